"""The voice split, decided once: which voices may be heard in training data, which are held out.

Collection scenes use training voices only (:func:`check_training_voices` is called on every
scene); ``evaluate-localisation`` on held-out voices uses the shared speech recordings (all of
them test voices) or the test clips.
"""

from __future__ import annotations

from pathlib import Path

from ..data import av_clips, speech_files
from ..errors import DataNotFoundError, InputError

__all__ = ["TRAIN_CLIPS", "TEST_CLIPS", "TEST_SPEECH", "training_clips", "test_clips", "test_speech_files",
           "check_training_voices"]

#: Talking-face clips (paths under ``shared/data/av``) whose voices may appear in collection
#: scenes, i.e. in training data: the GRID studio recordings (about ten speakers). Their mouth
#: tracks follow their audio closely (own-audio R_corr about 0.5 over 2 s windows), which the
#: confirmation by R_corr needs; the news clips' tracks correlate weakly with their audio
#: (-0.1 to 0.3), so they would mostly time out.
TRAIN_CLIPS: tuple[str, ...] = (
    "grid/bbaf2n.mpg", "grid/brbk7n.mpg", "grid/id2_vcd_swwp2s.mpg", "grid/lbax4n.mpg",
    "grid/lbbc2a.mpg", "grid/lrwp9a.mpg", "grid/lwbsza.mpg", "grid/pwij3p.mpg", "grid/sbia1a.mpg",
    "grid/sbwe5n.mpg", "grid/swiz3n.mpg",
)
#: Talking-face clips held out of training (other people: BBC television and news speech).
TEST_CLIPS: tuple[str, ...] = (
    "lrs2/00001.mp4", "lrs2/00004.mp4", "lrs2/00016.mp4", "lrs2/00019.mp4", "lrs2/00024.mp4",
    "retalking/face1.mp4", "retalking/face2.mp4", "retalking/face3.mp4", "retalking/face4.mp4",
    "retalking/face5.mp4",
)
#: Speech recordings (``shared/data/speech``): none is ever used for training; they are the
#: held-out voices of ``evaluate-localisation`` (its default ``--speech`` folder).
TEST_SPEECH: tuple[str, ...] = (
    "cmu_arctic_us_aew_a0001.wav", "cmu_arctic_us_aew_a0002.wav", "cmu_arctic_us_aew_a0003.wav",
    "cmu_arctic_us_axb_a0004.wav", "cmu_arctic_us_axb_a0005.wav", "cmu_arctic_us_axb_a0006.wav",
    "picovoice_test_de.wav", "picovoice_test_es.wav",
    "sisec2011_dev1_female4_src_1.wav", "sisec2011_dev1_female4_src_2.wav",
    "sisec2011_dev1_female4_src_3.wav", "sisec2011_dev1_female4_src_4.wav",
    "sisec2011_dev1_male4_src_1.wav", "sisec2011_dev1_male4_src_2.wav",
    "sisec2011_dev1_male4_src_3.wav", "sisec2011_dev1_male4_src_4.wav",
    "vctk_p286_011.wav",
)


def _av_key(path) -> str:
    p = Path(path)
    return f"{p.parent.name}/{p.name}"


def training_clips() -> list[Path]:
    """The training clips that exist in the shared data (raises when none does)."""
    found = {_av_key(p): p for p in av_clips()}
    out = [found[k] for k in TRAIN_CLIPS if k in found]
    if not out:
        raise DataNotFoundError("none of the training clips (speakerloc.selfsup.voices.TRAIN_CLIPS) "
                                "is in the shared data's av/ folder")
    return out


def test_clips() -> list[Path]:
    """The held-out talking-face clips present in the shared data."""
    return [p for p in av_clips() if _av_key(p) in TEST_CLIPS]


def test_speech_files() -> list[Path]:
    """The held-out speech recordings present in the shared data."""
    return [p for p in speech_files() if p.name in TEST_SPEECH]


def check_training_voices(paths) -> None:
    """Raise InputError when a held-out voice is among ``paths`` (collection scenes call this)."""
    bad = [str(p) for p in paths
           if _av_key(p) in TEST_CLIPS or Path(p).name in TEST_SPEECH or _av_key(p) not in TRAIN_CLIPS]
    if bad:
        raise InputError(f"held-out (or unknown) voices in a collection scene: {bad}; "
                         "expected only speakerloc.selfsup.voices.TRAIN_CLIPS")
