"""What several commands share: one name, one type, one meaning and one default per concept.

- :class:`FromConfig`: an option's default read from the dataclass field (or the function
  parameter) that defines it, when the command runs or shows its help. The modules that hold
  those dataclasses load torch, SciPy's signal tools or Gymnasium, so reading them when the
  command is built would make ``speakerloc --help`` slow; :class:`Command` reads them for the
  one command being run.
- :data:`RENAMED`: old option spellings, kept as hidden aliases that still work and print one
  deprecation line naming the new one (``docs/cli.md`` has the table).
- Enums of the choices (click checks them and lists them in ``--help``).
- Option bundles that several commands take alike: :func:`attention_options` (one
  :class:`~speakerloc.config.AttentionConfig`), :func:`yarp_options` (one :class:`YarpOptions`).
"""

from __future__ import annotations

import ast
import dataclasses
import enum
import functools
import importlib
import inspect
import sys
from pathlib import Path

import numpy as np
import typer
from typer.core import TyperCommand

from ..config import ATTENTION_HEAD_MODELS, AttentionConfig
from ..data import data_path
from ..errors import InputError

# ---------------------------------------------------------------------------------------------
# defaults defined once


class FromConfig:
    """The default of an option: a dataclass field ``"module:Class.field"`` or a function's
    parameter ``"module:function(param)"`` (``"module:Class.method(param)"``), read when first
    needed.

    A default written as a literal is read from the module's source (:func:`source_default`),
    so that a command's ``--help`` does not load torch or SciPy to show it; any other default
    (a name, a call) is read from the imported module. ``show`` turns the value into what the
    option takes (``(2, 3)`` -> ``"2,3"``).
    """

    def __init__(self, target: str, show=None):
        self.target = target
        self.show = show

    def imported(self):
        """The default as the imported module has it."""
        mod, _, name = self.target.partition(":")
        m = importlib.import_module(mod)
        if name.endswith(")"):
            fn, _, param = name[:-1].partition("(")
            value = inspect.signature(functools.reduce(getattr, fn.split("."), m)).parameters[param].default
        else:
            cls, _, field = name.rpartition(".")
            f = {f.name: f for f in dataclasses.fields(getattr(m, cls))}[field]
            value = f.default_factory() if f.default is dataclasses.MISSING else f.default
        return value.value if isinstance(value, enum.Enum) else value

    def __call__(self):
        try:
            value = source_default(self.target)
        except LookupError:
            value = self.imported()
        return self.show(value) if self.show is not None else value

    def __repr__(self) -> str:
        return f"FromConfig({self.target!r})"


_PACKAGE = Path(__file__).resolve().parents[1]  # src/speakerloc


@functools.cache
def _module_ast(mod: str) -> ast.Module:
    parts = mod.split(".")[1:]
    path = _PACKAGE.joinpath(*parts).with_suffix(".py")
    if not path.is_file():
        path = _PACKAGE.joinpath(*parts, "__init__.py")
    return ast.parse(path.read_text(encoding="utf-8"))


def _is_package(mod: str) -> int:
    return int(_PACKAGE.joinpath(*mod.split(".")[1:], "__init__.py").is_file())


