"""No file the project ships names an absolute path of one machine.

Provenance inside models, recipes, results and docstrings must name data relative to the
project (``../shared/data/...``), by ``$SPEAKERLOC_DATA``, or relative to a run folder: a user
on another machine has other paths. Zip-based files (``.pt``, ``.zip``) are searched inside.
"""

from __future__ import annotations

import io
import re
import subprocess
import zipfile
from pathlib import Path

import pytest

from speakerloc.data import data_dir, portable_path

ROOT = Path(__file__).resolve().parents[1]
# an absolute path into a typical home, scratch or mount folder (not a URL, not "~/", not "$VAR/")
ABSOLUTE = re.compile(rb"(?<![\w.~$:/])/(?:work|home|root|Users|tmp|mnt|opt|var/folders)/[\w.+-]+")


def _tracked() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: nothing tracked to search")
    # tests may name impossible paths on purpose (e.g. /tmp/never_x for "does not exist")
    return [ROOT / f.decode() for f in out.split(b"\0") if f and not f.startswith(b"tests/")]


def _blobs(p: Path):
    b = p.read_bytes()
    if b[:4] == b"PK\x03\x04":
        with zipfile.ZipFile(io.BytesIO(b)) as z:
            for info in z.infolist():
                yield f"{p.name}:{info.filename}", z.read(info)
    else:
        yield p.name, b


def test_no_shipped_file_names_an_absolute_machine_path():
    hits = []
    for p in _tracked():
        if not p.is_file():
            continue
        for where, blob in _blobs(p):
            hits += [f"{p.relative_to(ROOT)} ({where}): {m.group().decode(errors='replace')}"
                     for m in ABSOLUTE.finditer(blob)]
    assert not hits, "absolute paths of one machine in tracked files:\n" + "\n".join(hits[:20])


def test_portable_path_names_data_by_the_variable_and_the_project_relatively(tmp_path):
    f = next(data_dir().joinpath("speech").glob("*.wav"))
    assert portable_path(f) == f"$SPEAKERLOC_DATA/speech/{f.name}"
    assert portable_path(ROOT / "src" / "speakerloc" / "data.py") == "src/speakerloc/data.py"
    outside = tmp_path / "x.pt"
    assert portable_path(outside) == str(outside)     # nothing to make it relative to: as given
