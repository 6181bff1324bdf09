"""Real YARP peers with their own ``yarpdev`` fake devices (no Python emulation).

A peer is a YARP build or install tree (``bin/yarpserver``, ``bin/yarpdev``, ``lib/``, the
plugin manifests under ``share/yarp``, the Python bindings under ``lib/python3``), named in
``SPEAKERLOC_YARP_PEERS`` (``os.pathsep``-separated). :func:`start_icub` runs, under a prefix,
the devices of that version (:func:`icub_device_commands`):

- YARP >= 3.10 (run here on 3.12.3 and 4.0.0): the network wrappers bundled with their device
  by ``deviceBundler``: ``controlBoard_nws_yarp`` + ``fakeMotionControl`` (6 joints; ports
  ``<prefix>/head/state:o``, ``command:i`` and ``rpc:i`` (vocab) on 3.x, ``nws/rpc:i``
  (thrift) on 4.x), ``frameGrabber_nws_yarp`` + ``fakeFrameGrabber`` (320x240, 25 fps) and
  ``audioRecorder_nws_yarp`` + ``fakeMicrophone`` (48 kHz stereo, 4800-sample packets,
  recording from the start, ``audio:o``);
- YARP < 3.10 (run here on 3.5.1): the 3.x wrappers with a ``--subdevice``:
  ``controlboardwrapper2``, ``grabberDual`` (its ``--period`` and fakeFrameGrabber's are in
  milliseconds there) and ``AudioRecorderWrapper`` (``--start`` is a flag).

These are the commands a user runs (README, "Pointing it at an iCub"). YARP 3.5's PyPI
source package has no device plugins, so it is not a device peer; a full 3.5 build is.
"""

from __future__ import annotations

import os
import re
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class YarpTree:
    """One YARP build/install tree."""

    root: Path

    @property
    def bin(self) -> Path:
        return self.root / "bin"

    @property
    def bindings(self) -> Path | None:
        for cand in [self.root / "lib" / "python3", *sorted(self.root.glob("lib/python3*/site-packages"))]:
            if (cand / "yarp.py").exists():
                return cand
        return None

    def env(self, base: dict) -> dict:
        e = dict(base)
        e["PATH"] = f"{self.bin}{os.pathsep}{e.get('PATH', '')}"
        e["LD_LIBRARY_PATH"] = f"{self.root / 'lib'}{os.pathsep}{e.get('LD_LIBRARY_PATH', '')}"
        e["YARP_DATA_DIRS"] = str(self.root / "share" / "yarp")
        return e

    def version(self) -> str:
        """The tree's YARP version (its CMake package version file, else ``yarp version``)."""
        for cfg in [self.root / "YARPConfigVersion.cmake",
                    *self.root.glob("lib/cmake/YARP/YARPConfigVersion.cmake")]:
            if cfg.exists():
                m = re.search(r'PACKAGE_VERSION "(\d+\.\d+\.\d+)', cfg.read_text())
                if m:
                    return m.group(1)
        out = subprocess.run([str(self.bin / "yarp"), "version"], capture_output=True, text=True,
                             timeout=30, env=self.env(os.environ))
        m = re.search(r"(\d+\.\d+\.\d+)", out.stdout + out.stderr)
        return m.group(1) if m else "?"

    def missing(self) -> str | None:
        for exe in ("yarpserver", "yarpdev"):
            if not (self.bin / exe).exists():
                return f"{self.bin / exe} not found"
        return None


def peer_trees() -> list[YarpTree]:
    raw = os.environ.get("SPEAKERLOC_YARP_PEERS", "")
    return [YarpTree(Path(p)) for p in raw.split(os.pathsep) if p.strip()]


def _version_tuple(version: str | None) -> tuple[int, int]:
    try:
        a, b = (version or "").split(".")[:2]
        return int(a), int(b)
    except ValueError:
        return (99, 0)  # unknown: the current form