def source_default(target: str):
    """The literal default of ``target`` (see :class:`FromConfig`) read from its module's source
    without importing it.

    Raises
    ------
    LookupError
        The default is not a literal (or ``target`` is not found): import the module instead.
    """
    mod, _, name = target.partition(":")
    if not mod.startswith("speakerloc."):
        raise LookupError(target)
    scope: list = _module_ast(mod).body
    path, _, param = name[:-1].partition("(") if name.endswith(")") else (name, "", "")
    *outer, last = path.split(".")
    top = (outer or [last])[0]
    if not any(isinstance(n, (ast.ClassDef, ast.FunctionDef)) and n.name == top for n in scope):
        # defined elsewhere and imported here (``from .config import CollectConfig``, ``import *``)
        for n in scope:
            if isinstance(n, ast.ImportFrom) and n.level and any(a.name in (top, "*") for a in n.names):
                base = mod.split(".")[: len(mod.split(".")) - n.level + _is_package(mod)]
                try:
                    return source_default(f"{'.'.join([*base, *([n.module] if n.module else [])])}:{name}")
                except LookupError:
                    continue
        raise LookupError(target)
    for part in outer:
        scope = next((n.body for n in scope if isinstance(n, ast.ClassDef) and n.name == part), None)
        if scope is None:
            raise LookupError(target)
    try:
        if param:
            fn = next(n for n in scope if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.name == last)
            a = fn.args
            pos = [*a.posonlyargs, *a.args]
            pairs = list(zip(pos[len(pos) - len(a.defaults):], a.defaults, strict=True))
            pairs += [(k, d) for k, d in zip(a.kwonlyargs, a.kw_defaults, strict=True) if d is not None]
            node = next(d for k, d in pairs if k.arg == param)
        else:
            node = next(n.value for n in scope if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)
                        and n.target.id == last and n.value is not None)
        return ast.literal_eval(node)
    except (StopIteration, ValueError, TypeError, SyntaxError):
        raise LookupError(target) from None


def _show_range(v) -> str:
    lo, hi = v if isinstance(v, (tuple, list)) else (v, v)
    return f"{lo}" if lo == hi else f"{lo},{hi}"


# ---------------------------------------------------------------------------------------------
# renamed options: hidden aliases

#: ``{command: {old spelling: new spelling}}``; docs/cli.md lists them with the reasons.
RENAMED: dict[str, dict[str, str]] = {
    "demo": {"--root": "--runs", "--no-progress": "--quiet"},
    "simulate": {"--people": "--talkers"},
    "train-policy": {"--resume": "--adapt"},
    "evaluate-policy": {"--bypass": "--localiser"},
    "localise": {"--model": "--localiser", "-m": "--localiser"},
    "attend": {"--window": "--attention-window", "--bands": "--attention-bands",
               "--frame-ms": "--attention-frame-ms", "--head-model": "--attention-head-model"},
}


def _rename(command: str, args: list[str]) -> list[str]:
    table = RENAMED.get(command, {})
    if not table:
        return args
    out, told = [], set()
    for i, a in enumerate(args):
        if a == "--":
            return out + args[i:]
        old, eq, value = a.partition("=")
        if old in table:
            if old not in told:
                told.add(old)
                print(f"warning: speakerloc {command} {old} is deprecated; use {table[old]}", file=sys.stderr)
            a = table[old] + eq + value
        out.append(a)
    return out


class Command(TyperCommand):
    """Every ``speakerloc`` command: reads its :class:`FromConfig` defaults, and turns the
    renamed spellings of :data:`RENAMED` into the new ones (with a deprecation line)."""

    def resolve_defaults(self) -> None:
        for p in self.params:
            if isinstance(p.default, FromConfig):
                p.default_from = p.default  # where it came from (tests compare the two readings)
                p.default = p.default()

    def get_params(self, ctx):  # help pages, completion and parsing all ask for the params here
        self.resolve_defaults()
        return super().get_params(ctx)

    def parse_args(self, ctx, args):
        self.resolve_defaults()
        return super().parse_args(ctx, _rename(self.name, list(args)))


# ---------------------------------------------------------------------------------------------
# choices


def _choices(name: str, values) -> type[enum.Enum]:
    return enum.Enum(name, [(v.replace("-", "_"), v) for v in values], type=str)


