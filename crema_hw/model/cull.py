"""Golden twin of the per-frame cull (:class:`crema_hw.gateware.CullUnit`): which
clusters each tile streams, for the current eye, in exact integers.

Per frame, for each cluster (its bounding box over its used slots,
:func:`crema_hw.scene.cull.cluster_boxes`) and each family of side planes
(:class:`crema_hw.scene.tiles.CullPlanes`, ``n(k) = a + k b``) and side ``s``, the
plane indices ``k`` whose plane has the whole box strictly outside:
``s n(k) . (X - P) < 0`` for the eight corners ``X``. With ``alpha = s a . (X - P)`` and
``beta = s b . (X - P)`` each corner is one linear condition ``alpha + k beta < 0`` on
``k``, so the indices form an interval (:func:`exclusion_intervals`; one division per
corner and side, done by the chip's divider as :func:`largest_below`). A tile row (column)
keeps the cluster unless the plane on one of its sides lies in that side's interval
(:func:`line_masks`), and a tile keeps it when its row and its column both do
(:func:`frame_masks`).

Why no pixel changes: a hit ``H = P + t D`` (``t > 0``) of a ray of the tile lies in
the convex hull of the box's corners, so ``s n . (H - P) < 0``; but the tile's rays have
``s n . D >= 0`` (verified when the planes were made), so ``s n . (H - P) = t s n . D >= 0``.
A cluster left out holds nothing the tile's rays can hit, and eq. 3's nearest hit (a total
order) over the rest is the same (tested against the unculled trace).
"""

import numpy as np

from ..scene.tiles import index_range

__all__ = ["largest_below", "box_terms", "exclusion_intervals", "line_masks", "frame_masks",
           "index_range"]


def largest_below(r, beta, bits):
    """The divider: the largest ``q`` in ``0 .. 2**bits - 1`` with ``q * beta < r``
    (``beta >= 0``), or -1 when there is none (``r <= 0``). The chip finds it bit by bit,
    from the top, with shifts and subtractions (restoring division)."""
    if r <= 0:
        return -1
    if beta == 0:
        return (1 << bits) - 1
    return min((1 << bits) - 1, (r - 1) // beta)


def box_terms(lo, hi, eye, a, b):
    """``(alpha, beta)`` before the side's sign: ``a . (X - P)`` and ``b . (X - P)`` at the
    eight corners ``X`` of the box ``[lo, hi]`` (corner ``i`` takes ``hi`` on axis ``c``
    where bit ``c`` of ``i`` is set), Python integers."""
    out = []
    for i in range(8):
        x = [int(hi[c] if (i >> c) & 1 else lo[c]) - int(eye[c]) for c in range(3)]
        out.append((sum(int(a[c]) * x[c] for c in range(3)),
                    sum(int(b[c]) * x[c] for c in range(3))))
    return out


def _interval(terms, sign, bits):
    k_lo, k_hi = index_range(bits)
    lo, hi = k_lo, k_hi
    for a, b in terms:
        alpha, beta = sign * a, sign * b
        if beta >= 0:           # alpha + k beta < 0  <=>  k <= k_lo + q
            q = largest_below(-alpha - k_lo * beta, beta, bits)
            hi = min(hi, k_lo + q)
        else:                   # <=>  k >= k_hi - q
            q = largest_below(k_hi * -beta - alpha, -beta, bits)
            lo = max(lo, k_hi - q)
    return lo, hi


def exclusion_intervals(boxes, eye, planes):
    """Per cluster, family and side, the inclusive interval ``[lo, hi]`` of plane indices
    whose plane has the cluster's box strictly outside (``lo > hi``: none): int array
    (clusters, 2, 2, 2). ``boxes`` is ``(lo, hi, used)`` of
    :func:`~crema_hw.scene.cull.cluster_boxes`; a family without a margin excludes
    nothing."""
    lo_b, hi_b, used = boxes
    bits = planes.index_bits
    k_lo, k_hi = index_range(bits)
    out = np.zeros((len(lo_b), 2, 2, 2), np.int64)
    out[..., 0], out[..., 1] = k_hi, k_lo           # empty
    for f in (0, 1):
        a, b, sign, margin, _, _ = planes.family(f)
        if margin is None:
            continue
        for c in range(len(lo_b)):
            terms = box_terms(lo_b[c], hi_b[c], eye, a, b)
            for side, s in ((0, sign), (1, -sign)):
                out[c, f, side] = _interval(terms, s, bits)
    return out


def line_masks(intervals, used, planes):
    """``(rows, cols)``: bool (tile rows, clusters) and (tile columns, clusters), True
    where the tile row (column) keeps the cluster: no plane of its sides lies in that
    side's interval, and the cluster holds a used slot."""
    out = []
    for f in (0, 1):
        _, _, _, _, _, lines = planes.family(f)
        keep = np.ones((lines, len(used)), bool) & np.asarray(used, bool)[None]
        for side in (0, 1):
            k = np.array([planes.plane_index(f, side, n) for n in range(lines)])[:, None]
            iv = intervals[None, :, f, side]
            keep &= ~((iv[..., 0] <= k) & (k <= iv[..., 1]))
        out.append(keep)
    return tuple(out)


def frame_masks(boxes, eye, planes):
    """Which clusters each tile streams for the eye: bool (tiles, clusters), tile ``t``
    at tile row ``t // tile_cols`` and column ``t % tile_cols`` (the ray generator's
    order, :func:`crema_hw.scene.tiles.tile_pixels`)."""
    rows, cols = line_masks(exclusion_intervals(boxes, eye, planes), boxes[2], planes)
    return (rows[:, None, :] & cols[None, :, :]).reshape(-1, rows.shape[1])
