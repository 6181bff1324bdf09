"""Stage ``report``: ``report.html`` from the stages' results, and the headline table of the run."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

from ..report.html import Headline, Section, write_report
from .config import DemoConfig
from .context import RunContext, StageResult
from .fmt import deg, lookup, pct

__all__ = ["headlines", "stage_report"]


def headlines(cfg: DemoConfig, results: dict) -> list:
    """The headline table: each number beside what it is compared against."""
    H = []
    q = "" if cfg.preset == "full" else " [quick preset]"
    a = results.get("attention")
    if a and a.status == "ok":
        H.append(Headline("attention" + q, "map maximum within 10° of the talker (single-talker frames)",
                          pct(a.metrics["within_10deg"]), "random front direction ≈ 11 %"))
        H.append(Headline("attention" + q, "fuzzy location right", pct(a.metrics["fuzzy_accuracy"]),
                          "chance 20 %"))
        av = a.metrics.get("attended") or {}
        if av.get("median_si_sdr_gain_overlap_db") is not None:
            H.append(Headline("attended voice" + q, "SI-SDR gain over the better ear, overlapping talkers "
                              f"(median of {av['overlap_segments']} 1 s segments)",
                              f"{av['median_si_sdr_gain_overlap_db']:+.1f} dB",
                              f"one talker alone {av.get('median_si_sdr_gain_single_db')} dB; the better ear 0 dB"))
    s = results.get("sync")
    if s and s.status == "ok":
        H.append(Headline("who is talking" + q, "best-correlated face is the talker",
                          pct(s.metrics["active_speaker_accuracy"]), f"chance {pct(s.metrics['chance'])}"))
    p = results.get("policy")
    if p and p.status == "ok":
        c = p.metrics["controllers"]
        H.append(Headline("policy" + q, f"success ≤ 10 s ({p.metrics['episodes']} episodes)",
                          pct(lookup(c, "policy", "success_rate")),
                          f"scripted {pct(lookup(c, 'scripted', 'success_rate'))}, random {pct(lookup(c, 'random', 'success_rate'))}"))
        H.append(Headline("policy" + q, "median time to fixation (s)", lookup(c, "policy", "median_time_to_fixation_s"),
                          f"scripted {lookup(c, 'scripted', 'median_time_to_fixation_s')}, random "
                          f"{lookup(c, 'random', 'median_time_to_fixation_s')}"))
        H.append(Headline("policy" + q, "time a talker is in view", pct(lookup(c, "policy", "frac_time_speaker_in_view")),
                          f"scripted {pct(lookup(c, 'scripted', 'frac_time_speaker_in_view'))}, random "
                          f"{pct(lookup(c, 'random', 'frac_time_speaker_in_view'))}"))
    c = results.get("collect")
    if c and c.status == "ok":
        qq = c.metrics["quality"]
        H.append(Headline("self-labelling" + q, f"label error, mean ({c.metrics['samples']} labels)",
                          deg(qq.get("label_mae_deg")), "simulator's truth (metadata only)"))
        H.append(Headline("self-labelling" + q, "labels on the wrong person", pct(qq.get("wrong_person_share")),
                          "simulator's truth"))
    lo = results.get("localiser")
    if lo and lo.status == "ok":
        ev = lo.metrics["evaluation"]
        ms, cov, (a, b) = ev["methods"], ev["mae_in_labelled_range_deg"], ev["labelled_range_deg"]
        me = "localiser (this run)"
        H.append(Headline("localiser" + q, f"MAE, held-out voices, directions in the labelled range {a:.0f}°…{b:.0f}°",
                          deg(cov.get(me)), ", ".join(f"{k} {deg(v)}" for k, v in cov.items() if k != me)))
        H.append(Headline("localiser" + q, "MAE, held-out voices, all directions −90°…90°",
                          deg(ms.get(me, {}).get("mae_deg")),
                          ", ".join(f"{k} {deg(v['mae_deg'])}" for k, v in ms.items() if k != me)))
        b = lo.metrics["bypass"]
        H.append(Headline("bypass" + q, "median time to fixation (s)", lookup(b, "bypass", "median_time_to_fixation_s"),
                          f"policy {lookup(b, 'policy', 'median_time_to_fixation_s')} (same episodes)"))
        H.append(Headline("bypass" + q, "success ≤ 10 s", pct(lookup(b, "bypass", "success_rate")),
                          f"policy {pct(lookup(b, 'policy', 'success_rate'))} (same episodes)"))
    for name, r in results.items():
        if r.status != "ok":
            H.append(Headline(name, "stage " + r.status, r.error[:200], ""))
    return H


_TITLES = {"scene": "1. The scene", "attention": "2. Audio attention (Figs. 1-2)",
           "sync": "3. Who is talking (Figs. 3-5)", "policy": "4. The head policy",
           "collect": "5. Self-supervised labelling", "localiser": "6. The deep localiser and the bypass",
           "tracks": "7. Several talkers: tracks (Fig. 6)"}


def stage_report(cfg: DemoConfig, out: Path, ctx: RunContext) -> StageResult:
    """Write ``report.html`` from the stages' results."""
    upd = ctx.bars.task("report", 1)
    sections = []
    if cfg.preset == "quick":
        sections.append(Section("About this run", "QUICK PRESET: every stage runs, at toy sizes (a "
                                "short scene, a couple of policy episodes, a few dozen labels, a "
                                "localiser trained for seconds). Its numbers show the loop works, not how "
                                "well; run `speakerloc demo` for the default run."))
    for name, r in ctx.results.items():
        if name == "report":
            continue
        if r.status == "ok":
            sections.append(Section(_TITLES.get(name, name) + f" ({r.seconds:.0f} s)", r.text,
                                    [(c, Path(f)) for c, f in r.figures], r.tables))
        else:
            sections.append(Section(_TITLES.get(name, name) + f" — {r.status.upper()}", r.error))
    total = sum(r.seconds for r in ctx.results.values())
    meta = (f"{time.strftime('%Y-%m-%d %H:%M')} · {platform.node()} · {os.cpu_count()} cores · "
            f"{cfg.preset} preset · seed {cfg.seed} · {total:.0f} s so far")
    path = write_report(out / "report.html", title=f"speakerloc demo: {cfg.name}",
                        headlines=headlines(cfg, ctx.results), sections=sections, config=cfg.to_dict(),
                        meta=meta)
    upd(1)
    return StageResult("report", {"report": path.name}, [], "")
