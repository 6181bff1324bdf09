"""What the device tests check, runnable in this process (pure client) or as a script in a
process that imports a given YARP's bindings (``--transport bindings``); prints one JSON line.

Steps: open :class:`~speakerloc.robot.yarp.YarpRobot` on the peer's real devices; command a
head pose and read it back from the encoders (the state stream and the board's own RPC);
``read(0.5)``; let the watchdog stop the head; optionally kill a device (``--kill-pgid``) and
time the typed error.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time


def run(transport: str, host: str, port: int, prefix: str, *, kill_pgid: int | None = None,
        watchdog_s: float = 0.5, timeout: float = 2.0, audio_port: str | None = None) -> dict:
    from speakerloc.robot.yarp import YarpRobot
    from speakerloc.robot.yarp.bottle import to_text
    from speakerloc.robot.yarp.errors import YarpError

    out: dict = {"transport": transport}
    t0 = time.monotonic()
    r = YarpRobot(prefix, transport=transport, host=host, port=port, timeout=timeout,
                  watchdog_s=watchdog_s, local_prefix=f"/speakerloc/{transport}{os.getpid()}",
                  audio_port=audio_port)
    try:
        out["open_s"] = time.monotonic() - t0
        out["protocol"], out["rpc_port"] = r.board.protocol, r.board.port
        out["axes"] = r.board.n_axes
        out["describe"] = r.describe()
        out["wire_version"] = getattr(r.transport, "wire_version", None)
        if transport == "bindings":
            import yarp

            ver = getattr(yarp, "YARP_VERSION", None) or (
                yarp.Network.getYarpVersion() if hasattr(yarp.Network, "getYarpVersion") else None)
            out["bindings"] = {"file": yarp.__file__, "version": str(ver) if ver else None}
        if kill_pgid is not None:
            os.killpg(kill_pgid, signal.SIGKILL)
            t1 = time.monotonic()
            try:
                r.read(0.5)
                out["gone_error"] = None
            except YarpError as exc:
                out["gone_error"] = type(exc).__name__
                out["gone_message"] = str(exc)[:200]
            out["gone_s"] = time.monotonic() - t1
            return out
        # 1. a commanded pose, read back
        r.move(20.0, -10.0)
        t1 = time.monotonic()
        pose = r.head()
        while time.monotonic() - t1 < 3.0:
            pose = r.head()
            if abs(pose.pan_deg - 20.0) < 0.1 and abs(pose.tilt_deg + 10.0) < 0.1:
                break
            time.sleep(0.02)
        out["pose"] = [pose.pan_deg, pose.tilt_deg]
        out["pose_s"] = time.monotonic() - t1
        enc = r.board.encoders()
        out["encoders"] = [float(v) for v in enc]
        out["commands"] = [to_text(b) for b in r.sent[-2:]]
        # 2. half a second of the senses
        obs = r.read(0.5)
        out["audio_shape"] = list(obs.audio.samples.shape)
        out["sr"] = obs.audio.sr
        out["frames"] = len(obs.frames)
        out["frame_shape"] = list(obs.frames[0].image.shape) if obs.frames else None
        out["head_track"] = len(obs.head_track)
        out["sound_layout"] = getattr(r.transport, "sound_layout", None)
        # 3. the watchdog: no command for longer than watchdog_s -> the head is stopped
        r.move(-15.0, 5.0)
        n_before = len(r.sent)
        time.sleep(watchdog_s + 0.6)
        after = [to_text(b) for b in r.sent[n_before:]]
        out["watchdog_commands"] = after
        out["moving_after_watchdog"] = r._moving
        out["pose_after_watchdog"] = [r.head().pan_deg, r.head().tilt_deg]
    finally:
        r.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--transport", default="bindings")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--prefix", default="/icubSim")
    ap.add_argument("--kill-pgid", type=int, default=None)
    ap.add_argument("--audio-port", default=None)
    a = ap.parse_args()
    res = run(a.transport, a.host, a.port, a.prefix, kill_pgid=a.kill_pgid, audio_port=a.audio_port)
    sys.stdout.write("RESULT " + json.dumps(res) + "\n")


if __name__ == "__main__":
    main()
