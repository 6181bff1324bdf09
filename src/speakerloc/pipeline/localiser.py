"""Stage ``localiser``: the deep localiser trained on the collected labels, scored against the Bayesian
map and GCC-PHAT on held-out voices at fixed directions, and the bypass (localiser → head) against
the policy.

The Bayesian baseline uses the bands of the demo's attention (:attr:`DemoConfig.attention`), the
bypass episodes its perception (``EnvConfig.attention``); the deep localiser keeps the features it
was built with (its own model configuration).
"""

from __future__ import annotations

import contextlib
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..audio.headmodel import FreeFieldHead
from ..dataset import Dataset
from ..errors import InputError, SpeakerlocError
from ..evaluation import EvaluationResult, evaluate_localisation
from ..localiser import DeepLocaliser, LocaliserTrainConfig
from ..localiser import train as train_localiser
from ..report.localisation import plot_error_by_azimuth
from ..rl.bypass import BypassController, evaluate_with_bypass
from ..rl.evaluate import summarise
from ..rl.policy import PolicyController
from ..selfsup.collect import test_speech_files
from ..selfsup.defaults import default_model_path, merge_datasets
from ..world.roomset import icub_room_set
from .config import DemoConfig
from .context import RunContext, StageResult
from .policy import env_config, policy_dir

__all__ = ["stage_localiser"]


def _renamed(result, names: dict):
    methods = {names.get(k, k): replace(v, name=names.get(k, k)) for k, v in result.methods.items()}
    return EvaluationResult(methods, result.config)


