"""Figures of the audio attention and a self-contained demo on real speech and measured HRIRs.

- :func:`plot_map`: the map over time (Fig. 1 style of Gonzalez-Billandon et al. 2020): world
  azimuth against time, ``p(θ)`` as an image, the maximum of each frame marked, the head's
  direction and (optionally) the true source directions drawn on it.
- :func:`plot_fuzzy`: the five fuzzy location memberships over the ego azimuth (Fig. 2 style).
- :func:`run_attention_demo`: renders a real speech file from behind the head with measured HRIRs,
  turns a simulated head so that the front mirror image dies out, and writes both figures and
  the metrics.

Figures are written atomically (:mod:`speakerloc.atomic`) with matplotlib's Agg backend.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..angles import wrap_deg
from ..atomic import write_json
from ..audio.attention import attend, estimate_azimuth
from ..audio.headmodel import MeasuredHead
from ..audio.hrir import load_sofa
from ..audio.io import load_audio
from ..audio.render import diffuse_noise, mix_at_snr, render_direction
from ..config import FRAME_MS, SR
from ..data import data_path, noise_files, speech_files
from ..errors import InputError, SofaConventionWarning
from ..fuzzy import BREAKPOINTS, LOCATIONS, location, memberships
from ._figure import pyplot, save


def plot_map(result, path, *, true_azimuth_world=None, title: str | None = None) -> Path:
    """Fig-1-style plot of the attention map over time.

    Parameters
    ----------
    result : AttentionResult
    path : str or Path
        Output image (PNG, PDF, SVG by suffix).
    true_azimuth_world : float, sequence of float, or ndarray of shape (frames,), optional
        True source direction(s) in world degrees: constants are drawn as horizontal lines, an
        array of one value per frame as a track.
    title : str, optional

    Returns
    -------
    Path
    """
    plt = pyplot(force=True)
    t, post = result.t, result.posterior
    # A long recording's map is decimated (mean of consecutive frames, times in posterior_t).
    tp = t if getattr(result, "posterior_t", None) is None else result.posterior_t
    if post.ndim != 2 or post.shape[0] != tp.size:
        raise InputError(f"result.posterior must be (frames, 360), got {post.shape}")
    dt = float(tp[1] - tp[0]) if tp.size > 1 else result.frame_length / result.sr
    grid = result.azimuth_grid_deg
    fig, ax = plt.subplots(figsize=(8, 4.2))
    im = ax.imshow(
        post.T, origin="lower", aspect="auto", cmap="viridis",
        extent=(tp[0] - dt / 2, tp[-1] + dt / 2, grid[0] - 0.5, grid[-1] + 0.5),
    )
    n0, step = t.size, max(1, -(-t.size // 20_000))
    if step > 1:  # one marker per frame of a long recording is an unreadable blot
        t = t[::step]
        result = _Thin(result, step)
    fig.colorbar(im, ax=ax, label="p(θ)")
    ax.plot(t, result.azimuth_world, "o", ms=3, mfc="none", mec="red", label="map maximum")
    ax.plot(t, result.pan_deg, "-", color="white", lw=1, alpha=0.8, label="head (pan)")
    if true_azimuth_world is not None:
        tru = np.asarray(true_azimuth_world, dtype=np.float64)
        if tru.ndim == 1 and tru.size == n0 and n0 > 1:
            ax.plot(t, tru[::step], "--", color="orange", lw=1.5, label="true direction")
        else:
            for i, a in enumerate(np.atleast_1d(tru)):
                ax.axhline(float(a), ls="--", color="orange", lw=1.5, label="true direction" if i == 0 else None)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("world azimuth (deg, + = left)")
    ax.set_ylim(-180, 180)
    ax.set_yticks(np.arange(-180, 181, 45))
    ax.legend(loc="upper right", fontsize=7, framealpha=0.6)
    if title:
        ax.set_title(title)
    try:
        return save(fig, path, dpi=120)
    finally:
        plt.close(fig)


class _Thin:
    """Every ``step``-th frame of a result's per-frame tracks (for drawing only)."""

    def __init__(self, result, step: int):
        self.azimuth_world = result.azimuth_world[::step]
        self.pan_deg = result.pan_deg[::step]


