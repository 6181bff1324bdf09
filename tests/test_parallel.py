"""Parallel collection on Ray: the serial dataset for the same seed, and a killed worker loses
only its uncommitted scene (the run stops, ``resume`` on more workers completes it identically)."""

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from speakerloc.dataset import Dataset
from speakerloc.errors import InputError
from speakerloc.selfsup import collect as C

ray = pytest.importorskip("ray")

from speakerloc.parallel import ParallelError, collect_parallel  # noqa: E402

CFG = C.CollectConfig(scene_s=8.0, n_talkers=(2, 2), turn_s=(3.0, 5.0), consistency_deg=None)  # seed 3: 5, 0, 5 labels


def _descends_from_us(pid: int) -> bool:
    """Whether ``pid`` is a descendant of this process (the local Ray this test started)."""
    me = os.getpid()
    try:
        while pid > 1:
            pid = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
            if pid == me:
                return True
    except (OSError, ValueError, IndexError):
        pass
    return False


def _busy_scene_workers() -> list[int]:
    """PIDs of our Ray's worker processes running a collection scene right now (Ray titles them)."""
    pids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if (p / "cmdline").read_bytes().startswith(b"ray::scene_task") and _descends_from_us(int(p.name)):
                    pids.append(int(p.name))
            except OSError:
                pass
    return pids


def _kill_second_scene(out: Path, done: threading.Event, killed: list) -> None:
    """Once scene 0 is committed, SIGKILL the worker running scene 1 (one worker: the only busy one)."""
    while not done.is_set():
        log = C.read_log(out) if out.exists() else {}
        if log.get("next_scene", 0) >= 1:
            pids = _busy_scene_workers()
            if pids:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])
                return
        time.sleep(0.05)


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, object_store_memory=128 << 20)
    yield
    ray.shutdown()


@pytest.mark.slow
def test_parallel_collection_is_the_serial_one_and_a_killed_worker_loses_only_its_scene(tmp_path, local_ray):
    serial = tmp_path / "serial"
    r_serial = C.collect(serial, samples=10_000, head="icub", config=CFG, seed=3, max_scenes=3)

    out = tmp_path / "parallel"
    done, killed = threading.Event(), []
    watcher = threading.Thread(target=_kill_second_scene, args=(out, done, killed), daemon=True)
    watcher.start()
    try:
        with pytest.raises(ParallelError, match="lost"):
            collect_parallel(out, workers=1, retries=0, samples=10_000, head="icub", config=CFG, seed=3,
                             max_scenes=3)
    finally:
        done.set()
        watcher.join()
    assert killed, "no worker was seen running scene 1"
    # Only the killed scene is missing: the dataset holds exactly the serial run's scene 0.
    ser = Dataset.open(serial, "r").arrays(fields=("t", "x", "azimuth_deg"))
    part = Dataset.open(out, "r").arrays(fields=("t", "x", "azimuth_deg"))
    n0 = int(np.sum(ser["t"] < C.SCENE_T_STRIDE))
    assert part["t"].size == n0 > 0
    np.testing.assert_array_equal(part["x"], ser["x"][:n0])
    assert C.read_log(out)["next_scene"] == 1

    # Resumed on two workers: scenes 1 and 2 run at once, and the dataset is the serial one.
    r = collect_parallel(out, workers=2, samples=10_000, head="icub", seed=3, resume=True, max_scenes=2)
    assert Dataset.open(out, "r").content_hash() == Dataset.open(serial, "r").content_hash()
    for k in ("samples", "onsets", "kept", "labelled", "dropped", "scenes"):
        assert r[k] == r_serial[k], k


def test_parallel_collection_refuses_what_cannot_match_the_serial_run(tmp_path):
    with pytest.raises(InputError, match="random"):
        collect_parallel(tmp_path / "r", workers=2, samples=10, head="icub", config=CFG, policy="random")
    with pytest.raises(InputError, match="workers"):
        collect_parallel(tmp_path / "w", workers=0, samples=10, head="icub", config=CFG)


@pytest.mark.slow
def test_parallel_evaluation_gives_the_serial_metrics(local_ray):
    from speakerloc.parallel import build_controllers, evaluate_parallel
    from speakerloc.rl.evaluate import evaluate

    spec = {"names": ["policy", "scripted"], "model": None, "bypass": None, "fidelity": "fast",
            "scenario": "eval"}
    ctl, ecfg = build_controllers(spec)
    serial = evaluate(ctl, episodes=2, seed=500, fidelity="fast", env_config=ecfg, keep_records=True)
    par = evaluate_parallel(spec, episodes=2, seed=500, workers=2)
    for name in ("policy", "scripted"):
        assert par[name]["records"] == serial[name]["records"]
        for k in ("success_rate", "median_time_to_fixation_s", "frac_time_speaker_in_view"):
            assert par[name][k] == serial[name][k], (name, k)
    with pytest.raises(InputError, match="random"):
        evaluate_parallel({**spec, "names": ["random"]}, episodes=1, seed=0, workers=2)


def _pids_with(marker: str) -> list[int]:
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if marker.encode() in (p / "cmdline").read_bytes():
                    out.append(int(p.name))
            except OSError:
                pass
    return out


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("SPEAKERLOC_TEST_RAY_CLUSTER") != "1",
                    reason="opt-in (about a minute): SPEAKERLOC_TEST_RAY_CLUSTER=1 starts a two-node local Ray cluster")
def test_collect_on_a_two_node_local_cluster_is_the_serial_one(tmp_path):
    """``ray start --head`` plus a second ``ray start --address`` node on this machine (loopback),
    then ``speakerloc collect --workers 2 --address``: the dataset is the serial one."""
    import subprocess
    import sys

    ray_bin = str(Path(sys.executable).with_name("ray"))
    import shutil
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="rt", dir="/tmp"))  # short: Ray's socket paths must fit 107 bytes
    port = 6300 + os.getpid() % 500
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p.endswith("src"))
           or os.environ.get("PYTHONPATH", "")}
    try:
        subprocess.run([ray_bin, "start", "--head", "--port", str(port), "--node-ip-address", "127.0.0.1",
                        "--num-cpus", "1", "--include-dashboard", "false", "--disable-usage-stats",
                        "--temp-dir", str(tmp)], check=True, env=env, capture_output=True, timeout=120)
        subprocess.run([ray_bin, "start", "--address", f"127.0.0.1:{port}", "--node-ip-address", "127.0.0.1",
                        "--num-cpus", "1", "--disable-usage-stats"], check=True, env=env, capture_output=True,
                       timeout=120)
        out = tmp_path / "cluster"
        subprocess.run([sys.executable, "-m", "speakerloc", "collect", "--out", str(out), "--scene-seconds", "8",
                        "--talkers", "2,2", "--max-scenes", "3", "-n", "100000", "--seed", "3", "--json",
                        "--workers", "2", "--address", f"127.0.0.1:{port}"], check=True, env=env,
                       capture_output=True, timeout=300)
    finally:
        for pid in _pids_with(str(tmp)):
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
        shutil.rmtree(tmp, ignore_errors=True)
    serial = tmp_path / "serial"
    C.collect(serial, samples=100_000, head="icub", config=C.CollectConfig(scene_s=8.0, n_talkers=(2, 2)), seed=3,
              max_scenes=3)
    assert Dataset.open(out, "r").content_hash() == Dataset.open(serial, "r").content_hash()
