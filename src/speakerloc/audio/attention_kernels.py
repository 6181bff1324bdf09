"""The attention's compiled kernels (numba): one frame of a band group, and one frame of the map.

- :func:`group_frame`: gammatone (:func:`.gammatone._gammatone_cascade`) and ITD beams
  (:func:`.beams._rows_xcorr`, :func:`.beams._rows_finish`) of a group of at most
  :data:`~.gammatone.LANES` bands over one frame, time-major, in one call.
- :func:`map_frame`: the map step of all bands at once (Lanczos interpolation onto the front
  grid, the log-likelihood, the room's frame, the sliding-window sum in blocks, softmax and the
  band mean), with no allocation.
- :func:`exp_nonpos`, :func:`log_pos`: branch-free exp and log (~1 ulp) that vectorise, on
  bit casts (:func:`f64_bits`, :func:`bits_f64`).

Used by :class:`speakerloc.audio.attention.BayesianAzimuthMap`; the numbers equal the plain
numpy/scipy reference of ``tests/attention_reference.py`` to 1e-9.

Numba caches these compilations next to this file and invalidates them when this file changes,
not when :data:`.gammatone.LANES` (a compile-time constant here) does: the kernels that take
buffers sized by ``LANES`` check the sizes at run time, so a stale cache compiled for another
``LANES`` fails loudly instead of reading past a row.
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from .beams import _rows_finish, _rows_xcorr
from .gammatone import LANES, _gammatone_cascade


@intrinsic
def f64_bits(typingctx, x):
    """The IEEE-754 bits of a float64 as an int64 (a bit cast: vectorises)."""
    sig = types.int64(types.float64)

    def codegen(context, builder, signature, args):  # pragma: no cover - compile time
        return builder.bitcast(args[0], ir.IntType(64))

    return sig, codegen


@intrinsic
def bits_f64(typingctx, i):
    """The float64 whose IEEE-754 bits are the int64 ``i`` (a bit cast: vectorises)."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):  # pragma: no cover - compile time
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


_MAGIC = 6755399441055744.0  # 1.5 * 2**52: adding it rounds a double (|x| < 2**51) to an integer
_MAGIC_BITS = 0x4338000000000000
_LN2_HI = 6.93147180369123816490e-01  # fdlibm's split of ln 2 (the high part has trailing zeros)
_LN2_LO = 1.90821492927058770002e-10
_LOG2E = 1.44269504088896338700e00
_SQRT2 = 1.4142135623730951


@numba.njit(cache=True, inline="always")
def exp_nonpos(x):  # pragma: no cover - compiled
    """``exp(x)`` for ``x <= 0`` to ~1 ulp, branch-free so that a loop of it vectorises; below
    -708 it gives exp(-708) ~ 3e-308 instead of a subnormal or 0."""
    x = max(x, -708.0)
    t = x * _LOG2E + _MAGIC
    k = t - _MAGIC
    r = (x - k * _LN2_HI) - k * _LN2_LO  # |r| <= ln2 / 2
    p = 1.0 / 6227020800.0
    p = p * r + 1.0 / 479001600.0
    p = p * r + 1.0 / 39916800.0
    p = p * r + 1.0 / 3628800.0
    p = p * r + 1.0 / 362880.0
    p = p * r + 1.0 / 40320.0
    p = p * r + 1.0 / 5040.0
    p = p * r + 1.0 / 720.0
    p = p * r + 1.0 / 120.0
    p = p * r + 1.0 / 24.0
    p = p * r + 1.0 / 6.0
    p = p * r + 0.5
    p = p * r + 1.0
    p = p * r + 1.0
    return p * bits_f64((f64_bits(t) - _MAGIC_BITS + 1023) << 52)


