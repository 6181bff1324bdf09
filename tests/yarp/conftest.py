"""Opt-in real-peer tests (``make test-yarp``): a real ``yarpserver`` and ports opened with the
official yarp bindings, on 127.0.0.1 only.

The peer lives in a separate venv (``.venv-yarp``, built by ``tools/yarp/install_peer.sh``;
override with ``SPEAKERLOC_YARP_PYTHON=/path/to/python``). The tests run only when that peer is
there AND they were asked for (``-m yarp`` or ``SPEAKERLOC_TEST_YARP=1``), so the plain
``make test`` stays fast and never needs YARP.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent


def peer_python() -> Path:
    return Path(os.environ.get("SPEAKERLOC_YARP_PYTHON", ROOT / ".venv-yarp" / "bin" / "python"))


def yarpserver_bin() -> str | None:
    cand = peer_python().parent / "yarpserver"
    return str(cand) if cand.exists() else shutil.which("yarpserver")


def non_loopback_interfaces() -> list[str]:
    # if_nameindex asks the kernel for THIS network namespace (/sys/class/net may not)
    return sorted(name for _, name in socket.if_nameindex() if name != "lo")


def peer_missing_reason() -> str | None:
    # yarpserver always starts a multicast fallback (224.2.1.1:10001) and YARP clients may scan
    # for it: run only where nothing but loopback exists (tools/yarp/run_isolated.sh makes a
    # private network namespace), unless explicitly allowed.
    ifaces = non_loopback_interfaces()
    if ifaces and os.environ.get("SPEAKERLOC_YARP_ALLOW_HOST_NET") != "1":
        return (f"network interfaces {ifaces} present: run the real-peer tests in a private "
                "network namespace (make test-yarp / tools/yarp/run_isolated.sh)")
    py = peer_python()
    if not py.exists():
        return f"no YARP peer venv at {py} (run tools/yarp/install_peer.sh or make test-yarp)"
    if yarpserver_bin() is None:
        return "yarpserver not found next to the peer's python nor on PATH"
    ok = subprocess.run([str(py), "-c", "import yarp"], capture_output=True, timeout=60)
    if ok.returncode != 0:
        return f"`import yarp` fails in {py}: {ok.stderr.decode()[-200:]}"
    return None


def device_peers_missing_reason() -> str | None:
    """Why the device-peer tests (test_devices.py) cannot run, or None."""
    ifaces = non_loopback_interfaces()
    if ifaces and os.environ.get("SPEAKERLOC_YARP_ALLOW_HOST_NET") != "1":
        return (f"network interfaces {ifaces} present: run the real-peer tests in a private "
                "network namespace (tools/yarp/run_isolated.sh)")
    from devices import peer_trees

    trees = peer_trees()
    if not trees:
        return ("no device peer: set SPEAKERLOC_YARP_PEERS to YARP build/install trees "
                "(bin/yarpserver, bin/yarpdev, the fake device plugins)")
    for t in trees:
        why = t.missing()
        if why:
            return why
    return None


DEVICE_TESTS = {"test_devices.py"}


def pytest_collection_modifyitems(config, items):
    here = [it for it in items if Path(str(it.fspath)).resolve().is_relative_to(HERE)]
    if not here:
        return
    asked = "yarp" in (config.getoption("-m") or "") or os.environ.get("SPEAKERLOC_TEST_YARP") == "1"
    optin = None if asked else "real-peer YARP tests are opt-in: make test-yarp (pytest -m yarp)"
    devices = [it for it in here if Path(str(it.fspath)).name in DEVICE_TESTS]
    others = [it for it in here if it not in devices]
    for group, why in ((devices, device_peers_missing_reason), (others, peer_missing_reason)):
        reason = optin or (why() if group else None)
        if reason:
            for it in group:
                it.add_marker(pytest.mark.skip(reason=reason))


def stop_group(proc: subprocess.Popen) -> None:
    """Terminate a process started with ``start_new_session=True`` and all its children."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            proc.poll()  # reap the leader so the group can vanish
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.1)


