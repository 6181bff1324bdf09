"""``python -m speakerloc``: the same as the ``speakerloc`` command."""

import sys

from .cli import main

sys.exit(main())
