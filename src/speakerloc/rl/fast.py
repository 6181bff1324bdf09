"""The fast world: the episode's geometry, turns and head, without audio (for training).

Each step moves the head (at most its speed times the step, clamped to the neck limits, as the
simulator's kinematics do for a relative command), projects every face with the simulator's own
pinhole :class:`~speakerloc.world.camera.Camera`, builds the face grid M with
:func:`~speakerloc.vision.grid.face_grid`, and draws what the audio pipeline would have
perceived from a measured :class:`~speakerloc.rl.errormodel.ErrorModel`: the fuzzy location (or
nothing heard) given the true ego direction of the current talker, and the centred face's R_corr
given how much that face talked over the window. Consecutive R_corr windows overlap (1.4 of
1.6 s at 0.2 s steps), so each face's quantile follows a Gaussian AR(1) process of lag-one
correlation :data:`CORR_RHO` instead of being drawn afresh at every step. With the ``"cca"``
perception and a model measured with it, the drawn value is the decision's posterior for the
centred face, which the Percept's ``speaker`` names when it reaches the decision's confidence
(:mod:`speakerloc.rl.errormodel`). It returns the same
:class:`~speakerloc.perception.Percept` as the full world, so the environment, the reward and the
controllers cannot tell the two apart (except for ``map``, which is None here).

It reads the episode spec (the truth) by design: it *is* the simulator. The policy sees only the
Percepts it returns.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.special import ndtr

from ..config import CameraConfig, HeadConfig
from ..errors import SpeakerlocWarning
from ..perception import Percept, nearest_centre_face
from ..sync.decision import CONFIDENCE, Decision
from ..vision.grid import face_grid
from ..world.camera import Camera
from ..world.geometry import direction_vector, head_rotation, vector_direction
from .env import EnvConfig
from .errormodel import (
    NONE,
    SEEN_WINDOW_S,
    ErrorModel,
    SeenTalk,
    TalkerKey,
    load_default,
    talk_fraction,
)
from .scenario import EpisodeSpec

_EYE = np.eye(5, dtype=np.float32)
#: Lag-one correlation of a face's R_corr quantile between steps (overlapping windows) when the
#: error model did not measure it.
CORR_RHO = 0.85


class FastWorld:
    """Audio-free simulation of an episode with a measured attention error model.

    Parameters
    ----------
    error_model : ErrorModel, optional
        Default: the shipped model measured with ``config.sync``
        (:func:`~speakerloc.rl.errormodel.load_default`). A measured model of another measure
        than ``config.sync`` warns (:class:`~speakerloc.errors.SpeakerlocWarning`) once, given or
        fallen back to: its R_corr is not the one the policy will see on the robot.
    config : EnvConfig, optional
    camera : CameraConfig, optional
    limits : HeadConfig, optional
    """

    def __init__(self, error_model: ErrorModel | None = None, *, config: EnvConfig | None = None,
                 camera: CameraConfig | None = None, limits: HeadConfig | None = None):
        self.config = config if config is not None else EnvConfig()
        self.error_model = error_model if error_model is not None else load_default(self.config.sync)
        em_sync = self.error_model.sync
        # load_default has already warned when it fell back to another measure's model
        if error_model is not None and self.error_model.meta.get("measured") and em_sync != self.config.sync:
            warnings.warn(f"the error model was measured with sync={em_sync!r} and the environment uses "
                          f"{self.config.sync!r}: the fast world's R_corr is the {em_sync!r} one",
                          SpeakerlocWarning, stacklevel=2)
        # the decision is drawn only from a model that measured it
        self._decides = self.config.sync == "cca" and em_sync == "cca"
        self._confidence = float(self.error_model.meta.get("confidence", CONFIDENCE))
        # how long a face's value persists: measured with the model, else the windows' overlap
        self._rho = float(self.error_model.meta.get("corr_rho") or CORR_RHO)
        self._sq = float(np.sqrt(1.0 - self._rho**2))
        self._face_share = float(self.error_model.meta.get("corr_face_share") or 0.0)
        self._seen_key = self.error_model.meta.get("corr_key") == "seen"
        self._seen_window_s = float(self.error_model.meta.get("corr_key_window_s") or SEEN_WINDOW_S)
        self.camera = camera if camera is not None else CameraConfig()
        self.limits = limits if limits is not None else HeadConfig()
        self._cam = Camera(self.camera)
        self._rng = np.random.default_rng(0)
        self.spec: EpisodeSpec | None = None

    def reset(self, spec: EpisodeSpec, *, seed: int | None = None) -> Percept:
        """Start an episode; returns the Percept after the first ``step_s`` of sensing."""
        self._rng = np.random.default_rng(seed if seed is not None else spec.seed)
        self.spec = spec
        lim = self.limits
        self.pan = float(np.clip(spec.pan0_deg, lim.yaw_min_deg, lim.yaw_max_deg))
        self.tilt = float(np.clip(spec.tilt0_deg, lim.pitch_min_deg, lim.pitch_max_deg))
        self.t = 0.0
        ppl = spec.people
        self._vec = np.stack([p.distance_m * direction_vector(p.azimuth_deg, p.elevation_deg) for p in ppl])
        self._face = np.array([p.has_face for p in ppl])
        self._turn_taker = [p.mode == "turns" for p in ppl]
        self._cont = np.array([p.mode == "continuous" for p in ppl])
        self._cond = int(self._cont.any())
        self._turns = [(w, a, b) for w, a, b in spec.turns]
        self._by_person = {i: [(a, b) for w, a, b in self._turns if w == i] for i in range(len(ppl))}
        self._key = TalkerKey()
        self._view_cache: dict = {}
        self._was_active = False
        self._z = self._rng.standard_normal(len(ppl))
        # the part of each face's value that stays with it all episode (0 unless measured)
        self._face_z = self._rng.standard_normal(len(ppl)) if self._face_share > 0 else np.zeros(len(ppl))
        self._seen = SeenTalk(self._by_person, self._cont, window_s=self._seen_window_s, step_s=self.config.step_s)
        return self._advance()

    def step(self, d_pan: float, d_tilt: float) -> Percept:
        """Command a relative head move, sense for ``step_s``; returns the Percept."""
        v = self.limits.speed_dps * self.config.step_s
        lim = self.limits
        self.pan = float(np.clip(self.pan + np.clip(d_pan, -v, v), lim.yaw_min_deg, lim.yaw_max_deg))
        self.tilt = float(np.clip(self.tilt + np.clip(d_tilt, -v, v), lim.pitch_min_deg, lim.pitch_max_deg))
        return self._advance()

    # ---------------------------------------------------------------------------------------
    def _score(self, i: int) -> float:
        """Face ``i``'s normal score now: its own lasting part plus the AR(1) remainder."""
        w = self._face_share
        return float(np.sqrt(w) * self._face_z[i] + np.sqrt(1.0 - w) * self._z[i])

    def _speaking(self, t: float) -> list[bool]:
        out = list(self._cont)
        for w, a, b in self._turns:
            if a <= t < b:
                out[w] = True
        return out

    def _view(self):
        key = (round(self.pan, 6), round(self.tilt, 6))
        hit = self._view_cache.get(key)
        if hit is None:
            ego = self._vec @ head_rotation(self.pan, self.tilt)  # rows: R^T v
            az, el, r = vector_direction(ego)
            faces = []
            for i in np.flatnonzero(self._face):
                box = self._cam.project_face(float(az[i]), float(el[i]), float(r[i]))
                if box is not None:
                    faces.append((int(i), box))
            faces = tuple(faces)
            m = face_grid([b for _, b in faces], image_size=(self.camera.width, self.camera.height),
                          grid=self.config.grid)
            centre, centred = nearest_centre_face(faces, self.camera, self.config.grid)
            hit = self._view_cache[key] = (az, faces, m, centre, centred)
        return hit

    def _advance(self) -> Percept:
        self.t += self.config.step_s
        t = self.t
        az, faces, m, centre, centred = self._view()
        speaking = self._speaking(t)
        ph, k = self._key.update(t, speaking, self._turn_taker, az)
        out = self.error_model.sample_outcome(self._rng, self._cond, ph, k)
        active = out != NONE
        onset = active and not self._was_active
        self._was_active = active
        self._z = self._rho * self._z + self._sq * self._rng.standard_normal(self._z.size)
        rc = {}
        if self._seen_key:
            self._seen.update(t, [i for i, _ in faces])
        if centre is not None:
            if self._seen_key:
                frac = self._seen.fraction(centre, t)
            else:
                frac = talk_fraction(self._by_person[centre], t, self.config.corr_window_s)
            rc[centre] = self.error_model.sample_corr(self._rng, frac, u=float(ndtr(self._score(centre))))
        speaker = None
        if self._decides:
            p = float(np.clip(rc[centre][0], 0.0, 1.0)) if centre is not None else 0.0
            if centre is not None:
                rc[centre] = (p, True)
            named = centre is not None and p >= self._confidence
            # only the centred face is modelled: "nobody" holds the rest of the mass
            speaker = Decision(who=centre if named else None, best=centre, confidence=p if named else 1.0 - p,
                               nobody=1.0 - p, posterior={} if centre is None else {centre: p})
        loc = _EYE[out] if active else np.zeros(5, dtype=np.float32)
        return Percept(t=t, map=None, azimuth_world=None, azimuth_ego=None, location=loc,
                       face_grid=m, head=(self.pan, self.tilt), r_corr=rc, centre_face=centre,
                       centred=centred, speech_active=active, speech_onset=onset, faces=faces,
                       speaker=speaker)
