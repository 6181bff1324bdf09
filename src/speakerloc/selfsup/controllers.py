"""The controller that turns the head while the collector waits for a fixation."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..rl.baselines import controllers
from ..rl.env import EnvConfig
from ..rl.policy import PolicyController

__all__ = ["make_collection_controller"]


def make_collection_controller(spec: str = "scripted", *, seed: int = 0):
    """A controller from a name (``"scripted"``, ``"random"``) or a trained policy's path.

    Returns
    -------
    (controller, EnvConfig) : the env config fixes the step length, head steps, the state and the
    attention (:class:`~speakerloc.config.AttentionConfig`) the collection runs with.
    """
    if spec in controllers:
        return controllers[spec](seed), EnvConfig()
    p = None if spec in ("policy", "default") else spec
    if p is not None and not Path(p).exists():
        raise InputError(f"--policy {spec!r}: expected 'scripted', 'random', 'default' or the path of a "
                         "trained policy (run folder or model.pt)")
    ctl = PolicyController(p)
    return ctl, ctl.env_config