#: Bodies (``speakerloc.robot.factory.ROBOTS``).
Robot = _choices("Robot", ("sim", "yarp"))
Transport = _choices("Transport", ("auto", "bindings", "pure"))
Faces = _choices("Faces", ("dlib", "none"))
#: Who-is-talking measures (``speakerloc.perception.SYNC_METHODS``).
Sync = _choices("Sync", ("lagged", "paper", "cca"))
Status = _choices("Status", ("auto", "live", "lines", "none"))
AttendFrom = _choices("AttendFrom", ("auto", "track", "map", "fixation"))
#: Spatial filters of the attended voice (``speakerloc.enhance``).
EnhanceMethod = _choices("EnhanceMethod", ("learned", "learned-mvdr", "mask", "mvdr", "ds"))
#: What the learned mask multiplies (``speakerloc.enhance.learned.MASKED``).
MaskTarget = _choices("MaskTarget", ("ear", "rtf-sum"))
Fidelity = _choices("Fidelity", ("full", "fast"))
#: Episode presets (``speakerloc.rl.scenario.PRESETS``).
Scenario = _choices("Scenario", ("eval", "train", "hard"))
Algo = _choices("Algo", ("ppo", "dqn"))
Explore = _choices("Explore", ("away", "random", "edges"))
Gate = _choices("Gate", ("itd", "azimuth", "off"))
#: The attention's ear models (``speakerloc.config.ATTENTION_HEAD_MODELS``).
AttentionHead = _choices("AttentionHead", ATTENTION_HEAD_MODELS)
#: Head models of the localisation baselines (``speakerloc.audio.headmodel``).
HeadModel = _choices("HeadModel", ("measured", "spherical", "free-field"))
#: Shipped deep-localiser recipes (``speakerloc.localiser.shipped.MODEL_NAMES``).
ShippedLocaliser = _choices("ShippedLocaliser", ("cortex", "icub"))


def value(v):
    """An Enum choice's string (a plain value as it is)."""
    return v.value if isinstance(v, enum.Enum) else v


# ---------------------------------------------------------------------------------------------
# single shared options (each call makes a fresh option of the same name, type and meaning)

#: Parent folder of named run folders (``--runs``, with ``--name``).
RUNS = Path("runs")


def quiet_option():
    return typer.Option(False, "--quiet", "-q", help="No progress bars.")


def json_option(what: str = "the result", help_text: str | None = None):
    return typer.Option(False, "--json", help=help_text or f"Print {what} as JSON.")


def runs_option():
    return typer.Option(RUNS, "--runs", help="Parent folder of the run folders (relative to the working "
                                             "directory); the run goes to <runs>/<name>.")


def localiser_option(default=None, what: str = "the deep localiser"):
    return typer.Option(default, "--localiser",
                        help=f"{what}: model:icub, model:cortex (the shipped ones) or a model file from "
                             "train-localiser.")


def talkers_option(default: FromConfig, what: str = "Sim: talking faces in the scene"):
    return typer.Option(default, "--talkers", metavar="N|LO,HI",
                        help=f"{what}: N, or LO,HI for a count drawn from that range with the seed.")


def sync_option():
    return typer.Option(FromConfig("speakerloc.rl.env:EnvConfig.sync"), "--sync",
                        help="Who-is-talking measure: cca (mouth features vs. beamed band envelopes + "
                             "sequential decision) | lagged (the paper's R_corr at each face's tracked "
                             "audio-video lag) | paper (the paper's R_corr, lag 0).")


def robot_option(help_text: str = "Body: sim (a simulated scene) | yarp (the iCub over YARP)."):
    return typer.Option(Robot.sim, "--robot", help=help_text)


def talker_range(text: str, option: str = "--talkers") -> tuple[int, int]:
    """``"3"`` -> (3, 3), ``"2,3"`` -> (2, 3); refused unless 1 <= LO <= HI."""
    try:
        parts = [int(v) for v in str(text).split(",")]
    except ValueError:
        parts = []
    if len(parts) == 1:
        parts = parts * 2
    if len(parts) != 2 or not 1 <= parts[0] <= parts[1]:
        raise InputError(f"{option} {text!r}: expected a count N or a range LO,HI like 2,3 (1 <= LO <= HI)")
    return parts[0], parts[1]


def resolve_head(head: str) -> str:
    """``--head``: ``icub`` (the free-field pair in the room), ``cortex`` (the measured Surrey set in
    the shared data; ``surrey`` too) or the path of a ``.sofa`` file."""
    if head == "icub":
        return "icub"
    if head in ("cortex", "surrey"):
        return str(data_path("brir", "UniS_Anechoic_BRIR_48k.sofa"))
    p = Path(head)
    if p.suffix.lower() != ".sofa":
        raise InputError(f"--head {head!r}: expected 'icub', 'cortex' or the path of a .sofa file")
    if not p.is_file():
        raise InputError(f"--head {head}: the SOFA file does not exist")
    return str(p)


