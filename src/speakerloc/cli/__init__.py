"""The ``speakerloc`` command. Each sub-command lives in its own module of this package."""

from __future__ import annotations

import functools
import math
import sys
import warnings

from ..errors import InputError as SpeakerlocInputError
from ..errors import SpeakerlocError, TruncatedInputWarning
from ._app import app

# Importing a module registers its commands on ``app``.
# command modules: one import line each (keep sorted)
from . import attend  # noqa: F401,E402
from . import collect  # noqa: F401,E402
from . import correlate  # noqa: F401,E402
from . import demo  # noqa: F401,E402
from . import enhance  # noqa: F401,E402
from . import evaluate  # noqa: F401,E402
from . import localiser  # noqa: F401,E402
from . import models  # noqa: F401,E402
from . import multisource  # noqa: F401,E402
from . import policy  # noqa: F401,E402
from . import run  # noqa: F401,E402
from . import simulate  # noqa: F401,E402
from . import yarp  # noqa: F401,E402


def _one_line(text: str) -> str:
    return "; ".join(s.strip() for s in str(text).splitlines() if s.strip())


def _refuse_non_finite(callback):
    """Wrap a command so that a NaN or inf float option is refused before any work is done
    (``--snr nan`` made noiseless scenes and wrote NaN into JSON); typer still reads the
    command's own signature through ``__wrapped__``."""
    @functools.wraps(callback)
    def checked(*args, **kwargs):
        for name, v in kwargs.items():
            for x in v if isinstance(v, (tuple, list)) else (v,):
                if isinstance(x, float) and not math.isfinite(x):
                    raise SpeakerlocInputError(f"--{name.replace('_', '-')} {x}: expected a finite number")
        return callback(*args, **kwargs)

    return checked


for _cmd in app.registered_commands:
    _cmd.callback = _refuse_non_finite(_cmd.callback)


def main(argv: list[str] | None = None) -> int:
    """Entry point: typed errors (and OSError on a user's path) become one line on stderr and
    exit status 2, never a traceback.

    Usage errors (unknown command, bad option) are click's own: a usage line and status 2.
    """
    show = warnings.showwarning

    def one_line(message, category, *args, **kwargs):
        if issubclass(category, TruncatedInputWarning):  # a note for the user, not a code location
            print(f"warning: {message}", file=sys.stderr)
        else:
            show(message, category, *args, **kwargs)

    warnings.showwarning = one_line
    try:
        app(args=argv, prog_name="speakerloc")
    except SpeakerlocError as exc:
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:  # a path the user gave: unreadable, a folder, disk full, ...
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        what = exc.strerror or str(exc) or type(exc).__name__
        print(f"error: {_one_line(where + what)}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # standalone mode always ends here: --help, usage errors, success
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    finally:
        warnings.showwarning = show
    return 0


if __name__ == "__main__":
    sys.exit(main())
