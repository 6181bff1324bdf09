"""Where the dataset format lived before it moved below the localiser: :mod:`speakerloc.dataset`.

Kept as a re-export for the callers outside this package's owners (``selfsup.defaults``, the
demo pipeline, the ``collect`` and ``train-localiser`` commands); new code imports
:mod:`speakerloc.dataset`.
"""

from __future__ import annotations

from ..dataset import *  # noqa: F403
from ..dataset import __all__  # noqa: F401
