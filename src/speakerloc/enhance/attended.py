"""The attended voice of a live run, streamed into ``attended.wav`` as the loop goes.

:class:`AttendedVoice` takes each chunk of the robot's ears with the chunk's :class:`Percept` and
steers an :class:`~speakerloc.enhance.core.Enhancer` at the attended talker. Where the direction
comes from is a parameter (``source``):

``"track"``     the attended track of the multi-talker tracker (``tracks=``: a callable giving the
                current :class:`speakerloc.tracking.Track` list, e.g. a track-driven controller's
                ``tracker.tracks``; or ``percept.tracks`` when the percept carries them): the one
                talking, else the active one, nearest to where the head looks; steered at its room
                direction minus the head's current pan;
``"map"``       the Bayesian map's maximum (``percept.azimuth_ego``) while speech is detected;
``"fixation"``  straight ahead (0°) while a face is centred — the head's fixation target — else
                the map's maximum;
``"auto"``      (default) ``"track"`` when tracks are there, else ``"map"``.

Between detections the last direction holds. The ears are low-passed and decimated to 16 kHz
first when their rate is a multiple of it (speech needs no more, and it costs a ninth), by a
stateful FIR so that chunk edges leave no trace. ``attended.wav`` is written to
a temporary beside it (:func:`speakerloc.atomic.atomic_path`) and renamed when the run
closes cleanly (removed otherwise), beside
``attended_steering.json`` (the direction used over time, readable by ``speakerloc enhance --track``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import soundfile as sf

from ..atomic import atomic_path, write_json
from ..audio.headmodel import wrap_deg
from ..audio.streaming import StreamDecimator
from ..errors import InputError
from .core import EnhanceConfig, Enhancer

SOURCES = ("auto", "track", "map", "fixation")
#: Output rate (Hz) when the input rate is a whole multiple of it.
OUT_SR = 16_000


def attended_azimuth(percept, *, source: str = "auto", tracks=None) -> tuple[float | None, str]:
    """The attended direction (deg, head frame) in one percept, and where it came from.

    ``tracks``: the tracker's current tracks (default ``percept.tracks`` when it has them).
    Returns ``(None, "none")`` when the percept says nothing (no speech, no track).
    """
    if source not in SOURCES:
        raise InputError(f"attended source {source!r}: expected one of {list(SOURCES)}")
    if tracks is None:
        tracks = getattr(percept, "tracks", None)
    if source in ("auto", "track") and tracks:
        talking = [t for t in tracks if getattr(t, "talking", False)]
        pool = talking or [t for t in tracks if getattr(t, "active", False)]
        if pool:
            head = getattr(percept, "head", None)
            pan = float(head[0]) if head is not None else None

            def ego(t):
                # the head may have turned since the track's last update: its room direction is what holds
                return float(wrap_deg(t.azimuth_world - pan)) if pan is not None else float(wrap_deg(t.azimuth_ego))

            best = min(pool, key=lambda t: abs(ego(t)))
            return ego(best), "track"
    if source == "fixation" and getattr(percept, "centred", False):
        return 0.0, "fixation"
    if getattr(percept, "speech_active", False) and getattr(percept, "azimuth_ego", None) is not None:
        return float(wrap_deg(percept.azimuth_ego)), "map"
    return None, "none"


class AttendedVoice:
    """Streams the enhanced voice of the attended talker of a live run into a WAV file.

    Parameters
    ----------
    path : path
        The WAV to write (``attended.wav`` of the run folder).
    head : str, HeadModel, HRIRSet or path
        Whose transfer functions steer the filter (default the iCub's free-field pair).
    config : EnhanceConfig, optional
    source : str
        Where the direction comes from (:data:`SOURCES`).
    tracks : callable, optional
        ``tracks() -> list of Track``: the multi-talker tracker's current tracks.
    """

    def __init__(self, path, *, head="icub", config: EnhanceConfig | None = None, source: str = "auto",
                 tracks=None):
        if source not in SOURCES:
            raise InputError(f"attended source {source!r}: expected one of {list(SOURCES)}")
        self.path = Path(path)
        self.head, self.config, self.source = head, config or EnhanceConfig(), source
        self._tracks = tracks
        self._enh: Enhancer | None = None
        self._dec: StreamDecimator | None = None
        self._file = None
        self._az = 0.0
        self._steer: list[tuple[float, float, str]] = []
        self._n_in = 0
        self._skip = 0
        self.sr_in: int | None = None

    def _open(self, sr: int) -> None:
        self.sr_in = int(sr)
        factor = self.sr_in // OUT_SR if self.sr_in % OUT_SR == 0 else 1
        self._dec = StreamDecimator(factor, taps_per_phase=24)
        self._enh = Enhancer(self.sr_in // factor, head=self.head, config=self.config)
        # the file keeps the ears' clock: its sample k is ear sample k enhanced (the filter's
        # latency is dropped from its start, and flushed at the end)
        self._skip = self._enh.latency_samples
        # the one atomic-write helper, held open for the whole run (entered here, left in close)
        self._atomic = atomic_path(self.path)
        tmp = self._atomic.__enter__()
        self._file = sf.SoundFile(str(tmp), "w", samplerate=self._enh.sr, channels=1,
                                  subtype="PCM_24", format="WAV")

    def feed(self, samples, sr: int, percept=None, *, t: float | None = None) -> None:
        """One chunk of the ears (2, n) at ``sr`` and the percept computed from it (``t``: the
        chunk's start on the file's clock, default the samples fed so far)."""
        if self._enh is None:
            self._open(sr)
        elif int(sr) != self.sr_in:
            raise InputError(f"audio rate changed from {self.sr_in} to {sr} Hz during the run")
        tracks = self._tracks() if self._tracks is not None else None
        az, why = (attended_azimuth(percept, source=self.source, tracks=tracks) if percept is not None
                   else (None, "none"))
        if az is not None:
            self._az = az
        # stream time of the chunk's first sample: the file's own time axis
        tt = float(t) if t is not None else self._n_in / self.sr_in
        self._steer.append((round(tt, 4), round(self._az, 3), why))
        x = self._dec(np.asarray(samples, dtype=np.float64))
        self._n_in += np.shape(samples)[-1]
        if x.shape[1]:
            self._write(self._enh.process(x, azimuth_ego=self._az))

    def _write(self, y: np.ndarray) -> None:
        if self._skip:
            k = min(self._skip, y.size)
            y, self._skip = y[k:], self._skip - k
        if y.size:
            self._file.write(np.clip(y, -1.0, 1.0))

    def close(self, *, ok: bool = True) -> dict:
        """Flush and rename into place (``ok``), or remove the partial file. Returns what was written."""
        if self._file is None:
            return {}
        if ok:
            self._write(self._enh.flush(azimuth_ego=self._az))
        self._file.close()
        self._file = None
        if not ok:
            # leaving the context with an exception removes the temporary and keeps any old file
            self._atomic.__exit__(InterruptedError, InterruptedError("the run did not close cleanly"), None)
            return {}
        self._atomic.__exit__(None, None, None)
        steer = self.path.with_name(self.path.stem + "_steering.json")
        write_json(steer, {"t": [t for t, _, _ in self._steer], "azimuth_ego": [a for _, a, _ in self._steer],
                           "from": [w for _, _, w in self._steer]}, indent=None)
        froms = [w for _, _, w in self._steer]
        return {
            "attended": str(self.path), "attended_steering": str(steer), "sr": self._enh.sr,
            "seconds": round(self._n_in / self.sr_in, 3), "latency_ms": round(1e3 * self._enh.latency_samples / self._enh.sr, 1),
            "method": self.config.method, "source": self.source,
            "steered_from": {k: froms.count(k) for k in sorted(set(froms))},
        }
