"""``speakerloc make-models``: the recipes of the shipped models (``models/*/``), one command each.

``make-models localiser cortex|icub`` collects, merges, labels and trains a shipped deep
localiser (:data:`speakerloc.selfsup.defaults.RECIPES`); ``make-models multi-localiser`` the
shipped multi-source one (:data:`~speakerloc.selfsup.defaults.MULTI_RECIPES`); ``make-models policy`` measures the
attention error model and trains the default head policy; ``make-models enhance`` trains the
attended voice's learned mask; ``make-models sync`` fits the who-is-talking CCA model; ``merge``, ``truth-labels`` and ``recipe`` are the recipe's own
steps. ``--dry-run`` prints the commands and runs none.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import typer

from ..atomic import atomic_path
from ..errors import InputError
from ._app import _App, app
from ._options import MaskTarget, ShippedLocaliser, json_option, value

models_app = _App(name="make-models", no_args_is_help=True, rich_markup_mode=None,
                  help="Rebuild the shipped models from their recipes (models/*/REPRODUCE.md).",
                  context_settings={"show_default": True, "max_content_width": 100})
app.add_typer(models_app, name="make-models")

#: The default policy's recipe (models/policy/README.md): the error model, then PPO on it; and the
#: error model measured with the cca decision, which train-policy --sync cca trains on.
POLICY_FILES = ("model.pt", "config.json", "errormodel.json", "errormodel-cca.json", "learning_curve.png",
                "train.json")


def policy_recipe(out: Path) -> list[list[str]]:
    """The ``speakerloc`` commands that make the shipped policy (trained with the ``lagged``
    R_corr) and the shipped error models into ``out``."""
    em = Path(out) / "errormodel.json"
    measure = ["measure-error-model", "--scenes", "30", "--seed", "1000"]
    # cca with fewer random head moves: the decision needs a face held in view, and at 0.3 the
    # fast world under-predicted the scripted rule's perceived success (0.375 vs 0.55 in full
    # fidelity, seeds 0-119); at 0.1, 0.61 vs 0.59 on held-out seeds 200-279
    return [[*measure, "--epsilon", "0.3", "--sync", "lagged", "--out", str(em)],
            ["train-policy", "--out", str(Path(out) / "policy"), "--error-model", str(em), "--sync", "lagged",
             "--json"],
            [*measure, "--epsilon", "0.1", "--sync", "cca", "--out", str(Path(out) / "errormodel-cca.json")]]


def _echo(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


@models_app.command("localiser")
def localiser_cmd(
    name: ShippedLocaliser = typer.Argument(..., help="Which shipped localiser: cortex | icub."),
    out: Path = typer.Option(Path("runs/defaults"), "--out", help="Build folder (datasets, models, logs)."),
    install: bool = typer.Option(False, "--install", help="Copy the model and its curves into the package's "
                                                          "models/localiser/."),
    scale: float = typer.Option(1.0, "--scale", help="Scale the sample counts (e.g. 0.1 for a quick try)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Print the commands; run none, write nothing."),
    as_json: bool = json_option("the commands and the build's folders"),
) -> None:
    """Collect, merge (with mirror images), and train one shipped deep localiser and its
    ground-truth upper bound (about an hour on one core); rerun to resume."""
    # the recipes import the localiser (torch): not at `speakerloc --help`
    from ..selfsup.defaults import build

    info = build(name.value, out, install=install, scale=scale, dry_run=dry_run, echo=_echo)
    if as_json:
        print(json.dumps(info, indent=1))


@models_app.command("multi-localiser")
def multi_localiser_cmd(
    name: str = typer.Argument("multi-icub", help="Which shipped multi-source localiser: multi-icub."),
    out: Path = typer.Option(Path("runs/multi"), "--out", help="Build folder (datasets, model)."),
    install: bool = typer.Option(False, "--install", help="Copy the model and its provenance JSON into the "
                                                          "package's models/localiser/."),
    scale: float = typer.Option(1.0, "--scale", help="Scale the sample counts (e.g. 0.1 for a quick try)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Print the commands; run none, write nothing."),
    as_json: bool = json_option("the commands and the model's path"),
) -> None:
    """Collect four self-labelled sessions of the simulated iCub and train the shipped multi-source
    localiser on their mixtures (about 40 minutes on one core); rerun to resume a collection."""
    # the recipes import the localiser (torch): not at `speakerloc --help`
    from ..selfsup.defaults import build_multi

    info = build_multi(name, out, install=install, scale=scale, dry_run=dry_run, echo=_echo)
    if as_json:
        print(json.dumps(info, indent=1))


@models_app.command("policy")
def policy_cmd(
    out: Path = typer.Option(Path("runs/policy-recipe"), "--out", help="Build folder (errormodel.json, policy/)."),
    install: bool = typer.Option(False, "--install", help="Copy the policy's files into the package's "
                                                          "models/policy/."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Print the commands; run none, write nothing."),
    as_json: bool = json_option("the commands"),
) -> None:
    """Measure the attention error model on 30 full-fidelity scenes, then train the default
    head policy on it (the defaults of train-policy; about half an hour on one core)."""
    # the loop and Stable-Baselines3 load in the steps' own processes
    from ..selfsup.defaults import run_command

    log: list[str] = []
    for args in policy_recipe(out):
        run_command(args, log, dry_run=dry_run, echo=_echo)
    if install and not dry_run:
        from ..rl.policy import default_model_dir

        for f in POLICY_FILES:
            src = out / f if f.startswith("errormodel") else out / "policy" / f
            with atomic_path(default_model_dir() / f) as tmp:
                shutil.copyfile(src, tmp)
    if as_json:
        print(json.dumps({"commands": log, "out": str(out)}, indent=1))


@models_app.command("merge")
def merge_cmd(
    sources: list[Path] = typer.Argument(..., help="Dataset folders of the same rate, head and chunk length."),
    out: Path = typer.Option(..., "--out", help="Merged dataset folder (replaced)."),
    mirror: bool = typer.Option(False, "--mirror", help="Add each sample's left-right mirror image."),
) -> None:
    """Concatenate datasets (a recipe step)."""
    # h5py and SciPy: not at `speakerloc --help`
    from ..selfsup.defaults import merge_datasets

    ds = merge_datasets(sources, out, mirror=mirror, overwrite=True)
    print(f"wrote {out}: {len(ds)} samples")


@models_app.command("truth-labels")
def truth_labels_cmd(
    source: Path = typer.Argument(..., help="A collected dataset folder (with the simulator's truth)."),
    out: Path = typer.Option(..., "--out", help="Dataset folder to write (replaced)."),
) -> None:
    """The same evidence labelled with the simulator's truth: the upper bound (a recipe step)."""
    # h5py and SciPy: not at `speakerloc --help`
    from ..selfsup.defaults import truth_labelled

    ds = truth_labelled(source, out, overwrite=True)
    print(f"wrote {out}: {len(ds)} samples")


