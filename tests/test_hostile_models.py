"""Hostile and broken model files (issue 14, item 1 and the model cases of item 5).

No code may run from a model file: a Stable-Baselines3 zip whose cloudpickled ``data`` would
create a file is refused by every command that takes a policy, and the file is not created.
Any other broken policy or localiser file (not a zip, truncated, wrong keys or shapes, NaN
weights, a deflate bomb) is a typed :class:`~speakerloc.errors.ModelFileError`; the CLI exits 2
with one line naming the file.
"""

from __future__ import annotations

import base64
import io
import json
import pickle
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from speakerloc.cli import main
from speakerloc.errors import ModelFileError, UnsafeModelFileError
from speakerloc.localiser.infer import DeepLocaliser
from speakerloc.rl.policy import PolicyController, default_model_dir
from speakerloc.rl.policyfile import load_algo, read_policy, save_policy
from speakerloc.rl.train import TrainConfig, make_fast_env

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_LOC = ROOT / "src" / "speakerloc" / "models" / "localiser" / "icub.pt"


class _Touch:
    """Unpickling this calls ``open(path, "w")``: creates the file (the attack's witness)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def evil_sb3_zip(dest: Path, marker: Path) -> Path:
    """A genuine SB3 ``model.save`` zip with one ``data`` entry replaced by a cloudpickle-style
    payload, exactly where SB3 puts its pickled objects (``":serialized:"``)."""
    from stable_baselines3 import PPO

    cfg = TrainConfig(n_envs=1, n_steps=16, batch_size=16)
    model = PPO("MlpPolicy", make_fast_env(cfg), n_steps=16, batch_size=16, device="cpu")
    good = dest.with_name("sb3_clean.zip")
    model.save(str(good))
    with zipfile.ZipFile(good) as z:
        members = {n: z.read(n) for n in z.namelist()}
    data = json.loads(members["data"])
    data["policy_class"][":serialized:"] = base64.b64encode(pickle.dumps(_Touch(marker))).decode()
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(dest, "w") as z:
        for n, b in members.items():
            z.writestr(n, b)
    return dest


@pytest.fixture(scope="module")
def evil(tmp_path_factory):
    d = tmp_path_factory.mktemp("evil")
    marker = d / "PWNED"
    return evil_sb3_zip(d / "EVIL.zip", marker), marker


@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory):
    """A valid policy file of our format (an untrained PPO of the default config)."""
    torch.set_num_threads(1)
    from speakerloc.rl.policyfile import build_algo

    cfg = TrainConfig(n_envs=1, n_steps=16, batch_size=16)
    model = build_algo(cfg, make_fast_env(cfg), seed=0)
    p = tmp_path_factory.mktemp("pol") / "model.pt"
    save_policy(model, p, cfg)
    return p


def test_sb3_itself_would_run_the_payload(evil, tmp_path):
    """Control: the crafted zip is a real attack (SB3's own loader executes it)."""
    path, _ = evil
    marker2 = tmp_path / "PWNED2"
    data = json.loads(zipfile.ZipFile(path).read("data"))
    data["policy_class"][":serialized:"] = base64.b64encode(pickle.dumps(_Touch(marker2))).decode()
    z2 = tmp_path / "e2.zip"
    with zipfile.ZipFile(path) as zi, zipfile.ZipFile(z2, "w") as zo:
        for n in zi.namelist():
            zo.writestr(n, json.dumps(data) if n == "data" else zi.read(n))
    from stable_baselines3.common.save_util import load_from_zip_file

    load_from_zip_file(str(z2), device="cpu")
    assert marker2.exists()


def test_policy_loader_refuses_the_pickle_and_runs_nothing(evil):
    path, marker = evil
    with pytest.raises(UnsafeModelFileError, match="pickle"):
        PolicyController(path)
    with pytest.raises(UnsafeModelFileError):
        read_policy(path)
    assert not marker.exists()


def test_cli_evaluate_policy_refuses_the_evil_zip_in_one_line(evil):
    path, marker = evil
    r = subprocess.run([sys.executable, "-m", "speakerloc", "evaluate-policy", str(path), "--episodes", "1",
                        "--fidelity", "fast"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and "Traceback" not in r.stderr, r.stderr
    assert not marker.exists()


@pytest.mark.parametrize("argv", [
    ["run", "--policy", "{p}", "--seconds", "2", "--runs", "{d}"],
    ["collect", "--policy", "{p}", "--out", "{d}/ds", "--samples", "2", "--quiet"],
    ["train-policy", "--adapt", "{p}", "--out", "{d}/ad", "--steps", "8"],
])
def test_every_command_taking_a_policy_refuses_it(evil, argv, tmp_path, capsys):
    path, marker = evil
    rc = main([a.format(p=path, d=tmp_path) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "pickle" in err[0], err
    assert not marker.exists()


def test_a_pickle_inside_a_torch_file_is_refused(tmp_path):
    """torch.save of an object whose unpickling opens a file: weights_only refuses it."""
    marker = tmp_path / "PWNED"
    p = tmp_path / "model.pt"
    buf = io.BytesIO()
    torch.save({"meta_json": "{}", "params": {"policy": _Touch(marker)}}, buf)
    p.write_bytes(buf.getvalue())
    for load in (read_policy, DeepLocaliser.load):
        with pytest.raises(ModelFileError, match="not a readable"):
            load(p)
    assert not marker.exists()


def test_shipped_policy_is_the_safe_format():
    d = default_model_dir()
    assert (d / "model.pt").exists() and not (d / "model.zip").exists()
    meta, cfg, _ = read_policy(d / "model.pt")
    assert meta["format"] == "speakerloc-policy" and meta["num_timesteps"] >= cfg.total_steps
    # what train-policy recorded beside it is the configuration inside it
    assert TrainConfig.from_dict(json.loads((d / "config.json").read_text())["train"]) == cfg


def test_policy_round_trip_keeps_the_actions(tiny_policy):
    model, meta = load_algo(tiny_policy)
    obs = np.random.default_rng(0).uniform(-1, 1, (64, *model.observation_space.shape)).astype(np.float32)
    a1, _ = model.predict(obs, deterministic=True)
    pc = PolicyController(tiny_policy)
    a2 = np.array([pc.act(o, None) for o in obs])
    assert np.array_equal(a1, a2) and meta["num_timesteps"] == 0


def _resave(src: Path, dst: Path, edit) -> Path:
    blob = torch.load(src, weights_only=True)
    edit(blob)
    buf = io.BytesIO()
    torch.save(blob, buf)
    dst.write_bytes(buf.getvalue())
    return dst


def _bomb(dst: Path, mb: int = 40) -> Path:
    """A real torch file of ``mb`` MB of zeros, re-zipped with deflate: ~40 kB on disk, and
    torch itself (miniz) would unpack every byte on load."""
    buf = io.BytesIO()
    torch.save({"info_json": "{}", "state_dict": {"w": torch.zeros(mb << 18)}}, buf)
    with zipfile.ZipFile(buf) as zi, zipfile.ZipFile(dst, "w", compression=zipfile.ZIP_DEFLATED) as zo:
        for n in zi.namelist():
            zo.writestr(n, zi.read(n))
    return dst


def _broken_cases(src: Path, tmp: Path, *, state_key: str):
    def nan(b):
        sd = b[state_key]["policy"] if state_key == "params" else b[state_key]
        k = next(k for k, v in sd.items() if v.is_floating_point())
        sd[k] = sd[k].clone().fill_(float("nan"))

    def drop(b):
        sd = b[state_key]["policy"] if state_key == "params" else b[state_key]
        sd.pop(next(iter(sd)))

    def shape(b):
        sd = b[state_key]["policy"] if state_key == "params" else b[state_key]
        k = next(k for k, v in sd.items() if v.ndim == 2)
        sd[k] = sd[k][:, :-1].clone()

    data = src.read_bytes()
    (tmp / "text.pt").write_text("not a model\n")
    (tmp / "half.pt").write_bytes(data[: len(data) // 2])
    return {
        "not a zip": (tmp / "text.pt", "not a zip"),
        "truncated": (tmp / "half.pt", "truncated"),
        "NaN weights": (_resave(src, tmp / "nan.pt", nan), "NaN"),
        "missing key": (_resave(src, tmp / "drop.pt", drop), "missing"),
        "wrong shape": (_resave(src, tmp / "shape.pt", shape), "shape"),
        "deflate bomb": (_bomb(tmp / "bomb.pt"), "compressed"),
    }


def test_broken_policy_files_are_typed_errors(tiny_policy, tmp_path, capsys):
    for case, (p, msg) in _broken_cases(tiny_policy, tmp_path, state_key="params").items():
        with pytest.raises(ModelFileError, match=msg):
            PolicyController(p)
        rc = main(["evaluate-policy", str(p), "--episodes", "1", "--fidelity", "fast"])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and str(p) in err[0], (case, err)


def test_broken_localiser_files_are_typed_errors(tmp_path, capsys):
    import resource

    wav = tmp_path / "x.wav"
    import soundfile as sf

    sf.write(wav, np.zeros((1600, 2), np.float32), 16000)
    for case, (p, msg) in _broken_cases(SHIPPED_LOC, tmp_path, state_key="state_dict").items():
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        with pytest.raises(ModelFileError, match=msg):
            DeepLocaliser.load(p)
        # nothing was unpacked: the peak memory did not grow by the bomb's 40 MB
        assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 20_000, case
        rc = main(["localise", str(wav), "--localiser", str(p)])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and str(p) in err[0], (case, err)


# ------------------------------------------------------------------------------- fuzz
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


def _pkl_span(data: bytes) -> tuple[int, int]:
    """Byte range of torch's data.pkl inside a model file (where a mutation reaches the unpickler)."""
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        info = next(i for i in z.infolist() if i.filename.endswith("data.pkl"))
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    return start, start + info.file_size


@pytest.fixture(scope="module")
def fuzz_seeds(tiny_policy):
    out = {}
    for name, p in (("policy", tiny_policy), ("localiser", SHIPPED_LOC)):
        data = p.read_bytes()
        out[name] = (data, _pkl_span(data))
    return out


@settings(max_examples=120, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                 HealthCheck.data_too_large])
@given(which=st.sampled_from(["policy", "localiser"]),
       op=st.sampled_from(["truncate", "flip", "flip_pickle", "splice_pickle", "prefix"]),
       data=st.data())
def test_fuzzed_model_files_give_typed_errors_only(fuzz_seeds, tmp_path_factory, which, op, data):
    """Mutated policy and localiser files: each either loads (finite weights, right shapes) or is
    a ModelFileError, never another exception (no traceback) and never code run."""
    from speakerloc.errors import InputError

    raw, (p0, p1) = fuzz_seeds[which]
    b = bytearray(raw)
    if op == "truncate":
        b = b[: data.draw(st.integers(0, len(b) - 1))]
    elif op in ("flip", "flip_pickle"):
        lo, hi = (0, len(b)) if op == "flip" else (p0, p1)
        for i in data.draw(st.lists(st.integers(lo, hi - 1), min_size=1, max_size=8)):
            b[i] ^= data.draw(st.integers(1, 255))
    elif op == "splice_pickle":
        at = data.draw(st.integers(p0, p1 - 1))
        chunk = data.draw(st.binary(min_size=1, max_size=32))
        b[at: at + len(chunk)] = chunk  # same length: the zip's offsets still point right
    else:
        b = bytearray(data.draw(st.binary(min_size=0, max_size=64))) + b
    p = tmp_path_factory.getbasetemp() / f"fuzz_{which}.pt"
    p.write_bytes(bytes(b))
    try:
        if which == "policy":
            load_algo(p)
        else:
            DeepLocaliser.load(p)
    except InputError:  # ModelFileError, UnsafeModelFileError, ModelMismatchError
        pass
