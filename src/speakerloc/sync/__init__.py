"""Who is talking: synchrony of each face's mouth with the sound.

- :mod:`~speakerloc.sync.paper`: the paper's R_corr (mouth area vs. broadband envelope,
  Pearson r, calibrated p), the lag search, and the per-face :class:`LagTracker`.
- :mod:`~speakerloc.sync.features`: mouth features from landmarks, audio band envelopes and the
  beam steered at a face.
- :mod:`~speakerloc.sync.model`: the FaceSync-style canonical correlation of the two.
- :mod:`~speakerloc.sync.decision`: the sequential decision over {nobody, face_1..face_n}.

Everything the package offered as a single module (``speakerloc.sync.r_corr`` etc.) is still
importable from here.
"""

from .paper import (  # noqa: F401
    DETREND_HZ,
    MIN_ENV_STD,
    MIN_MOUTH_STD,
    TRACK_LAG_STEP_S,
    TRACK_MAX_LAG_S,
    TRACK_TAU_S,
    CorrResult,
    LagTracker,
    WindowCorr,
    active_speaker,
    correlate_windows,
    effective_n,
    estimate_lag,
    lag_curve,
    nonstationary_factor,
    pearson_p,
    r_corr,
    r_corr_env,
    windows,
)