def plot_fuzzy(path, *, azimuth_ego=None, breakpoints=None, title: str | None = None) -> Path:
    """Fig-2-style plot of the five fuzzy location memberships over the ego azimuth.

    Parameters
    ----------
    path : str or Path
    azimuth_ego : float, optional
        An estimate to mark, with its memberships.
    breakpoints : sequence of 5 floats, optional
        Default :data:`speakerloc.fuzzy.BREAKPOINTS`.
    """
    bp = BREAKPOINTS if breakpoints is None else breakpoints
    plt = pyplot(force=True)
    az = np.linspace(-90, 90, 721)
    m = memberships(az, breakpoints=bp)
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for i, name in enumerate(LOCATIONS):
        ax.plot(az, m[:, i], lw=2, label=name)
    if azimuth_ego is not None:
        a = float(azimuth_ego)
        mm = memberships(a, breakpoints=bp)
        # Behind-the-head azimuths saturate to ±90° (the fuzzy module's default), drawn there.
        ax.axvline(float(np.clip(a, -90.0, 90.0)), color="k", ls="--", lw=1)
        ax.set_title(
            (title + ": " if title else "")
            + f"azimuth {a:.1f}° → L = {location(a, breakpoints=bp)} ("
            + ", ".join(f"{n} {v:.2f}" for n, v in zip(LOCATIONS, mm, strict=True) if v > 0)
            + ")",
            fontsize=9,
        )
    elif title:
        ax.set_title(title)
    ax.invert_xaxis()  # left of the robot on the left of the figure
    ax.set_xlabel("ego azimuth (deg, + = left)")
    ax.set_ylabel("membership")
    ax.set_ylim(-0.02, 1.05)
    ax.legend(fontsize=7, ncol=5, loc="upper center", bbox_to_anchor=(0.5, -0.2))
    try:
        return save(fig, path, dpi=120)
    finally:
        plt.close(fig)


def render_head_track(x, hrirs, azimuth_world_deg: float, pan_deg, frame_length: int) -> np.ndarray:
    """Render a mono source fixed in the room while the head turns, frame by frame.

    Each frame is rendered from the measured direction nearest to its ego azimuth
    ``world - pan`` (the pose is held during a frame, as the attention assumes).

    Parameters
    ----------
    x : ndarray, shape (samples,)
        Mono source at ``hrirs.sr``; at least ``len(pan_deg) * frame_length`` samples.
    hrirs : HRIRSet
    azimuth_world_deg : float
    pan_deg : array_like, shape (frames,)
    frame_length : int

    Returns
    -------
    ndarray, shape (2, frames * frame_length)
    """
    pans = np.asarray(pan_deg, dtype=np.float64).ravel()
    n = int(frame_length)
    total = pans.size * n
    x = np.asarray(x, dtype=np.float64).ravel()
    if x.size < total:
        raise InputError(f"source has {x.size} samples, need {total} for {pans.size} frames of {n}")
    x = x[:total]
    y = np.zeros((2, total))
    cache: dict[int, np.ndarray] = {}
    for j, p in enumerate(pans):
        idx = hrirs.nearest(float(azimuth_world_deg - p))
        if idx not in cache:
            cache[idx] = render_direction(x, hrirs.subset([idx]), float(hrirs.azimuth_deg[idx]),
                                          float(hrirs.elevation_deg[idx]))
        y[:, j * n : (j + 1) * n] = cache[idx][:, j * n : (j + 1) * n]
    return y


def demo_pan_track(n_frames: int, frame_s: float, *, amplitude_deg: float = 20.0, speed_dps: float = 30.0,
                   still_s: float = 1.0) -> np.ndarray:
    """Head pan per frame: still for ``still_s``, then to +A, then to -A, then back, at ``speed_dps``."""
    t = (np.arange(n_frames) + 0.5) * frame_s
    ramp = amplitude_deg / speed_dps
    hold = 0.5
    knots_t = [0.0, still_s, still_s + ramp, still_s + ramp + hold, still_s + 3 * ramp + hold,
               still_s + 3 * ramp + 2 * hold, still_s + 4 * ramp + 2 * hold]
    knots_p = [0.0, 0.0, amplitude_deg, amplitude_deg, -amplitude_deg, -amplitude_deg, 0.0]
    return np.interp(t, knots_t, knots_p)