@numba.njit(cache=True, inline="always")
def log_pos(v):  # pragma: no cover - compiled
    """``log(v)`` for normal positive finite ``v`` to ~1 ulp, branch-free (vectorises)."""
    bits = f64_bits(v)
    e = (bits >> 52) - 1023
    m = bits_f64((bits & 0x000FFFFFFFFFFFFF) | 0x3FF0000000000000)  # v = m 2^e, m in [1, 2)
    big = m > _SQRT2
    m = m * 0.5 if big else m
    e = e + 1 if big else e
    ef = bits_f64(e + _MAGIC_BITS) - _MAGIC  # e as a float (exact)
    f = m - 1.0
    s = f / (2.0 + f)  # log m = 2 atanh s
    z = s * s
    r = 1.0 / 23.0
    r = r * z + 1.0 / 21.0
    r = r * z + 1.0 / 19.0
    r = r * z + 1.0 / 17.0
    r = r * z + 1.0 / 15.0
    r = r * z + 1.0 / 13.0
    r = r * z + 1.0 / 11.0
    r = r * z + 1.0 / 9.0
    r = r * z + 1.0 / 7.0
    r = r * z + 1.0 / 5.0
    r = r * z + 1.0 / 3.0
    s2 = 2.0 * s
    return ef * _LN2_HI + (s2 * (z * r) + ef * _LN2_LO + s2)


@numba.njit(cache=True, fastmath={"contract"}, boundscheck=False, nogil=True, error_model="numpy")
def row_sum(x, nb):  # pragma: no cover - compiled
    """``sum(x[:nb])`` with 4 partial sums (independent chains)."""
    s0 = s1 = s2 = s3 = 0.0
    b = 0
    while b + 4 <= nb:
        s0 += x[b]
        s1 += x[b + 1]
        s2 += x[b + 2]
        s3 += x[b + 3]
        b += 4
    while b < nb:
        s0 += x[b]
        b += 1
    return (s0 + s1) + (s2 + s3)


