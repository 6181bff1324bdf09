"""Controllers: who decides the head's next move. The learned policy and two baselines.

A :class:`Controller` has ``reset()`` and ``act(obs, percept) -> action``: ``obs`` is the
environment's stacked state S_t (what a learned policy reads), ``percept`` the
:class:`~speakerloc.perception.Percept` of the last step (what a hand-written rule reads). Both
come from the robot's senses only. A later controller (e.g. "bypass": turn straight to a deep
localiser's estimate) plugs in the same way and is evaluated on the same episodes
(:func:`speakerloc.rl.evaluate.evaluate`).

Registry: :data:`controllers` maps a name to a factory; ``"policy"`` (the SB3 model) lives in
:mod:`speakerloc.rl.policy` and registers itself there.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..config import CameraConfig
from .env import ACTIONS

NOTHING, LEFT, UP, DOWN, RIGHT = range(len(ACTIONS))


@runtime_checkable
class Controller(Protocol):
    """Chooses an action from what the robot senses."""

    name: str

    def reset(self) -> None:
        """A new episode starts."""
        ...

    def act(self, obs: np.ndarray | None, percept) -> int:
        """The action (index into :data:`speakerloc.rl.env.ACTIONS`)."""
        ...


class RandomController:
    """Uniformly random actions (seeded)."""

    name = "random"

    def __init__(self, seed: int = 0):
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)

    def reset(self) -> None:
        pass

    def act(self, obs, percept) -> int:
        return int(self._rng.integers(len(ACTIONS)))


class ScriptedController:
    """Turn toward the fuzzy location L until a face is centred, then hold.

    - a face is centred and L says ``center`` (or nothing is heard): hold;
    - L says left / far_left (right / far_right): turn left (right);
    - L says ``center`` (or nothing is heard) and no face is centred: step toward the face
      nearest the image centre, if one is in view (the fuzzy ``center`` label is wider than the
      grid's centre cells, so the rule needs this last fine step to ever centre a face); else hold.
    """

    name = "scripted"

    def reset(self) -> None:
        pass

    def act(self, obs, percept) -> int:
        loc = np.asarray(percept.location)
        heard = bool(percept.speech_active and loc.any())
        lab = int(np.argmax(loc)) if heard else None
        if lab in (0, 1):
            return LEFT
        if lab in (3, 4):
            return RIGHT
        if percept.centred:
            return NOTHING
        return _toward_nearest_face(percept)


def _toward_nearest_face(percept) -> int:
    """One step toward the face nearest the image centre (the larger of the two offsets)."""
    if percept.centre_face is None or not percept.faces:
        return NOTHING
    box = dict(percept.faces).get(percept.centre_face)
    if box is None:
        return NOTHING
    m = np.asarray(percept.face_grid)
    rows, cols = m.shape
    # image size from the grid's own geometry is not known here: use the box's normalised centre
    x, y, w, h = box
    W, H = _image_size(percept)
    dx = (x + w / 2) / W - 0.5  # > 0: face on the right of the image -> turn right
    dy = (y + h / 2) / H - 0.5  # > 0: face low in the image -> look down
    half_x, half_y = (1.0 / cols), (1.0 / rows)  # centre cells span ±one cell around the middle
    if abs(dx) * half_y >= abs(dy) * half_x:
        return RIGHT if dx > 0 else LEFT
    return DOWN if dy > 0 else UP


def _image_size(percept) -> tuple[float, float]:
    cam = getattr(percept, "camera", None) or CameraConfig()
    return float(cam.width), float(cam.height)


#: name -> factory(seed) of the baseline controllers.
controllers = {
    "random": lambda seed=0: RandomController(seed),
    "scripted": lambda seed=0: ScriptedController(),
}
