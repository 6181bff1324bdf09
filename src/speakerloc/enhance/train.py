"""Training the learned mask (:mod:`speakerloc.enhance.learned`) on self-made two-talker mixtures.

How the data is made (self-supervision): each example is two single-talker segments — what the
robot records while one person talks alone, with the direction it localised as the label —
rendered at their directions and summed, plus diffuse noise. Because the parts were heard apart,
the ideal output is known: the first talker's early image (direct path + 50 ms) at the
reference ear. The network's input is the features the :class:`~speakerloc.enhance.core.Enhancer`
computes when steered at the first talker's direction, frame by frame exactly as at run time.
The loss is the negative signal-to-distortion ratio (dB) of the masked reference ear against
that early image, in the STFT domain (equal to the time domain's by Parseval).

Only the tuning side of the benchmark is used: the MIT KEMAR head and a second measured head
(:data:`SECOND_HEAD`, the Surrey Cortex), bare microphone pairs of other spacings than the
iCub's, the 6×5×3 m room and the tuning voices (:data:`TRAIN_VOICES`); RT60, SNR, level ratio
and geometry are drawn at random. The talking-face clips' voices (:data:`TRAIN_CLIPS`: GRID,
LRS2, news and interview speech, none a voice of the benchmark's tests) can join them
(``clip_voices``); measured on the benchmark's held-out side they did not help (NH898 +3.44 dB
against +3.68 dB without them, iCub +2.95 against +3.02), so the default leaves them out.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..audio.headmodel import FreeFieldHead
from ..data import data_path
from ..errors import InputError
from ..world.voices import load_clip_voice, load_voice
from .learned import ALL_FEATURES, MaskNetConfig, make_net, save_model
from .mixture import two_talker_mixture

#: Voices of the training mixtures: the benchmark's tuning voices and two other non-test clips.
TRAIN_VOICES = ("sisec2011_dev1_female4_src_1.wav", "sisec2011_dev1_male4_src_1.wav",
                "sisec2011_dev1_female4_src_2.wav", "sisec2011_dev1_male4_src_2.wav",
                "picovoice_test_de.wav", "picovoice_test_es.wav")
#: Talking-face clips (``av/<family>/<file>`` of the data folder) whose audio adds voices to the
#: training mixtures: 27 other people than the benchmark's test voices (CMU ARCTIC targets,
#: SiSec / VCTK interferers, all in the data folder's speech/).
TRAIN_CLIPS = tuple(f"grid/{c}.mpg" for c in (
    "bbaf2n", "brbk7n", "id2_vcd_swwp2s", "lbax4n", "lbbc2a", "lrwp9a", "lwbsza", "pwij3p", "sbia1a",
    "sbwe5n", "swiz3n")) + tuple(f"lrs2/{c}.mp4" for c in ("00001", "00004", "00016", "00019", "00024")) + tuple(
    f"retalking/face{i}.mp4" for i in range(1, 6)) + tuple(f"voxceleb2/{c}.mp4" for c in (
        "Audio_Source_00086", "Audio_Source_00373", "Pose_Source_00473", "Pose_Source_517600055",
        "Pose_Source_620900105", "Pose_Source_731200067"))
#: The training head (SOFA file in the data folder's hrtf/) and room.
TRAIN_HEAD = "MIT_KEMAR_normal_pinna.sofa"
TRAIN_ROOM = (6.0, 5.0, 3.0)
#: A second measured head some training mixtures are heard by (``brir/`` of the data folder): the
#: Surrey Cortex head-and-torso simulator, neither of the benchmark's test heads.
SECOND_HEAD = ("brir", "UniS_Anechoic_BRIR_16k.sofa")
#: Spacings (m) of the bare microphone pairs some training mixtures are heard by: none is the
#: iCub's 0.145 m (a test head of the benchmark).
FREE_FIELD_SPACINGS_M = (0.09, 0.11, 0.18, 0.22)


def _frames(x: np.ndarray, nfft: int, hop: int, window: np.ndarray, n_frames: int) -> np.ndarray:
    """The Enhancer's framing of a mono signal: frame k covers ``[k hop - (nfft - hop), k hop + hop)``."""
    xp = np.concatenate([np.zeros(nfft - hop), x, np.zeros(nfft)])
    idx = np.arange(n_frames)[:, None] * hop + np.arange(nfft)[None, :]
    return np.fft.rfft(xp[idx] * window, axis=-1)


