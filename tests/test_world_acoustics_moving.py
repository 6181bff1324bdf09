"""Binaural rendering for a moving head in a reverberant room: the response split into an early
part (every 1° of yaw) and a late part (every 5°), each crossfaded at its own key changes.

Measured on rendered real speech against an independent per-hop reference (the whole response
of each 1° yaw, crossfaded hop by hop), for exactness, chunking, the cost of the coarse late
step, and clicks where the reverberant tail switches.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from speakerloc.data import data_path
from speakerloc.errors import InputError
from speakerloc.world.acoustics import HOP, SceneAudio, make_renderer
from speakerloc.world.head import HeadKinematics
from speakerloc.world.scene import Person, Room, Scene
from speakerloc.world.voices import load_voice

SR = 48_000
VOICE = "sisec2011_dev1_male4_src_1.wav"  # 10 s of continuous real speech


def room_source(az=40.0, *, rt60=0.3, room=(5.0, 4.0, 2.8), dist=1.3, duration=3.0):
    v = load_voice(data_path("speech", VOICE))
    people = (Person("v", az, 0.0, dist, v, False, "continuous"),)
    head = (0.4 * room[0], 0.5 * room[1], 1.2)
    return Scene(Room(room, rt60), head, people, (), duration, 0, SR, None, (), ())


def sweep(t_cmd=0.2, target=40.0):
    kin = HeadKinematics()
    kin.command(target, 0.0, t=t_cmd)  # 30 deg/s
    return kin.pose_at


def per_hop_reference(sc, r, n, pose_fn):
    """Every hop through the whole response of its own key, raised-cosine crossfade where the
    key changes (the construction the mixer must equal when every part follows the 1° key)."""
    keys = r.keys(0, pose_fn(np.arange(-1, n // HOP) * HOP / SR))
    ramp = 0.5 - 0.5 * np.cos(np.pi * (np.arange(HOP) + 0.5) / HOP)
    out = np.zeros((2, n))

    def conv(k, j):
        h = r.ir(0, k)
        x = sc.dry(0, j * HOP - h.shape[-1] + 1, (j + 1) * HOP)
        return signal.fftconvolve(x[None], h, mode="valid", axes=-1)

    for j in range(n // HOP):
        k, kp = keys[j + 1], keys[j]
        out[:, j * HOP : (j + 1) * HOP] = conv(k, j) if k == kp else ramp * conv(k, j) + (1 - ramp) * conv(kp, j)
    return out


@pytest.fixture(scope="module")
def scene():
    return room_source()


def direct_sum(r, pan_early, pan_late):
    """The response from first principles: each pyroomacoustics image source to the rotated
    mics (3-D distances), windowed-sinc delays for images within 50 ms of the direct path (from
    the head centre) at ``pan_early``, linear interpolation for the others at ``pan_late``."""
    imgs, damp = r._images(0)
    head = np.asarray(r.scene.head_position)
    dc = np.linalg.norm(imgs - head[:, None], axis=0)
    early = dc <= dc.min() + 0.050 * r.c
    out = np.zeros((2, 20_000))
    t = np.arange(-40, 41)
    win = np.hanning(83)[1:-1]
    for m in range(2):
        for sel, pan in ((early, pan_early), (~early, pan_late)):
            d = np.linalg.norm(imgs[:, sel] - r.mic_positions(pan)[m][:, None], axis=0)
            tau, g = d / r.c * SR + 40, damp[sel] / d
            k = np.floor(tau).astype(int)
            if sel is early:
                h = np.sinc(t[None, :] - (tau - k)[:, None]) * win * g[:, None]
                np.add.at(out[m], k[:, None] + t, h)
            else:
                np.add.at(out[m], k, g * (1 - (tau - k)))
                np.add.at(out[m], k + 1, g * (tau - k))
    return out


def test_response_equals_image_source_sum(scene):
    r = make_renderer(scene, "icub")
    for pan in (-23.0, 7.0, 31.0):
        key = r.keys(0, np.array([[pan, 0.0]]))[0]
        whole = r.ir(0, key)
        assert [p for p, _ in r.parts(0, [key])] == ["early", "late"]
        ref = direct_sum(r, key * 1.0, r.late_key(key) * 5.0)
        assert np.max(np.abs(ref[:, : whole.shape[1]] - whole)) < 1e-9 * np.max(np.abs(whole))
        assert np.max(np.abs(ref[:, whole.shape[1] :])) == 0.0
        # the late part starts after the direct path plus the early window (about 50 ms)
        off = r.part_ir(0, "late", r.late_key(key))[0]
        onset = np.argmax(np.abs(whole).max(axis=0) > 0.5 * np.abs(whole).max())
        assert 0.045 * SR < off - onset < 0.055 * SR


@pytest.mark.parametrize("head", ["icub", "nh898"])
def test_moving_head_render_equals_per_hop_crossfade_of_whole_responses(scene, head):
    # the parts change at different hops (early every 1 deg, late every 5 deg; or the measured
    # direct path and the 5 deg reflections): crossfading parts must equal crossfading wholes
    r = make_renderer(scene, "icub" if head == "icub" else str(data_path("hrtf", "hrtf_c_nh898.sofa")))
    n = int(1.6 * SR)
    pose = sweep()
    y = SceneAudio(scene, r).render(0, n, pose)
    ref = per_hop_reference(scene, r, n, pose)
    assert np.max(np.abs(y - ref)) < 1e-9 * np.max(np.abs(ref))


def test_coarse_late_step_costs_little(scene):
    # the default 5 deg late step against responses exact at every 1 deg
    exact = make_renderer(scene, "icub", late_step_deg=1.0)
    r = make_renderer(scene, "icub")
    n = int(1.6 * SR)
    pose = sweep()
    y = SceneAudio(scene, r).render(0, n, pose)
    ref = per_hop_reference(scene, exact, n, pose)
    err_db = 10 * np.log10(np.sum((y - ref) ** 2) / np.sum(ref**2))
    assert err_db < -30.0, err_db


@pytest.mark.parametrize("head", ["icub", "nh898"])
def test_moving_head_in_a_room_is_chunk_independent(scene, head):
    r = make_renderer(scene, "icub" if head == "icub" else str(data_path("hrtf", "hrtf_c_nh898.sofa")))
    pose = sweep(t_cmd=0.3)
    n = 2 * SR
    a = SceneAudio(scene, r).render(0, n, pose)
    au = SceneAudio(scene, r)
    cuts = np.r_[0, 7_001, 24_000, 24_240, 50_123, 70_000, n]
    b = np.concatenate([au.render(p, q, pose) for p, q in zip(cuts[:-1], cuts[1:], strict=True)], axis=1)
    assert np.max(np.abs(a - b)) < 1e-9 * np.max(np.abs(a))


def _hf_peaks(y, hops):
    sos = signal.butter(8, 10_000, "highpass", fs=SR, output="sos")
    e = np.abs(signal.sosfiltfilt(sos, y, axis=-1)).max(axis=0)
    return np.array([e[j * HOP - 3 : j * HOP + 3].max() for j in hops])


def test_reverberant_tail_switch_does_not_click(scene):
    # where the late part (5 deg) switches, the output must be as smooth as anywhere else;
    # switching whole responses hop by hop without crossfade shows the detector works here
    r = make_renderer(scene, "icub")
    n = int(2.0 * SR)
    pose = sweep()
    y = SceneAudio(scene, r).render(0, n, pose)
    keys = r.keys(0, pose(np.arange(n // HOP) * HOP / SR))
    late = [r.late_key(k) for k in keys]
    at = [j for j in range(1, len(keys)) if late[j] != late[j - 1]]
    quiet = [j for j in range(1, len(keys)) if keys[j] == keys[j - 1]]
    assert len(at) >= 5
    ratio = np.median(_hf_peaks(y, at)) / np.median(_hf_peaks(y, quiet))
    hard = np.zeros_like(y)
    for j, k in enumerate(keys):
        h = r.ir(0, k)
        x = scene.dry(0, j * HOP - h.shape[-1] + 1, (j + 1) * HOP)
        hard[:, j * HOP : (j + 1) * HOP] = signal.fftconvolve(x[None], h, mode="valid", axes=-1)
    ratio_hard = np.median(_hf_peaks(hard, at)) / np.median(_hf_peaks(hard, quiet))
    assert ratio_hard > 50.0
    assert ratio < 10.0


def test_head_that_stops_continues_smoothly(scene):
    # moving chunks mix parts, still chunks the whole response: at the stop they must agree
    r = make_renderer(scene, "icub")
    kin = HeadKinematics()
    kin.command(10.0, 0.0, t=0.1)  # arrives before 0.5 s, on a 5 deg late step
    au = SceneAudio(scene, r)
    n = int(1.2 * SR)
    chunked = np.concatenate([au.render(a, a + 12_000, kin.pose_at) for a in range(0, n, 12_000)], axis=1)
    exact = make_renderer(scene, "icub", late_step_deg=1.0)
    ref = per_hop_reference(scene, exact, n, kin.pose_at)
    # the head arrives at 0.44 s, inside the chunk [0.25, 0.5) s that mixes parts; from then on
    # both must be the whole 10 deg response
    tail = slice(int(0.46 * SR), n)
    assert np.max(np.abs(chunked[:, tail] - ref[:, tail])) < 1e-9 * np.max(np.abs(ref))


def test_bad_late_step_is_refused(scene):
    with pytest.raises(InputError, match="late_step_deg"):
        make_renderer(scene, "icub", late_step_deg=0.0)
    with pytest.raises(InputError, match="late_step_deg"):
        make_renderer(scene, "icub", late_step_deg=float("nan"))
