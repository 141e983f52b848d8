"""Golden twins of exact hard shadows from a point light: the shadow-ray direction, the
any-hit test against the light's own per-frame setup, and the lit flag of every pixel.

The light ``L`` is the shared origin of a second per-frame setup, exactly as the eye ``P``
is of the first (:func:`crema_hw.model.frame_setup` with ``L`` in place of ``P``): edge
terms ``(X - L) x (Y - L)`` and numerators ``a' = E_AB . (C - L)`` once per slot per frame.

A primary hit ``(a, b)`` with ``b > 0`` (sign-normalised) lies at ``X = P + (a/b) D``. Its
shadow ray starts at ``L`` with the integer direction

    ``Ds = b (P - L) + a D = b (X - L)``,

a positive multiple of ``X - L``: no division, and the same set of triangles as the ray
from ``L`` through ``X``. Along it, ``X`` sits at the parameter ``1/b``. A triangle hit by
the shadow ray at ``t' = a'/b'`` (sign-normalised, ``b' > 0``) lies strictly between the
light and ``X`` exactly when

    ``0 < a'``  and  ``a' b < b'``     (eq. 3's division-free compare against ``1/b``).

The receiving triangle, and any neighbour through ``X`` (a shared edge or vertex), is hit
at exactly ``t' = 1/b``, where ``a' b = b'``: the strict compare rejects it with no
epsilon, so there is no acne. The edge volumes' zeros count as inside (the hit rule of
:func:`crema_hw.model.hit_flags`), so a ray through an edge shared by two occluding
triangles is stopped by both: no light leaks through a closed occluder. A triangle whose
plane holds ``L`` has ``a' = 0`` and never shadows (its plane meets every shadow ray at
the light itself or not at all); a hit point exactly at the light has ``Ds = 0``, which
meets nothing, and is lit.

A shadow ray needs any hit, not the nearest: the result per pixel is one bit.
"""

import numpy as np

from .nano import frame_setup
from .select import wide_mul

__all__ = ["shadow_directions", "occluded_by", "trace_shadows", "lit_flags", "WIDE_BITS",
           "edge_volumes_exact", "shadow_edge_volumes"]


def shadow_directions(hit, d, eye, light):
    """``Ds = b (P - L) + a D`` for every valid hit (sign-normalised ``a, b``); rows of
    zeros where the primary ray missed. ``d`` (R, 3) the primary directions; (R, 3) int64,
    or Python integers (object dtype) where a component passes 62 bits (16-bit scenes).
    """
    pl = np.asarray(eye, np.int64) - np.asarray(light, np.int64)
    a = np.where(hit.valid, hit.a, 0).astype(object)[:, None]
    b = np.where(hit.valid, hit.b, 0).astype(object)[:, None]
    ds = b * pl.astype(object)[None, :] + a * np.asarray(d, np.int64).astype(object)
    return ds.astype(np.int64) if int(np.abs(ds).max(initial=0)) < (1 << 62) else ds


# Shadow-ray values reach past 64 bits (an edge volume ``Ds . E`` is about five
# coordinate widths plus a direction width): the fast path keeps them exactly as two
# int64 limbs, ``value = hi * 2^31 + lo`` with ``0 <= lo < 2^31`` (so ``value < 0``
# exactly when ``hi < 0``), which holds every value below 2^92 while ``|Ds| < 2^62`` and
# ``|E| < 2^31``; past that (16-bit scenes) the model takes Python integers, slower and
# exact at any width (:func:`shadow_edge_volumes` chooses).
_SHIFT = 31
_MASK = (1 << _SHIFT) - 1

#: Widest signed value the model's two-limb shadow arithmetic holds.
WIDE_BITS = 92


def _wide_mul(x, y):
    """``x * y`` as limbs, for ``|x| < 2^62`` and ``|y| < 2^31`` (int64 arrays)."""
    xh, xl = x >> _SHIFT, x & _MASK
    low = xl * y
    return xh * y + (low >> _SHIFT), low & _MASK