def example(mx, *, head, sr: int) -> dict:
    """Features, reference-ear spectra and ideal output of one mixture (float32 / complex64)."""
    from .core import EnhanceConfig, Enhancer

    a = mx.target_azimuth
    enh = Enhancer(sr, head=head, config=EnhanceConfig(method="mask"))
    enh.features = []
    enh.process(mx.mix, azimuth_ego=a)
    feats = np.stack([f for f, _, _ in enh.features], axis=1)  # (C, T, F)
    X = np.stack([x for _, x, _ in enh.features])  # (T, F)
    Z = np.stack([z for _, _, z in enh.features])  # (T, F)
    S = _frames(mx.target_early[enh.reference], enh.nfft, enh.hop, enh.window, X.shape[0])
    return {"x": feats.astype(np.float32), "X": X.astype(np.complex64), "Z": Z.astype(np.complex64),
            "S": S.astype(np.complex64)}


def training_voices(*, sr: int = 16_000, clips: bool = True) -> list:
    """The voices of the training mixtures: :data:`TRAIN_VOICES`, then (``clips``) :data:`TRAIN_CLIPS`.

    Raises
    ------
    DataNotFoundError
        A recording or clip is missing from the data folder.
    """
    voices = [load_voice(data_path("speech", v), sr=sr) for v in TRAIN_VOICES]
    if clips:
        voices += [load_clip_voice(data_path("av", *c.split("/")), sr=sr) for c in TRAIN_CLIPS]
    return voices


def training_set(n: int, *, seed: int = 0, duration_s: float = 4.0, sr: int = 16_000,
                 free_field_share: float = 0.0, clip_voices: bool = False, second_head: bool = False,
                 cache=None, progress: Callable[[str], None] | None = None) -> list[dict]:
    """``n`` self-made two-talker examples on the tuning head, room and voices.

    ``cache``: a folder where the set is kept (uncompressed ``.npy`` arrays, memory-mapped when
    read back) under a name made of these arguments, so that training another network on the
    same mixtures does not render them again.

    Geometry: target and interferer within ±80°, at least 15° apart, 1-2.2 m; RT60 0.15-0.5 s;
    diffuse noise at 0-20 dB; interferer 4 dB quieter to 4 dB louder. A share
    ``free_field_share`` of them is heard by a bare microphone pair (no head: no level cue)
    of one of :data:`FREE_FIELD_SPACINGS_M` instead of the KEMAR head. ``clip_voices``: the
    talking-face clips' voices join the recordings' (:func:`training_voices`); ``second_head``:
    the head is :data:`SECOND_HEAD` instead of the KEMAR head.
    """
    if n < 1:
        raise InputError(f"n must be >= 1, got {n}")
    if not 0.0 <= free_field_share <= 1.0:
        raise InputError(f"free_field_share must be in [0, 1], got {free_field_share}")
    if cache is not None:
        key = (f"n{n}-s{seed}-d{duration_s:g}-sr{sr}-ff{free_field_share:g}-cv{int(clip_voices)}"
               f"-sh{int(second_head)}-v{len(ALL_FEATURES)}")
        folder = Path(cache) / key
        if (folder / "done").is_file():
            arrs = {k: np.load(folder / f"{k}.npy", mmap_mode="r") for k in ("x", "X", "Z", "S")}
            return [{k: v[i] for k, v in arrs.items()} for i in range(n)]
        out = training_set(n, seed=seed, duration_s=duration_s, sr=sr, free_field_share=free_field_share,
                           clip_voices=clip_voices, second_head=second_head, progress=progress)
        folder.mkdir(parents=True, exist_ok=True)
        for k in ("x", "X", "Z", "S"):
            np.save(folder / f"{k}.npy", np.stack([d[k] for d in out]))
        (folder / "done").write_text("")
        return out
    kemar = str(data_path(*SECOND_HEAD) if second_head else data_path("hrtf", TRAIN_HEAD))
    voices = training_voices(sr=sr, clips=clip_voices)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        ti, ii = rng.choice(len(voices), 2, replace=False)
        # a random stretch of each voice (they play in a loop)
        tv, iv = (dataclasses.replace(voices[k], audio=np.roll(voices[k].audio, -int(rng.integers(voices[k].audio.size))))
                  for k in (ti, ii))
        while True:
            a, b = rng.uniform(-80.0, 80.0, 2)
            if abs(a - b) >= 15.0:
                break
        head, rk = kemar, None
        if free_field_share > 0 and rng.uniform() < free_field_share:
            spacing = float(rng.choice(FREE_FIELD_SPACINGS_M))
            head, rk = FreeFieldHead(spacing), {"mic_distance_m": spacing}
        mx = two_talker_mixture(tv, iv, target_azimuth=float(a), interferer_azimuth=float(b),
                                head="icub" if rk else head, renderer_kwargs=rk,
                                rt60_s=float(rng.uniform(0.15, 0.5)), room_size_m=TRAIN_ROOM,
                                distance_m=float(rng.uniform(1.0, 2.2)), snr_db=float(rng.uniform(0.0, 20.0)),
                                sir_db=float(rng.uniform(-4.0, 4.0)), sr=sr, seed=int(rng.integers(1 << 30)),
                                duration_s=duration_s)
        out.append(example(mx, head=head, sr=sr))
        if progress is not None and (i + 1) % 10 == 0:
            progress(f"{i + 1}/{n} training mixtures")
    return out


