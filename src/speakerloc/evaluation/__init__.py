"""Localisation evaluation on measured heads: real speech, measured HRIR/BRIR, real diffuse noise.

Each speech recording is rendered from each measured direction of a SOFA set, cut into segments,
mixed with a diffuse noise field built from real noise recordings at a given SNR, and localised by
every method of :mod:`speakerloc.audio.doa`. Silent segments (speech pauses) are skipped by an
energy gate on the dry source, so the same segments are used at every direction and by every method.

Metrics (per method)
--------------------
``mae_deg``         mean absolute front-hemifield error (deg): both the estimate and the truth are
                    folded onto [-90, 90] first, because two ears cannot tell front from back.
``within_5``        percent of segments with that error <= 5°.
``within_10``       percent of segments with that error <= 10°.
``front_back``      percent of segments with a front/back confusion: the estimate is nearer the
                    truth's mirror image across the interaural axis (``180° - θ``) than the truth
                    itself. Front-only methods score 0 while the truth is in front, and 100 % for
                    sources behind (off the interaural axis). This is stricter than "more than 90°
                    from the truth", which would count a left/right error (-80° for 80°) and miss
                    the mirror image of a source at 120° (60°).
``ms_per_segment``  mean wall-clock time of one ``locate`` call (ms).
``n``               number of segments scored.

References
----------
The protocol follows the static evaluation of binaural localisers with measured HRTFs, e.g.
T. May, S. van de Par, A. Kohlrausch, "A probabilistic model for robust localization based on a
binaural auditory front-end", IEEE TASLP 19(1), 2011.
"""

from __future__ import annotations

# the package's names, re-exported ("x as x": explicit re-exports, see PEP 484)
from .inputs import AUDIO_SUFFIXES as AUDIO_SUFFIXES
from .inputs import active_segment_starts as active_segment_starts
from .inputs import audio_files_in as audio_files_in
from .inputs import parse_azimuths as parse_azimuths
from .inputs import select_directions as select_directions
from .run import DEFAULT_METHODS as DEFAULT_METHODS
from .run import evaluate_localisation as evaluate_localisation
from .scores import SUMMARY_KEYS as SUMMARY_KEYS
from .scores import EvaluationResult as EvaluationResult
from .scores import MethodScores as MethodScores
from .scores import front_back_confusion as front_back_confusion
from .scores import score_localisers as score_localisers
from .segments import Segment as Segment
from .segments import iter_segments as iter_segments