def _wide_add(p, q):
    lo = p[1] + q[1]
    return p[0] + q[0] + (lo >> _SHIFT), lo & _MASK


def _wide_neg(p):
    hi, lo = p
    return np.where(lo == 0, -hi, -hi - 1), np.where(lo == 0, 0, (1 << _SHIFT) - lo)


def _wide_edge_volumes(e, ds):
    """Eq. 1 for shadow rays, ``s = Ds . E`` as limbs ``(hi, lo)`` of shape (R, S, 5)."""
    ds = np.asarray(ds, np.int64)[:, None, None, :]
    e = np.asarray(e, np.int64)[None]
    terms = [_wide_mul(ds[..., c], e[..., c]) for c in range(3)]
    return _wide_add(_wide_add(terms[0], terms[1]), terms[2])


def _less_product(x, y, z):
    """``x * y < z`` exactly: ``x, y`` non-negative int64 below 2^62, ``z`` limbs."""
    hi, lo = wide_mul(x, y)                       # base 2^62
    zh, zl = z
    z_hi = zh >> _SHIFT                           # z in base 2^62 (z >= 0 here)
    z_lo = ((zh & _MASK) << _SHIFT) | zl
    return (hi < z_hi) | ((hi == z_hi) & (lo < z_lo))


def _limbs_hold(e, ds):
    """Whether the two-limb arithmetic holds ``Ds . E``: ``|Ds| < 2^62``, ``|E| < 2^31``."""
    ds = np.asarray(ds)
    return (ds.dtype != object and int(np.abs(ds).max(initial=0)) < (1 << 62)
            and int(np.abs(np.asarray(e)).max(initial=0)) < (1 << _SHIFT))


def edge_volumes_exact(e, ds):
    """Eq. 1 for shadow rays in Python integers (object dtype), any width: (R, S, 5)."""
    ds = np.asarray(ds).astype(object)[:, None, None, :]
    e = np.asarray(e).astype(object)[None]
    return ds[..., 0] * e[..., 0] + ds[..., 1] * e[..., 1] + ds[..., 2] * e[..., 2]


def shadow_edge_volumes(e, ds):
    """Eq. 1 for shadow rays: limbs where they hold the values (the fast path), else
    Python integers; either form goes to :func:`occluded_by`."""
    return _wide_edge_volumes(e, ds) if _limbs_hold(e, ds) else edge_volumes_exact(e, ds)


def _limb_sign(v):
    return np.where(v[0] < 0, -1, np.where((v[0] == 0) & (v[1] == 0), 0, 1))


def _limb_closer(a_abs, b_hit, b, sb, inside):
    """Sign-normalised ``|a'| b < |b'|`` for ``b'`` in limbs (the fast path)."""
    bn = tuple(np.where(sb < 0, n, p) for n, p in zip(_wide_neg(b), b))
    return _less_product(np.where(inside, a_abs, 0),
                         np.where(inside, np.broadcast_to(b_hit, inside.shape), 0), bn)


def _exact_sign(v):
    return (v > 0).astype(np.int64) - (v < 0).astype(np.int64)


def _exact_closer(a_abs, b_hit, b, sb, inside):
    """Sign-normalised ``|a'| b < |b'|`` in Python integers (any width)."""
    return (a_abs.astype(object) * b_hit.astype(object)) < (b * sb)


#: The two number representations :func:`occluded_by` works in: int64 limbs, and Python
#: integers. Each gives the part ``k`` of the edge volumes, a sum, a negation, a sign and
#: the strict compare against the hit point; the hit rule is written once, over them.
_LIMBS = dict(part=lambda s, k: (s[0][..., k], s[1][..., k]), add=_wide_add, neg=_wide_neg,
              sign=_limb_sign, closer=_limb_closer)
