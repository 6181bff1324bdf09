"""``speakerloc simulate``: render a scene to files a person can listen to and look at."""

from __future__ import annotations

import contextlib
import csv
import json
import time
from array import array
from pathlib import Path

import numpy as np
import typer

from ..atomic import atomic_path, write_text
from ..errors import InputError
from ..report.scene import plot_scene
from ._app import app
from ._options import (
    FromConfig,
    _show_range,
    draw_count,
    head_option,
    json_option,
    pan_track_option,
    quiet_option,
    resolve_head,
    talker_range,
    talkers_option,
)
from ._pantrack import pan_commands, parse_pan_track  # noqa: F401 - parse_pan_track: as before

_SCENE = "speakerloc.world.random_scene:make_scene"


def _write_text(path: Path, text: str) -> None:
    write_text(path, text)


@app.command("simulate")
def simulate(
    out: Path = typer.Option(..., "--out", help="Output folder (created)."),
    talkers: str = talkers_option(FromConfig(f"{_SCENE}(n_people)", _show_range),
                                  "Talkers with a real face and voice"),
    seconds: float = typer.Option(FromConfig(f"{_SCENE}(duration_s)"), "--seconds", help="Scene length (s)."),
    seed: int = typer.Option(0, "--seed", help="Seed of positions, clips, turns and noise."),
    rt60: float = typer.Option(FromConfig(f"{_SCENE}(rt60_s)"), "--rt60", help="Reverberation time (s); 0 = anechoic."),
    snr: float = typer.Option(FromConfig(f"{_SCENE}(snr_db)"), "--snr", help="Talker-to-diffuse-noise ratio (dB)."),
    no_noise: bool = typer.Option(False, "--no-noise", help="No background noise."),
    head: str = head_option(),
    pan_track: str = pan_track_option(),
    hidden: int = typer.Option(0, "--hidden", help="Extra talkers without a face (real speech files)."),
    radios: int = typer.Option(0, "--radios", help="Faceless sources that never stop (a radio)."),
    silent_faces: int = typer.Option(0, "--silent-faces", help="Faces that never speak (listeners)."),
    muted: int = typer.Option(0, "--muted", help="Faces on a muted screen: talking mouths, no sound (not heard)."),
    whisperers: int = typer.Option(0, "--whisperers",
                                   help="Faces whispering to a neighbour: talking mouths in bursts, voice far "
                                        "below the room (not heard)."),
    whisper_db: float = typer.Option(FromConfig(f"{_SCENE}(whisper_db)"), "--whisper-db", help="Whisperers' level (dB re a normal voice)."),
    noise_sources: int = typer.Option(0, "--noise-sources", help="Point sources of real noise, never stopping."),
    room: str = typer.Option(FromConfig(f"{_SCENE}(room_size_m)", lambda v: ",".join(f"{x:g}" for x in v)),
                             "--room", help="Room size Lx,Ly,Lz (m)."),
    chunk: float = typer.Option(0.5, "--chunk", help="Read size (s) of the simulated robot."),
    as_json: bool = json_option("the summary"),
    quiet: bool = quiet_option(),
) -> None:
    """Render a scene of real voices and faces around a simulated iCub head.

    Writes binaural.wav (48 kHz, channel 0 = left), faces.csv (face boxes and mouth areas per
    camera frame), head.csv, truth.csv / truth.json (who speaks when, every person's world and
    ego direction, head pose) and scene.png (directions and speaking turns over time).
    In truth.csv ``speaking`` is heard speech and ``talking`` a mouth moving with speech: muted
    screens and whisperers talk without speaking (their turns carry ``"heard": false``).
    """
    # the renderer (SciPy, pyroomacoustics) and soundfile: not at `speakerloc --help`
    import soundfile as sf
    from rich.progress import Progress

    from ..robot.sim import SimRobot
    from ..world.camera import Camera
    from ..world.random_scene import make_scene

    try:
        size = tuple(float(v) for v in room.split(","))
    except ValueError as exc:
        raise InputError(f"--room {room!r}: expected three lengths in metres, e.g. 6,5,3") from exc
    if len(size) != 3:
        raise InputError(f"--room {room!r}: expected three lengths Lx,Ly,Lz")
    if not (np.isfinite(seconds) and seconds > 0):
        raise InputError(f"--seconds must be > 0, got {seconds}")
    if not (np.isfinite(chunk) and 0.01 <= chunk <= 10):
        raise InputError(f"--chunk must be in [0.01, 10] s, got {chunk}")
    commands = pan_commands(pan_track)
    lo, hi = talker_range(talkers)
    people = draw_count(seed, lo, hi)
    head = resolve_head(head)
    scene = make_scene(people, duration_s=seconds, seed=seed, rt60_s=rt60, room_size_m=size,
                       n_hidden=hidden, n_radios=radios, n_silent_faces=silent_faces,
                       n_muted=muted, n_whisperers=whisperers, whisper_db=whisper_db,
                       n_noise_sources=noise_sources, snr_db=None if no_noise else snr)
    sim = SimRobot(scene, head=head)
    out.mkdir(parents=True, exist_ok=True)
    gt = sim.ground_truth
    cam = Camera(sim.camera)
    names = [p.name for p in scene.people]
    face_fields = ["t", "track_id", "name", "x", "y", "w", "h", "mouth_area"]
    head_fields = ["t", "pan_deg", "tilt_deg", "n_faces", "face_grid"]
    truth_fields = ["t", "person", "name", "speaking", "talking", "azimuth_world", "elevation_world", "azimuth_ego",
                    "elevation_ego", "distance_m", "has_face", "pan_deg", "tilt_deg"]
    # Everything is written as it is rendered, so memory does not grow with --seconds; only the
    # head's (t, pan) is kept, for the figure.
    head_t, head_pan = array("d"), array("d")
    peak = 0.0
    t_start = time.perf_counter()
    # every file through the one atomic helper, held open while the scene renders: renamed into
    # place (fsynced) when it is done, removed on an error or Ctrl-C
    with contextlib.ExitStack() as files:
        parts = {name: files.enter_context(atomic_path(out / name))
                 for name in ("binaural.wav", "faces.csv", "head.csv", "truth.csv")}
        with sf.SoundFile(str(parts["binaural.wav"]), "w", scene.sr, 2, subtype="PCM_24", format="WAV") as wav, \
                open(parts["faces.csv"], "w", newline="") as f_faces, \
                open(parts["head.csv"], "w", newline="") as f_head, \
                open(parts["truth.csv"], "w", newline="") as f_truth, \
                Progress(transient=True, disable=quiet) as prog:
            w_faces, w_head, w_truth = (csv.DictWriter(f, fieldnames=fl, lineterminator="\n") for f, fl in
                                        ((f_faces, face_fields), (f_head, head_fields), (f_truth, truth_fields)))
            for w in (w_faces, w_head, w_truth):
                w.writeheader()
            task = prog.add_task("rendering", total=seconds)
            k = 0
            while sim.remaining > 1e-9:
                while k < len(commands) and commands[k][0] <= sim.t + 1e-9:
                    sim.move(commands[k][1], commands[k][2])
                    k += 1
                step = min(chunk, sim.remaining)
                if k < len(commands):
                    step = min(step, max(commands[k][0] - sim.t, 1.0 / scene.sr))
                obs = sim.read(step)
                y = obs.audio.samples
                peak = max(peak, float(np.max(np.abs(y))))
                wav.write(np.clip(y, -1.0, 1.0).T)
                for f in obs.frames:
                    pan, tilt = (float(v) for v in gt.head_pose(f.t))
                    m = cam.grid(f)
                    head_t.append(f.t)
                    head_pan.append(pan)
                    w_head.writerow({"t": round(f.t, 4), "pan_deg": round(pan, 3), "tilt_deg": round(tilt, 3),
                                     "n_faces": len(f.faces), "face_grid": "".join(map(str, m.ravel()))})
                    for face in f.faces:
                        x, y_, w, h = face.box
                        w_faces.writerow({"t": round(f.t, 4), "track_id": face.track_id,
                                          "name": names[face.track_id], "x": round(x, 2), "y": round(y_, 2),
                                          "w": round(w, 2), "h": round(h, 2),
                                          "mouth_area": "" if not np.isfinite(face.mouth_area)
                                          else round(face.mouth_area, 5)})
                    st = gt.at(f.t)
                    for i, ps in enumerate(st.people):
                        w_truth.writerow({"t": round(f.t, 4), "person": i, "name": ps.name,
                                          "speaking": int(ps.speaking), "talking": int(ps.talking),
                                          "azimuth_world": round(ps.azimuth_world, 3),
                                          "elevation_world": round(ps.elevation_world, 3),
                                          "azimuth_ego": round(ps.azimuth_ego, 3),
                                          "elevation_ego": round(ps.elevation_ego, 3),
                                          "distance_m": round(ps.distance_m, 3), "has_face": int(ps.has_face),
                                          "pan_deg": round(pan, 3), "tilt_deg": round(tilt, 3)})
                prog.update(task, completed=sim.t)
    elapsed = time.perf_counter() - t_start
    summary = {
        "scene": {"people": people, "hidden": hidden, "radios": radios, "silent_faces": silent_faces,
                  "muted": muted, "whisperers": whisperers, "whisper_db": whisper_db,
                  "noise_sources": noise_sources,
                  "seconds": seconds, "seed": seed, "rt60_s": rt60, "snr_db": None if no_noise else snr,
                  "room_m": list(size), "head": head, "pan_track": commands, "sr": scene.sr,
                  "head_position_m": list(scene.head_position)},
        "people": gt.people(),
        "turns": gt.turns(),
        "render_seconds": elapsed,
        "real_time_factor": seconds / elapsed if elapsed > 0 else None,
        "peak": peak,
        "files": ["binaural.wav", "faces.csv", "head.csv", "truth.csv", "truth.json", "scene.png"],
    }
    _write_text(out / "truth.json", json.dumps(summary, indent=2, allow_nan=False))
    step = max(1, -(-len(head_t) // 20_000))  # the figure needs no more points than pixels
    head_rows = [{"t": a, "pan_deg": b} for a, b in zip(head_t[::step], head_pan[::step], strict=True)]
    plot_scene(out / "scene.png", [], gt.people(), head_rows, gt.turns(),
               title=f"{people} talkers, RT60 {rt60:g} s, head {Path(head).name}, seed {seed}")
    sim.close()
    if as_json:
        typer.echo(json.dumps(summary, indent=2, allow_nan=False))
    else:
        typer.echo(f"wrote {out}/ ({', '.join(summary['files'])}): {seconds:g} s rendered in "
                   f"{elapsed:.1f} s ({summary['real_time_factor']:.1f}x real time)")
