import numpy as np
import pytest

from speakerloc.errors import InputError
from speakerloc.vision.grid import centre_cells, face_grid


def test_centred_face_marks_centre_cells():
    m = face_grid([[140, 100, 40, 40]], image_size=(320, 240), grid=(8, 6))
    rs, cs = centre_cells((8, 6))
    assert m[rs, cs].all() and m.sum() == 4


def test_face_in_corner_and_outside():
    m = face_grid([[0, 0, 20, 20], [400, 10, 30, 30]], image_size=(320, 240))
    assert m[0, 0] == 1 and m.sum() == 1
    assert face_grid(np.zeros((0, 4)), image_size=(320, 240)).sum() == 0


def test_grid_errors():
    with pytest.raises(InputError, match="NaN"):
        face_grid([[np.nan, 0, 1, 1]], image_size=(320, 240))
    with pytest.raises(InputError, match="positive"):
        face_grid([], image_size=(0, 240))
