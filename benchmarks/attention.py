"""Audio attention speed (and accuracy) on one core, beside pyroomacoustics SRP-PHAT.

Real speech rendered with the Surrey anechoic BRIRs (48 kHz) plus real diffuse noise at 10 dB.
Speed: seconds of 48 kHz stereo audio processed per second of wall time (real-time factor) for
the batch map (``attend``) and the frame-by-frame stream (``BayesianAzimuthMap.update``) with 64
and 128 bands, and for SRP-PHAT (``pyroomacoustics.doa.algorithms['SRP']``, 2 mics 0.145 m apart
on the y axis, left at +y, nfft 512) over the same 85 ms frames. Both CPU (process) time and
wall-clock time are reported, one thread (the machine is shared, so wall time is noisy). A stage
breakdown in CPU seconds (gammatone, beams, map) says what limits the speed; the ``limits``
lines of the JSON spell it out. Accuracy: front-hemifield MAE on
0.5 s segments.

Usage: ``python benchmarks/attention.py [--quick]``; writes ``benchmarks/results/attention.json``.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

SR = 48_000


def load_scene(seconds: float, seed: int = 0):
    from speakerloc.audio.hrir import load_sofa
    from speakerloc.audio.io import load_audio
    from speakerloc.audio.render import diffuse_noise, mix_at_snr, render_direction
    from speakerloc.data import data_path, noise_files, speech_files

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        hr = load_sofa(data_path("brir", "UniS_Anechoic_BRIR_48k.sofa"))
    sp = [p for p in speech_files() if p.stem.startswith("sisec2011")]
    x = np.concatenate([load_audio(p, sr=SR, channels=1)[0][0] for p in sp[:2]])
    n = int(seconds * SR)
    y = render_direction(x[:n], hr, 30.0)
    noise = [load_audio(p, sr=SR, channels=1)[0][0][: 40 * SR] for p in noise_files()]
    return hr, x, noise, mix_at_snr(y, diffuse_noise(noise, hr, n, rng=seed), 10.0)


def best_time(fn, repeats: int) -> tuple[float, float]:
    """Best wall-clock and best CPU (process) time of ``repeats`` runs (s)."""
    wall, cpu = np.inf, np.inf
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def stage_times(att, y) -> dict:
    """CPU seconds per stage over the frames of ``y``, through the kernels of the per-frame path
    of ``run`` called one by one (``run`` calls them in one compiled call per band group):
    gammatone (time-major, into the beams' buffer), beams (the cross-correlation kernel, the
    energies and the history) and map (the compiled map step: Lanczos interpolation,
    log-likelihood, world frame, window, softmax; then the peak and activity in Python)."""
    from speakerloc.audio.attention import BAND_GROUP
    from speakerloc.audio.beams import _rows_finish, _rows_xcorr
    from speakerloc.audio.gammatone import LANES, _gammatone_cascade

    att.reset()
    n, nb = att.frame_length, att.filterbank.n_bands
    bb = att.beams
    h, half = bb.history_length, bb._L
    k_lo, k_hi = bb._lag_range
    y = np.ascontiguousarray(y)
    t = {"gammatone": 0.0, "beams": 0.0, "map": 0.0}
    clock = time.process_time
    for j in range(y.shape[1] // n):
        frame = np.ascontiguousarray(y[:, j * n : (j + 1) * n])
        power, e = np.empty((nb, h + 1)), np.empty(nb)
        for lo in range(0, nb, BAND_GROUP):
            hi = min(nb, lo + BAND_GROUP)
            ext = bb._rows_buffer(lo, n)
            flat, rows = ext.reshape(-1), ext.shape[1]
            c0 = clock()
            _gammatone_cascade(frame, 0, n, *att.filterbank._kernel_args, att._gt_state, lo, hi - lo, flat, rows, h)
            c1 = clock()
            acc = np.zeros((h + 1) * LANES)
            _rows_xcorr(flat[: rows * LANES], flat[rows * LANES :], hi - lo, half, 0, n, k_lo, k_hi, acc)
            _rows_finish(flat[: rows * LANES], flat[rows * LANES :], hi - lo, n, half, k_lo, k_hi, acc,
                         power[lo:hi], e[lo:hi])
            ext[:, :h] = ext[:, n:]
            t["gammatone"] += c1 - c0
            t["beams"] += clock() - c1
        c0 = clock()
        att._step(power, 0.5 * float(e.sum()), 0.0, (j + 0.5) * n / att.sr)
        t["map"] += clock() - c0
    return t


def srp_setup():
    import pyroomacoustics as pra

    mics = np.array([[0.0, 0.0], [0.0725, -0.0725]])  # x front, y left: mic 0 (left) at +y
    grid = np.deg2rad(np.arange(0, 360, 1.0))
    doa = pra.doa.algorithms["SRP"](mics, SR, 512, c=343.0, num_src=1, azimuth=grid)
    return doa


def srp_frames(doa, y, frame_length: int) -> np.ndarray:
    """SRP-PHAT azimuth (deg, folded to the front) of each frame of y."""
    from scipy.signal import stft

    out = []
    for j in range(y.shape[1] // frame_length):
        seg = y[:, j * frame_length : (j + 1) * frame_length]
        _, _, X = stft(seg, nperseg=512, noverlap=256, boundary=None, padded=False)
        doa.locate_sources(X, num_src=1)
        out.append(np.rad2deg(doa.azimuth_recon[0]))
    from speakerloc.audio.headmodel import mirror_to_front

    return mirror_to_front(np.array(out))


def machine() -> dict:
    """What the figures were measured on: CPU model, cores, load average (the machine is shared)."""
    import platform

    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {"cpu": model, "cores": os.cpu_count(), "load_average_1_5_15": load, "python": platform.python_version()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter audio, fewer repeats and trials")
    args = ap.parse_args()
    from rich.console import Console
    from rich.table import Table

    from speakerloc.audio.attention import BayesianAzimuthMap, attend, estimate_azimuth
    from speakerloc.audio.headmodel import FreeFieldHead, MeasuredHead
    from speakerloc.audio.render import diffuse_noise, mix_at_snr, render_direction

    machine_start = machine()
    seconds = 4.0 if args.quick else 10.0
    repeats = 1 if args.quick else 2
    console = Console(width=140)
    hr, x, noise, y = load_scene(seconds)
    head = MeasuredHead.from_hrir(hr)
    rows = []

    attend(y[:, :SR], SR)  # load the compiled kernels (numba cache) before timing
    for n_bands in (64, 128):
        att = BayesianAzimuthMap(SR, n_bands=n_bands)
        n = att.frame_length
        t_batch = best_time(lambda nb=n_bands: attend(y, SR, n_bands=nb), repeats)

        def stream(att=att, n=n):
            att.reset()
            for j in range(y.shape[1] // n):
                att.update(y[:, j * n : (j + 1) * n], 0.0)

        t_stream = best_time(stream, repeats)
        st = min((stage_times(att, y) for _ in range(repeats)), key=lambda d: sum(d.values()))
        rows.append({
            "method": f"attention {n_bands} bands (batch)", "bands": n_bands, "seconds": t_batch[0],
            "cpu_s": t_batch[1], "rtf": seconds / t_batch[0], "rtf_cpu": seconds / t_batch[1],
            **{f"{k}_s": v for k, v in st.items()},
        })
        rows.append({"method": f"attention {n_bands} bands (stream)", "bands": n_bands, "seconds": t_stream[0],
                     "cpu_s": t_stream[1], "rtf": seconds / t_stream[0], "rtf_cpu": seconds / t_stream[1]})

    doa = srp_setup()
    t_srp = best_time(lambda: srp_frames(doa, y, 4080), repeats)
    rows.append({"method": "pyroomacoustics SRP-PHAT (nfft 512)", "bands": None, "seconds": t_srp[0],
                 "cpu_s": t_srp[1], "rtf": seconds / t_srp[0], "rtf_cpu": seconds / t_srp[1]})

    # Accuracy on 0.5 s segments from directions across the front.
    rng = np.random.default_rng(0)
    front = hr.horizontal_front()
    n_trials = 10 if args.quick else 24
    errs = {"attention (measured head)": [], "attention (free-field)": [], "SRP-PHAT": []}
    seg = SR // 2
    for _ in range(n_trials):
        az = float(front.azimuth_deg[rng.integers(len(front))])
        s0 = int(rng.integers(0, x.size - seg))
        yy = mix_at_snr(render_direction(x[s0 : s0 + seg], hr, az), diffuse_noise(noise, hr, seg, rng=rng), 10.0)
        errs["attention (measured head)"].append(abs(estimate_azimuth(yy, SR, head_model=head) - az))
        errs["attention (free-field)"].append(abs(estimate_azimuth(yy, SR, head_model=FreeFieldHead()) - az))
        from scipy.signal import stft

        _, _, X = stft(yy, nperseg=512, noverlap=256, boundary=None, padded=False)
        doa.locate_sources(X, num_src=1)
        from speakerloc.audio.headmodel import mirror_to_front

        errs["SRP-PHAT"].append(abs(float(mirror_to_front(np.rad2deg(doa.azimuth_recon[0]))) - az))
    mae = {k: float(np.mean(v)) for k, v in errs.items()}

    srp_rtf = rows[-1]["rtf_cpu"]
    for r in rows:
        r["x_srp_cpu"] = r["rtf_cpu"] / srp_rtf
    table = Table(title=f"audio attention, {seconds:g} s of 48 kHz stereo, one core")
    for c in ("method", "wall (s)", "x real time", "CPU (s)", "x real time (CPU)",
              "x SRP-PHAT (CPU)", "gammatone CPU (s)", "beams CPU (s)", "map CPU (s)"):
        table.add_column(c, justify="right")
    for r in rows:
        table.add_row(
            r["method"], f"{r['seconds']:.3f}", f"{r['rtf']:.1f}", f"{r['cpu_s']:.3f}", f"{r['rtf_cpu']:.1f}",
            f"{r['rtf_cpu'] / srp_rtf:.2f}",
            *(f"{r[k]:.3f}" if k in r else "" for k in ("gammatone_s", "beams_s", "map_s")),
        )
    console.print(table)
    console.print(f"machine: {machine_start['cpu']}, {machine_start['cores']} cores, load average at start "
                  f"{machine_start['load_average_1_5_15']}")
    limits = []
    for r in rows:
        if "beams_s" in r:
            stages = {k: r[f"{k}_s"] for k in ("gammatone", "beams", "map")}
            stages["python"] = max(r["cpu_s"] - sum(stages.values()), 0.0)
            total = sum(stages.values())
            top = max(stages, key=stages.get)
            # What each stage alone would allow: the real-time factor if everything else were free.
            ceil = ", ".join(f"{k} {100 * v / total:.0f}% (alone {seconds / v:.0f}x)" for k, v in stages.items() if v > 0)
            limits.append(f"{r['bands']} bands: {top} limits ({ceil})")
    for line in limits:
        console.print("limit: " + line)
    acc = Table(title=f"front-hemifield MAE, Surrey BRIR, 0.5 s, 10 dB diffuse noise, {n_trials} trials")
    acc.add_column("method")
    acc.add_column("MAE (deg)", justify="right")
    for k, v in mae.items():
        acc.add_row(k, f"{v:.2f}")
    console.print(acc)

    out = {
        "machine_at_start": machine_start, "machine_at_end": machine(),
        "audio_seconds": seconds, "sr": SR, "threads": 1, "quick": args.quick, "speed": rows,
        "mae_deg": mae, "trials": n_trials, "limits": limits,
        "targets": {"64 bands >= 50x": rows[0]["rtf_cpu"] >= 50, "128 bands >= 25x": rows[2]["rtf_cpu"] >= 25},
        "note": "best of repeats; wall clock and CPU (process) time; the machine is shared, so wall numbers are noisy",
    }
    res_dir = Path(__file__).resolve().parent / "results"
    res_dir.mkdir(parents=True, exist_ok=True)
    from speakerloc.atomic import write_text

    write_text(res_dir / "attention.json", json.dumps(out, indent=1))
    console.print(f"written {res_dir / 'attention.json'}")


if __name__ == "__main__":
    main()
