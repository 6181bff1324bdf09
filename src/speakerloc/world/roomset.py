"""The iCub's free-field pair in a room, as a set of binaural room responses (an :class:`HRIRSet`)."""

from __future__ import annotations

import numpy as np

from ..audio.hrir import HRIRSet
from .freefield import FreeFieldRoomRenderer
from .scene import Person, Room, Scene

__all__ = ["icub_room_set"]


def icub_room_set(*, azimuths_deg, sr: int = 16_000, rt60_s: float = 0.3, distance_m: float = 1.5,
                  room_size_m=(6.0, 5.0, 3.0), head_position=(2.4, 2.5, 1.2), ring_step_deg: float = 15.0):
    """Binaural room responses of the iCub's free-field pair for given ego azimuths, as an HRIRSet.

    One source at ``distance_m`` straight ahead of the head's rest pose; the head is turned by
    ``-azimuth`` for each direction, so the room's reflections turn with it as they would on the
    robot. Used to score the localiser and the classic methods with
    :func:`speakerloc.evaluation.evaluate_localisation` on the same head the data was collected with
    (the demo's localiser stage).

    The set also holds a ring of directions every ``ring_step_deg`` around the head: the
    evaluation's diffuse noise is played from directions spread over the set, and a set of the
    test directions alone would put the noise sources exactly on them.
    """
    ring = np.arange(-180.0 + ring_step_deg, 180.0 + 1e-9, ring_step_deg) if ring_step_deg else np.zeros(0)
    az = np.unique(np.round(np.r_[np.asarray(azimuths_deg, dtype=np.float64), ring], 6))
    scene = Scene(Room(tuple(room_size_m), float(rt60_s)), tuple(head_position),
                  (Person("probe", 0.0, 0.0, float(distance_m), None, False, "silent"),), (), 1.0, 0, int(sr))
    ren = FreeFieldRoomRenderer(scene, yaw_step_deg=0.5)
    irs = [ren.ir_at(0, pan_deg=-float(a)) for a in az]
    n = max(h.shape[1] for h in irs)
    ir = np.zeros((az.size, 2, n))
    for k, h in enumerate(irs):
        ir[k, :, : h.shape[1]] = h
    return HRIRSet(ir, int(sr), az.copy(), np.zeros(az.size), np.full(az.size, float(distance_m)),
                   name=f"icub free-field pair, {room_size_m[0]:g}x{room_size_m[1]:g}x{room_size_m[2]:g} m room, "
                        f"RT60 {rt60_s:g} s, {distance_m:g} m")