@numba.njit(cache=True, fastmath={"contract"}, boundscheck=False, nogil=True, error_model="numpy")
def map_frame(power, tap0, taps, half_sharp, i0, frac, ring, prefix, slot, full, work,
               llf, post):  # pragma: no cover - compiled
    """One frame of the map, all bands at once (the SIMD lanes), no allocation.

    Per band: the beam power (``power`` (bands, lags)) onto the front grid (the sparse Lanczos
    taps: grid point ``g`` reads lags ``tap0[g] ..`` with weights ``taps[g]``), the
    log-likelihood ``half_sharp * log(power + floor)``, linear interpolation into the room's
    360 bins (``i0``, ``frac``) stored in ``ring[slot]``, the window's sum, softmax, and the mean
    over bands into ``post``; ``llf`` gets the front log-likelihood summed over bands. Arrays
    are (grid or bins, bands): every step runs along rows of bands.

    The window's sum is a sliding-window sum in blocks of ``W`` frames (the ring's length):
    ``prefix`` holds the sum of the current block's frames so far, and when a block is complete
    its slots are turned into suffix sums in place, so that the window ending at slot ``o`` is
    ``prefix + ring[o + 1]`` (``ring[o + 1]`` = the last block's frames ``o + 1 .. W - 1``, not
    yet overwritten): about 3 additions per bin and frame instead of ``W``. ``full``: a whole
    block came before this one. ``work``: scratch of at least ``(lags + 2 G + 362) * bands``.
    """
    nb, n_lags = power.shape
    n_g, n_t = taps.shape
    n_k = i0.size
    w_len = ring.shape[0]
    # scratch: power transposed (lags, nb), grid (G, nb), log-likelihood (G, nb), world (360,
    # nb), and two rows of nb
    o = 0
    pt = work[o : o + n_lags * nb]
    o += n_lags * nb
    pg = work[o : o + n_g * nb]
    o += n_g * nb
    ll = work[o : o + n_g * nb]
    o += n_g * nb
    ac = work[o : o + n_k * nb]
    o += n_k * nb
    mx = work[o : o + nb]
    o += nb
    tot = work[o : o + nb]
    for b in range(nb):
        for j in range(n_lags):
            pt[j * nb + b] = power[b, j]
    # Lanczos interpolation onto the front grid, and each band's maximum
    for b in range(nb):
        mx[b] = 0.0
    for g in range(n_g):
        j0 = tap0[g]
        row = pg[g * nb : (g + 1) * nb]
        src = pt[j0 * nb : (j0 + n_t) * nb]
        for b in range(nb):
            a = 0.0
            for j in range(n_t):
                a += src[j * nb + b] * taps[g, j]
            a = max(a, 0.0)
            row[b] = a
            mx[b] = max(mx[b], a)
    for b in range(nb):
        mx[b] = 1e-12 * mx[b] + 1e-300  # the floor: silence is flat, not -inf
    for g in range(n_g):
        src = pg[g * nb : (g + 1) * nb]
        row = ll[g * nb : (g + 1) * nb]
        for b in range(nb):
            row[b] = half_sharp * log_pos(src[b] + mx[b])
        llf[g] = row_sum(row, nb)
    # into the room's frame (mirrored to the back), the window's sum, each band's maximum
    rs_all = ring[slot]
    suffix = full and slot + 1 < w_len
    for b in range(nb):
        mx[b] = -np.inf
    for k in range(n_k):
        i = i0[k]
        f = frac[k]
        lo_row = ll[i * nb : (i + 1) * nb]
        hi_row = ll[(i + 1) * nb : (i + 2) * nb]
        rs = rs_all[k]
        pb = prefix[k]
        arow = ac[k * nb : (k + 1) * nb]
        for b in range(nb):
            rs[b] = lo_row[b] * (1.0 - f) + hi_row[b] * f
        if slot == 0:
            for b in range(nb):
                pb[b] = rs[b]
        else:
            for b in range(nb):
                pb[b] += rs[b]
        if suffix:
            sb = ring[slot + 1, k]
            for b in range(nb):
                v = pb[b] + sb[b]
                arow[b] = v
                mx[b] = max(mx[b], v)
        else:
            for b in range(nb):
                v = pb[b]
                arow[b] = v
                mx[b] = max(mx[b], v)
    # softmax per band, mean over bands
    for b in range(nb):
        tot[b] = 0.0
    for k in range(n_k):
        arow = ac[k * nb : (k + 1) * nb]
        for b in range(nb):
            v = exp_nonpos(arow[b] - mx[b])
            arow[b] = v
            tot[b] += v
    for k in range(n_k):
        arow = ac[k * nb : (k + 1) * nb]
        for b in range(nb):
            arow[b] = arow[b] / tot[b]
        post[k] = row_sum(arow, nb)
    s = 0.0
    for k in range(n_k):
        post[k] /= nb
        s += post[k]
    for k in range(n_k):
        post[k] /= s
    if slot == w_len - 1:  # a block of the window is complete: its suffix sums, in place
        for w in range(w_len - 2, 0, -1):
            cur = ring[w]
            nxt = ring[w + 1]
            for k in range(n_k):
                c = cur[k]
                d = nxt[k]
                for b in range(nb):
                    c[b] += d[b]


@numba.njit(cache=True, boundscheck=False, nogil=True, error_model="numpy")
def group_frame(x, gain, q, p1, p2, state, lo, nb, ext, rows, half, k_lo, k_hi,
                 power, energy):  # pragma: no cover - compiled
    """Gammatone and beams of bands ``lo .. lo + nb`` over one frame ``x`` (2, n) in one call:
    filter into the time-major buffer ``ext`` (flat (2 * rows * LANES,), the first ``2 half``
    rows of each ear the history), correlate, then the energies, the power (``power``
    (nb, 2 half + 1), ``energy`` (nb,)) and the history for the next frame."""
    n = x.shape[1]
    m = 2 * half
    W = LANES
    lx = ext[: rows * W]
    rx = ext[rows * W :]
    _gammatone_cascade(x, 0, n, gain, q, p1, p2, state, lo, nb, ext, rows, m)
    acc = np.zeros((m + 1) * W)
    _rows_xcorr(lx, rx, nb, half, 0, n, k_lo, k_hi, acc)
    _rows_finish(lx, rx, nb, n, half, k_lo, k_hi, acc, power, energy)
    for c in range(2):
        e = ext[c * rows * W : (c + 1) * rows * W]
        for i in range(m * W):
            e[i] = e[n * W + i]
