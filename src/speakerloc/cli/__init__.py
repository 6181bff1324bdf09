"""The ``speakerloc`` command. Each sub-command lives in its own module of this package."""

from __future__ import annotations

import sys

from ..errors import SpeakerlocError
from ._app import app

# Importing a module registers its commands on ``app``.
# command modules: one import line each (keep sorted)
from . import attend  # noqa: F401,E402
from . import correlate  # noqa: F401,E402
from . import simulate  # noqa: F401,E402
from . import yarp  # noqa: F401,E402


def main(argv: list[str] | None = None) -> int:
    """Entry point: typed errors become one clear line and exit status 2."""
    try:
        app(args=argv, standalone_mode=False)
    except SpeakerlocError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except SystemExit as exc:  # --help and click's usage errors
        return int(exc.code or 0)
    except Exception as exc:
        import click

        if isinstance(exc, click.exceptions.ClickException):
            exc.show()
            return exc.exit_code
        if isinstance(exc, click.exceptions.Abort):
            return 130
        raise
    return 0


if __name__ == "__main__":
    sys.exit(main())