def free_port(low: int = 20000, high: int = 31000) -> int:
    """A free port for a yarpserver, BELOW the kernel's ephemeral range (32768-60999 here).

    yarpserver hands out the ports after its own to every port registered with it; from a port
    in the ephemeral range those collide with the source ports of live client connections, and
    a device then fails to open ("address conflict", seen with YARP 3.12.3) or registers a port
    that refuses connections (seen with 3.5.1)."""
    rng = random.Random()
    for _ in range(500):
        port = rng.randrange(low, high)
        s = socket.socket()
        try:
            s.bind(("127.0.0.1", port))
            return port
        except OSError:
            continue
        finally:
            s.close()
    raise RuntimeError(f"no free port in [{low}, {high})")


@pytest.fixture(scope="session")
def yarp_env(tmp_path_factory):
    """A real yarpserver on 127.0.0.1; yields (host, port, env for peer processes)."""
    conf = tmp_path_factory.mktemp("yarpconf")
    port = free_port()
    env = dict(os.environ, YARP_CONF=str(conf), XDG_CONFIG_HOME=str(conf),
               XDG_DATA_HOME=str(conf), XDG_CACHE_HOME=str(conf), YARP_CLOCK="")
    env.pop("YARP_CLOCK")
    (conf / "yarp").mkdir(exist_ok=True)
    for d in (conf, conf / "yarp"):
        (d / "yarp.conf").write_text(f"127.0.0.1 {port} yarp\n")
    log = open(conf / "yarpserver.log", "w")
    # own process group: the pip-installed `yarpserver` is a wrapper that starts the real
    # binary as a child, and the whole group must go at the end
    proc = subprocess.Popen([yarpserver_bin(), "--ip", "127.0.0.1", "--socket", str(port),
                             "--read"], env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    from speakerloc.robot.yarp.errors import YarpError
    from speakerloc.robot.yarp.nameserver import NameServer

    ns = NameServer("127.0.0.1", port, timeout=1.0)
    deadline = time.monotonic() + 30
    while True:
        try:
            ns.request("list")
            break
        except YarpError:
            if proc.poll() is not None or time.monotonic() > deadline:
                stop_group(proc)
                raise RuntimeError(
                    f"yarpserver did not start: {(conf / 'yarpserver.log').read_text()}"
                ) from None
            time.sleep(0.2)
    yield "127.0.0.1", port, env, conf
    stop_group(proc)
    log.close()


@pytest.fixture(scope="session")
def peer_data(tmp_path_factory):
    """Real speech (stereo, right ear 7 samples late) and a real video frame, as .npy files."""
    import av

    from speakerloc.audio.io import load_audio
    from speakerloc.data import av_clips, speech_files

    d = tmp_path_factory.mktemp("peerdata")
    y, _ = load_audio(speech_files()[0], sr=48000)
    stereo = np.vstack([y[0], np.roll(y[0], 7)])
    x = np.round(np.clip(stereo, -1, 1 - 1 / 32768) * 32768).astype(np.int16)
    np.save(d / "audio.npy", x)
    with av.open(str(av_clips()[0])) as c:
        frame = next(c.decode(video=0)).to_ndarray(format="rgb24")
    np.save(d / "image.npy", frame)
    return d, x, frame


def start_peer(yarp_env, peer_data, *, prefix, lifetime=0.0, sr=48000):
    host, port, env, conf = yarp_env
    d, _, _ = peer_data
    logfile = conf / f"rpc{prefix.replace('/', '_')}.jsonl"
    logfile.write_text("")
    proc = subprocess.Popen(
        [str(peer_python()), str(HERE / "peer.py"), "--prefix", prefix,
         "--audio", str(d / "audio.npy"), "--image", str(d / "image.npy"),
         "--log", str(logfile), "--lifetime", str(lifetime), "--sr", str(sr)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True)
    deadline = time.monotonic() + 60
    lines = []
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if line.strip() == "READY":
            return proc, logfile
    stop_group(proc)
    raise RuntimeError("peer did not start:\n" + "".join(lines))


@pytest.fixture(scope="session")
def peer(yarp_env, peer_data):
    proc, logfile = start_peer(yarp_env, peer_data, prefix="/icubSim")
    time.sleep(0.5)
    yield proc, logfile
    stop_group(proc)


@pytest.fixture
def run_in_peer_python(yarp_env):
    """Run a Python snippet with the official bindings (the peer venv), speakerloc on PYTHONPATH."""
    host, port, env, conf = yarp_env

    def run(code: str, timeout: float = 60.0) -> str:
        e = dict(env, PYTHONPATH=str(ROOT / "src"))
        out = subprocess.run([str(peer_python()), "-c", code], env=e, capture_output=True,
                             text=True, timeout=timeout)
        if out.returncode != 0:
            raise AssertionError(f"bindings snippet failed:\n{out.stdout}\n{out.stderr}")
        return out.stdout

    return run


@pytest.fixture
def peer_starter(yarp_env, peer_data):
    """Start an extra peer: ``peer_starter(prefix=..., lifetime=...) -> (proc, logfile)``."""
    procs = []

    def start(**kw):
        proc, logfile = start_peer(yarp_env, peer_data, **kw)
        procs.append(proc)
        return proc, logfile

    yield start
    for p in procs:
        stop_group(p)


def start_yarpserver(binary: str, conf: Path, env: dict):
    """A yarpserver on 127.0.0.1 with its own config dir; returns (proc, port, log)."""
    port = free_port()
    (conf / "yarp").mkdir(parents=True, exist_ok=True)
    for d in (conf, conf / "yarp"):
        (d / "yarp.conf").write_text(f"127.0.0.1 {port} yarp\n")
    log = open(conf / "yarpserver.log", "w")
    proc = subprocess.Popen([binary, "--ip", "127.0.0.1", "--socket", str(port), "--read"], env=env,
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    from speakerloc.robot.yarp.errors import YarpError
    from speakerloc.robot.yarp.nameserver import NameServer

    ns = NameServer("127.0.0.1", port, timeout=1.0)
    deadline = time.monotonic() + 30
    while True:
        try:
            ns.request("list")
            return proc, port, log, ns
        except YarpError:
            if proc.poll() is not None or time.monotonic() > deadline:
                stop_group(proc)
                raise RuntimeError(f"yarpserver did not start: {(conf / 'yarpserver.log').read_text()}"
                                   ) from None
            time.sleep(0.2)


def _device_params():
    from devices import peer_trees

    trees = peer_trees()
    return trees or [None], [t.root.name if t else "none" for t in trees] or ["none"]


_PARAMS, _IDS = _device_params()


@pytest.fixture(scope="session", params=_PARAMS, ids=_IDS)
def device_peer(request, tmp_path_factory):
    """A real YARP peer (one tree of SPEAKERLOC_YARP_PEERS): its yarpserver and its yarpdev fake
    devices of an iCub head, left camera and microphone under /icubSim."""
    from devices import start_icub

    tree = request.param
    if tree is None:
        pytest.skip("no SPEAKERLOC_YARP_PEERS")
    conf = tmp_path_factory.mktemp(f"peer-{tree.root.name}")
    env = dict(os.environ, YARP_CONF=str(conf), XDG_CONFIG_HOME=str(conf), XDG_DATA_HOME=str(conf),
               XDG_CACHE_HOME=str(conf))
    env.pop("YARP_CLOCK", None)
    env = tree.env(env)
    proc, port, log, ns = start_yarpserver(str(tree.bin / "yarpserver"), conf, env)
    devs = None
    try:
        devs = start_icub(tree, env, conf, prefix="/icubSim", ns=ns, stop_group=stop_group)
        yield {"tree": tree, "version": tree.version(), "host": "127.0.0.1", "port": port,
               "env": env, "conf": conf, "ns": ns, "devices": devs}
    finally:
        if devs is not None:
            for pr in devs.procs.values():
                stop_group(pr)
        stop_group(proc)
        log.close()
