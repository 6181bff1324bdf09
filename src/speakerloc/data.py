"""Where the shared real data lives (``../shared/data`` beside the project, or ``$SPEAKERLOC_DATA``).

Nothing is downloaded: tests, benchmarks and the demo read third-party recordings from there.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from .errors import DataNotFoundError

ENV_VAR = "SPEAKERLOC_DATA"


@lru_cache(maxsize=1)
def data_dir() -> Path:
    """Return the shared data folder.

    Looks at ``$SPEAKERLOC_DATA``, then for ``shared/data`` beside any parent of the working
    directory or of this package's source.
    """
    env = os.environ.get(ENV_VAR)
    if env:
        p = Path(env).expanduser()
        if not p.is_dir():
            raise DataNotFoundError(f"${ENV_VAR}={env!r} is not a folder; expected the shared data folder")
        return p
    starts = [Path.cwd().resolve(), Path(__file__).resolve()]
    for start in starts:
        for parent in [start, *start.parents]:
            cand = parent / "shared" / "data"
            if cand.is_dir() and (cand / "README.md").exists():
                return cand
    raise DataNotFoundError(
        "shared data not found: expected a folder 'shared/data' beside the project "
        f"(e.g. ../shared/data) or ${ENV_VAR} pointing to it"
    )


def data_path(*parts: str) -> Path:
    """Path of a file inside the shared data folder; raises if it does not exist."""
    p = data_dir().joinpath(*parts)
    if not p.exists():
        raise DataNotFoundError(f"{p} does not exist in the shared data folder {data_dir()}")
    return p


def speech_files() -> list[Path]:
    """The real speech recordings (mono WAV), sorted by name."""
    return sorted(data_path("speech").glob("*.wav"))


def noise_files() -> list[Path]:
    """The real background-noise recordings (mono WAV), sorted by name."""
    return sorted(data_path("noise").glob("*.wav"))


def av_clips() -> list[Path]:
    """The real talking-face clips with their audio, sorted by path."""
    root = data_path("av")
    return sorted(p for p in root.rglob("*") if p.suffix in {".mpg", ".mp4"})


def portable_path(path) -> str:
    """``path`` as a string another machine can read: never an absolute path of this one.

    Inside the shared data folder it becomes ``$SPEAKERLOC_DATA/<relative>``; inside this
    project's checkout (the folder holding ``src/speakerloc``) or the working directory, a path
    relative to it; anything else is returned as given. Provenance written into models,
    recipes and results goes through here, so a shipped file names no one's home folder.
    """
    p = Path(path).expanduser()
    try:
        r = p.resolve()
    except OSError:
        return str(path)
    try:
        roots = [(data_dir().resolve(), f"${ENV_VAR}/")]
    except DataNotFoundError:
        roots = []
    roots += [(_PROJECT_ROOT, ""), (Path.cwd().resolve(), "")]
    for root, prefix in roots:
        if r == root or root in r.parents:
            return prefix + r.relative_to(root).as_posix()
    return str(path)


# the checkout this module was imported from (src/speakerloc/data.py → the project)
_PROJECT_ROOT = Path(__file__).resolve().parents[2]
