"""Parallel runs on Ray: collection scenes and evaluation episodes spread over cores and machines.

Both jobs are sequences of independent units (a collection scene is drawn from ``(seed, k)``,
an evaluation episode from its number) whose results are combined in a fixed order, so a
parallel run gives the serial run's results for the same seeds:

- :func:`collect_parallel`: scenes run on Ray workers a few ahead of the dataset, and come back
  through :func:`ray_map` in scene order; the collector commits each as one shard, exactly as the
  serial collector does. A worker lost mid-scene (killed, its machine gone) loses only that
  uncommitted scene: Ray runs the task again (``retries`` times), and if it cannot, the run
  stops with a :class:`ParallelError` leaving every scene committed before it (``--resume``
  continues).
- :func:`evaluate_parallel`: one task per episode, merged by episode number
  (:func:`speakerloc.rl.evaluate.merge`).

Ray is imported only when a parallel run starts (the CLI starts without it). ``address=None``
starts a local Ray with ``workers`` CPUs; an address (``ray start --head`` prints one, or
``"auto"``) joins that cluster, whose nodes must see the same speakerloc code and data (start
them with the same ``PYTHONPATH`` / install and ``SPEAKERLOC_DATA``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator

from .errors import InputError, SpeakerlocError
from .rl.baselines import ScriptedController
from .rl.bypass import BypassController
from .rl.env import with_sync
from .rl.evaluate import evaluate, merge
from .rl.policy import PolicyController
from .selfsup.collect import collect


class ParallelError(SpeakerlocError):
    """A parallel unit (scene, episode) failed on its worker, or Ray could not start or connect."""


#: Object store of a local Ray (bytes): results are a scene's labels, a few MB at most.
LOCAL_OBJECT_STORE_BYTES = 256 << 20


def _check_workers(workers) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers must be a positive integer, got {workers!r}")
    return workers


def _ray(workers: int, address: str | None):
    """Ray, initialised (local with ``workers`` CPUs, or joined to ``address``); and whether we started it."""
    if not address:
        # A local Ray binds the machine's network address unless told it is a one-machine Ray
        # (read when ray is imported): keep our own workers on loopback.
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    try:
        import ray  # lazy: slow to import; only a parallel run needs it (see the module docstring)
    except ImportError as exc:  # pragma: no cover - ray is a dependency
        raise ParallelError("parallel runs need ray (pip install ray)") from exc
    if ray.is_initialized():
        return ray, False
    kw = {"include_dashboard": False, "log_to_driver": False, "configure_logging": True,
          "logging_level": "error"}
    try:
        if address:
            ray.init(address=address, **kw)
        else:
            # "local": a fresh Ray of our own, never a cluster someone started on this machine
            ray.init(address="local", num_cpus=workers, object_store_memory=LOCAL_OBJECT_STORE_BYTES, **kw)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = f"the Ray cluster at {address}" if address else "a local Ray"
        raise ParallelError(f"could not start or join {where}: {exc}") from None
    return ray, True


def ray_map(fn: Callable, items: Iterable, *, workers: int, address: str | None = None,
            retries: int = 2, ahead: int = 4) -> Iterator:
    """``fn(item)`` for each item on Ray workers, yielded in the items' order.

    ``workers`` units run at once; a worker that finishes takes the next item at once, even
    when an older unit is still running (its result waits, at most ``ahead * workers`` items
    beyond the oldest unfinished one), so one slow unit does not idle the others. A consumer
    that stops early (closes the generator) has the units in flight cancelled.

    Parameters
    ----------
    fn : callable
        A module-level function (pickled by reference: the workers import its module).
    items : iterable
        Picklable arguments, possibly endless (consumed lazily).
    workers : int
        Units at once (the local Ray's CPUs when ``address`` is None).
    address : str, optional
        Ray cluster to join; default a local Ray of its own, shut down when the generator ends.
    retries : int
        Times a unit is run again after its worker process died (an exception raised *by*
        ``fn`` is not retried: it is a bug or bad input, and raised here).
    ahead : int
        Results kept waiting for an older unit, in multiples of ``workers``.

    Raises
    ------
    ParallelError
        When the consumer reaches a unit whose worker died more than ``retries`` times (every
        older result has been yielded first), or Ray is not reachable.
    Exception
        What ``fn`` raised on the worker (its own type when it is a SpeakerlocError), at that
        unit's turn.
    """
    workers = _check_workers(workers)
    ray, started = _ray(workers, address)
    task = ray.remote(num_cpus=1, max_retries=int(retries), retry_exceptions=False)(fn)
    it = iter(items)
    running: dict = {}  # ObjectRef -> index
    done: dict = {}  # index -> (ok, value)
    n_in, n_out, exhausted = 0, 0, False
    limit = max(1, int(ahead)) * workers

    def fetch(ref):
        try:
            return True, ray.get(ref)
        except ray.exceptions.RayTaskError as exc:
            cause = getattr(exc, "cause", None)
            if isinstance(cause, SpeakerlocError):
                return False, cause
            return False, ParallelError(f"a parallel unit failed on its worker: {cause!r}")
        except ray.exceptions.RayError as exc:
            return False, ParallelError(
                f"a parallel unit was lost ({type(exc).__name__}) after {retries} retries; what was "
                "committed before it is kept")

    try:
        while True:
            while not exhausted and len(running) < workers and n_in - n_out < limit:
                try:
                    item = next(it)
                except StopIteration:
                    exhausted = True
                    break
                running[task.remote(item)] = n_in
                n_in += 1
            if n_out in done:
                ok, value = done.pop(n_out)
                n_out += 1
                if not ok:
                    raise value
                yield value
                continue
            if not running:
                return
            ready, _ = ray.wait(list(running), num_returns=1)
            for ref in ready:
                done[running.pop(ref)] = fetch(ref)
    finally:
        for ref in running:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - best effort: the unit may have finished meanwhile
                pass
        if started:
            ray.shutdown()


def collect_parallel(out, *, workers: int, address: str | None = None, retries: int = 2, **kw) -> dict:
    """:func:`speakerloc.selfsup.collect.collect` with its scenes on ``workers`` Ray workers.

    Same arguments and result as ``collect`` (simulated scenes only); the dataset is the one
    ``collect`` writes serially for the same seed. ``retries``: runs of a scene after its worker
    died (see :func:`ray_map`).
    """

    _check_workers(workers)
    if kw.get("robot", "sim") != "sim":
        raise InputError("parallel collection runs simulated scenes; a body (--robot yarp) collects serially")

    def scene_map(fn, items):
        return ray_map(fn, items, workers=workers, address=address, retries=retries)

    return collect(out, scene_map=scene_map, **kw)


_WORKER_CONTROLLERS: dict = {}


def _episode_task(item) -> dict:
    """Evaluate the controllers of ``spec`` on one episode (records kept, for :func:`merge`)."""
    episode, spec = item

    key = repr(sorted((k, v) for k, v in spec.items() if k in ("names", "model", "bypass", "sync")))
    if key not in _WORKER_CONTROLLERS:
        # built once per worker process (loading a policy costs more than a fast episode);
        # every controller is reset at each episode, as in the serial run
        _WORKER_CONTROLLERS.clear()
        _WORKER_CONTROLLERS[key] = build_controllers(spec)
    controllers, env_config = _WORKER_CONTROLLERS[key]
    return evaluate(controllers, episodes=1, seed=int(episode), fidelity=spec["fidelity"],
                    scenario=spec["scenario"], env_config=env_config, keep_records=True)


def build_controllers(spec: dict) -> tuple[dict, object]:
    """Controllers ``{name: controller}`` and the policy's env config from a picklable spec:
    ``names`` (policy, scripted, bypass), ``model`` (policy path or None), ``bypass`` (model spec),
    ``sync`` (the perception's who-is-talking measure; default the policy's own)."""

    pc = PolicyController(spec.get("model"))
    out: dict = {}
    for n in spec["names"]:
        if n == "policy":
            out[n] = pc
        elif n == "scripted":
            out[n] = ScriptedController()
        elif n == "bypass":
            out[n] = BypassController(spec["bypass"], pan_step_deg=pc.env_config.pan_step_deg)
        else:
            raise InputError(f"controller {n!r} cannot be evaluated in parallel (expected policy, scripted, bypass)")
    if spec.get("sync") is None:
        return out, pc.env_config

    return out, with_sync(pc.env_config, spec["sync"])


def evaluate_parallel(spec: dict, *, episodes: int, seed: int, workers: int, address: str | None = None,
                      progress=None) -> dict:
    """:func:`speakerloc.rl.evaluate.evaluate` with one Ray task per episode, merged by episode.

    ``spec``: ``names``, ``model``, ``bypass``, ``fidelity``, ``scenario`` (see
    :func:`build_controllers`). The random baseline is refused: its generator runs across
    episodes, so its episodes cannot run apart and still match the serial run.

    Returns the merged ``{name: metrics}`` with every controller's per-episode ``records``.
    """

    if "random" in spec["names"]:
        raise InputError("the random controller's generator runs across episodes; evaluate it serially "
                         "(--workers 1) or leave it out of --controllers")
    details = []
    items = ((int(seed) + k, spec) for k in range(int(episodes)))
    for i, d in enumerate(ray_map(_episode_task, items, workers=workers, address=address)):
        details.append(d)
        if progress is not None:
            progress(i + 1, int(episodes))
    res = merge(details)
    for name in res:
        res[name]["records"] = sorted((r for d in details for r in d[name]["records"]), key=lambda r: r["episode"])
        res[name]["wall_s"] = round(sum(d[name]["wall_s"] for d in details), 1)
    return res

