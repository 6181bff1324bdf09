"""The paper's face grid M: the image divided into w×h cells, a cell is 1 where a face is."""

from __future__ import annotations

import numpy as np

from ..errors import InputError

#: Default grid (columns, rows).
GRID = (8, 6)


def face_grid(boxes, *, image_size: tuple[int, int], grid: tuple[int, int] = GRID) -> np.ndarray:
    """Mark the grid cells covered by face boxes.

    Parameters
    ----------
    boxes : array_like, shape (faces, 4)
        ``(x, y, w, h)`` in pixels, origin top-left. May be empty.
    image_size : (width, height)
        Image size in pixels.
    grid : (columns, rows)
        Grid size.

    Returns
    -------
    ndarray, shape (rows, columns), uint8
        1 where a face box overlaps the cell by at least a quarter of the cell or contains the
        cell holding the box centre, else 0.
    """
    width, height = image_size
    cols, rows = grid
    if width <= 0 or height <= 0 or cols <= 0 or rows <= 0:
        raise InputError(f"image_size {image_size} and grid {grid} must be positive")
    m = np.zeros((rows, cols), dtype=np.uint8)
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if not np.all(np.isfinite(b)):
        raise InputError("face boxes contain NaN or inf")
    cw, ch = width / cols, height / rows
    for x, y, w, h in b:
        x0, x1 = np.clip([x, x + w], 0, width)
        y0, y1 = np.clip([y, y + h], 0, height)
        if x1 <= x0 or y1 <= y0:
            continue
        for r in range(rows):
            oy = max(0.0, min(y1, (r + 1) * ch) - max(y0, r * ch))
            for c in range(cols):
                ox = max(0.0, min(x1, (c + 1) * cw) - max(x0, c * cw))
                if ox * oy >= 0.25 * cw * ch:
                    m[r, c] = 1
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        m[min(int(cy // ch), rows - 1), min(int(cx // cw), cols - 1)] = 1
    return m


def centre_cells(grid: tuple[int, int] = GRID) -> tuple[slice, slice]:
    """Row and column slices of the grid's central cells (2×2 for even sizes, 1×1 for odd)."""
    cols, rows = grid
    rs = slice((rows - 1) // 2, rows // 2 + 1)
    cs = slice((cols - 1) // 2, cols // 2 + 1)
    return rs, cs