def run_attention_demo(out_dir, *, seed: int = 0, azimuth_world_deg: float = 150.0,
                       snr_db: float = 10.0, duration_s: float = 5.0) -> dict:
    """Audio attention on real speech from behind the head, resolved by turning the head.

    A real speech recording is rendered with the measured MIT KEMAR HRIRs (resampled to 48 kHz)
    from ``azimuth_world_deg`` while a simulated head stays still for 1 s and then turns ±20° at
    30°/s; real background noise (diffuse, from 8 directions) is added at ``snr_db``. The
    attention uses the measured head model of the same set.

    Writes ``map.png``, ``fuzzy.png`` and ``attention.json`` into ``out_dir``.

    Returns
    -------
    dict
        ``true_azimuth_world``, ``still_estimate_world`` (the map at the end of the still
        second: the front mirror image is expected), ``final_estimate_world``,
        ``final_error_deg``, ``fraction_resolved_after_turn`` (frames after the first turn
        within 10° of the truth), ``still_head_estimate_ego`` (one-frame estimate), files.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SofaConventionWarning)
        hr = load_sofa(data_path("hrtf", "MIT_KEMAR_normal_pinna.sofa")).resampled(SR)
    head = MeasuredHead.from_hrir(hr)
    files = [p for p in speech_files() if p.stem.startswith("sisec2011")] or speech_files()
    speech_path = files[int(rng.integers(len(files)))]
    x = load_audio(speech_path, sr=SR, channels=1)[0][0]
    frame_length = int(round(FRAME_MS * SR / 1000))
    n_frames = int(min(duration_s * SR, x.size) // frame_length)
    pans = demo_pan_track(n_frames, frame_length / SR)
    y = render_head_track(x, hr, azimuth_world_deg, pans, frame_length)
    noise = [load_audio(p, sr=SR, channels=1)[0][0][: 30 * SR] for p in noise_files()]
    y = mix_at_snr(y, diffuse_noise(noise, hr, y.shape[1], rng=rng), snr_db)
    y /= max(1.0, 1.01 * np.max(np.abs(y)))
    res = attend(y, SR, pan_deg=pans, head_model=head)
    still = pans == 0.0
    first_still = np.flatnonzero(~still)[0] if np.any(~still) else n_frames
    still_est = float(res.azimuth_world[max(first_still - 1, 0)])
    one_frame = estimate_azimuth(y[:, : first_still * frame_length], SR, head_model=head)
    err = np.abs(wrap_deg(res.azimuth_world - azimuth_world_deg))
    after = np.arange(n_frames) >= first_still + 6  # once the window holds turned frames
    metrics = {
        "speech": speech_path.name,
        "hrir": hr.name,
        "snr_db": snr_db,
        "seed": seed,
        "true_azimuth_world": azimuth_world_deg,
        "still_estimate_world": still_est,
        "still_head_estimate_ego": one_frame,
        "expected_mirror_ego": float(180.0 - azimuth_world_deg) if abs(azimuth_world_deg) > 90 else azimuth_world_deg,
        "final_estimate_world": float(res.azimuth_world[-1]),
        "final_error_deg": float(err[-1]),
        "fraction_resolved_after_turn": float(np.mean(err[after] <= 10.0)) if after.any() else float("nan"),
        "median_error_after_turn_deg": float(np.median(err[after])) if after.any() else float("nan"),
        "final_location": location(res.azimuth_ego[-1]),
        "frames": int(n_frames),
    }
    plot_map(res, out_dir / "map.png", true_azimuth_world=azimuth_world_deg,
             title=f"{speech_path.name} at {azimuth_world_deg:g}° (KEMAR), head turning, {snr_db:g} dB noise")
    plot_fuzzy(out_dir / "fuzzy.png", azimuth_ego=float(res.azimuth_ego[-1]), title="last frame")
    doc = dict(metrics, frames_detail=res.rows(), files={"map": "map.png", "fuzzy": "fuzzy.png"})
    write_json(out_dir / "attention.json", doc)
    metrics["files"] = {k: str(out_dir / v) for k, v in doc["files"].items()}
    metrics["files"]["json"] = str(out_dir / "attention.json")
    return metrics