def icub_device_commands(prefix: str, *, packet: int = 4800, sr: int = 48000,
                         version: str | None = None) -> dict[str, list[str]]:
    """The ``yarpdev`` command lines of the head, the left camera and the microphone, in the
    form of the given YARP version (``None``: the current, >= 3.10, form)."""
    audio = ["--min_samples_over_network", str(packet), "--max_samples_over_network", str(packet),
             "--AUDIO_BASE::rate", str(sr), "--AUDIO_BASE::channels", "2"]
    if _version_tuple(version) < (3, 10):
        return {
            "head": ["yarpdev", "--device", "controlboardwrapper2", "--subdevice",
                     "fakeMotionControl", "--name", f"{prefix}/head", "--GENERAL::Joints", "6"],
            "camera": ["yarpdev", "--device", "grabberDual", "--subdevice", "fakeFrameGrabber",
                       "--name", f"{prefix}/cam/left", "--width", "320", "--height", "240",
                       "--period", "40"],
            "microphone": ["yarpdev", "--device", "AudioRecorderWrapper", "--subdevice",
                           "fakeMicrophone", "--name", f"{prefix}/microphone", "--start", *audio],
        }
    return {
        "head": ["yarpdev", "--device", "deviceBundler", "--wrapper_device", "controlBoard_nws_yarp",
                 "--attached_device", "fakeMotionControl", "--name", f"{prefix}/head",
                 "--GENERAL::Joints", "6"],
        "camera": ["yarpdev", "--device", "deviceBundler", "--wrapper_device", "frameGrabber_nws_yarp",
                   "--attached_device", "fakeFrameGrabber", "--name", f"{prefix}/cam/left",
                   "--width", "320", "--height", "240", "--period", "0.04"],
        "microphone": ["yarpdev", "--device", "deviceBundler", "--wrapper_device", "audioRecorder_nws_yarp",
                       "--attached_device", "fakeMicrophone", "--name", f"{prefix}/microphone",
                       "--start", "true", "--send_sound_on_stop", "false", *audio],
    }


@dataclass
class Devices:
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    logs: dict[str, Path] = field(default_factory=dict)

    def log_text(self) -> str:
        return "\n".join(f"--- {k}\n{p.read_text(errors='replace')[-3000:]}" for k, p in self.logs.items())


def start_icub(tree: YarpTree, env: dict, logdir: Path, *, prefix: str, ns, stop_group,
               which=("head", "camera", "microphone"), packet: int = 4800,
               wait_ports=None, timeout: float = 60.0) -> Devices:
    """Start the devices; return once every expected port is registered."""
    d = Devices()
    cmds = icub_device_commands(prefix, packet=packet, version=tree.version())
    for name in which:
        log = logdir / f"yarpdev-{prefix.strip('/').replace('/', '_')}-{name}.log"
        d.logs[name] = log
        cmd = [str(tree.bin / cmds[name][0]), *cmds[name][1:]]
        d.procs[name] = subprocess.Popen(cmd, env=tree.env(env), stdout=open(log, "w"),
                                         stderr=subprocess.STDOUT, start_new_session=True)
    expect = wait_ports or {
        "head": [f"{prefix}/head/state:o"], "camera": [f"{prefix}/cam/left"],
        "microphone": [f"{prefix}/microphone/audio:o"]}
    want = [p for name in which for p in expect.get(name, [])]
    deadline = time.monotonic() + timeout
    from speakerloc.robot.yarp.errors import YarpError

    while True:
        missing = []
        for p in want:
            try:
                ns.query(p)
            except YarpError:
                missing.append(p)
        if not missing:
            time.sleep(0.5)
            return d
        dead = [k for k, pr in d.procs.items() if pr.poll() is not None]
        if dead or time.monotonic() > deadline:
            for pr in d.procs.values():
                stop_group(pr)
            raise RuntimeError(f"yarpdev devices did not start (dead: {dead}, missing: {missing})\n"
                               + d.log_text())
        time.sleep(0.3)
