"""Golden twins of the selectors: eq. 3's division-free compare, one Selector, the
SelectorTree, and an exact fast path for the nearest hit."""

from typing import NamedTuple

import numpy as np

from ..spec import tree_shape

__all__ = ["Hit", "wide_mul", "narrow", "closer", "selector", "tree_shape", "tree_reduce",
           "nearest"]

class Hit(NamedTuple):
    """A hit record as it travels from a nano processor through the selector tree.

    Members
    -------
    valid : bool array
    a, b : int64 arrays, sign-normalised so that ``b > 0`` and ``a > 0`` where valid
    id : int64 array, triangle id (-1 where not valid)
    back : bool array, the ray met the slot normal from behind (original ``b > 0``)
    """
    valid: np.ndarray
    a: np.ndarray
    b: np.ndarray
    id: np.ndarray
    back: np.ndarray


_LOW = (1 << 31) - 1


def wide_mul(x, y):
    """Exact product of non-negative int64 arrays below 2^62, as limbs ``(hi, lo)``.

    The value is ``hi * 2^62 + lo`` with ``0 <= lo < 2^62`` (split into 31-bit halves).
    """
    x = np.asarray(x, np.int64)
    y = np.asarray(y, np.int64)
    xh, xl = x >> 31, x & _LOW
    yh, yl = y >> 31, y & _LOW
    p0 = xl * yl
    p1 = xh * yl + xl * yh
    p2 = xh * yh
    lo = p0 + ((p1 & _LOW) << 31)
    hi = p2 + (p1 >> 31) + (lo >> 62)
    return hi, lo & ((1 << 62) - 1)


def _bitlen(x):
    """Bit length of non-negative int64 values (vectorised)."""
    x = np.asarray(x, np.int64)
    n = np.zeros(x.shape, np.int64)
    for k in (32, 16, 8, 4, 2, 1):
        big = (x >> (n + k)) > 0
        n = n + k * big
    return n + (x > 0)


def narrow(a, b, bits):
    """Optional eq. 3 operand narrowing: shift ``a`` and ``b`` right together until the
    larger has at most ``bits`` significant bits. ``bits=None`` is exact (no change)."""
    if bits is None:
        return a, b
    sh = np.maximum(_bitlen(np.maximum(a, b)) - bits, 0)
    return a >> sh, b >> sh


def closer(a1, b1, id1, a2, b2, id2, compare_bits=None):
    """Eq. 3, division-free: is candidate 1 strictly nearer than candidate 2?

    Operands are sign-normalised (``b > 0``). ``t1 < t2  <=>  a1*b2 < a2*b1``; on an exact
    tie the lower triangle id is the nearer one, so overlaps resolve deterministically.
    """
    a1, b1 = narrow(a1, b1, compare_bits)
    a2, b2 = narrow(a2, b2, compare_bits)
    h1, l1 = wide_mul(a1, b2)
    h2, l2 = wide_mul(a2, b1)
    less = (h1 < h2) | ((h1 == h2) & (l1 < l2))
    tie = (h1 == h2) & (l1 == l2)
    return less | (tie & (id1 < id2))


def _pick(first, x, y):
    return Hit(*(np.where(first, fx, fy) for fx, fy in zip(x, y)))


def selector(x, y, compare_bits=None):
    """One Selector: keep the nearer of two hit records (invalid loses)."""
    first = x.valid & ~y.valid
    both = np.nonzero(x.valid & y.valid)   # eq. 3 only where both hold a hit (same result)
    if len(both[0]):
        first[both] = closer(x.a[both], x.b[both], x.id[both], y.a[both], y.b[both],
                             y.id[both], compare_bits)
    out = _pick(first, x, y)
    return out._replace(valid=x.valid | y.valid)


def tree_reduce(hits, compare_bits=None):
    """The SelectorTree over the last axis: adjacent pairs per stage, an odd last record
    passes through. Returns a :class:`Hit` with that axis removed."""
    h = hits
    while h.valid.shape[-1] > 1:
        n = h.valid.shape[-1]
        m = n // 2
        left = Hit(*(f[..., 0:2 * m:2] for f in h))
        right = Hit(*(f[..., 1:2 * m:2] for f in h))
        out = selector(left, right, compare_bits)
        if n % 2:
            out = Hit(*(np.concatenate([fo, f[..., n - 1:]], axis=-1) for fo, f in zip(out, h)))
        h = out
    return Hit(*(f[..., 0] for f in h))


#: Relative margin of :func:`nearest`'s float pre-selection; far above the float error of
#: ``t = a / b`` (at most about ``3 * 2**-53``: a, b and the quotient each rounded once).
NEAREST_MARGIN = 1e-12


def nearest(hits):
    """Exact nearest over the last axis without mirroring the tree (fast path).

    With exact eq. 3 the order (t, id) is total, so the tree's result does not depend on its
    shape: this equals :func:`tree_reduce` with ``compare_bits=None`` (tested).

    A float ``t = a / b`` picks the candidates; eq. 3 decides among them exactly. The bound:
    each float ``ft`` is within a relative ``e = 3 * 2**-53`` of the exact ``t`` (a, b and
    the quotient are each rounded once; all are positive), so for the exactly nearest hit
    ``h`` and the hit ``m`` with the least float, ``ft(h) <= t(h) (1 + e) <= t(m) (1 + e)
    <= ft(m) (1 + e) / (1 - e) < ft(m) (1 + NEAREST_MARGIN)``: ``h`` is always among the
    candidates, and the exact reduction over them runs as many rounds as the largest
    candidate set has members (no round limit).
    """
    valid = hits.valid
    r_idx, s_idx = np.nonzero(valid)
    out = Hit(valid.any(-1), np.zeros(valid.shape[0], np.int64),
              np.zeros(valid.shape[0], np.int64), np.full(valid.shape[0], -1, np.int64),
              np.zeros(valid.shape[0], bool))
    if len(r_idx) == 0:
        return out
    a = hits.a[r_idx, s_idx]
    b = hits.b[r_idx, s_idx]
    ids = hits.id[r_idx, s_idx]
    back = hits.back[r_idx, s_idx]
    t = a.astype(np.float64) / b.astype(np.float64)
    tmin = np.full(valid.shape[0], np.inf)
    np.minimum.at(tmin, r_idx, t)
    cand = np.flatnonzero(t <= tmin[r_idx] * (1 + NEAREST_MARGIN))
    cand = cand[np.argsort(r_idx[cand], kind="stable")]
    rc = r_idx[cand]
    first = np.ones(len(cand), bool)
    first[1:] = rc[1:] != rc[:-1]
    start = np.flatnonzero(first)
    rank = np.arange(len(cand)) - np.repeat(start, np.diff(np.append(start, len(cand))))
    win = np.full(valid.shape[0], -1, np.int64)
    win[rc[first]] = cand[first]
    for k in range(1, int(rank.max()) + 1):
        kth = cand[rank == k]
        w = win[r_idx[kth]]
        better = closer(a[kth], b[kth], ids[kth], a[w], b[w], ids[w])
        win[r_idx[kth[better]]] = kth[better]
    rows = np.flatnonzero(win >= 0)
    sel = win[rows]
    out.a[rows], out.b[rows], out.id[rows], out.back[rows] = a[sel], b[sel], ids[sel], back[sel]
    return out
