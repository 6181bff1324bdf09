"""Evaluating controllers on the same episodes, with metrics from the simulator's ground truth.

The controllers (learned policy, scripted, random, and any later one such as a "bypass" to a deep
localiser) act on what the robot senses; the *metrics* alone read the truth
(:attr:`speakerloc.robot.sim.SimRobot.ground_truth` in the full world, the episode spec in the
fast one). Per episode, at the end of every step:

- a person is *in view* when the camera projection of their true ego direction falls inside
  the image, and *centred* when it falls in the face grid's centre cells (the same test the
  perception applies to detected faces);
- the *current speakers* are the faces talking at that time (a radio is never a speaker).

Metrics (per controller, over the episodes):

``success_rate``               a current speaker was centred within 10 s of the first speech onset
``median_time_to_fixation_s``  from the first onset to the first centred current speaker (s);
                               episodes without fixation count as +inf (the median is then
                               None if more than half failed)
``frac_time_speaker_in_view``  time with a current speaker in view / time with someone talking
``median_refixation_s``        after each change of speaker (a turn by someone else than the
                               previous turn's talker): time until the new talker is centred,
                               +inf if not before their turn ends (None if the median is inf)
``refixation_rate``            fraction of speaker changes re-fixated during the new turn
``episodes``                   number of episodes
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..errors import InputError
from ..vision.grid import centre_cells
from ..world.camera import Camera
from ..world.geometry import head_rotation, vector_direction
from .env import EnvConfig, SpeakerEnv
from .fast import FastWorld
from .full import FullWorld, tap_factory
from .scenario import draw_episode, preset

#: Fixation deadline (s after the first speech onset) of ``success_rate``.
SUCCESS_S = 10.0


def _truth_people(world, t: float):
    """[(speaking, has_face, az_ego, el_ego, dist)] at ``t`` from the world's ground truth."""
    robot = getattr(world, "robot", None)
    if robot is not None and hasattr(robot, "ground_truth"):
        st = robot.ground_truth.at(t)
        return [(p.speaking, p.has_face, p.azimuth_ego, p.elevation_ego, p.distance_m) for p in st.people]
    spec = world.spec
    sp = spec.speaking(t)
    ego = world._vec @ head_rotation(world.pan, world.tilt)
    az, el, r = vector_direction(ego)
    return [(bool(sp[i]), p.has_face, float(az[i]), float(el[i]), float(r[i])) for i, p in enumerate(spec.people)]


class Referee:
    """Ground-truth view test: in view / centred for a true ego direction (evaluation only)."""

    def __init__(self, camera, grid):
        self.cam = Camera(camera)
        cols, rows = grid
        rs, cs = centre_cells(grid)
        cw, ch = camera.width / cols, camera.height / rows
        self.x = (cs.start * cw, cs.stop * cw)
        self.y = (rs.start * ch, rs.stop * ch)

    def view(self, az, el, r) -> tuple[bool, bool]:
        p = self.cam.project_point(az, el, r)
        if p is None:
            return False, False
        u, v, _ = p
        W, H = self.cam.image_size
        if not (0 <= u < W and 0 <= v < H):
            return False, False
        return True, bool(self.x[0] <= u < self.x[1] and self.y[0] <= v < self.y[1])


def run_episode(env: SpeakerEnv, controller, episode: int, *, trace: bool = False, spec=None) -> dict:
    """Run one controller on one episode (seeded by ``episode``, or the given ``spec``); return
    its metrics.

    The controller sees ``(obs, env.percept)`` only; the referee reads the truth after each step.
    """
    opts = {"spec": spec} if spec is not None else {"episode": int(episode)}
    obs, _ = env.reset(seed=int(episode), options=opts)
    controller.reset()
    spec = env.episode
    ref = Referee(env.camera, env.config.grid)
    ts, speaking, centred, inview, pans = [], [], [], [], []
    ret, done = 0.0, False
    while not done:
        a = controller.act(obs, env.percept)
        obs, r, term, trunc, _ = env.step(a)
        ret += r
        done = term or trunc
        t = env.percept.t
        people = _truth_people(env.world, t)
        ts.append(t)
        pans.append(env.percept.head[0])
        speaking.append([s and f for s, f, *_ in people])
        views = [ref.view(az, el, d) if f else (False, False) for _, f, az, el, d in people]
        inview.append([v[0] for v in views])
        centred.append([v[1] for v in views])
    t = np.asarray(ts)
    sp = np.asarray(speaking, dtype=bool)
    ce = np.asarray(centred, dtype=bool)
    iv = np.asarray(inview, dtype=bool)
    spk_centred = np.any(sp & ce, axis=1)
    spk_inview = np.any(sp & iv, axis=1)
    anyone = np.any(sp, axis=1)
    face_turns = sorted((a, b, w) for w, a, b in spec.turns if spec.people[w].has_face)
    onset = face_turns[0][0] if face_turns else math.inf
    hits = np.flatnonzero(spk_centred & (t >= onset))
    ttf = float(t[hits[0]] - onset) if hits.size else math.inf
    refix = []
    for k in range(1, len(face_turns)):
        a, b, w = face_turns[k]
        if w == face_turns[k - 1][2]:
            continue
        sel = np.flatnonzero((t >= a) & (t <= b) & ce[:, w])
        refix.append(float(t[sel[0]] - a) if sel.size else math.inf)
    out = {"episode": int(episode), "return": float(ret), "time_to_fixation_s": ttf,
           "success": bool(ttf <= SUCCESS_S), "speaking_steps": int(anyone.sum()),
           "in_view_steps": int((spk_inview & anyone).sum()), "refixation_s": refix}
    if trace:
        out["trace"] = {"t": t.tolist(), "pan": pans, "speaking": sp.tolist(), "centred": spk_centred.tolist(),
                        "people": [{"azimuth_world": p.azimuth_deg, "has_face": p.has_face, "name": f"person {i}"}
                                   for i, p in enumerate(spec.people)],
                        "controller": getattr(controller, "name", ""), "episode": int(episode)}
    return out