HEAD_HELP = ("Simulated ears: icub (free-field pair 0.145 m in the room), cortex (measured Surrey set + "
             "simulated reflections) or a SOFA path.")


def head_option():
    return typer.Option("icub", "--head", help=HEAD_HELP)


PAN_TRACK_HELP = ("Head pan over time: a CSV with columns t,pan_deg, or inline 'T:PAN[:TILT],...' "
                  "(s, deg), e.g. '0:0,3:30,8:-30'.")


def pan_track_option():
    return typer.Option(None, "--pan-track", metavar="CSV|T:PAN,...", help=PAN_TRACK_HELP)


def draw_count(rng_seed: int, lo: int, hi: int) -> int:
    """A count from LO..HI drawn with the seed (LO itself when LO == HI)."""
    if lo == hi:
        return lo
    return int(np.random.default_rng([int(rng_seed), 4099]).integers(lo, hi + 1))


# ---------------------------------------------------------------------------------------------
# option bundles: several options of a command passed on as one object


def _bundle(options: dict, build):
    """A decorator adding ``options`` (``{parameter: (annotation, make_option)}``) to a command;
    the command gets ``build(**their values)`` as its keyword ``name`` (the decorated
    function's parameter that ``build``'s result goes to is named by ``build.target``)."""
    target = build.target

    def deco(fn):
        sig = inspect.signature(fn)
        keep = [p for p in sig.parameters.values() if p.name != target]
        extra = [inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY, default=make(), annotation=ann)
                 for n, (ann, make) in options.items()]

        @functools.wraps(fn)
        def wrapper(*args, **kw):
            kw[target] = build(**{n: kw.pop(n) for n in options})
            return fn(*args, **kw)

        wrapper.__signature__ = sig.replace(parameters=keep + extra)
        ann = {k: v for k, v in getattr(fn, "__annotations__", {}).items() if k != target}
        wrapper.__annotations__ = {**ann, **{n: a for n, (a, _) in options.items()}}
        return wrapper

    return deco


_ATT = AttentionConfig()


_ATT_OPTION = {"sr": "--attention-rate", "n_bands": "--attention-bands", "fmin_hz": "--attention-fmin",
               "fmax_hz": "--attention-fmax", "frame_ms": "--attention-frame-ms",
               "window_frames": "--attention-window", "head_model": "--attention-head-model"}


def _attention(attention_rate, attention_bands, attention_fmin, attention_fmax, attention_frame_ms,
               attention_window, attention_head_model) -> AttentionConfig:
    try:
        return AttentionConfig(sr=int(attention_rate), n_bands=int(attention_bands), fmin_hz=float(attention_fmin),
                               fmax_hz=float(attention_fmax), frame_ms=float(attention_frame_ms),
                               window_frames=int(attention_window), head_model=value(attention_head_model))
    except InputError as exc:  # name the options, not the fields
        msg = str(exc)
        for field, opt in _ATT_OPTION.items():
            msg = msg.replace(f"attention {field}", opt)
        raise InputError(msg) from None


_attention.target = "attention"

def _attention_option(field: str, help_text: str, choices=None):
    default = getattr(_ATT, field)
    return lambda: typer.Option(choices(default) if choices else default, _ATT_OPTION[field],
                                help=f"Attention: {help_text}")


#: The --attention-* options: one AttentionConfig, the loop's own by default.
ATTENTION_OPTIONS = {
    f"attention_{name}": (typ, _attention_option(field, text, typ if typ is AttentionHead else None))
    for name, typ, field, text in (
        ("rate", int, "sr", "lowest rate (Hz) the audio is decimated to (48 kHz -> 16 kHz)."),
        ("bands", int, "n_bands", "gammatone bands (ERB-spaced)."),
        ("fmin", float, "fmin_hz", "centre frequency of the lowest band (Hz)."),
        ("fmax", float, "fmax_hz", "centre frequency of the highest band (Hz)."),
        ("frame_ms", float, "frame_ms", "frame length (ms)."),
        ("window", int, "window_frames", "frames in the map's sliding window."),
        ("head_model", AttentionHead, "head_model",
         "ear model of the beams (body = the body's own ears; the free-field iCub pair without a body)."),
    )
}