@models_app.command("recipe")
def recipe_cmd(
    out: Path = typer.Option(Path("runs/defaults"), "--out", help="The build folder of make-models localiser."),
    results: Path = typer.Option(Path("benchmarks/results/selfsup.json"), "--results",
                                 help="benchmarks/selfsup.py's JSON (the measured evaluation)."),
) -> None:
    """Write models/localiser/recipe.json of the installed localisers from a build folder."""
    # torch: not at `speakerloc --help`
    from ..selfsup.defaults import write_recipe

    print(f"wrote {write_recipe(out, results=results)}")


@models_app.command("sync")
def sync_cmd(
    families: str = typer.Option("grid", "--families", help="Comma-separated clip families of the shared "
                                 "data's av/ to fit on (the shipped model: grid)."),
    flow: bool = typer.Option(False, "--flow/--no-flow", help="Also weigh the mouth's optical flow "
                              "(speakerloc.vision.flow; for benchmarks: the live loop cannot give it)."),
    out: Path = typer.Option(Path("runs/sync"), "--out", help="Folder of the fitted cca.json."),
    install: bool = typer.Option(False, "--install", help="Copy cca.json into the package's models/sync/ "
                                                          "(the default of the cca decision)."),
    as_json: bool = json_option("the model's file, families and canonical correlations"),
) -> None:
    """Fit the who-is-talking CCA model on the clips' own audio, each clip at its own lag (seconds;
    the shipped models/sync/cca.json is `make-models sync --install`)."""
    from ..sync.evaluate import fit_families
    from ..sync.model import DEFAULT_MODEL_PATH

    if install and flow:
        raise InputError("--install with --flow: the live loop's Perception cannot give the flow columns "
                         "(install a landmark-only model, or use the flow one with benchmarks/mouth.py)")
    model = fit_families([f.strip() for f in families.split(",") if f.strip()], flow=flow)
    path = Path(out) / "cca.json"
    model.save(path)
    if install:
        model.save(DEFAULT_MODEL_PATH)
        _echo(f"installed into {DEFAULT_MODEL_PATH}")
    info = {"model": str(path), "fitted_on": list(model.fitted_on), "mouth_features": list(model.mouth_features),
            "rho": model.rho, "rho_area": model.rho_area, "installed": bool(install)}
    if as_json:
        print(json.dumps(info, indent=1))
    else:
        _echo(f"wrote {path}: fitted on {', '.join(model.fitted_on)}, canonical r {model.rho:.3f} "
              f"(area only {model.rho_area:.3f})")