def _median(x) -> float | None:
    if not len(x):
        return None
    m = float(np.median(np.asarray(x, dtype=np.float64)))
    return None if not math.isfinite(m) else round(m, 3)


def summarise(records: list[dict]) -> dict:
    """Aggregate per-episode records into the metrics of the module docstring."""
    if not records:
        raise InputError("no episodes to summarise")
    ttf = [r["time_to_fixation_s"] for r in records]
    refix = [x for r in records for x in r["refixation_s"]]
    spk = sum(r["speaking_steps"] for r in records)
    return {
        "success_rate": round(float(np.mean([r["success"] for r in records])), 4),
        "median_time_to_fixation_s": _median(ttf),
        "frac_time_speaker_in_view": round(sum(r["in_view_steps"] for r in records) / max(spk, 1), 4),
        "median_refixation_s": _median(refix),
        "refixation_rate": round(float(np.mean(np.isfinite(refix))), 4) if refix else None,
        "speaker_changes": len(refix),
        "mean_return": round(float(np.mean([r["return"] for r in records])), 3),
        "episodes": len(records),
    }


def evaluate(
    controllers: dict,
    *,
    episodes: int = 20,
    seed: int = 0,
    fidelity: str = "full",
    scenario="eval",
    env_config: EnvConfig | None = None,
    error_model=None,
    progress=None,
    keep_records: bool = False,
    trace_first: bool = False,
) -> dict:
    """Evaluate controllers on the same episodes ``seed .. seed + episodes - 1``.

    Parameters
    ----------
    controllers : dict
        name -> controller (``reset()``, ``act(obs, percept)``).
    fidelity : {"full", "fast"}
        The policy is judged in ``"full"``; ``"fast"`` is for quick checks.
    scenario : ScenarioConfig or str
        Default ``"eval"``: 2-3 people taking turns, RT60 0.3 s, SNR 10 dB.
    env_config : EnvConfig, optional
        Must be the policy's when a PolicyController is among the controllers.
    progress : callable, optional
        ``progress(done, total)`` after every (episode, controller) run.
    keep_records : bool
        Also return the per-episode records under ``"records"`` of each controller.
    trace_first : bool
        Also return the first episode's trajectory under ``"trace"`` of each controller (for
        :func:`speakerloc.report.policy.plot_trajectory`).

    Returns
    -------
    dict
        ``{name: metrics}`` (see :func:`summarise`), plus ``wall_s`` per controller.
    """
    if not controllers:
        raise InputError("no controllers to evaluate")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise InputError(f"episodes must be a positive integer, got {episodes!r}")
    cfg = env_config if env_config is not None else EnvConfig()
    if fidelity == "full":
        # a controller that listens to the raw audio (the localiser bypass) is fed every
        # Observation by a tap on the episode's robot
        listeners = [c for c in controllers.values() if hasattr(c, "observe")]
        if listeners:
            world = FullWorld(config=cfg, robot_factory=tap_factory(listeners))
        else:
            world = FullWorld(config=cfg)
    elif fidelity == "fast":
        world = FastWorld(error_model, config=cfg)
    else:
        raise InputError(f"fidelity must be 'full' or 'fast', got {fidelity!r}")
    env = SpeakerEnv(world, scenario=preset(scenario), config=cfg)
    recs = {name: [] for name in controllers}
    wall = dict.fromkeys(controllers, 0.0)
    total, done = episodes * len(controllers), 0
    try:
        for k in range(episodes):
            ep = int(seed) + k
            for name, ctl in controllers.items():
                t0 = time.time()
                recs[name].append(run_episode(env, ctl, ep, trace=trace_first and k == 0))
                wall[name] += time.time() - t0
                done += 1
                if progress is not None:
                    progress(done, total)
    finally:
        env.close()
    out = {}
    for name, rr in recs.items():
        trace = rr[0].pop("trace", None)
        out[name] = summarise(rr)
        if trace is not None:
            out[name]["trace"] = trace
        out[name]["wall_s"] = round(wall[name], 1)
        out[name]["fidelity"] = fidelity
        if keep_records:
            out[name]["records"] = rr
    return out


def check_episodes_drawable(seed: int, episodes: int, scenario="eval") -> None:
    """Draw the episode specs once (cheap) so that a bad scenario fails before any rendering."""
    for k in range(episodes):
        draw_episode(int(seed) + k, preset(scenario))


def merge(details: list[dict]) -> dict:
    """Combine evaluations of disjoint episode ranges (``evaluate(..., keep_records=True)``
    outputs, e.g. shards run in parallel) into one ``{name: metrics}``.

    Raises
    ------
    InputError
        A controller without records, or an episode evaluated twice.
    """
    recs: dict[str, list] = {}
    for d in details:
        for name, v in d.items():
            if "records" not in v:
                raise InputError(f"controller {name!r} has no per-episode records (run with keep_records)")
            recs.setdefault(name, []).extend(v["records"])
    out = {}
    for name, rr in recs.items():
        eps = [r["episode"] for r in rr]
        if len(set(eps)) != len(eps):
            raise InputError(f"controller {name!r}: some episodes appear twice in the shards")
        out[name] = summarise(sorted(rr, key=lambda r: r["episode"]))
        out[name]["fidelity"] = next(iter(d[name]["fidelity"] for d in details if name in d))
    return out
