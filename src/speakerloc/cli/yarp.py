"""``speakerloc yarp-probe``: check that a YARP network has what the iCub body needs.

Read-only: it asks the name server for its version and every port, reads one message
from each stream (head encoders, sound, left camera). It never moves the head.
"""

from __future__ import annotations

import json

import typer

from ._app import app


@app.command("yarp-probe")
def yarp_probe(
    prefix: str = typer.Option("/icub", help="Robot port prefix: /icub or /icubSim."),
    server: str = typer.Option(None, help="Name server host:port (default: YARP config, "
                                          "$SPEAKERLOC_YARP_SERVER, 127.0.0.1:10000)."),
    audio_port: str = typer.Option(None, help="Sound port (default <prefix>/microphone/audio:o)."),
    camera_port: str = typer.Option(None, help="Image port (default <prefix>/cam/left)."),
    rpc_port: str = typer.Option(None, "--rpc-port", help="Control-board RPC port (default: "
                                 "<prefix>/head/nws/rpc:i (YARP 4.x) or <prefix>/head/rpc:i (3.x))."),
    command_port: str = typer.Option(None, "--command-port",
                                     help="Control-board streaming port [<prefix>/head/command:i]."),
    timeout: float = typer.Option(3.0, min=0.1, help="Seconds for each network operation."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
) -> None:
    """Report the peer's YARP version, wire format, control-board protocol, sound layout and
    every port (read-only: the board is only asked for its axes and encoders)."""
    from ..errors import InputError
    from ..robot.yarp import PureTransport, YarpPorts
    from ..robot.yarp.controlboard import detect_board
    from ..robot.yarp.errors import YarpError
    from ..robot.yarp.messages import SOUND_LAYOUTS

    host = port = None
    if server:
        host, _, p = server.rpartition(":")
        if not p.isdigit() or not host:
            raise InputError(f"--server must be host:port, e.g. 127.0.0.1:10000, got {server!r}")
        port = int(p)
    t = PureTransport(host or None, port, timeout=timeout)
    ports = YarpPorts.for_prefix(prefix, audio=audio_port, camera=camera_port, rpc=rpc_port,
                                 command=command_port)
    report = {"name_server": f"{t.ns.host}:{t.ns.port}",
              "peer_version": t.peer_version,
              "wire_version": t.wire_version, "transport": t.describe(), "ports": {},
              "control_board": None, "sound_layout": None, "registered": []}
    try:
        try:
            report["registered"] = sorted(c.name for c in t.ns.list())
        except YarpError as exc:
            report["registered"] = f"name server list failed: {exc}"
        for name, kind in [(ports.head_state, "vector"), (ports.audio, "sound"),
                           (ports.camera, "image")]:
            entry = {"registered": t.exists(name)}
            if entry["registered"] and kind:
                try:
                    s = t.open_stream(name, kind, local=f"/speakerloc/probe{name}")
                    item = s.get(timeout)
                    if item is None:
                        entry["data"] = f"no message within {timeout:g} s"
                    elif kind == "vector":
                        entry["data"] = [round(float(v), 2) for v in item.value]
                    elif kind == "sound":
                        x, sr = item.value
                        entry["data"] = {"sr": sr, "channels": int(x.shape[0]),
                                         "samples": int(x.shape[1])}
                    else:
                        entry["data"] = {"height": int(item.value.shape[0]),
                                         "width": int(item.value.shape[1])}
                    entry["stamped"] = item is not None and item.stamp is not None
                except YarpError as exc:
                    entry["error"] = str(exc)
            report["ports"][name] = entry
        for name in (*ports.rpc_candidates, ports.head_command):
            report["ports"][name] = {"registered": t.exists(name)}
        try:
            board = detect_board(t, ports.rpc_candidates, local="/speakerloc/probe/rpc:o")
            enc = board.encoders()
            report["control_board"] = {"port": board.port, "protocol": board.protocol,
                                       "axes": board.n_axes,
                                       "encoders": [round(float(v), 2) for v in enc]}
            report["ports"][board.port]["data"] = f"{board.protocol} RPC, {board.n_axes} axes"
        except YarpError as exc:
            report["control_board"] = {"error": str(exc)}
    finally:
        t.close()
    report["wire_version"], report["transport"] = t.wire_version, t.describe()
    if t.sound_layout:
        report["sound_layout"] = {"layout": t.sound_layout,
                                  "means": SOUND_LAYOUTS[t.sound_layout]}
    if as_json:
        typer.echo(json.dumps(report, indent=2))
        return
    told = report["peer_version"] or "version not told (the name server does not answer it)"
    typer.echo(f"name server {report['name_server']}: peer YARP {told}")
    typer.echo(f"  {report['transport']}")
    cb = report["control_board"] or {}
    if "error" in cb:
        typer.echo(f"  control board: NOT FOUND ({cb['error']})")
    else:
        typer.echo(f"  control board: {cb['port']} speaks {cb['protocol']} RPC, {cb['axes']} "
                   f"axes, encoders {cb['encoders']}")
    sl = report["sound_layout"]
    typer.echo(f"  sound layout: {sl['layout']} ({sl['means']})" if sl else
               "  sound layout: no sound read")
    for name, e in report["ports"].items():
        state = "ok" if e["registered"] else "MISSING"
        typer.echo(f"  {name:40s} {state:8s} {e.get('data', e.get('error', ''))}")
    reg = report["registered"]
    if isinstance(reg, list):
        typer.echo(f"  every registered port ({len(reg)}): " + " ".join(reg))
    else:
        typer.echo(f"  {reg}")
