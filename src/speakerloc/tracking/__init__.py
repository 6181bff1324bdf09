"""Several talkers at once: source hypotheses from the map's peaks, tracked in the room's frame.

Stable API (what the attended-voice enhancement and the controllers steer with):

- :class:`Track` (frozen): ``id``, ``azimuth_world``, ``azimuth_ego``, ``elevation``, ``active``,
  ``face_id``, ``talking``, ``t``, ``t_birth``, ``t_last``, ``std_deg``, ``velocity_deg_s``, ``hits``;
- :class:`TalkerTracker`: ``update(t, detections, *, pan_deg, faces, talking) -> list[Track]``,
  ``tracks``, ``track(id)``, ``reset()``;
- :func:`ospa`, :func:`identity_switches` (:mod:`.metrics`): tracking metrics.

The per-frame detections come from the streaming mixture map,
:class:`speakerloc.audio.multisource.MultiSourceMap` (``readout="explain"`` by default in
:func:`.scenes.track_audio` and :class:`speakerloc.rl.tracks.TrackController`).
"""

from .metrics import angular_distance, identity_switches, ospa
from .tracker import GATE_CHI2, Detection, TalkerTracker, Track

__all__ = ["Track", "Detection", "TalkerTracker", "GATE_CHI2", "ospa", "identity_switches", "angular_distance"]