#: Adds the --attention-* options; the command gets them as ``attention: AttentionConfig``.
attention_options = _bundle(ATTENTION_OPTIONS, _attention)


def attention_given(ctx) -> bool:
    """True when any --attention-* option was given (command line or environment)."""
    return any(getattr(ctx.get_parameter_source(n), "name", "") in ("COMMANDLINE", "ENVIRONMENT")
               for n in ATTENTION_OPTIONS)


@dataclasses.dataclass(frozen=True)
class YarpOptions:
    """The YARP options of a command (used when ``--robot yarp``)."""

    prefix: str
    server: str | None
    transport: str
    timeout: float
    faces: str
    audio_port: str | None
    camera_port: str | None
    rpc_port: str | None
    command_port: str | None

    @property
    def host_port(self) -> tuple[str | None, int | None]:
        return parse_server(self.server)

    def robot_kwargs(self) -> dict:
        """Keywords of :func:`speakerloc.robot.factory.make_robot` for ``"yarp"``."""
        host, port = self.host_port
        return {"prefix": self.prefix, "transport": self.transport, "host": host, "port": port,
                "timeout": self.timeout, "face_detector": self.faces, "audio_port": self.audio_port,
                "camera_port": self.camera_port, "rpc_port": self.rpc_port, "command_port": self.command_port}


def parse_server(server: str | None) -> tuple[str | None, int | None]:
    """``host:port`` -> (host, port); None -> (None, None) (YARP config / environment)."""
    if not server:
        return None, None
    host, _, p = server.rpartition(":")
    if not p.isdigit() or not host:
        raise InputError(f"--server must be host:port, e.g. 127.0.0.1:10000, got {server!r}")
    return host, int(p)


def _yarp(prefix, server, transport, timeout, faces, audio_port, camera_port, rpc_port, command_port) -> YarpOptions:
    o = YarpOptions(prefix, server, value(transport), float(timeout), value(faces), audio_port, camera_port,
                    rpc_port, command_port)
    o.host_port  # noqa: B018 - a bad --server is refused before any work
    return o


_yarp.target = "yarp"
_ROBOT = "speakerloc.robot.factory:make_robot"

YARP_OPTIONS = {
    "prefix": (str, lambda: typer.Option(FromConfig(f"{_ROBOT}(prefix)"), "--prefix",
                                         help="YARP robot port prefix: /icub or /icubSim.")),
    "server": (str, lambda: typer.Option(None, "--server", help="YARP name server host:port [default: "
                                         "$SPEAKERLOC_YARP_SERVER, the YARP config, or 127.0.0.1:10000].")),
    "transport": (Transport, lambda: typer.Option(FromConfig(f"{_ROBOT}(transport)"), "--transport",
                                                  help="YARP client: auto | bindings | pure.")),
    "timeout": (float, lambda: typer.Option(FromConfig(f"{_ROBOT}(timeout)"), "--timeout", min=0.1,
                                            help="YARP: seconds for each network operation.")),
    "faces": (Faces, lambda: typer.Option(FromConfig(f"{_ROBOT}(face_detector)"), "--faces",
                                          help="YARP: face detector on the camera images.")),
    "audio_port": (str, lambda: typer.Option(None, "--audio-port",
                                             help="YARP sound port [<prefix>/microphone/audio:o].")),
    "camera_port": (str, lambda: typer.Option(None, "--camera-port", help="YARP image port [<prefix>/cam/left].")),
    "rpc_port": (str, lambda: typer.Option(None, "--rpc-port", help="YARP control-board RPC port [detected: "
                                           "<prefix>/head/nws/rpc:i (4.x) or <prefix>/head/rpc:i (3.x)].")),
    "command_port": (str, lambda: typer.Option(None, "--command-port",
                                               help="YARP control-board streaming port [<prefix>/head/command:i].")),
}

#: Adds the YARP options; the command gets them as ``yarp: YarpOptions``.
yarp_options = _bundle(YARP_OPTIONS, _yarp)
