"""Stamps as a real body sends them: the perception and the YARP body must not care about an ulp.

- YARP writes an envelope stamp as text with 15 significant digits, so a chunk start computed
  from it (``stamp - n/sr``) is an ulp or two off the simulator's (2.1999999999999997 vs 2.2).
  With 25 frames/s, 0.2 s steps and a 1.6 s window a frame falls exactly on the R_corr window's
  start in every step; the perception must give the same R_corr either way.
- A camera frame that lands after the audio block closing its chunk (separate connections)
  comes with the next read instead of being lost, once, in time order.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from speakerloc import perception as perception_mod
from speakerloc.live import make_controller, make_perception
from speakerloc.robot.base import CameraFrame
from speakerloc.robot.sim import SimRobot
from speakerloc.robot.yarp import YarpRobot
from speakerloc.robot.yarp.bottle import Vocab
from speakerloc.robot.yarp.messages import Stamp, format_envelope, parse_envelope, sound_start_time
from speakerloc.robot.yarp.transport import StreamItem, StreamReader, Transport
from speakerloc.world.random_scene import make_scene

STEPS = 25


def _through_yarp_text(t: float, seq: int = 0) -> float:
    return parse_envelope(format_envelope(Stamp(seq, float(t)))).t


def _as_yarp_sends_it(obs):
    """The Observation a YarpRobot builds from the same readings: every stamp through the text
    envelope, the chunk start from the END stamp of the sound block."""
    a = obs.audio
    n = a.samples.shape[1]
    t0 = sound_start_time(_through_yarp_text(a.t0 + n / a.sr), n, a.sr)
    frames = tuple(dataclasses.replace(f, t=_through_yarp_text(f.t)) for f in obs.frames)
    return dataclasses.replace(obs, audio=dataclasses.replace(a, t0=t0), frames=frames)


@pytest.fixture(scope="module")
def observations():
    scene = make_scene(2, duration_s=STEPS * 0.2 + 1.0, seed=3, rt60_s=0.3, snr_db=20.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        body = SimRobot(scene, head="icub")
    # a still head: two faces in view, one talking at a time, are all R_corr needs
    obs = [body.read(0.2) for _ in range(STEPS)]
    body.close()
    return obs


def _r_corr_run(observations, cfg):
    perc = make_perception(48000, env_config=cfg)
    return [perc.update(o).r_corr for o in observations]


def _worst(a, b):
    worst, n_def = 0.0, 0
    for ra, rb in zip(a, b, strict=True):
        assert ra.keys() == rb.keys()
        for k in ra:
            assert ra[k][1] == rb[k][1]
            n_def += ra[k][1]
            worst = max(worst, abs(ra[k][0] - rb[k][0]))
    return worst, n_def


@pytest.mark.parametrize("sync", ["lagged", "cca"])
def test_r_corr_is_the_same_with_stamps_through_yarp_text(observations, sync):
    # "cca": a mouth sample plus a lag on the 20 ms grid falls on the envelope's last frame, where
    # an ulp kept or dropped it from the lag curve and the tracked lag went another way (0.33)
    _, cfg = make_controller("default")
    cfg = dataclasses.replace(cfg, sync=sync)
    yarp_obs = [_as_yarp_sends_it(o) for o in observations]
    moved = [o.audio.t0 != y.audio.t0 for o, y in zip(observations, yarp_obs, strict=True)]
    assert sum(moved) >= 3  # the text envelope does move the chunk starts by an ulp
    worst, n_def = _worst(_r_corr_run(observations, cfg), _r_corr_run(yarp_obs, cfg))
    assert n_def >= 10      # enough defined R_corr values to mean something
    assert worst < 1e-3, worst


def test_exact_window_edges_were_what_made_r_corr_jump(observations, monkeypatch):
    """The same comparison with the edge tolerance off: the window keeps 39 or 40 frames by
    rounding, and R_corr moves by far more than the int16 quantisation ever does."""
    _, cfg = make_controller("default")
    monkeypatch.setattr(perception_mod, "EDGE_TOL_S", 0.0)
    yarp_obs = [_as_yarp_sends_it(o) for o in observations]
    worst, _ = _worst(_r_corr_run(observations, cfg), _r_corr_run(yarp_obs, cfg))
    assert worst > 0.01, worst


def test_mouth_window_holds_every_frame_of_the_half_open_window(observations):
    """[t_end - window, t_end): 40 frames at 25 frames/s in a 1.6 s window, whatever the ulps."""
    _, cfg = make_controller("default")
    for obs in (observations, [_as_yarp_sends_it(o) for o in observations]):
        perc = make_perception(48000, env_config=cfg)
        counts = []
        for o in obs:
            perc.update(o)
            counts.extend(len(b.t) for b in perc._mouths.values())
        full = [c for c in counts if c >= 39]
        assert full and set(full) == {round(perc.window_s * 25)}, sorted(set(counts))


# ---------------------------------------------------------------------------------------------
class _Probe(Transport):
    name = "probe"

    def __init__(self):
        self.s = {}

    def open_stream(self, port, kind, *, local):
        self.s[kind] = StreamReader(port, kind)
        return self.s[kind]

    def rpc(self, port, bottle, *, local):
        return [Vocab("ok")]

    def exists(self, port):
        return True

    def close(self):
        pass


def test_a_frame_arriving_after_its_audio_comes_with_the_next_read():
    t = _Probe()
    r = YarpRobot("/probe", transport=t, wait_first=False, watchdog_s=0)
    img = np.zeros((240, 320, 3), np.uint8)

    def frame(j):
        t.s["image"]._push(StreamItem(img, Stamp(j, j / 25.0), 0.0))

    try:
        for k in range(6):
            t.s["vector"]._push(StreamItem(np.zeros(6), Stamp(k, 0.2 * k), 0.0))
        got: list[list[float]] = []
        for k in range(4):
            for j in range(5 * k, 5 * k + 4):   # on time
                frame(j)
            t.s["sound"]._push(StreamItem((np.zeros((2, 9600), np.int16), 48000),
                                          Stamp(k, 0.2 * k + 0.2), 0.0))
            obs = r.read(0.2)
            got.append([f.t for f in obs.frames])
            frame(5 * k + 4)                    # the chunk's last frame, after its audio was read
        flat = [x for g in got for x in g]
    finally:
        r.close()
    # every frame of the first three chunks once, in order (the fourth one's late frame would
    # come with a fifth read)
    assert flat == [j / 25.0 for j in range(19)]
    assert got[0] == [j / 25.0 for j in range(4)]
    assert got[1] == [j / 25.0 for j in range(4, 9)]  # chunk 0's late frame first


def test_a_frame_older_than_the_previous_chunk_is_still_dropped():
    t = _Probe()
    r = YarpRobot("/probe", transport=t, wait_first=False, watchdog_s=0)
    img = np.zeros((240, 320, 3), np.uint8)
    try:
        for k in range(4):
            t.s["vector"]._push(StreamItem(np.zeros(6), Stamp(k, 0.2 * k), 0.0))
        for k in range(2):
            t.s["sound"]._push(StreamItem((np.zeros((2, 9600), np.int16), 48000),
                                          Stamp(k, 0.2 * k + 0.2), 0.0))
            r.read(0.2)
        # stamped in chunk 0 but arriving after chunk 1 was read: too old for chunk 2
        t.s["image"]._push(StreamItem(img, Stamp(0, 0.1), 0.0))
        t.s["image"]._push(StreamItem(img, Stamp(1, 0.44), 0.0))
        t.s["sound"]._push(StreamItem((np.zeros((2, 9600), np.int16), 48000), Stamp(2, 0.6), 0.0))
        obs = r.read(0.2)
    finally:
        r.close()
    assert [f.t for f in obs.frames] == [0.44]
    assert all(isinstance(f, CameraFrame) for f in obs.frames)
