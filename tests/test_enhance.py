"""The attended voice (``speakerloc.enhance``): gains on held-out real mixtures, streaming = batch,
typed errors, the metrics' libraries, and the ``speakerloc enhance`` command."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import soundfile as sf

from speakerloc.atomic import TMP_GLOB
from speakerloc.cli import main
from speakerloc.data import data_path
from speakerloc.enhance import EnhanceConfig, Enhancer, enhance
from speakerloc.enhance.metrics import align, si_sdr, stoi, transcribe, wer
from speakerloc.enhance.mixture import two_talker_mixture
from speakerloc.enhance.steer import parse_track
from speakerloc.errors import AudioInputError, InputError

# Held out: the benchmark tunes on MIT KEMAR in a 6×5×3 m room with SiSec voices; these use the
# ARI NH898 set and the iCub pair in a 7×5.5×3.2 m room with a CMU ARCTIC target.
ROOM = (7.0, 5.5, 3.2)
TARGET, INTERFERER = "cmu_arctic_us_aew_a0003.wav", "sisec2011_dev1_male4_src_3.wav"
AZ_T, AZ_I = 30.0, -25.0


def _mixture(head):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return two_talker_mixture(
            data_path("speech", TARGET), data_path("speech", INTERFERER), target_azimuth=AZ_T,
            interferer_azimuth=AZ_I, head=head, rt60_s=0.3, room_size_m=ROOM, distance_m=1.2,
            snr_db=10.0, seed=3,
        )


@pytest.fixture(scope="module")
def nh898_path():
    return str(data_path("hrtf", "hrtf_c_nh898.sofa"))


@pytest.fixture(scope="module")
def mix_nh898(nh898_path):
    return _mixture(nh898_path)


@pytest.fixture(scope="module")
def mix_icub():
    return _mixture("icub")


def _gain(mx, y):
    """SI-SDR (dB) of ``y`` against the early target image at the left ear (the target's side),
    minus the better unprocessed ear's."""
    better = max(si_sdr(mx.target_early[e], mx.mix[e]) for e in (0, 1))
    return si_sdr(mx.target_early[0], align(mx.target_early[0], y, mx.sr)) - better


@pytest.mark.parametrize("which", ["nh898", "icub"])
def test_steered_at_the_target_beats_the_better_ear(which, request, nh898_path):
    mx = request.getfixturevalue(f"mix_{which}")
    head = nh898_path if which == "nh898" else "icub"
    y = enhance(mx.mix, mx.sr, azimuth_ego=AZ_T, head=head)
    assert y.shape == (mx.mix.shape[1],)
    # measured with the default (learned) mask: +5.5 dB (NH898) and +4.5 dB (iCub) on this mixture
    assert _gain(mx, y) >= 3.0
    # the gain is spatial: steered at the interferer, the target is lost (measured -18.8 / -7.5 dB)
    wrong = enhance(mx.mix, mx.sr, azimuth_ego=AZ_I, head=head)
    assert _gain(mx, wrong) <= -4.0
    # and the intelligibility index agrees
    s_ear = max(stoi(mx.target_early[e], mx.mix[e], mx.sr) for e in (0, 1))
    assert stoi(mx.target_early[0], align(mx.target_early[0], y, mx.sr), mx.sr) > s_ear


def test_streaming_in_any_blocks_equals_batch(mix_icub):
    mx = mix_icub
    n = mx.mix.shape[1]
    steer_t = np.array([0.0, 1.0, 2.0])
    steer_a = np.array([30.0, 28.0, 31.0])  # a direction over time (a track)
    for method in ("mask", "mvdr"):
        cfg = EnhanceConfig(method=method)
        batch = enhance(mx.mix, mx.sr, azimuth_ego=steer_a, times=steer_t, config=cfg)
        enh = Enhancer(mx.sr, config=cfg)
        rng = np.random.default_rng(0)
        from speakerloc.enhance import azimuth_function

        f = azimuth_function(steer_t, steer_a)
        parts, s = [], 0
        while s < n:
            k = int(rng.integers(1, 3000))
            parts.append(enh.process(mx.mix[:, s : s + k], azimuth_ego=f))
            s += k
        parts.append(enh.flush(azimuth_ego=f))
        stream = np.concatenate(parts)[enh.latency_samples : enh.latency_samples + n]
        assert stream.shape == batch.shape
        assert np.max(np.abs(stream - batch)) <= 1e-9 * max(1.0, np.max(np.abs(batch)))
        # bounded latency: one frame minus one hop (24 ms at the default 32 ms frames)
        assert enh.latency_samples / mx.sr <= 0.03


def test_bad_input_raises_typed_errors(mix_icub):
    x = mix_icub.mix[:, :8000]
    with pytest.raises(AudioInputError, match="1 channel"):
        enhance(x[:1], 16_000, azimuth_ego=0.0)
    with pytest.raises(AudioInputError, match="sample rate"):
        enhance(x, 4_000, azimuth_ego=0.0)
    bad = x.copy()
    bad[1, 100] = np.nan
    with pytest.raises(AudioInputError, match="NaN"):
        enhance(bad, 16_000, azimuth_ego=0.0)
    for az in (181.0, -200.0, float("nan")):
        with pytest.raises(InputError, match="azimuth_ego"):
            enhance(x, 16_000, azimuth_ego=az)
    with pytest.raises(InputError, match="times"):
        enhance(x, 16_000, azimuth_ego=[0.0, 10.0])
    with pytest.raises(InputError, match="method"):
        EnhanceConfig(method="gev2")
    with pytest.raises(InputError, match="no track with id 7"):
        parse_track([{"id": 1, "t": 0.0, "azimuth_ego": 3.0}], track_id=7)


def test_metrics_come_from_the_field_libraries(mix_icub):
    mx = mix_icub
    ref = mx.target_early[0]
    assert si_sdr(ref, ref) > 100.0  # fast-bss-eval
    assert si_sdr(ref, 0.3 * ref) > 100.0  # scale-invariant
    assert stoi(ref, ref, mx.sr) > 0.99 > stoi(ref, mx.mix[1], mx.sr)  # pystoi
    # PocketSphinx on the clean ARCTIC sentence (its published prompt, tests/data/arctic_prompts.txt)
    text = "For the twentieth time that evening the two men shook hands."
    assert wer(text, transcribe(mx.target_dry, mx.sr)) <= 0.1  # measured 0.0
    assert wer("a b c d", "a x c") == pytest.approx(0.5)  # jiwer: 1 substitution + 1 deletion


def test_track_rows_pick_the_talking_track():
    rows = [{"id": 1, "t": 0.0, "azimuth_ego": -40.0, "talking": False},
            {"id": 2, "t": 0.0, "azimuth_ego": 25.0, "talking": True},
            {"id": 2, "t": 0.5, "azimuth_ego": 20.0, "talking": True},
            {"id": 1, "t": 0.5, "azimuth_ego": -41.0, "talking": False}]
    t, a, info = parse_track({"tracks": rows})
    assert info["track_id"] == 2 and a.tolist() == [25.0, 20.0] and t.tolist() == [0.0, 0.5]


def test_cli_help_json_and_errors(capsys, tmp_path, mix_icub):
    assert main(["enhance", "--help"]) == 0
    assert "--azimuth" in capsys.readouterr().out
    wav = tmp_path / "mix.wav"
    sf.write(wav, mix_icub.mix.T, mix_icub.sr, subtype="FLOAT")
    tracks = tmp_path / "tracks.json"
    tracks.write_text(json.dumps([{"id": 4, "t": 0.0, "azimuth_ego": AZ_T, "talking": True}]))
    out = tmp_path / "attended.wav"
    assert main(["enhance", str(wav), "--track", str(tracks), "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["steer"]["track_id"] == 4 and doc["method"] == "learned" and doc["latency_ms"] == 24.0
    y, sr = sf.read(out)
    assert sr == mix_icub.sr and y.shape == (mix_icub.mix.shape[1],)
    assert _gain(mix_icub, y) >= 2.0  # the file holds the enhanced voice (24-bit)
    mono = tmp_path / "mono.wav"
    sf.write(mono, mix_icub.mix[0], mix_icub.sr)
    assert main(["enhance", str(mono), "--azimuth", "10", "--out", str(tmp_path / "x.wav")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "channel" in err and len(err.splitlines()) == 1
    assert main(["enhance", str(wav), "--azimuth", "190", "--out", str(tmp_path / "x.wav")]) == 2
    assert "outside [-180, 180]" in capsys.readouterr().err


def test_live_writer_at_48k_equals_offline_enhancement_of_the_decimated_ears(tmp_path):
    from types import SimpleNamespace

    from scipy import signal

    from speakerloc.audio.streaming import StreamDecimator
    from speakerloc.enhance.attended import AttendedVoice

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mx = two_talker_mixture(data_path("speech", TARGET), data_path("speech", INTERFERER), target_azimuth=AZ_T,
                                interferer_azimuth=AZ_I, head="icub", rt60_s=0.3, room_size_m=ROOM,
                                distance_m=1.2, snr_db=10.0, seed=3, sr=48_000, duration_s=2.0)
    voice = AttendedVoice(tmp_path / "attended.wav")
    # the percept says speech at the map's maximum for the first half, nothing after: the direction holds
    rng = np.random.default_rng(1)
    n, s = mx.mix.shape[1], 0
    while s < n:
        k = int(rng.integers(2000, 15000))
        p = SimpleNamespace(speech_active=s < n // 2, azimuth_ego=AZ_T, centred=False)
        voice.feed(mx.mix[:, s : s + k], 48_000, p)
        s += k
    info = voice.close()
    assert info["sr"] == 16_000 and info["seconds"] == 2.0 and set(info["steered_from"]) == {"map", "none"}
    y, sr = sf.read(tmp_path / "attended.wav")
    assert sr == 16_000 and not list(tmp_path.glob(TMP_GLOB))
    dec = StreamDecimator(3, taps_per_phase=24)
    x16 = signal.lfilter(dec.h, 1.0, mx.mix, axis=-1)[:, ::3]
    ref = enhance(x16, 16_000, azimuth_ego=AZ_T)
    # the file keeps the ears' clock (the filter's 24 ms latency is not in it)
    assert y.size == ref.size == 32_000
    assert np.max(np.abs(y - ref)) < 1e-5  # 24-bit PCM
    steer = parse_track(json.loads((tmp_path / "attended_steering.json").read_text()))[1]
    assert np.all(steer == AZ_T)


def test_run_writes_attended_wav_on_the_ears_clock(tmp_path, capsys):
    code = main(["run", "--robot", "sim", "--policy", "scripted", "--seconds", "1", "--runs", str(tmp_path),
                 "--name", "a", "--json", "--talkers", "1"])
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    att = res["attended"]
    y, sr = sf.read(tmp_path / "a" / "attended.wav")
    assert sr == 16_000 and y.size == int(att["seconds"] * sr) == 16_000 and np.std(y) > 0
    steer = json.loads((tmp_path / "a" / "attended_steering.json").read_text())
    assert len(steer["t"]) == res["steps"] and sum(att["steered_from"].values()) == res["steps"]
    code = main(["run", "--robot", "sim", "--policy", "scripted", "--seconds", "1", "--runs", str(tmp_path),
                 "--name", "b", "--json", "--talkers", "1", "--no-attended"])
    assert code == 0 and "attended" not in json.loads(capsys.readouterr().out)
    assert not (tmp_path / "b" / "attended.wav").exists()


def test_attended_direction_prefers_the_talking_track_then_the_map():
    from types import SimpleNamespace as NS

    from speakerloc.enhance.attended import attended_azimuth

    tracks = [NS(id=1, azimuth_world=-50.0, azimuth_ego=-50.0, active=True, talking=False),
              NS(id=2, azimuth_world=40.0, azimuth_ego=40.0, active=True, talking=True)]
    p = NS(head=(10.0, 0.0), speech_active=True, azimuth_ego=-60.0, centred=True)
    # the head turned to pan 10° since the tracks' last update: steer at 40 - 10
    assert attended_azimuth(p, tracks=tracks) == (30.0, "track")
    assert attended_azimuth(p, source="map", tracks=tracks) == (-60.0, "map")
    assert attended_azimuth(p, source="fixation") == (0.0, "fixation")
    assert attended_azimuth(NS(head=(0.0, 0.0), speech_active=False, azimuth_ego=None)) == (None, "none")
    with pytest.raises(InputError, match="attended source"):
        attended_azimuth(p, source="loudest")
