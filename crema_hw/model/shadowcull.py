"""The shadow pass's cull, per tile, for the frame's light: golden twin of the ray units'
hit-point dividers and of :class:`~crema_hw.gateware.shadowcull.ShadowCull`.

A shadow ray leaves the light ``L`` towards the hit point ``X = L + Ds / b``
(:func:`crema_hw.model.shadow_directions`). Whatever shadows ``X`` is met on the segment
from ``L`` to ``X``, inside its own triangle, so inside its cluster's box ``C``. Each ray
unit bounds its hit point by one restoring division a component (:func:`hit_offsets`):
``X - L`` lies in the integer box ``[lo, lo + 1]``. A tile's hit points lie in the union
``H`` of its rays' boxes (:func:`tile_offsets`), and its shadow segments in the convex hull
of ``L`` and ``H``; a cluster whose box misses that hull shadows no point of the tile
(:func:`hull_keeps`), so the tile's shadow pass leaves it out and no lit flag changes.
"""

import numpy as np

__all__ = ["hit_offsets", "tile_offsets", "hull_conditions", "hull_keeps",
           "tile_shadow_masks"]


def hit_offsets(ds, b_hit, valid, bits):
    """Each ray's hit point box relative to the light: ``lo`` (R, 3) int64 with
    ``X - L`` in ``[lo, lo + 1]`` on every axis.

    The unit divides ``|Ds_c|`` by ``b`` bit by bit from the top (restoring division,
    ``bits`` quotient bits: ``q = min(|Ds_c| // b, 2**bits - 1)``, exact when ``bits``
    covers every ``|X_c - L_c|``, :attr:`ShadowWidths.offset`), then ``lo = q`` for
    ``Ds_c >= 0`` and ``-q - 1`` below. Rows of zeros where ``valid`` is False."""
    ds = np.asarray(ds)
    valid = np.asarray(valid, bool)
    b = np.where(valid, np.asarray(b_hit, np.int64), 1).astype(object)[:, None]
    mag = np.abs(ds.astype(object))
    q = np.minimum(mag // b, (1 << bits) - 1)
    lo = np.where(ds.astype(object) < 0, -q - 1, q)
    return np.where(valid[:, None], lo, 0).astype(np.int64)


def tile_offsets(lo, valid, units):
    """The box of a tile's hit points relative to the light: ``(h_lo, h_hi, hit)``, the
    componentwise minimum of its hit rays' ``lo`` and maximum of their ``lo + 1``
    ((tiles, 3) int64, zeros without a hit) and whether any of its rays hit ((tiles,)
    bool). Rays in stream order, whole tiles of ``units``."""
    lo = np.asarray(lo, np.int64).reshape(-1, units, 3)
    valid = np.asarray(valid, bool).reshape(-1, units)
    big = np.int64(1) << 62
    h_lo = np.where(valid[..., None], lo, big).min(axis=1)
    h_hi = np.where(valid[..., None], lo + 1, -big).max(axis=1)
    hit = valid.any(axis=1)
    return (np.where(hit[:, None], h_lo, 0), np.where(hit[:, None], h_hi, 0), hit)


def hull_conditions(h_lo, h_hi, c_lo, c_hi):
    """The six conditions ``k s <= m`` on ``s`` in ``[0, 1]`` under which the hull's slice
    ``s H`` (coordinates relative to the light) meets the box ``[c_lo, c_hi]``: on axis
    ``a``, ``s h_lo_a <= c_hi_a`` (condition ``a``) and ``-s h_hi_a <= -c_lo_a``
    (condition ``a + 3``). Broadcasts; returns ``(k, m)`` with a last axis of six."""
    k = np.concatenate(np.broadcast_arrays(np.asarray(h_lo), -np.asarray(h_hi)), axis=-1)
    m = np.concatenate(np.broadcast_arrays(np.asarray(c_hi), -np.asarray(c_lo)), axis=-1)
    k, m = np.broadcast_arrays(k, m)
    return k, m


def hull_keeps(k, m):
    """Whether the conditions ``k s <= m`` (last axis) have a common solution ``s`` in
    ``[0, 1]``, in exact integers: every condition with ``k = 0`` holds (``m >= 0``),
    every upper bound (``k > 0``) is at least 0 (``m >= 0``), every lower bound
    (``k < 0``) at most 1 (``m >= k``), and every lower bound ``m_i / k_i`` at most every
    upper bound ``m_j / k_j``: ``m_i k_j >= m_j k_i``. The operands are coordinate
    differences (at most 18 bits at 16-bit coordinates), so the products fit int64."""
    k = np.asarray(k, np.int64)
    m = np.asarray(m, np.int64)
    ok = (m >= np.minimum(k, 0)).all(axis=-1)
    ki, mi = k[..., :, None], m[..., :, None]
    kj, mj = k[..., None, :], m[..., None, :]
    pair = (ki < 0) & (kj > 0)
    ok &= (~pair | (mi * kj >= mj * ki)).all(axis=(-2, -1))
    return ok


def tile_shadow_masks(boxes, light, h_lo, h_hi, hit):
    """The clusters each tile's shadow pass streams: bool (tiles, clusters), those used
    clusters whose box ``boxes = (lo, hi, used)``
    (:func:`crema_hw.scene.cull.cluster_boxes`) meets the hull of the light and the tile's
    hit box (:func:`tile_offsets`); none for a tile without a hit."""
    c_lo, c_hi, used = boxes
    light = np.asarray(light, np.int64)
    rel_lo = np.asarray(c_lo, np.int64) - light
    rel_hi = np.asarray(c_hi, np.int64) - light
    h_lo = np.asarray(h_lo, np.int64)
    h_hi = np.asarray(h_hi, np.int64)
    out = np.zeros((len(h_lo), len(rel_lo)), bool)
    step = 256
    for t0 in range(0, len(h_lo), step):
        k, m = hull_conditions(h_lo[t0:t0 + step, None], h_hi[t0:t0 + step, None],
                               rel_lo[None], rel_hi[None])
        out[t0:t0 + step] = hull_keeps(k, m)
    return out & np.asarray(used, bool)[None] & np.asarray(hit, bool)[:, None]