@models_app.command("enhance")
def enhance_cmd(
    out: Path = typer.Option(Path("runs/enhance-mask"), "--out", help="Folder of the trained model "
                                                                     "(mask.pt, config.json)."),
    install: bool = typer.Option(False, "--install", help="Copy the model into the package's models/enhance/ "
                                                          "(the default of `speakerloc enhance`)."),
    n_train: int = typer.Option(300, "--n-train", min=1, help="Training mixtures on the KEMAR head (4 s each)."),
    n_free_field: int = typer.Option(150, "--n-free-field", min=0, help="More heard by bare pairs of other "
                                                                      "spacings than the iCub's."),
    n_val: int = typer.Option(12, "--n-val", min=1, help="Validation mixtures (other seeds, same side)."),
    epochs: int = typer.Option(16, "--epochs", min=1, help="Passes over the training mixtures."),
    seed: int = typer.Option(0, "--seed", help="Seed of the mixtures and of the training."),
    n_second_head: int = typer.Option(150, "--n-second-head", min=0, help="More heard by the Surrey Cortex "
                                      "head (brir/UniS_Anechoic_BRIR_16k.sofa)."),
    clip_voices: bool = typer.Option(False, "--clip-voices/--no-clip-voices", help="Add the talking-face "
                                     "clips' voices (av/) to the tuning recordings'."),
    gru_hidden: int = typer.Option(0, "--gru-hidden", min=0, max=256, help="Width of a GRU over time in "
                                   "every bin after the convolutions (0: none)."),
    spectral: bool = typer.Option(False, "--spectral/--no-spectral", help="Also give the network both ears' "
                                  "log spectra (ALL_FEATURES), not only the interaural cues."),
    masked: MaskTarget = typer.Option("ear", "--masked", help="What the mask multiplies: the reference ear, "
                                      "or both ears summed after aligning them by the head's RTF."),
    cache: Path = typer.Option(None, "--cache", help="Folder keeping the rendered mixtures for the next run."),
    as_json: bool = json_option("the recipe, the learning curve and the CPU time"),
) -> None:
    """Train the attended voice's learned mask on self-made two-talker mixtures of the tuning head
    (MIT KEMAR), room and voices only (about 25 minutes on one core)."""
    # torch and the renderer: not at `speakerloc --help`
    from ..enhance.learned import ALL_FEATURES, FEATURES, MaskNetConfig, default_model_dir
    from ..enhance.train import make_model

    cfg = MaskNetConfig(gru_hidden=gru_hidden, features=ALL_FEATURES if spectral else FEATURES,
                        masked=value(masked))
    info = make_model(out, n_train=n_train, n_free_field=n_free_field, n_val=n_val, epochs=epochs, seed=seed,
                      n_second_head=n_second_head, clip_voices=clip_voices, cfg=cfg, cache=cache, progress=_echo)
    if install:
        for f in ("mask.pt", "config.json"):
            with atomic_path(default_model_dir() / f) as tmp:
                shutil.copyfile(Path(out) / f, tmp)
        _echo(f"installed into {default_model_dir()}")
    if as_json:
        print(json.dumps(info, indent=1))
