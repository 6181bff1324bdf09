"""The pinhole camera: boxes, face grid cells, field of view, real mouth areas per frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from speakerloc.config import CameraConfig
from speakerloc.errors import InputError
from speakerloc.robot.sim import SimRobot
from speakerloc.vision.grid import centre_cells
from speakerloc.vision.tracks import cached_face_tracks
from speakerloc.vision.video import read_audio
from speakerloc.world.camera import Camera
from speakerloc.world.scene import EDGE_S, Person, Room, Scene, Turn
from speakerloc.world.voices import available_clips, load_talker, voiced_span

GRID = [p for p in available_clips() if p.parent.name == "grid"]


def direction_of_pixel(u, v, cfg=CameraConfig()):
    """Ego (azimuth, elevation) in degrees that the field of view puts at pixel (u, v).

    Derived from the FOV alone (not from Camera): the ray through the pixel is
    (1, Y, Z) with Y = (W/2 - u)/(W/2) tan(hfov/2), Z = (H/2 - v)/(H/2) tan(vfov/2).
    """
    y = (cfg.width / 2 - u) / (cfg.width / 2) * math.tan(math.radians(cfg.hfov_deg / 2))
    z = (cfg.height / 2 - v) / (cfg.height / 2) * math.tan(math.radians(cfg.vfov_deg / 2))
    return math.degrees(math.atan2(y, 1.0)), math.degrees(math.atan2(z, math.hypot(1.0, y)))


@pytest.mark.parametrize("col, row", [(1, 3), (6, 2), (0, 0), (7, 5), (4, 1)])
def test_face_at_known_direction_lands_in_its_grid_cell(col, row):
    cam = Camera()
    u, v = (col + 0.5) * 40.0, (row + 0.5) * 40.0  # centre of the cell in the 8x6 grid of 320x240
    az, el = direction_of_pixel(u, v)
    # the ego direction of a face seen from the head centre at 3 m: the box centre is the cell centre
    box = cam.project_face(az, el, 3.0)
    assert box is not None
    cx, cy = box[0] + box[2] / 2, box[1] + box[3] / 2
    assert cx == pytest.approx(u, abs=0.6) and cy == pytest.approx(v, abs=0.6)
    from speakerloc.robot.base import CameraFrame, Face

    m = cam.grid(CameraFrame(0.0, (Face(0, box, 0.1),)))
    assert m[row, col] == 1


def test_face_ahead_fills_the_centre_cells_and_has_its_physical_size():
    cam = Camera()
    box = cam.project_face(0.0, 0.0, 1.0)  # at 1 m a face covers a quarter of each centre cell
    fx, fy = 160 / math.tan(math.radians(35.5)), 120 / math.tan(math.radians(28.0))
    assert box[2] == pytest.approx(fx * 0.16) and box[3] == pytest.approx(fy * 0.22)
    far = cam.project_face(0.0, 0.0, 3.0)
    assert far[2] == pytest.approx(box[2] / 3) and far[3] == pytest.approx(box[3] / 3)
    from speakerloc.robot.base import CameraFrame, Face

    m = cam.grid(CameraFrame(0.0, (Face(0, box, 0.1),)))
    rs, cs = centre_cells()
    assert m[rs, cs].all()


def test_left_is_left_in_the_image():
    cam = Camera()
    left, right = cam.project_face(20.0, 0.0, 2.0), cam.project_face(-20.0, 0.0, 2.0)
    assert left[0] < 160 < right[0]
    up = cam.project_face(0.0, 15.0, 2.0)
    assert up[1] + up[3] / 2 < 120


@pytest.mark.parametrize("az, el", [(36.5, 0.0), (-37.0, 0.0), (0.0, 29.0), (0.0, -29.0), (180.0, 0.0), (95.0, 0.0)])
def test_face_outside_the_field_of_view_yields_nothing(az, el):
    assert Camera().project_face(az, el, 2.0) is None


def test_turning_the_head_brings_a_face_into_view():
    tal = load_talker(GRID[0])
    sc = Scene(Room(), (2.4, 2.5, 1.2), (Person("p", 50.0, 0.0, 1.5, tal),), (Turn(0, 0.2, 1.8, 0.0),), 6.0)
    sim = SimRobot(sc, render_audio=False)
    obs = sim.read(0.2)
    assert all(len(f.faces) == 0 for f in obs.frames)
    sim.move(40.0, 0.0)
    seen = []
    for _ in range(10):
        o = sim.read(0.2)
        seen += [(f.t, len(f.faces)) for f in o.frames]
    first = next(t for t, n in seen if n)
    # visible once the ego azimuth is inside the half-FOV 35.5 deg: pan >= 14.5 deg at 30 deg/s
    assert first == pytest.approx(0.2 + 14.5 / 30.0, abs=0.05)


def test_mouth_areas_are_the_real_track_at_the_right_clip_time():
    clip = GRID[1]
    tal = load_talker(clip)
    sc = Scene(Room(), (2.4, 2.5, 1.2), (Person("p", 10.0, 0.0, 1.5, tal),), (Turn(0, 0.5, 2.5, 0.0),), 4.0)
    sim = SimRobot(sc, render_audio=False)
    frames = [f for _ in range(16) for f in sim.read(0.25).frames]
    assert len(frames) == 100 and np.allclose(np.diff([f.t for f in frames]), 0.04)
    t = np.array([f.t for f in frames])
    area = np.array([f.faces[0].mouth_area for f in frames])
    during = (t >= 0.5) & (t < 2.5)
    # independent check: the clip's raw face track at clip time = voiced-stretch start + (t - turn start)
    y, sr, t0 = read_audio(clip, sr=48_000)
    start, _ = voiced_span(y.mean(axis=0), sr)
    clip_t = t0 + start / sr + (t[during] - 0.5)
    raw = cached_face_tracks(clip)
    tr = max(raw.tracks, key=lambda x: np.isfinite(x.mouth_area).sum())
    k = np.argmin(np.abs(np.asarray(tr.t)[None, :] - clip_t[:, None]), axis=1)
    expected = tr.mouth_area[k]
    same = np.isclose(area[during], expected, equal_nan=True)
    assert same.mean() > 0.95
    assert np.std(area[during]) > 0  # a real, moving mouth
    # silent stretches show the listener track: the clip's real quiet frames (or a blend of two
    # of them), smaller than while talking; next to the turn the face settles into it over EDGE_S
    silent = ~during
    away = silent & (np.minimum(np.abs(t - 0.5), np.abs(t - 2.5)) > EDGE_S + 1e-9)
    assert np.allclose(area[away], tal.idle_at(t[away]))
    lo, hi = np.nanmin(tal.idle_area), np.nanmax(tal.idle_area)
    assert np.all((area[away] >= lo - 1e-9) & (area[away] <= hi + 1e-9))
    assert np.nanmean(area[silent]) < np.nanmean(area[during])


def test_frames_carry_the_real_landmarks_scaled_to_the_face():
    from speakerloc.vision.mouth import mouth_area

    tal = load_talker(GRID[2])
    sc = Scene(Room(), (2.4, 2.5, 1.2), (Person("p", -15.0, 3.0, 1.2, tal),), (Turn(0, 0.3, 2.0, 0.0),), 3.0)
    sim = SimRobot(sc, render_audio=False)
    faces = [f.faces[0] for _ in range(10) for f in sim.read(0.25).frames]
    ok = [f for f in faces if np.isfinite(f.mouth_area)]
    assert len(ok) > 0.8 * len(faces)
    # the perception's own mouth measure on the simulated landmarks gives the frame's mouth area
    got = np.array([float(mouth_area(f.landmarks)) for f in ok])
    want = np.array([f.mouth_area for f in ok])
    assert np.allclose(got, want, rtol=1e-4)
    for f in ok:  # and the landmarks sit on the face box
        x, y, w, h = f.box
        cx, cy = np.nanmean(f.landmarks, axis=0)
        assert x <= cx <= x + w and y <= cy <= y + h


def test_bad_camera_configs_are_refused():
    with pytest.raises(InputError, match="field of view"):
        Camera(CameraConfig(hfov_deg=190.0))
    with pytest.raises(InputError, match="image size"):
        Camera(CameraConfig(width=0))
    with pytest.raises(InputError, match="frames/s"):
        Camera(CameraConfig(fps=0.0))
    with pytest.raises(InputError, match="CameraConfig"):
        Camera("320x240")