def stage_localiser(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """Train the deep localiser on the collected dataset; score it against the Bayesian map and
    GCC-PHAT on held-out voices; run the bypass (localiser → head) against the policy."""
    ds = ctx.objects.get("dataset") or out / "dataset"
    if not (Path(ds) / "meta.json").exists():
        raise InputError(f"no dataset at {ds}: run the collect stage first")
    upd = ctx.bars.task("localiser: training", 1)
    model_path = out / "localiser.pt"
    train_ds = ds
    if cfg.localiser_mirror:
        train_ds = out / "dataset-mirrored"
        merge_datasets([ds], train_ds, mirror=True, overwrite=True)
    tr = train_localiser(LocaliserTrainConfig(
        dataset=str(train_ds), out=str(model_path), epochs=cfg.localiser_epochs, seed=cfg.seed,
        time_limit_s=cfg.localiser_time_limit_s, progress=False, augment_copies=cfg.localiser_augment_copies,
        sigma_az_deg=cfg.localiser_sigma_az_deg, balance_azimuth=cfg.localiser_balance,
        mute_cues=tuple(cfg.localiser_mute_cues), members=cfg.localiser_members,
        itd_prior=cfg.localiser_itd_prior, command=f"speakerloc demo ({cfg.preset} preset)"))
    upd(1)
    loc = DeepLocaliser.load(model_path)
    # held-out voices: speech recordings never used in collection (only the clips' voices are)
    voices = test_speech_files()
    if cfg.eval_voices is not None:
        rng = np.random.default_rng(cfg.seed)
        voices = [voices[k] for k in sorted(rng.choice(len(voices), size=min(cfg.eval_voices, len(voices)),
                                                       replace=False))]
    step = cfg.eval_azimuth_step_deg
    az = np.arange(-90.0, 90.0 + 1e-9, step)
    hr = icub_room_set(azimuths_deg=az, sr=loc.sr)
    methods = [f"model:{model_path}"]
    names = {f"model:{model_path}": "localiser (this run)"}
    shipped = None
    if cfg.compare_shipped:
        with contextlib.suppress(SpeakerlocError):
            path = default_model_path("icub")
            DeepLocaliser.load(path)  # a shipped model this version cannot read is left out, not fatal
            shipped = path
            methods.append(f"model:{shipped}")
            names[f"model:{shipped}"] = "localiser (shipped, model:icub)"
    methods += list(cfg.eval_methods)
    names.update({"bayes": "Bayesian map", "gcc-phat": "GCC-PHAT"})
    n_seg = len(voices) * az.size * cfg.eval_segments_per_file
    upd = ctx.bars.task("localiser: held-out evaluation", n_seg)
    # the Bayesian baseline with the bands of the demo's attention (a still head: no frame, no window)
    a = cfg.attention
    opts = {"bayes": {"n_bands": a.n_bands, "fmin": a.fmin_hz, "fmax": a.fmax_hz}} if "bayes" in methods else {}
    ev = evaluate_localisation(sofa=hr, speech_files=voices, snr_db=cfg.eval_snr_db, azimuths=az,
                               methods=methods, head_model=FreeFieldHead(), seed=cfg.seed,
                               max_segments_per_file=cfg.eval_segments_per_file, sr=loc.sr,
                               method_options=opts, progress=lambda d, n: upd(d, n))
    ev = _renamed(ev, names)
    ev.save_json(out / "localiser_evaluation.json")
    f1 = plot_error_by_azimuth(ev, out / "fig_localiser_error_by_azimuth.png",
                               title=f"held-out voices, iCub pair in a room (RT60 0.3 s), diffuse noise "
                                     f"{cfg.eval_snr_db:g} dB, 0.5 s segments")
    summ = ev.to_dict()["methods"]
    # the directions the robot labelled: a localiser learns only where its labels are
    lab = Dataset.open(ds, "r").arrays(fields=("azimuth_deg",))["azimuth_deg"]
    lo_hi = (float(np.percentile(lab, 2.5)), float(np.percentile(lab, 97.5))) if lab.size else (0.0, 0.0)
    covered = {}
    for k, sc in ev.methods.items():
        sel = (sc.true_azimuth_deg >= lo_hi[0]) & (sc.true_azimuth_deg <= lo_hi[1])
        covered[k] = round(float(np.mean(sc.error_deg[sel])), 3) if sel.any() else None
    figs = [("The localiser's error by true azimuth beside the Bayesian map and GCC-PHAT (front "
             "hemifield: two ears cannot tell front from back)", f1)]
    if tr.curve_png is not None and Path(tr.curve_png).exists():
        figs.append(("The localiser's training curve on the self-labelled data", Path(tr.curve_png)))
    m = {"train": {"samples": int(loc.info["dataset"]["n_samples"]), "best_epoch": tr.best_epoch,
                   "epochs_run": len(tr.curve), "best_val_mae_deg": round(float(tr.best_val_mae_deg), 2),
                   "train_seconds": round(tr.train_seconds, 1), "n_params": tr.n_params},
         "evaluation": {"methods": summ, "voices": [p.name for p in voices], "azimuths_deg": az.tolist(),
                        "snr_db": cfg.eval_snr_db, "set": hr.name,
                        "labelled_range_deg": [round(v, 1) for v in lo_hi],
                        "mae_in_labelled_range_deg": covered,
                        "bayes_bands": {"n_bands": a.n_bands, "fmin_hz": a.fmin_hz, "fmax_hz": a.fmax_hz}},
         "shipped_model": None if shipped is None else str(shipped)}
    # the bypass: the localiser's estimate turns the head at each onset
    env_cfg = ctx.objects.get("policy_env_config")
    records = ctx.objects.get("policy_records")
    others = {}
    if env_cfg is None or records is None or len(records.get("policy", [])) < cfg.bypass_episodes:
        pc = PolicyController(ctx.objects.get("policy_dir") or policy_dir(cfg, out))
        env_cfg, others = env_config(cfg, pc), {"policy": pc}
    bp = BypassController(model=str(model_path), pan_step_deg=env_cfg.pan_step_deg)
    upd = ctx.bars.task("localiser: bypass episodes", cfg.bypass_episodes * (1 + len(others)))
    byp = evaluate_with_bypass(bp, others, episodes=cfg.bypass_episodes, seed=cfg.policy_seed,
                               env_config=env_cfg, progress=lambda d, n: upd(d, n))
    if not others:
        byp["policy"] = summarise(records["policy"][: cfg.bypass_episodes])
    byp["bypass"].pop("model", None)
    m["bypass"] = byp
    rows = [[names.get(k, k), v["mae_deg"], covered.get(k), v["within_5"], v["within_10"], v["ms_per_segment"],
             v["n"]] for k, v in summ.items()]
    t1 = (f"held-out voices at fixed directions (labelled range: 95 % of the labels lie in "
          f"{lo_hi[0]:.0f}°…{lo_hi[1]:.0f}°)",
          ["method", "MAE, all directions (°)", "MAE in the labelled range (°)", "≤ 5° (%)", "≤ 10° (%)",
           "ms / segment", "segments"], rows)
    t2 = (f"bypass vs policy, {cfg.bypass_episodes} full-fidelity episodes (seeds from {cfg.policy_seed})",
          ["controller", "success ≤ 10 s", "median time to fixation (s)", "speaker in view", "re-fixation rate"],
          [[k, v["success_rate"], v["median_time_to_fixation_s"], v["frac_time_speaker_in_view"],
            v["refixation_rate"]] for k, v in byp.items() if isinstance(v, dict)])
    text = (f"The deep localiser trained for {tr.train_seconds:.0f} s on {m['train']['samples']} self-labelled "
            f"samples; it is scored on {len(voices)} speech recordings never heard in collection, at "
            f"{az.size} fixed directions, with the iCub's pair in a room, against the Bayesian map and "
            "GCC-PHAT on the same segments. It learns only the directions it labelled: 95 % of its "
            f"labels lie in {lo_hi[0]:.0f}°…{lo_hi[1]:.0f}° (where the policy fixated talkers), and "
            "beyond that range its error grows; the table gives the error over all directions and "
            "within that range. The bypass turns the head straight to the localiser's estimate at each "
            "speech onset, no learned policy in the loop.")
    return StageResult("localiser", m, figs, text, [t1, t2])
