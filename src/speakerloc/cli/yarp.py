"""``speakerloc yarp-probe``: check that a YARP network has what the iCub body needs.

Read-only: it asks the name server for its version and the robot's ports, and reads one message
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
    timeout: float = typer.Option(3.0, min=0.1, help="Seconds for each network operation."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
) -> None:
    """Report the name server, the YARP wire version and which robot ports answer."""
    from ..errors import InputError
    from ..robot.yarp import PureTransport, YarpPorts
    from ..robot.yarp.errors import YarpError

    host = port = None
    if server:
        host, _, p = server.rpartition(":")
        if not p.isdigit() or not host:
            raise InputError(f"--server must be host:port, e.g. 127.0.0.1:10000, got {server!r}")
        port = int(p)
    t = PureTransport(host or None, port, timeout=timeout)
    ports = YarpPorts.for_prefix(prefix, audio=audio_port, camera=camera_port)
    report = {"name_server": f"{t.ns.host}:{t.ns.port}", "peer_version": t.peer_version,
              "wire_version": t.wire_version, "transport": t.describe(), "ports": {}}
    try:
        for name, kind in [(ports.head_state, "vector"), (ports.audio, "sound"),
                           (ports.camera, "image"), (ports.head_rpc, None)]:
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
    finally:
        t.close()
    report["wire_version"], report["transport"] = t.wire_version, t.describe()
    if as_json:
        typer.echo(json.dumps(report, indent=2))
        return
    typer.echo(f"name server {report['name_server']}: {report['transport']}")
    for name, e in report["ports"].items():
        state = "ok" if e["registered"] else "MISSING"
        typer.echo(f"  {name:40s} {state:8s} {e.get('data', e.get('error', ''))}")
