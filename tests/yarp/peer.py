"""A real YARP peer built with the OFFICIAL yarp Python bindings (run in .venv-yarp).

It opens, under ``--prefix`` (default ``/icubSim``), the ports an iCub head exposes:

- ``<prefix>/head/state:o``   BufferedPortVector, 6 head joints at 100 Hz, envelope Stamp
- ``<prefix>/head/rpc:i``     RpcServer answering control-board commands (velg, posg, stog,
                              icmd) and moving the simulated joints at the reference speed
- ``<prefix>/cam/left``       BufferedPortImageRgb at 25 fps, envelope Stamp
- ``<prefix>/microphone/audio:o``  BufferedPortSound, stereo blocks, envelope Stamp = END of
                              the block (as yarp's AudioRecorderWrapper does)
- ``<prefix>/echo:i``         RpcServer replying ``(toString) <the bottle itself>``
- ``<prefix>/bottle:o``       BufferedPortBottle publishing a fixed Bottle with float64 and
                              float32 values

Every RPC command is appended as one JSON line to ``--log``. Prints READY when all ports are
open. Stops on SIGTERM or after ``--lifetime`` seconds (to test a peer that dies).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time

import numpy as np
import yarp


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--prefix", default="/icubSim")
    ap.add_argument("--audio", required=True, help=".npy int16 (2, n) samples")
    ap.add_argument("--image", required=True, help=".npy uint8 (H, W, 3) frame")
    ap.add_argument("--sr", type=int, default=48000)
    ap.add_argument("--block", type=int, default=4800)
    ap.add_argument("--log", required=True)
    ap.add_argument("--lifetime", type=float, default=0.0)
    a = ap.parse_args()

    yarp.Network.init()
    if not yarp.Network.checkNetwork(5.0):
        print("NO NAME SERVER", flush=True)
        sys.exit(2)
    audio = np.load(a.audio)
    frame = np.ascontiguousarray(np.load(a.image))
    p = a.prefix
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())

    state = yarp.BufferedPortVector()
    rpc = yarp.RpcServer()
    cam = yarp.BufferedPortImageRgb()
    mic = yarp.BufferedPortSound()
    echo = yarp.RpcServer()
    bot = yarp.BufferedPortBottle()
    for port, name in [(state, "/head/state:o"), (rpc, "/head/rpc:i"), (cam, "/cam/left"),
                       (mic, "/microphone/audio:o"), (echo, "/echo:i"), (bot, "/bottle:o")]:
        if not port.open(p + name):
            print(f"cannot open {p + name}", flush=True)
            sys.exit(3)

    joints = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    target = joints.copy()
    speed = np.full(6, 10.0)
    lock = threading.Lock()
    logf = open(a.log, "a")

    def serve_rpc():
        while not stop.is_set():
            cmd, reply = yarp.Bottle(), yarp.Bottle()
            if not rpc.read(cmd, True):
                continue
            words = [cmd.get(i).toString() for i in range(cmd.size())]
            logf.write(json.dumps({"t": yarp.now(), "cmd": cmd.toString()}) + "\n")
            logf.flush()
            with lock:
                if len(words) > 1 and words[1] in ("posg", "velg", "stog"):
                    js = cmd.get(3).asList()
                    idx = [js.get(i).asInt32() for i in range(js.size())]
                    if words[1] == "stog":
                        target[idx] = joints[idx]
                    else:
                        vals = cmd.get(4).asList()
                        v = [vals.get(i).asFloat64() for i in range(vals.size())]
                        (target if words[1] == "posg" else speed)[idx] = v
            if len(words) > 1 and words[0] == "get" and words[1] in ("axes", "encs"):
                # as RPCMessagesParser (3.x) answers: [is] [what] value [tsta] count time [ok]
                reply.addVocab32("is")
                reply.addVocab32(words[1])
                if words[1] == "axes":
                    reply.addInt32(6)
                else:
                    enc = reply.addList()
                    with lock:
                        for v in joints:
                            enc.addFloat64(float(v))
                reply.addVocab32("tsta")                # appendTimeStamp: flat, not a list
                reply.addInt32(0)
                reply.addFloat64(yarp.now())
            reply.addVocab32("ok")
            rpc.reply(reply)

    def serve_echo():
        while not stop.is_set():
            cmd, reply = yarp.Bottle(), yarp.Bottle()
            if not echo.read(cmd, True):
                continue
            reply.addString(cmd.toString())
            reply.append(cmd)
            echo.reply(reply)

    for fn in (serve_rpc, serve_echo):
        threading.Thread(target=fn, daemon=True).start()

    print("READY", flush=True)
    t_start = yarp.now()
    born = time.monotonic()
    k_audio = k_cam = k_state = 0
    n = a.block
    dt = 0.01
    while not stop.is_set():
        if a.lifetime and time.monotonic() - born > a.lifetime:
            break
        now = yarp.now()
        # audio: block k covers [t_start + k n/sr, t_start + (k+1) n/sr); send when complete
        while t_start + (k_audio + 1) * n / a.sr <= now:
            i0 = (k_audio * n) % (audio.shape[1] - n)
            snd = mic.prepare()
            snd.resize(n, 2)
            snd.setFrequency(a.sr)
            snd.vecNonInterleaved2Sound(yarp.ShortVector(audio[:, i0:i0 + n].ravel().tolist()), n, 2)
            mic.setEnvelope(yarp.Stamp(k_audio, t_start + (k_audio + 1) * n / a.sr))
            mic.write()
            k_audio += 1
        while t_start + k_cam * 0.04 <= now:
            img = cam.prepare()
            img.resize(frame.shape[1], frame.shape[0])
            ext = yarp.ImageRgb()
            ext.resize(frame.shape[1], frame.shape[0])
            ext.setExternal(frame.data, frame.shape[1], frame.shape[0])
            img.copy(ext)
            cam.setEnvelope(yarp.Stamp(k_cam, t_start + k_cam * 0.04))
            cam.write()
            k_cam += 1
        with lock:
            step = np.clip(target - joints, -speed * dt, speed * dt)
            joints[:] = joints + step
            v = state.prepare()
            v.resize(6)
            for i in range(6):
                v[i] = float(joints[i])
        state.setEnvelope(yarp.Stamp(k_state, now))
        state.write()
        k_state += 1
        b = bot.prepare()
        b.clear()
        b.addFloat64(0.1)
        b.addFloat32(0.25)
        b.addInt32(-7)
        b.addString("hello")
        b.addVocab32("ok")
        b.addList().fromString("1.5 2.5 3.5")
        bot.write()
        time.sleep(dt)
    for port in (state, rpc, cam, mic, echo, bot):
        port.interrupt()
        port.close()
    yarp.Network.fini()


if __name__ == "__main__":
    main()
