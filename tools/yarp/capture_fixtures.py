"""Capture wire bytes from a running YARP peer into a small JSON fixture for the plain suite.

Usage (the peer's yarpserver and devices running, see tests/yarp/devices.py)::

    python tools/yarp/capture_fixtures.py --server 127.0.0.1:10000 --prefix /icubSim \\
        --mic-prefix /cap --version 4.0.0 --out tests/yarp_captures/yarp-4.0.0.json

It records, with this package's pure client: one message of ``<mic-prefix>/microphone/audio:o``
(start that microphone with small packets, e.g. 16 samples, to keep the fixture small), one
head-state Vector, and the request and reply bytes of the control-board RPC calls in both
protocols (a reply of ``null`` means the board only acknowledged: no reply). Read-only except
for the position-mode, speed, move and stop calls, which move the (fake) head to (0, 0).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from speakerloc.robot.yarp.bottle import Vocab, encode, to_text
from speakerloc.robot.yarp.carrier import Connection
from speakerloc.robot.yarp.controlboard import VOCAB_CM_POSITION
from speakerloc.robot.yarp.errors import PortNotFoundError, YarpConnectionError, YarpNoReplyError
from speakerloc.robot.yarp.nameserver import NameServer

THRIFT_CALLS = [
    ["getAxesRPC"],
    ["getEncoderAllRPC"],
    ["setControlModeGroupRPC", [0, 2], [VOCAB_CM_POSITION, VOCAB_CM_POSITION]],
    ["setTrajSpeedGroupRPC", [0, 2], [10.0, 10.0]],
    ["positionMoveGroupRPC", [0, 2], [0.0, 0.0]],
    ["stopGroupRPC", [0, 1, 2]],
]
VOCAB_CALLS = [
    [Vocab("get"), Vocab("axes")],
    [Vocab("get"), Vocab("encs")],
    [Vocab("set"), Vocab("icmd"), Vocab("cmod"), 0, Vocab("pos")],
    [Vocab("set"), Vocab("velg"), 2, [0, 2], [10.0, 10.0]],
    [Vocab("set"), Vocab("posg"), 2, [0, 2], [0.0, 0.0]],
    [Vocab("set"), Vocab("stog"), 3, [0, 1, 2]],
]


def read_one(ns: NameServer, port: str, timeout: float) -> bytes:
    c = ns.query(port)
    conn = Connection(c.host, c.port, name="/speakerloc/capture", timeout=timeout, target=port)
    try:
        conn.reverse()
        while True:
            msg = conn.read_message(timeout=timeout)
            if msg is not None and msg.command in ("d", "D"):
                return msg.payload
    finally:
        conn.close()


def rpc_calls(ns: NameServer, port: str, calls, version: int, timeout: float) -> list[dict]:
    out = []
    c = ns.query(port)
    conn = Connection(c.host, c.port, name="/speakerloc/capture/rpc", timeout=timeout, target=port)
    try:
        for b in calls:
            entry = {"text": to_text(b)}
            try:
                conn.rpc(b, version=version)
                entry["reply"] = conn.last_reply.hex()
            except YarpNoReplyError:
                entry["reply"] = None  # acknowledged only
            except YarpConnectionError as exc:
                entry["reply"] = f"no answer: {exc}"
                conn.close()
                conn = Connection(c.host, c.port, name="/speakerloc/capture/rpc", timeout=timeout,
                                  target=port)
            entry["request"] = encode(b, version=version).hex()
            out.append(entry)
    finally:
        conn.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--server", default="127.0.0.1:10000")
    ap.add_argument("--prefix", default="/icubSim")
    ap.add_argument("--mic-prefix", default=None)
    ap.add_argument("--version", required=True, help="the peer's YARP version, e.g. 4.0.0")
    ap.add_argument("--timeout", type=float, default=3.0)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    host, _, port = a.server.rpartition(":")
    ns = NameServer(host, int(port), timeout=a.timeout)
    major = int(a.version.split(".")[0])
    res = {"yarp_version": a.version, "name_server_version": ns.version()}
    mic = f"{a.mic_prefix or a.prefix}/microphone/audio:o"
    res["sound"] = read_one(ns, mic, a.timeout).hex()
    res["state"] = read_one(ns, f"{a.prefix}/head/state:o", a.timeout).hex()
    res["rpc"] = {}
    for name, calls, proto in ((f"{a.prefix}/head/nws/rpc:i", THRIFT_CALLS, "thrift"),
                               (f"{a.prefix}/head/rpc:i", VOCAB_CALLS, "vocab")):
        try:
            res["rpc"][name] = {"protocol_sent": proto,
                                "calls": rpc_calls(ns, name, calls, major, a.timeout)}
        except PortNotFoundError:
            res["rpc"][name] = None
    # the other protocol on the board's port: what a mismatch looks like on the wire
    board = next(k for k, v in res["rpc"].items() if v is not None)
    wrong = VOCAB_CALLS[:1] if board.endswith("/nws/rpc:i") else THRIFT_CALLS[:1]
    res["rpc_mismatch"] = {"port": board, "calls": rpc_calls(ns, board, wrong, major, a.timeout)}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {a.out} ({a.out.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
