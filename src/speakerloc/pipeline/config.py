"""The demo's configuration: every knob of one ``speakerloc demo`` run (``config.json``)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

from ..config import ATTENTION, AttentionConfig
from ..errors import InputError

__all__ = ["DemoConfig"]


@dataclass(frozen=True)
class DemoConfig:
    """Every knob of a demo run (saved as ``config.json``; ``DemoConfig.from_dict`` reads it back).

    Use :meth:`full` (the default run, ≤ 15 min on two cores) or :meth:`quick` (≤ 3 min, the
    end-to-end test) and override fields with keywords. ``attention``
    (:class:`~speakerloc.config.AttentionConfig`, default :data:`speakerloc.config.ATTENTION`)
    is the one attention setting every stage uses.
    """

    name: str = "demo"
    preset: str = "full"
    seed: int = 0
    # scene (the one shown in the attention and sync figures)
    n_people: int = 3
    scene_s: float = 20.0
    rt60_s: float = 0.3
    snr_db: float = 15.0
    head_turn_deg: float = 25.0
    # the one audio attention of every stage (Fig. 1's map, the tracks, the policy's episodes, the
    # collection, the Bayesian baseline of the localiser stage, the bypass); config.json records it
    attention: AttentionConfig = ATTENTION
    # sync (R_corr windows)
    corr_window_s: float = 2.0
    corr_hop_s: float = 0.5
    # who is talking in the policy's episodes, the collection's fixation gate and the bypass
    # (EnvConfig.sync: lagged | paper | cca); the sync stage reports the paper's R_corr and cca
    sync: str = "cca"
    # policy
    train_policy: bool = False
    policy_steps: int = 250_000
    policy_episodes: int = 10
    policy_seed: int = 10_000
    # collection, serial by default. 2000 labels with explore "edges" on two Ray workers
    # (collect_samples=2000, collect_max_scenes=400, collect_scene_s=40, collect_explore="edges",
    # collect_workers=2) took the whole run to 23.5 min at load 5-7 and, with the localiser
    # below, gave 11.2 deg over -90..90 and 5.0 in the labelled range: hardly better than these
    # 400 labels (11.3-12.3 and 5.3-5.7, two training seeds), so the default stays small
    collect_samples: int = 400
    collect_max_scenes: int = 60
    collect_scene_s: float = 30.0
    collect_explore: str = "away"
    collect_workers: int = 1
    # localiser: localiser_mirror=True also trains on the labels' left-right mirror images (the
    # iCub pair is symmetric), as the shipped model:icub was. localiser_balance weights each label
    # by the inverse share of labels in its 10-degree azimuth bin (the labels pile up ahead; the
    # evaluation spreads directions evenly); localiser_mute_cues hides cue rows from the network
    # ("shape": the per-ear spectral shape, which on the pinna-less pair carries the voice, not
    # the direction, and through which the eleven training voices were memorised: validation
    # error is lowest after 2-5 epochs); localiser_members networks on a short schedule average
    # their posteriors. On the default run's 333 labels these took the localiser from 16.2 deg
    # (-90..90) / 8.7 deg (labelled range) to 12.3 / 5.7 (GCC-PHAT 8.0 / 4.1), each adding about
    # a degree over -90..90; it still lost to GCC-PHAT, mostly at |azimuth| >= 70 deg.
    # localiser_itd_prior=True adds the physical prior (speakerloc.localiser.model): the azimuth
    # logits are the GCC read at each direction's free-field delay (D = the pair's 0.145 m) plus
    # the network's residual, which starts at zero and whose size is penalised, so directions
    # without labels keep the physical map. Tuned on seed 0 alone: 14.1 -> 5.1 deg (-90..90) and
    # 8.0 -> 3.0 (labelled range), GCC-PHAT 8.0 / 4.2. Held out: seed 1 13.6 -> 6.1 and 6.2 -> 3.2
    # (GCC-PHAT 8.2 / 4.3), seed 2 13.6 -> 7.6 and 6.1 -> 3.7 (GCC-PHAT 8.7 / 4.7). The prior alone
    # (residual zeroed) gave 5.9 / 3.5, 6.8 / 3.9, 6.6 / 3.9 on seeds 0, 1, 2. Without the residual penalty
    # seed 0 gave 4.9 / 3.2, but labels within +-40 deg of a dummy head then lost every lateral
    # direction (tests/test_localiser_prior.py)
    localiser_itd_prior: bool = True
    localiser_epochs: int = 6
    localiser_time_limit_s: float | None = 120.0
    localiser_mirror: bool = True
    localiser_augment_copies: int = 3
    localiser_sigma_az_deg: float = 2.0
    localiser_balance: bool = True
    localiser_mute_cues: tuple[str, ...] = ("shape",)
    localiser_members: int = 3
    eval_azimuth_step_deg: float = 10.0
    eval_segments_per_file: int = 2
    eval_voices: int | None = None  # held-out speech recordings used (None: all of them)
    eval_snr_db: float = 10.0
    eval_methods: tuple[str, ...] = ("bayes", "gcc-phat")
    compare_shipped: bool = True
    bypass_episodes: int = 6

    def __post_init__(self):
        if not isinstance(self.attention, AttentionConfig):
            raise InputError(f"attention must be an AttentionConfig, got {type(self.attention).__name__}")
        if self.preset not in ("full", "quick"):
            raise InputError(f"preset must be 'full' or 'quick', got {self.preset!r}")
        if not self.name or any(c in self.name for c in "/\\") or self.name in (".", ".."):
            raise InputError(f"run name {self.name!r} must be a plain folder name (no slashes)")
        for k in ("scene_s", "collect_scene_s", "corr_window_s", "corr_hop_s", "eval_azimuth_step_deg"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"{k} must be a number > 0, got {v!r}")
        for k in ("n_people", "policy_steps", "policy_episodes", "collect_samples", "collect_max_scenes",
                  "collect_workers", "localiser_epochs", "eval_segments_per_file", "bypass_episodes",
                  "localiser_augment_copies", "localiser_members"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"{k} must be a positive integer, got {v!r}")
        if self.sync not in ("lagged", "paper", "cca"):
            raise InputError(f"sync must be lagged, paper or cca, got {self.sync!r}")
        if self.collect_explore not in ("away", "random", "edges"):
            raise InputError(f"collect_explore must be away, random or edges, got {self.collect_explore!r}")
        if not all(c in ("ild", "shape", "coherence") for c in self.localiser_mute_cues):
            raise InputError(f"localiser_mute_cues must name cues out of ild, shape, coherence, "
                             f"got {list(self.localiser_mute_cues)}")
        if not (isinstance(self.localiser_sigma_az_deg, (int, float)) and self.localiser_sigma_az_deg > 0):
            raise InputError(f"localiser_sigma_az_deg must be a number > 0, got {self.localiser_sigma_az_deg!r}")
        if not 2 <= self.n_people <= 3:
            raise InputError(f"n_people must be 2 or 3 (the demo scene), got {self.n_people}")
        if self.scene_s < 6:
            raise InputError(f"scene_s must be >= 6 s (the head turns after a third of it), got {self.scene_s}")

    @classmethod
    def full(cls, **kw) -> DemoConfig:
        """The default run (``speakerloc demo``)."""
        return cls(**{"name": "demo", "preset": "full", **kw})

    @classmethod
    def quick(cls, **kw) -> DemoConfig:
        """A few-minute run (``speakerloc demo --quick``): every stage, tiny sizes."""
        base = dict(name="demo-quick", preset="quick", n_people=2, scene_s=8.0, policy_steps=20_000,
                    policy_episodes=2, collect_samples=16, collect_max_scenes=12, collect_scene_s=20.0,
                    collect_explore="away", collect_workers=1, localiser_mirror=False,
                    localiser_augment_copies=2, localiser_sigma_az_deg=4.0,
                    localiser_epochs=4, localiser_time_limit_s=8.0, localiser_members=1, eval_azimuth_step_deg=30.0,
                    eval_segments_per_file=1, eval_voices=2, compare_shipped=True, bypass_episodes=1)
        return cls(**{**base, **kw})

    def to_dict(self) -> dict:
        d = asdict(self)
        d["eval_methods"] = list(self.eval_methods)
        d["localiser_mute_cues"] = list(self.localiser_mute_cues)
        d["attention"] = self.attention.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> DemoConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise InputError(f"unknown demo settings {sorted(unknown)}; expected some of {sorted(known)}")
        d = dict(d)
        # a run saved before the physical prior existed trained without it: reading its
        # config.json back must make that run again, not today's default
        if "localiser_epochs" in d:
            d.setdefault("localiser_itd_prior", False)
        for f in fields(cls):  # a config file is input: each value must have its field's type
            if f.name == "attention":  # a run saved before the attention was recorded used the default
                d[f.name] = AttentionConfig.from_dict(d.get(f.name))
            elif f.name in d:
                d[f.name] = _typed_setting(f.name, str(f.type), d[f.name])
        return cls(**d)


def _typed_setting(name: str, annotation: str, v):
    """``v`` checked against a DemoConfig field's annotation (``int``, ``float | None``,
    ``tuple[str, ...]``...); NaN and inf are refused. Raises InputError."""
    kinds = [a.strip() for a in annotation.split("|")]
    if v is None and "None" in kinds:
        return None
    kind = kinds[0]
    ok = {"bool": lambda x: isinstance(x, bool),
          "int": lambda x: isinstance(x, int) and not isinstance(x, bool),
          "float": lambda x: isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x),
          "str": lambda x: isinstance(x, str)}
    if kind.startswith("tuple"):
        if isinstance(v, (list, tuple)) and all(isinstance(x, str) for x in v):
            return tuple(v)
    elif kind in ok and ok[kind](v):
        return v
    elif kind not in ok:
        return v
    raise InputError(f"demo setting {name}={v!r}: expected {annotation.replace('tuple[str, ...]', 'a list of names')}")