_EXACT = dict(part=lambda s, k: s[..., k], add=lambda p, q: p + q, neg=lambda p: -p,
              sign=_exact_sign, closer=_exact_closer)


def occluded_by(s, a, b_hit, ids):
    """Which slots hold a triangle strictly between the light and each hit point.

    ``s`` the shadow rays' edge volumes (eq. 1 against the light's edge terms), (R, S, 5)
    int64, limbs ``(hi, lo)`` from the model's two-limb arithmetic, or Python integers
    (object dtype, :func:`edge_volumes_exact`); ``a`` (S, 2) the light's numerators;
    ``b_hit`` (R,) the primary denominators (> 0 for a hit; 0 where the primary ray
    missed, which then tests nothing); ``ids`` (S, 2). Returns bool (R, S): some triangle
    of the slot has ``0 < a'/b' < 1/b``.
    """
    if not isinstance(s, tuple) and np.asarray(s).dtype == object:
        ar, s = _EXACT, np.asarray(s)
    else:
        ar = _LIMBS
        if not isinstance(s, tuple):
            s = np.asarray(s, np.int64)
            s = (s >> _SHIFT, s & _MASK)
    sk = [ar["part"](s, k) for k in range(5)]
    add = ar["add"]
    # eq. 2's denominators as sums of edge volumes (the model's :func:`denominators`)
    b1 = add(add(sk[0], sk[1]), sk[2])
    b2 = add(add(sk[3], ar["neg"](sk[1])), sk[4])
    a = np.asarray(a, np.int64)
    ids = np.asarray(ids, np.int64)
    bh = np.asarray(b_hit, np.int64)[:, None]
    sg = [ar["sign"](v) for v in sk]
    out = None
    for k, (b, edges) in enumerate(((b1, (sg[0], sg[1], sg[2])),
                                    (b2, (-sg[1], sg[3], sg[4])))):
        sb = ar["sign"](b)
        ak = a[None, :, k]
        inside = ((edges[0] * sb >= 0) & (edges[1] * sb >= 0) & (edges[2] * sb >= 0)
                  & (sb != 0) & (np.sign(ak) == sb) & (ids[None, :, k] >= 0))
        # sign normalisation: |a'| and |b'|, then a' b < b' (X sits at 1/b)
        hit = inside & ar["closer"](np.abs(ak), bh, b, sb, inside) & (bh > 0)
        out = hit if out is None else out | hit
    return out


def trace_shadows(slots, ids, light, ds, b_hit, *, chunk=None):
    """Any-hit of every shadow ray: bool (R,), True = the hit point is in shadow.

    ``ds`` (R, 3) from :func:`shadow_directions`, ``b_hit`` (R,) the primary denominators
    (0 for a miss). The light's setup is :func:`frame_setup` with ``L`` as the origin."""
    e, a = frame_setup(slots, light)
    ids = np.asarray(ids, np.int64)
    ds = np.asarray(ds)
    b_hit = np.asarray(b_hit, np.int64)
    n_slots = max(1, e.shape[0])
    chunk = chunk or max(64, (1 << 20) // n_slots)
    out = np.zeros(len(ds), bool)
    for start in range(0, len(ds), chunk):
        sl = slice(start, start + chunk)
        s = shadow_edge_volumes(e, ds[sl])
        out[sl] = occluded_by(s, a, b_hit[sl], ids).any(axis=-1)
    return out


def lit_flags(qscene, hit, d):
    """Per ray: the primary ray hit and its hit point is not in shadow (all hits are lit
    when the scene casts no shadows)."""
    if not getattr(qscene, "shadows", False):
        return np.asarray(hit.valid, bool).copy()
    ds = shadow_directions(hit, d, qscene.eye, qscene.light)
    b_hit = np.where(hit.valid, hit.b, 0)
    shadow = trace_shadows(qscene.slots, qscene.slot_ids, qscene.light, ds, b_hit)
    return np.asarray(hit.valid, bool) & ~shadow
