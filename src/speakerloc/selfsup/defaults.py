"""The two shipped deep-localiser models, and the commands that reproduce them.

``model:cortex``  trained on self-labelled data collected in the simulator with the measured
                  Surrey Cortex head (``UniS_Anechoic_BRIR_48k.sofa``) plus simulated
                  reflections (rooms of RT60 0.2-0.45 s, diffuse noise at 10 dB), training
                  voices only; an ensemble of four networks.
``model:icub``    the same with the iCub's free-field pair in pyroomacoustics-style rooms, its
                  self-labels cleaned by a first fit (``train-localiser --clean``).

Both live in ``speakerloc/models/localiser/`` (``<name>.pt``, its learning curve
``<name>.curve.json``/``.png``, ``<name>.json`` with the commands and the measured numbers, and
``REPRODUCE.md``). :func:`resolve_model` turns ``"model:cortex"``, ``"cortex"`` or a path into
the model file.

Reproduce (one command per model; about an hour each on one core)::

    speakerloc make-models localiser cortex --out runs/defaults --install
    speakerloc make-models localiser icub --out runs/defaults --install
    python benchmarks/selfsup.py                                  # the measured numbers
    speakerloc make-models recipe --out runs/defaults             # recipe.json from both

which runs ``speakerloc collect`` (several seeds, see :data:`RECIPES`), :func:`merge_datasets`
(``speakerloc make-models merge``), ``speakerloc train-localiser`` and, for the ground-truth upper
bound, :func:`truth_labelled` (``speakerloc make-models truth-labels``) + ``speakerloc
train-localiser`` on the same evidence with the simulator's labels. ``--dry-run`` lists the
commands without running them.
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np

from ..atomic import write_text
from ..errors import InputError

__all__ = ["MODEL_NAMES", "default_model_dir", "default_model_path", "resolve_model", "merge_datasets",
           "truth_labelled", "RECIPES", "build", "MULTI_RECIPES", "build_multi", "write_recipe", "command_line",
           "run_command"]

from ..dataset import Dataset
from ..localiser.infer import DeepLocaliser
from ..localiser.shipped import MODEL_NAMES, default_model_dir, default_model_path, resolve_model

# ---------------------------------------------------------------------------------------------
# dataset helpers of the recipes


def merge_datasets(sources, out, *, mirror: bool = False, overwrite: bool = False):
    """Concatenate datasets of the same rate, head and chunk length into a new one at ``out``.

    The truth group is carried along (quality metadata); the merged config lists the sources.
    With ``mirror``, every batch is followed by its left-right mirror image (ears swapped,
    azimuths negated, truth too): both simulated heads are symmetric (the free-field pair
    exactly, the Surrey dummy head up to its measurement), so this doubles the data and makes
    the label coverage symmetric. Each mirrored batch sits next to its original, so that a split
    by collection order keeps them on the same side.
    """

    srcs = [Dataset.open(Path(s), "r") for s in sources]
    if not srcs:
        raise InputError("no dataset to merge")
    m0 = srcs[0].metadata
    for d in srcs[1:]:
        m = d.metadata
        if (m.sr, m.head, m.n_samples, m.label_source) != (m0.sr, m0.head, m0.n_samples, m0.label_source):
            raise InputError(f"cannot merge {d.path} ({m.sr} Hz, {m.head}, {m.n_samples} samples, "
                             f"{m.label_source}) with {srcs[0].path} ({m0.sr} Hz, {m0.head}, {m0.n_samples}, "
                             f"{m0.label_source})")
    cfg = {"kind": "merged", "sources": [str(d.path) for d in srcs], "mirror": bool(mirror),
           "configs": [d.metadata.config for d in srcs]}
    out_ds = Dataset.create(out, sr=m0.sr, head=m0.head, mic_distance_m=m0.mic_distance_m,
                            label_source=m0.label_source, config=cfg, n_samples=m0.n_samples,
                            commit_every=1 << 30, fsync=False, overwrite=overwrite)
    try:
        for d in srcs:
            for b in d.iter_batches(64):
                out_ds.extend(b["x"], b["azimuth_deg"], b["elevation_deg"], pan_deg=b["pan_deg"],
                              tilt_deg=b["tilt_deg"], t=b["t"], truth=_truth_cols(b["truth"]))
                if mirror:
                    tr = _truth_cols(b["truth"])
                    if tr is not None:
                        tr = {**tr, "azimuth_deg": -tr["azimuth_deg"]}
                    out_ds.extend(b["x"][:, ::-1], -b["azimuth_deg"], b["elevation_deg"], pan_deg=-b["pan_deg"],
                                  tilt_deg=b["tilt_deg"], t=b["t"], truth=tr)
            out_ds.commit()
    finally:
        out_ds.close()
    return Dataset.open(out, "r")


def _truth_cols(tr: dict) -> dict | None:
    if not np.any(tr["present"]):
        return None
    return {k: tr[k] for k in ("azimuth_deg", "elevation_deg", "speaker_id", "labelled_id")}


def truth_labelled(source, out, *, overwrite: bool = False):
    """The same evidence as ``source``, labelled with the simulator's truth (the upper bound).

    Samples without a true talker (nobody spoke during the chunk) are left out.
    """

    src = Dataset.open(Path(source), "r")
    m = src.metadata
    cfg = {"kind": "truth-labelled", "source": str(src.path), "source_config": m.config}
    out_ds = Dataset.create(out, sr=m.sr, head=m.head, mic_distance_m=m.mic_distance_m,
                            label_source="ground-truth", config=cfg, n_samples=m.n_samples,
                            commit_every=1 << 30, fsync=False, overwrite=overwrite)
    kept = 0
    try:
        for b in src.iter_batches(512):
            tr = b["truth"]
            ok = tr["present"] & (tr["speaker_id"] >= 0) & np.isfinite(tr["azimuth_deg"])
            if not ok.any():
                continue
            out_ds.extend(b["x"][ok], tr["azimuth_deg"][ok], tr["elevation_deg"][ok], pan_deg=b["pan_deg"][ok],
                          tilt_deg=b["tilt_deg"][ok], t=b["t"][ok],
                          truth={k: tr[k][ok] for k in ("azimuth_deg", "elevation_deg", "speaker_id", "labelled_id")})
            kept += int(ok.sum())
        out_ds.commit()
    finally:
        out_ds.close()
    if kept == 0:
        raise InputError(f"{source} has no sample with simulator truth; cannot build ground-truth labels")
    return Dataset.open(out, "r")


# ---------------------------------------------------------------------------------------------
# the recipes

#: Per shipped model: the collection runs (seed, samples, extra ``collect`` flags), whether the
#: merged dataset gets mirror images, and the ``train-localiser`` options. A collection stops
#: after the scene that reaches its sample count, and scenes are a pure function of the seed, so
#: the same commands give the same data.
#:
#: Sessions, in the order they were recorded: random glances with an angle gate (``--explore
#: random --gate azimuth``) and the defaults (glances away from the confirmed face, a delay gate)
#: in the collection room (RT60 0.3 s); then rooms of RT60 0.2 / 0.3 / 0.45 s, glances near a neck
#: limit (``--explore edges``, for more lateral labels). The Surrey set only covers −90…90°, so
#: its later sessions drop labels beyond (``--max-label-azimuth 90``): farther sources are
#: rendered through the edge response and would teach a wrong cue.
_RANDOM = ["--explore", "random", "--gate", "azimuth"]
_EDGES = ["--explore", "edges", "--gate", "azimuth"]
_CAP = ["--max-label-azimuth", "90"]


def _rooms(seeds, n, flags, rt60s):
    return [(seed, n, [*flags, "--rt60", str(rt)]) for seed, rt in zip(seeds, rt60s, strict=True)]


RECIPES: dict[str, dict] = {
    "cortex": {"head": "cortex", "mirror": True,
               "collect": [(1, 296, _RANDOM), (2, 236, _RANDOM), (7, 215, []), (8, 176, []),
                           *_rooms((31, 32, 33), 400, [*_RANDOM, *_CAP], (0.2, 0.3, 0.45)),
                           *_rooms((41, 42, 43, 44, 45, 46), 500, [*_EDGES, *_CAP], (0.3, 0.2, 0.45, 0.2, 0.3, 0.45))],
               "train": ["--epochs", "30", "--augment-copies", "3", "--members", "4", "--sigma-az", "2"]},
    "icub": {"head": "icub", "mirror": True,
             "collect": _rooms((51, 52, 53, 54, 55, 56), 500, _EDGES, (0.3, 0.2, 0.45, 0.3, 0.2, 0.45)),
             "train": ["--epochs", "30", "--augment-copies", "3", "--members", "4", "--sigma-az", "2",
                       "--clean", "12"]},
}


#: The shipped multi-source localiser (``models/localiser/multi-icub.*``): four collections of
#: the simulated iCub (the defaults' gate, glances near a neck limit, three rooms), then
#: ``train-multi-localiser`` on mixtures of their self-labelled chunks, starting from
#: ``model:icub``'s first member, GCC features only (the free-field pair has no head shadow).
MULTI_RECIPES: dict[str, dict] = {
    "multi-icub": {"head": "icub",
                   "collect": [(seed, 300, ["--explore", "edges", "--rt60", rt])
                               for seed, rt in ((51, "0.3"), (52, "0.2"), (53, "0.45"), (54, "0.3"))],
                   "train": ["--init-from", "model:icub", "--no-cues", "--remix-every", "4", "--mixtures", "12000",
                             "--epochs", "16", "--lr", "1e-3"]},
}


def command_line(args: list[str]) -> str:
    """``speakerloc ARGS`` as one shell line."""
    return "speakerloc " + " ".join(shlex.quote(str(c)) for c in args)


def run_command(args: list[str], log: list[str], *, dry_run: bool = False, echo=print) -> None:
    """Run ``speakerloc ARGS`` (this interpreter's package, in its own process) and log the
    command line; ``dry_run``: only log and echo it."""
    log.append(command_line(args))
    echo(f"$ {log[-1]}")
    if not dry_run:
        subprocess.run([sys.executable, "-c", "import sys; from speakerloc.cli import main; sys.exit(main())",
                        *map(str, args)], check=True)


def _train(dataset: Path, model: Path, flags: list[str], log: list[str], *, dry_run: bool = False,
           echo=print) -> None:
    """``speakerloc train-localiser``, unless ``model`` was already made by this very command
    from this very data (same command line, same dataset content hash): a build interrupted
    after a long training resumes without redoing it."""

    args = ["train-localiser", str(dataset), "--out", str(model), *flags, "--json"]
    sidecar = model.with_suffix(".json")
    if not dry_run and model.is_file() and sidecar.is_file():
        info = json.loads(sidecar.read_text())
        if (info.get("train", {}).get("command") == "speakerloc " + " ".join(args)
                and info.get("dataset", {}).get("hash") == Dataset.open(dataset, "r").content_hash()):
            log.append(command_line(args))
            echo(f"$ {log[-1]}   (up to date: {model} was made by this command from this data)")
            return
    run_command(args, log, dry_run=dry_run, echo=echo)


def _collections(recipe: dict, out: Path, stem: str, *, scale: float, log: list[str], dry_run: bool, echo,
                 flags_before_out: bool, extra=()) -> list[Path]:
    """Run (or, ``dry_run``, list) a recipe's ``speakerloc collect`` commands into
    ``out/STEM-sSEED``; an interrupted one resumes. Returns the dataset folders.

    ``flags_before_out`` and ``extra`` keep each recipe's command lines as its shipped model
    recorded them (the dry-run tests compare them word for word)."""
    if isinstance(scale, bool) or not (isinstance(scale, (int, float)) and 0 < scale < float("inf")):
        raise InputError(f"scale must be a positive number, got {scale!r}")
    if not dry_run:
        out.mkdir(parents=True, exist_ok=True)
    parts = []
    for seed, n, flags in recipe["collect"]:
        d = out / f"{stem}-s{seed}"
        more = ["--resume"] if (d / "meta.json").exists() else []
        where = [*flags, "--out", str(d)] if flags_before_out else ["--out", str(d), *flags]
        run_command(["collect", "--robot", "sim", "--head", recipe["head"], "--samples", str(max(1, int(n * scale))),
                     "--seed", str(seed), *where, *more, *extra], log, dry_run=dry_run, echo=echo)
        parts.append(d)
    return parts


def build(name: str, out: Path, *, install: bool = False, scale: float = 1.0, dry_run: bool = False,
          echo=print) -> dict:
    """Collect, merge (with mirror images), and train one shipped model and its ground-truth
    upper bound under ``out``; with ``install``, copy the model and its curve into the package.

    ``speakerloc make-models localiser NAME``. ``dry_run``: list the commands (``info["commands"]``)
    and run none; nothing is written. ``echo`` receives each command line as it starts.
    """
    if name not in RECIPES:
        raise InputError(f"no recipe {name!r}; expected one of {', '.join(RECIPES)}")
    r = RECIPES[name]
    out = Path(out)
    log: list[str] = []
    parts = _collections(r, out, name, scale=scale, log=log, dry_run=dry_run, echo=echo, flags_before_out=False,
                         extra=["--json"])
    ds, gt = out / f"{name}-selfsup", out / f"{name}-truth"
    log.append(command_line(["make-models", "merge", *map(str, parts), *(["--mirror"] if r["mirror"] else []),
                             "--out", str(ds)]))
    echo(f"$ {log[-1]}")
    if not dry_run:
        merge_datasets(parts, ds, mirror=r["mirror"], overwrite=True)
    log.append(command_line(["make-models", "truth-labels", str(ds), "--out", str(gt)]))
    echo(f"$ {log[-1]}")
    if not dry_run:
        truth_labelled(ds, gt, overwrite=True)
    model = out / f"{name}.pt"
    _train(ds, model, r["train"], log, dry_run=dry_run, echo=echo)
    _train(gt, out / f"{name}-truth.pt", r["train"], log, dry_run=dry_run, echo=echo)
    info = {"name": name, "commands": log, "dataset": str(ds), "truth_dataset": str(gt)}
    if dry_run:
        return info
    write_text(out / f"{name}.commands.json", json.dumps(info, indent=1))
    if install:
        import shutil

        dst = default_model_dir()
        (dst / "upper-bound").mkdir(parents=True, exist_ok=True)
        for stem, where in ((name, dst), (f"{name}-truth", dst / "upper-bound")):
            for suffix in (".pt", ".curve.json", ".curve.png"):
                src = out / f"{stem}{suffix}"
                if src.exists():
                    shutil.copy2(src, where / f"{name}{suffix}" if stem == name else where / src.name)
    return info


def build_multi(name: str, out: Path, *, install: bool = False, scale: float = 1.0, dry_run: bool = False,
                echo=print) -> dict:
    """Collect and train a shipped multi-source localiser (:data:`MULTI_RECIPES`) under ``out``;
    with ``install``, copy the model and its provenance JSON into the package.

    ``speakerloc make-models multi-localiser NAME``; ``dry_run`` and ``echo`` as in :func:`build`.
    An interrupted collection resumes (``--resume``) when the command is run again.
    """
    if name not in MULTI_RECIPES:
        raise InputError(f"no multi-source recipe {name!r}; expected one of {', '.join(MULTI_RECIPES)}")
    r = MULTI_RECIPES[name]
    out = Path(out)
    log: list[str] = []
    parts = _collections(r, out, r["head"], scale=scale, log=log, dry_run=dry_run, echo=echo, flags_before_out=True)
    model = out / f"{name}.pt"
    run_command(["train-multi-localiser", *map(str, parts), "--out", str(model), *r["train"], "--json"], log,
                dry_run=dry_run, echo=echo)
    info = {"name": name, "commands": log, "model": str(model)}
    if install and not dry_run:
        import shutil

        for src in (model, model.with_suffix(".json")):
            shutil.copy2(src, default_model_dir() / src.name)
    return info


def write_recipe(out: Path, *, results: Path | None = None, dest: Path | None = None) -> Path:
    """``recipe.json`` of the installed models from a build folder ``out``: per model its files,
    size, training result, the commands the build ran, the summed collection counts, the label
    quality of its training set (against the simulator's truth) and, when ``results`` (the
    JSON of ``benchmarks/selfsup.py``) exists, the measured evaluation."""

    out = Path(out)
    mdir = default_model_dir()
    dest = Path(dest) if dest is not None else mdir / "recipe.json"
    bench = json.loads(Path(results).read_text()) if results is not None and Path(results).is_file() else {}
    recipe = {}
    for name in MODEL_NAMES:
        cmds = out / f"{name}.commands.json"
        if not cmds.is_file():
            continue
        loc = DeepLocaliser.load(mdir / f"{name}.pt")
        counts = {"onsets": 0, "kept": 0, "labelled": 0, "scenes": 0, "seconds": 0.0, "dropped": {}}
        for seed, _, _ in RECIPES[name]["collect"]:
            log = json.loads((out / f"{name}-s{seed}" / "collect.json").read_text())
            for k in ("onsets", "kept", "labelled", "scenes", "seconds"):
                counts[k] += log.get(k, 0)
            for k, v in log.get("dropped", {}).items():
                counts["dropped"][k] = counts["dropped"].get(k, 0) + int(v)
        counts["seconds"] = round(counts["seconds"], 1)
        ds = Dataset.open(out / f"{name}-selfsup", "r")
        az = ds.arrays(fields=("azimuth_deg",))["azimuth_deg"]
        edges = np.arange(-120, 121, 20)
        recipe[name] = {
            "model": f"{name}.pt", "upper_bound": f"upper-bound/{name}-truth.pt", "sr": loc.sr,
            "head": loc.head, "members": int(loc.net.cfg.members), "n_params": loc.n_params,
            "bytes": (mdir / f"{name}.pt").stat().st_size,
            "trained": {k: loc.info[k] for k in ("dataset", "result", "cleaning", "created") if k in loc.info},
            "commands": json.loads(cmds.read_text())["commands"],
            "collection": counts,
            "label_quality": {k: (round(v, 4) if isinstance(v, float) else v) for k, v in ds.quality().items()},
            "label_histogram_20deg": {"edges": edges.tolist(),
                                      "counts": np.histogram(az, bins=edges)[0].tolist()},
        }
        if recipe[name]["trained"].get("cleaning"):
            recipe[name]["trained"]["cleaning"] = {k: v for k, v in recipe[name]["trained"]["cleaning"].items()
                                                   if k != "dropped_indices"}
        keys = ("cortex",) if name == "cortex" else ("icub", "icub_other_room")
        if bench:
            recipe[name]["evaluation"] = {k: bench[k] for k in keys if k in bench}
    write_text(dest, json.dumps(recipe, indent=1) + "\n")
    return dest
