"""The whole loop in one run: attention → policy → self-labelling → localiser → report.

``speakerloc demo`` (``make demo``) calls :func:`run_demo`, which runs the stages below in order
and writes a run folder ``runs/<name>/``:

``config.json``            the :class:`DemoConfig` that reproduces the run (written first)
``metrics.partial.json``   the metrics of the stages done so far (after every stage), replaced by
``metrics.json``           the headline numbers of every stage (written atomically at the end)
``report.html``            one self-contained page (figures inline, no server needed)
``*.png``                  every figure of the report
``binaural.wav``           the demo scene as the robot's two ears hear it (48 kHz, 0 = left)
``attended.wav``           the voice the map attends to, enhanced (16 kHz mono; attention stage)
``policy/``, ``dataset/``, ``localiser.pt`` ...   the artefacts of the stages

One attention setting, :attr:`DemoConfig.attention` (default :data:`speakerloc.config.ATTENTION`),
serves every stage: Fig. 1's map, the tracks, the policy's and the bypass's episodes, the
collection and the Bayesian baseline of the localiser; ``config.json`` records it.

Every stage is a function ``stage_<name>(cfg, out, ctx)`` that can be called alone: it takes the
configuration, the run folder and a :class:`RunContext` (objects earlier stages left behind; a
stage rebuilds what it needs from ``cfg`` and ``out`` when they are absent) and returns a
:class:`StageResult` (its metrics dict, its figures, the text and tables of its report section).

==============  ====================================================================================
stage           what it does
==============  ====================================================================================
scene           a default scene from the seed: 2-3 real talking faces taking turns, a reverberant
                room, diffuse real noise; renders what the iCub's free-field pair hears while
                the head turns
attention       the Bayesian azimuth map over that audio (paper Fig. 1), the fuzzy locations (Fig. 2)
sync            who is talking: a real frame of one talker's clip with its landmarks (Fig. 3),
                mouth area over the speech envelope (Fig. 4), R_corr per face over time (Fig. 5)
policy          the shipped head policy (or a freshly trained one) against the scripted and random
                baselines on the same full-fidelity episodes
collect         a self-supervised dataset collected with that policy, and its label quality
localiser       the deep localiser trained on it, against the Bayesian map and GCC-PHAT on held-out
                voices at fixed directions, and the bypass (localiser → head) against the policy
tracks          several talkers at once: tracks over the mixture map (Fig. 6), OSPA and identity
                switches beside tracking the single map maximum
report          ``report.html`` and ``metrics.json``
==============  ====================================================================================

The package, a module a job:

==============  ====================================================================================
``config``      :class:`DemoConfig`
``context``     :class:`StageResult`, :class:`RunContext`, the progress bars
``fmt``         how the report writes numbers
``scene``, ``attention``, ``sync``, ``policy``, ``collect``, ``localiser``, ``tracks``, ``report``
                one stage each
``run``         :data:`STAGES` and :func:`run_demo`
==============  ====================================================================================

The figures are :mod:`speakerloc.report`'s, the room of the localiser's evaluation
:func:`speakerloc.world.roomset.icub_room_set`, the browser check
:mod:`speakerloc.report.browser`, the JSON :mod:`speakerloc.runfolder`'s. Importing the package
loads what the stages run on (torch, SciPy, the simulator): the CLI imports it inside the
``demo`` command, so that ``speakerloc`` starts without them.

References
----------
Gonzalez-Billandon, Grasse, Tata, Sciutti, Rea (2020), "Self-supervised reinforcement learning for
speaker localisation with the iCub humanoid robot" (the loop, Figs. 1-5).
"""

from __future__ import annotations

from ..report.browser import find_chromium, screenshot_report
from ..report.selfsup import plot_label_errors
from ..runfolder import write_json
from ..world.roomset import icub_room_set
from .attention import attended_voice, stage_attention
from .collect import stage_collect
from .config import DemoConfig
from .context import Bars, RunContext, StageResult
from .localiser import stage_localiser
from .policy import stage_policy
from .report import headlines, stage_report
from .run import STAGES, run_demo
from .scene import build_scene, head_commands, stage_scene
from .sync import stage_sync
from .tracks import stage_tracks

__all__ = [
    "DemoConfig", "StageResult", "RunContext", "Bars", "STAGES", "stage_scene", "stage_attention", "stage_sync",
    "stage_policy", "stage_collect", "stage_localiser", "stage_tracks", "stage_report", "run_demo", "write_json",
    "icub_room_set", "screenshot_report", "find_chromium", "build_scene", "head_commands", "headlines",
    "attended_voice", "plot_label_errors",
]