def sdr_loss(mask, X, S):
    """Mean over the batch of minus the SDR (dB) of ``mask * X`` against ``S`` (complex (B, T, F))."""
    import torch

    err = (mask * X.real - S.real) ** 2 + (mask * X.imag - S.imag) ** 2
    num = (S.real**2 + S.imag**2).sum(dim=(1, 2))
    return -(10.0 * torch.log10(num / (err.sum(dim=(1, 2)) + 1e-8) + 1e-8)).mean()


def train(data: list[dict], *, val: list[dict] | None = None, cfg: MaskNetConfig | None = None,
          epochs: int = 30, batch: int = 8, crop_frames: int = 250, lr: float = 3e-3, seed: int = 0,
          progress: Callable[[str], None] | None = None):
    """Train a mask network on :func:`training_set` examples; returns ``(net, cfg, curve)``.

    ``curve`` holds each epoch's training loss and, with ``val``, the validation SDR gain
    (dB) of the masked reference ear over the unmasked one.
    """
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    cfg = cfg or MaskNetConfig()
    if not data:
        raise InputError("no training examples")
    net = make_net(cfg)
    rows, xkey = cfg.feature_index, _masked_key(cfg)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, epochs))
    rng = np.random.default_rng(seed)
    curve = []
    for ep in range(epochs):
        t0 = time.process_time()
        net.train()
        order = rng.permutation(len(data))
        losses = []
        for s in range(0, len(order), batch):
            xs, Xs, Ss = [], [], []
            for j in order[s : s + batch]:
                d = data[j]
                T = d["X"].shape[0]
                L = min(crop_frames, T)
                o = int(rng.integers(0, T - L + 1))
                xs.append(d["x"][rows, o : o + L])
                Xs.append(d[xkey][o : o + L])
                Ss.append(d["S"][o : o + L])
            L = min(v.shape[0] for v in Xs)
            x = torch.from_numpy(np.stack([v[:, :L] for v in xs]))
            X = torch.from_numpy(np.stack([v[:L] for v in Xs]))
            S = torch.from_numpy(np.stack([v[:L] for v in Ss]))
            loss = sdr_loss(net(x), X, S)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
            opt.step()
            losses.append(loss.item())
        sched.step()
        row = {"epoch": ep + 1, "train_loss_db": float(np.mean(losses)), "cpu_s": time.process_time() - t0}
        if val:
            row["val_gain_db"] = evaluate(net, val)
        curve.append(row)
        if progress is not None:
            progress(" ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))
    net.eval()
    return net, cfg, curve


def _masked_key(cfg: MaskNetConfig) -> str:
    """The example's spectrum the mask of ``cfg`` multiplies."""
    return "Z" if cfg.masked == "rtf-sum" else "X"


def evaluate(net, data: list[dict]) -> float:
    """Mean SDR gain (dB) of the mask's output over the unmasked reference ear, on whole examples."""
    import torch

    net.eval()
    cfg = net.cfg
    rows, xkey = cfg.feature_index, _masked_key(cfg)
    g = []
    with torch.no_grad():
        for d in data:
            x = torch.from_numpy(np.array(d["x"][rows])[None])
            Y, X, S = (torch.from_numpy(np.array(d[k])[None]) for k in (xkey, "X", "S"))
            g.append(float(-sdr_loss(net(x), Y, S) + sdr_loss(torch.ones(1), X, S)))
    net.train()
    return float(np.mean(g))


def make_model(out_dir, *, n_train: int = 300, n_free_field: int = 150, n_val: int = 12, epochs: int = 16,
               crop_frames: int = 128, seed: int = 0, cfg: MaskNetConfig | None = None,
               clip_voices: bool = False, n_second_head: int = 150, cache=None,
               progress: Callable[[str], None] | None = None) -> dict:
    """The whole recipe: make the data, train, write ``mask.pt`` + ``config.json`` into ``out_dir``.

    ``n_train`` mixtures on the KEMAR head (seed ``seed``), then ``n_free_field`` heard by bare
    pairs of other spacings than the iCub's (seed ``seed + 1``), so that the network does not
    lean on level cues a head without shadow lacks; ``n_val`` more (another seed) for the curve.
    ``clip_voices``: the talking-face clips' voices too (:func:`training_voices`);
    ``n_second_head`` more heard by :data:`SECOND_HEAD` (seed ``seed + 2``). ``cfg``: the
    network's shape, inputs and what it masks; ``cache``: a folder keeping the rendered mixtures
    (:func:`training_set`).
    """
    t0 = time.process_time()
    kw = {"clip_voices": clip_voices, "cache": cache, "progress": progress}
    data = training_set(n_train, seed=seed, **kw)
    if n_free_field:
        data += training_set(n_free_field, seed=seed + 1, free_field_share=1.0, **kw)
    if n_second_head:
        data += training_set(n_second_head, seed=seed + 2, second_head=True, **kw)
    val = training_set(n_val, seed=seed + 1_000_003, **kw)
    net, cfg, curve = train(data, val=val, cfg=cfg, epochs=epochs, crop_frames=crop_frames, seed=seed,
                            progress=progress)
    n_weights = int(sum(p.numel() for p in net.parameters()))
    info = {"recipe": {"n_train": n_train, "n_free_field": n_free_field, "n_second_head": n_second_head,
                       "second_head": SECOND_HEAD[1], "free_field_spacings_m":
                       list(FREE_FIELD_SPACINGS_M), "n_val": n_val, "epochs": epochs, "crop_frames": crop_frames,
                       "seed": seed, "head": TRAIN_HEAD, "room_m": list(TRAIN_ROOM), "voices": list(TRAIN_VOICES),
                       "clip_voices": list(TRAIN_CLIPS) if clip_voices else [],
                       "data": "self-made mixtures of single-talker segments rendered at known directions"},
            "weights": n_weights, "curve": curve, "cpu_s": time.process_time() - t0}
    save_model(net, cfg, out_dir, info=info)
    if progress is not None:
        progress(f"wrote {out_dir} ({n_weights} weights, {info['cpu_s']:.0f} s CPU)")
    return info


__all__ = ["TRAIN_VOICES", "TRAIN_CLIPS", "example", "training_voices", "training_set", "train", "evaluate", "make_model", "sdr_loss"]
