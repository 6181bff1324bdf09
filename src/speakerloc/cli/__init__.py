"""The ``speakerloc`` command. Each sub-command lives in its own module of this package."""

from __future__ import annotations

import sys

from ..errors import SpeakerlocError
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
from . import policy  # noqa: F401,E402
from . import run  # noqa: F401,E402
from . import simulate  # noqa: F401,E402
from . import yarp  # noqa: F401,E402


def main(argv: list[str] | None = None) -> int:
    """Entry point: typed errors become one clear line and exit status 2.

    Usage errors (unknown command, bad option) are click's own: a usage line and status 2.
    """
    try:
        app(args=argv, prog_name="speakerloc")
    except SpeakerlocError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # standalone mode always ends here: --help, usage errors, success
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
