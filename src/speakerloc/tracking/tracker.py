"""Talkers as tracks in the room's frame: a Kalman filter per track, gating, global nearest neighbour.

Each frame brings a set of source hypotheses (world azimuths, from the streaming mixture map,
:class:`speakerloc.audio.multisource.MultiSourceMap`). :class:`TalkerTracker` keeps one constant-velocity
Kalman filter per talker over the world azimuth (deg, deg/s), wrapped on the circle:

- **predict** every frame (the process noise grows the track's uncertainty while it is silent, and
  its velocity decays towards zero, so that a silent talker stays where it was last heard);
- **gate**: a detection can update a track only when its squared Mahalanobis distance to the
  track's predicted azimuth is below :data:`GATE_CHI2` (99 % of a χ² with 1 degree of freedom);
- **assign** by global nearest neighbour (``scipy.optimize.linear_sum_assignment`` over the gated
  squared distances: each detection to at most one track and back);
- **birth**: an unassigned detection far enough from every confirmed track starts a tentative
  track, confirmed after ``confirm_hits`` hits, dropped when it is not confirmed within
  ``tentative_s``;
- **death**: a confirmed track that no detection has updated for ``max_silence_s`` seconds is
  deleted (a talker who paused for breath keeps their track and id, one who left does not).

Tracks are also joined to the camera's face tracks (nearest face in world azimuth within
``face_gate_deg``, by the same assignment) and to who-is-talking (a face's R_corr decision,
:mod:`speakerloc.sync`), so that the controller and the enhancement know which track is the face
that talks.

The published, stable view of a track is the frozen :class:`Track`; :meth:`TalkerTracker.update`
returns the confirmed ones.

References
----------
Y. Bar-Shalom, X.-R. Li, T. Kirubarajan, *Estimation with Applications to Tracking and Navigation*,
Wiley 2001 (Kalman filter, gating, GNN). F. Grondin, F. Michaud, "Lightweight and optimized sound
source localization and tracking methods for open and closed microphone array configurations",
Robotics and Autonomous Systems 113, 2019 (ODAS: SRP-PHAT peaks + tracker with birth and death).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..errors import InputError
from ..inputs import finite_number

__all__ = ["Track", "Detection", "TalkerTracker", "GATE_CHI2"]

#: Gate on the squared Mahalanobis distance of a detection to a track (χ²₁ at 99 %).
GATE_CHI2 = 6.63
_BIG = 1e9


def _wrap(a):
    """Wrap degrees to [-180, 180)."""
    return (np.asarray(a, dtype=np.float64) + 180.0) % 360.0 - 180.0


@dataclass(frozen=True)
class Detection:
    """One source hypothesis of one frame.

    Attributes
    ----------
    azimuth_world : float
        Direction in the room (deg, positive left).
    score : float
        The detector's strength (for the map peaks: peak mass over the uniform map's).
    """

    azimuth_world: float
    score: float = 1.0


@dataclass(frozen=True)
class Track:
    """A talker as the tracker sees it at time ``t`` (the stable API other modules steer with).

    Attributes
    ----------
    id : int
        Unique within one tracker (never reused), stable over the track's life.
    azimuth_world : float
        Filtered direction in the room (deg, positive left, in [-180, 180)).
    azimuth_ego : float
        The same relative to the head at ``t`` (``world - pan``, wrapped): where to steer a
        spatial filter or the head.
    elevation : float or None
        Elevation (deg, positive up) of the joined face, when there is one; the audio map is
        azimuth-only.
    active : bool
        A detection updated the track within the last ``active_hold_s`` (the talker is heard now).
    face_id : int or None
        Track id of the joined camera face (:class:`~speakerloc.perception.Percept` ``faces``).
    talking : bool
        Heard now and, when a face is joined, that face is the one who-is-talking says talks.
    t : float
        Time of this state (s, the stream's clock).
    t_birth, t_last : float
        When the track was born and when a detection last updated it (s).
    std_deg : float
        Standard deviation of the filtered azimuth (deg).
    velocity_deg_s : float
        Filtered angular velocity in the room (deg/s, positive = moving left).
    hits : int
        Detections that have updated the track.
    """

    id: int
    azimuth_world: float
    azimuth_ego: float
    elevation: float | None
    active: bool
    face_id: int | None
    talking: bool
    t: float
    t_birth: float
    t_last: float
    std_deg: float
    velocity_deg_s: float
    hits: int

    def to_dict(self) -> dict:
        """JSON-ready dict of the fields (floats rounded to 0.01)."""
        d = {}
        for k, v in self.__dict__.items():
            d[k] = round(v, 2) if isinstance(v, float) else v
        return d


class _KF:
    """Constant-velocity Kalman filter on a wrapped angle (state: deg, deg/s)."""

    __slots__ = ("x", "P")

    def __init__(self, az: float, *, std0: float, vstd0: float):
        self.x = np.array([float(_wrap(az)), 0.0])
        self.P = np.diag([std0**2, vstd0**2])

    def predict(self, dt: float, q: float, tau: float, *, coasting: bool = False) -> None:
        if dt <= 0:
            return
        decay = math.exp(-dt / tau) if coasting else 1.0
        F = np.array([[1.0, dt], [0.0, decay]])
        Q = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        self.x = F @ self.x
        self.x[0] = float(_wrap(self.x[0]))
        self.P = F @ self.P @ F.T + Q

    def innovation(self, z: float, r: float) -> tuple[float, float]:
        """(ν, S): wrapped innovation (deg) and its variance (deg²)."""
        return float(_wrap(z - self.x[0])), float(self.P[0, 0] + r)

    def update(self, z: float, r: float) -> None:
        nu, s = self.innovation(z, r)
        k = self.P[:, 0] / s
        self.x = self.x + k * nu
        self.x[0] = float(_wrap(self.x[0]))
        self.P = self.P - np.outer(k, self.P[0, :])
        self.P = 0.5 * (self.P + self.P.T)


class _TrackState:
    __slots__ = ("id", "kf", "t_birth", "t_last", "hits", "confirmed", "face_id", "elevation", "face_talking")

    def __init__(self, tid: int, kf: _KF, t: float):
        self.id, self.kf, self.t_birth, self.t_last = tid, kf, t, t
        self.hits, self.confirmed = 1, False
        self.face_id, self.elevation, self.face_talking = None, None, None


def _positive(name: str, v, *, allow_zero: bool = False) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a number, got {v!r}") from exc
    if not math.isfinite(f) or f < 0 or (f == 0 and not allow_zero):
        raise InputError(f"{name} must be a {'non-negative' if allow_zero else 'positive'} finite number, got {v!r}")
    return f


class TalkerTracker:
    """Multi-talker tracker in the room's frame (Kalman per track, χ² gating, GNN, birth/death).

    Parameters
    ----------
    meas_std_deg : float
        Standard deviation of a detection's azimuth (deg).
    accel_std_deg_s2 : float
        Process noise: white angular acceleration (deg/s²); sets how fast a talker may move
        and how fast a silent track's uncertainty grows.
    velocity_tau_s : float
        A track silent for more than ``active_hold_s`` has its velocity decay with this time
        constant (s).
    confirm_hits : int
        Hits that confirm a tentative track.
    tentative_s : float
        A tentative track not confirmed within this time (s) after its birth is dropped.
    max_silence_s : float
        A confirmed track not updated for this long (s) dies.
    birth_exclusion_deg : float
        No birth within this angle (deg) of a confirmed track (its side lobes, not a new talker).
    active_hold_s : float
        A track is ``active`` for this long (s) after its last update.
    max_std_deg : float
        Cap on a coasting track's azimuth standard deviation (deg), so that a long silence does
        not open its gate to the whole room.
    face_gate_deg : float
        A face joins a track when their world azimuths are within this angle (deg).
    merge_deg : float
        Two confirmed tracks that come closer than this (deg) are one talker: the younger is
        dropped and the older keeps its id.

    Examples
    --------
    >>> tr = TalkerTracker()
    >>> for t, dets in frames:                  # dets: world azimuths (deg) of one frame
    ...     tracks = tr.update(t, dets, pan_deg=pan)
    ...     [(k.id, k.azimuth_world, k.active) for k in tracks]
    """

    def __init__(
        self,
        *,
        meas_std_deg: float = 4.0,
        accel_std_deg_s2: float = 20.0,
        velocity_tau_s: float = 0.5,
        confirm_hits: int = 3,
        tentative_s: float = 0.6,
        max_silence_s: float = 5.0,
        birth_exclusion_deg: float = 15.0,
        active_hold_s: float = 0.3,
        max_std_deg: float = 20.0,
        face_gate_deg: float = 12.0,
        merge_deg: float = 10.0,
    ):
        self.r = _positive("meas_std_deg", meas_std_deg) ** 2
        self.q = _positive("accel_std_deg_s2", accel_std_deg_s2) ** 2
        self.tau = _positive("velocity_tau_s", velocity_tau_s)
        if isinstance(confirm_hits, bool) or not isinstance(confirm_hits, (int, np.integer)) or confirm_hits < 1:
            raise InputError(f"confirm_hits must be a positive integer, got {confirm_hits!r}")
        self.confirm_hits = int(confirm_hits)
        self.tentative_s = _positive("tentative_s", tentative_s)
        self.max_silence_s = _positive("max_silence_s", max_silence_s)
        self.birth_exclusion_deg = _positive("birth_exclusion_deg", birth_exclusion_deg, allow_zero=True)
        self.active_hold_s = _positive("active_hold_s", active_hold_s, allow_zero=True)
        self.max_std_deg = _positive("max_std_deg", max_std_deg)
        self.face_gate_deg = _positive("face_gate_deg", face_gate_deg)
        self.merge_deg = _positive("merge_deg", merge_deg, allow_zero=True)
        self.reset()

    def reset(self) -> None:
        """Forget every track (a new stream); ids restart from 1."""
        self._tracks: list[_TrackState] = []
        self._next_id = 1
        self._t: float | None = None
        self._pan = 0.0

    # -- the frame step ------------------------------------------------------------------------
    def update(self, t: float, detections=(), *, pan_deg: float = 0.0, faces=None, talking=None) -> list[Track]:
        """Advance to time ``t`` and take one frame's detections.

        Parameters
        ----------
        t : float
            Frame time (s), not earlier than the previous frame's.
        detections : sequence of float or Detection
            World azimuths (deg, positive left) of this frame's source hypotheses; empty in silence.
        pan_deg : float
            Head pan at ``t`` (deg), for the tracks' ego azimuths.
        faces : sequence of (face_id, azimuth_world, elevation), optional
            The camera's faces in this frame, their directions in the room (deg).
        talking : mapping face_id -> bool, optional
            Who-is-talking: whether each face's R_corr says it talks.

        Returns
        -------
        list of Track
            The confirmed tracks, by id.
        """
        t = finite_number(t, "t", unit="seconds")
        if self._t is not None and t < self._t - 1e-9:
            raise InputError(f"frames must come in time order: t={t} after t={self._t}")
        if not math.isfinite(float(pan_deg)):
            raise InputError(f"pan_deg must be finite, got {pan_deg!r}")
        z = np.array([d.azimuth_world if isinstance(d, Detection) else float(d) for d in detections], dtype=np.float64)
        if z.size and not np.all(np.isfinite(z)):
            raise InputError("detections must be finite azimuths in degrees")
        dt = 0.0 if self._t is None else t - self._t
        self._t, self._pan = t, float(pan_deg)
        for tr in self._tracks:
            # a silent track's velocity decays: it stays near where the talker was last heard
            tr.kf.predict(dt, self.q, self.tau, coasting=(t - tr.t_last) > self.active_hold_s)
            cap = self.max_std_deg**2
            if tr.kf.P[0, 0] > cap:
                tr.kf.P[0, :] *= math.sqrt(cap / tr.kf.P[0, 0])
                tr.kf.P[:, 0] = tr.kf.P[0, :]
                tr.kf.P[0, 0] = cap
        assigned = self._assign(z)
        used = set()
        for ti, di in assigned:
            tr = self._tracks[ti]
            tr.kf.update(float(z[di]), self.r)
            tr.t_last = t
            tr.hits += 1
            if not tr.confirmed and tr.hits >= self.confirm_hits:
                tr.confirmed = True
            used.add(di)
        for di in range(z.size):
            if di in used:
                continue
            near = [abs(float(_wrap(z[di] - tr.kf.x[0]))) for tr in self._tracks if tr.confirmed]
            if near and min(near) < self.birth_exclusion_deg:
                continue
            self._tracks.append(_TrackState(self._next_id, _KF(z[di], std0=math.sqrt(self.r) * 1.5, vstd0=5.0), t))
            self._next_id += 1
        self._tracks = [
            tr for tr in self._tracks
            if (tr.confirmed and t - tr.t_last <= self.max_silence_s)
            or (not tr.confirmed and t - tr.t_birth <= self.tentative_s)
        ]
        self._merge()
        self.join_faces(faces, talking)
        return self.tracks

    def _merge(self) -> None:
        conf = sorted((tr for tr in self._tracks if tr.confirmed), key=lambda s: s.id)
        drop = set()
        for i, a in enumerate(conf):
            if a.id in drop:
                continue
            for b in conf[i + 1 :]:
                if b.id not in drop and abs(float(_wrap(a.kf.x[0] - b.kf.x[0]))) < self.merge_deg:
                    drop.add(b.id)
                    a.t_last = max(a.t_last, b.t_last)
        if drop:
            self._tracks = [tr for tr in self._tracks if tr.id not in drop]

    def _assign(self, z: np.ndarray) -> list[tuple[int, int]]:
        if not self._tracks or not z.size:
            return []
        cost = np.full((len(self._tracks), z.size), _BIG)
        for i, tr in enumerate(self._tracks):
            for j in range(z.size):
                nu, s = tr.kf.innovation(float(z[j]), self.r)
                d2 = nu * nu / s
                if d2 < GATE_CHI2:
                    # confirmed tracks win ties with tentative ones for the same detection
                    cost[i, j] = d2 + (0.0 if tr.confirmed else 1.0)
        rows, cols = linear_sum_assignment(cost)
        return [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if cost[r, c] < _BIG]

    def join_faces(self, faces, talking=None) -> None:
        """Join the confirmed tracks to the camera's faces (GNN on world azimuth, ``face_gate_deg``).

        Parameters
        ----------
        faces : sequence of (face_id, azimuth_world, elevation) or None
            None keeps the previous joins; an empty sequence clears them.
        talking : mapping face_id -> bool, optional
            Who-is-talking per face.
        """
        conf = [tr for tr in self._tracks if tr.confirmed]
        if faces is None:
            return
        faces = list(faces)
        for tr in conf:
            tr.face_id, tr.elevation, tr.face_talking = None, None, None
        if not faces or not conf:
            return
        cost = np.full((len(conf), len(faces)), _BIG)
        for i, tr in enumerate(conf):
            for j, (_, az, _) in enumerate(faces):
                d = abs(float(_wrap(float(az) - tr.kf.x[0])))
                if d <= self.face_gate_deg:
                    cost[i, j] = d
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols, strict=True):
            if cost[r, c] < _BIG:
                fid, _, el = faces[c]
                conf[r].face_id = int(fid)
                conf[r].elevation = None if el is None else float(el)
                conf[r].face_talking = None if talking is None else bool(dict(talking).get(fid, False))

    # -- views -----------------------------------------------------------------------------------
    def _view(self, tr: _TrackState) -> Track:
        t = self._t if self._t is not None else tr.t_last
        active = (t - tr.t_last) <= self.active_hold_s + 1e-9
        talking = active and (tr.face_talking is None or tr.face_talking)
        az = float(_wrap(tr.kf.x[0]))
        return Track(
            id=tr.id, azimuth_world=az, azimuth_ego=float(_wrap(az - self._pan)), elevation=tr.elevation,
            active=bool(active), face_id=tr.face_id, talking=bool(talking), t=float(t), t_birth=tr.t_birth,
            t_last=tr.t_last, std_deg=float(math.sqrt(max(tr.kf.P[0, 0], 0.0))),
            velocity_deg_s=float(tr.kf.x[1]), hits=tr.hits,
        )

    @property
    def tracks(self) -> list[Track]:
        """The confirmed tracks now, by id."""
        return [self._view(tr) for tr in sorted(self._tracks, key=lambda s: s.id) if tr.confirmed]

    def track(self, track_id: int) -> Track | None:
        """The confirmed track with this id, or None when it is not (or no longer) there."""
        for tr in self._tracks:
            if tr.id == track_id and tr.confirmed:
                return self._view(tr)
        return None

    def with_pan(self, track: Track, pan_deg: float) -> Track:
        """``track`` with its ego azimuth recomputed for another head pan (deg)."""
        return replace(track, azimuth_ego=float(_wrap(track.azimuth_world - float(pan_deg))))
