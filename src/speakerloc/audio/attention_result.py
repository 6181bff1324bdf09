"""What the attention gives: one frame of the map (:class:`MapFrame`) and a whole signal's map
(:class:`AttentionResult`), as made by :class:`speakerloc.audio.attention.BayesianAzimuthMap`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MapFrame:
    """One frame of the attention map.

    Attributes
    ----------
    t : float
        Centre time of the frame (s).
    pan_deg : float
        Head pan during the frame (deg, positive left).
    posterior : ndarray, shape (360,)
        ``p(θ)`` over world azimuths :data:`~speakerloc.audio.attention.MAP_AZIMUTH_DEG`; sums to 1.
    azimuth_world, azimuth_ego : float
        The map's maximum (deg, sub-bin refined), in the room and relative to the head
        (``ego = world - pan``, wrapped to (-180, 180]). When the maximum behind the head ties
        with its front mirror image within 5 % (a still head cannot tell them apart), the front one
        is given.
    confidence : float
        Probability within ±10° of the maximum (uniform map: 21/360 ≈ 0.06).
    active, onset : bool
        Speech activity (energy above the running noise floor) and its rising edge.
    energy_db : float
        In-band energy of the frame (dB re full scale, both ears).
    loglik_front : ndarray, shape (G,)
        This frame's ego, front-hemifield log-likelihood summed over bands (on the beam bank's
        grid, -90..90°); defined up to a constant.
    """

    t: float
    pan_deg: float
    posterior: np.ndarray
    azimuth_world: float
    azimuth_ego: float
    confidence: float
    active: bool
    onset: bool
    energy_db: float
    loglik_front: np.ndarray


@dataclass(frozen=True)
class AttentionResult:
    """The attention map of a whole signal, one row per frame.

    Attributes
    ----------
    t : ndarray, shape (frames,)
        Frame centre times (s).
    pan_deg : ndarray, shape (frames,)
    posterior : ndarray, shape (frames, 360)
        World-frame map over :attr:`azimuth_grid_deg`.
    azimuth_world, azimuth_ego, confidence, energy_db : ndarray, shape (frames,)
    active, onset : ndarray of bool, shape (frames,)
    loglik_front : ndarray, shape (frames, G)
        Per-frame ego front-hemifield log-likelihood over :attr:`front_grid_deg`.
    azimuth_grid_deg : ndarray, shape (360,)
    front_grid_deg : ndarray, shape (G,)
    sr : int
    frame_length : int
        Samples per frame.
    head_model : str
        ``repr`` of the head model used.
    """

    t: np.ndarray
    pan_deg: np.ndarray
    posterior: np.ndarray
    azimuth_world: np.ndarray
    azimuth_ego: np.ndarray
    confidence: np.ndarray
    active: np.ndarray
    onset: np.ndarray
    energy_db: np.ndarray
    loglik_front: np.ndarray
    azimuth_grid_deg: np.ndarray
    front_grid_deg: np.ndarray
    sr: int
    frame_length: int
    head_model: str
    #: Times (s) of the rows of :attr:`posterior` when it is a decimated map (the mean of
    #: consecutive frames, see :meth:`BayesianAzimuthMap.run_stream`); ``None``: one row per frame.
    posterior_t: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t.size)

    def rows(self) -> list[dict]:
        """Per-frame scalars as dicts (t, pan_deg, azimuth_world, azimuth_ego, confidence, active, onset)."""
        return list(self.iter_rows())

    def iter_rows(self):
        """:meth:`rows` one at a time (a long recording's rows need not all be in memory)."""
        for i in range(len(self)):
            yield {
                "t": float(self.t[i]),
                "pan_deg": float(self.pan_deg[i]),
                "azimuth_world": float(self.azimuth_world[i]),
                "azimuth_ego": float(self.azimuth_ego[i]),
                "confidence": float(self.confidence[i]),
                "active": bool(self.active[i]),
                "onset": bool(self.onset[i]),
            }
