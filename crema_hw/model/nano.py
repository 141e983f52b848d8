"""Golden twin of the nano processor: per-frame setup (eq. 1's edge terms, eq. 2's
numerators), per-ray edge volumes (eq. 1), denominators (eq. 2), the hit rule and the pair
choice (eq. 3's outcome for the two triangles of a slot)."""

import numpy as np

from ..spec import EDGES, slot_folds
from .select import Hit, _pick, selector

__all__ = ["frame_setup", "edge_volumes", "denominators", "hit_flags", "normalise",
           "slot_folds", "pair_choice", "nano_processor"]

def _cross(x, y):
    return np.stack([x[..., 1] * y[..., 2] - x[..., 2] * y[..., 1],
                     x[..., 2] * y[..., 0] - x[..., 0] * y[..., 2],
                     x[..., 0] * y[..., 1] - x[..., 1] * y[..., 0]], axis=-1)


def frame_setup(slots, eye):
    """Per-frame setup of every nano processor (the paper's first enhancement).

    ``slots`` (S, 4, 3) int and ``eye`` (3,) int. Returns ``(E, a)``: the five edge terms
    ``E_XY = X' x Y'`` with ``X' = X - P`` in the order AB, BC, CA, BD, DC, shape (S, 5, 3),
    and the numerators of eq. 2 ``a1 = E_AB . C'`` and ``a2 = E_BD . C'``, shape (S, 2).
    """
    xp = np.asarray(slots, np.int64) - np.asarray(eye, np.int64)
    e = np.stack([_cross(xp[:, i], xp[:, j]) for i, j in EDGES], axis=1)
    c = xp[:, 2]
    a = np.stack([(e[:, 0] * c).sum(-1), (e[:, 3] * c).sum(-1)], axis=1)
    return e, a


def edge_volumes(e, d):
    """Eq. 1: the signed volume of each edge with the ray, ``s = D . E``; (R, S, 5)."""
    d = np.asarray(d, np.int64)
    return (d[:, 0, None, None] * e[None, :, :, 0] + d[:, 1, None, None] * e[None, :, :, 1]
            + d[:, 2, None, None] * e[None, :, :, 2])


def denominators(s):
    """Eq. 2 denominators as sums of edge volumes: ``b1 = s_AB + s_BC + s_CA`` and
    ``b2 = -s_BC + s_BD + s_DC`` (no multiplication); shape (..., 2)."""
    return np.stack([s[..., 0] + s[..., 1] + s[..., 2],
                     s[..., 3] - s[..., 1] + s[..., 4]], axis=-1)


def _tri_hit(s1, s2, s3, a, b):
    pos = (b > 0) & (s1 >= 0) & (s2 >= 0) & (s3 >= 0) & (a > 0)
    neg = (b < 0) & (s1 <= 0) & (s2 <= 0) & (s3 <= 0) & (a < 0)
    return pos | neg


def hit_flags(s, a, b, ids):
    """The hit rule for both triangles of each slot; bool (..., 2).

    A triangle is hit when ``b != 0``, each of its three edge volumes is zero or has the
    sign of ``b``, and ``a`` has the sign of ``b`` (so ``t = a/b > 0``).
    """
    h1 = _tri_hit(s[..., 0], s[..., 1], s[..., 2], a[..., 0], b[..., 0]) & (ids[..., 0] >= 0)
    h2 = _tri_hit(-s[..., 1], s[..., 3], s[..., 4], a[..., 1], b[..., 1]) & (ids[..., 1] >= 0)
    return np.stack([h1, h2], axis=-1)


def normalise(a, b):
    """Negate ``a`` and ``b`` together where ``b < 0`` (prepares eq. 3); returns a, b, back."""
    neg = b < 0
    return np.where(neg, -a, a), np.where(neg, -b, b), ~neg


def pair_choice(h1, h2, a1, s_bc, fold, id1, id2):
    """Which triangle of a slot is nearer when both are hit: True = the second.

    This is eq. 3's outcome without multiplying. Both triangles contain the shared edge BC.
    The ray crosses plane 1 at ``t1``; points before it lie on the eye's side, whose sign is
    that of ``-a1``. Triangle 2's hit point lies off plane 1 by ``lambda_D * fold`` with
    ``lambda_D = -s_BC / b2 > 0``, so ``t2 < t1`` exactly when ``fold * a1 < 0``. With
    ``s_BC = 0`` both hits are the same point of line BC, with ``fold = 0`` the pair is
    coplanar: then ``t1 = t2`` and the lower id wins, as in eq. 3. (Tested against
    :func:`closer` in ``tests/test_model.py``.)
    """
    tie = (s_bc == 0) | (fold == 0)
    prefer2 = ((fold > 0) & (a1 < 0)) | ((fold < 0) & (a1 > 0))
    return h2 & (~h1 | np.where(tie, id2 < id1, prefer2))


def nano_processor(s, a, ids, fold=None, *, use_eq3=False):
    """Output of each nano processor for each ray: the nearer of its two triangles.

    ``s`` (R, S, 5) edge volumes, ``a`` (S, 2) numerators, ``ids`` (S, 2) triangle ids,
    ``fold`` (S,) from :func:`slot_folds`. The pair choice is :func:`pair_choice` (what the
    hardware does); ``use_eq3=True`` decides it by :func:`closer` instead (same result).
    Returns a :class:`Hit` of shape (R, S).
    """
    b = denominators(s)
    a = np.broadcast_to(a, b.shape)
    ids = np.broadcast_to(ids, b.shape)
    hits = hit_flags(s, a, b, ids)
    an, bn, back = normalise(a, b)
    t = [Hit(hits[..., k], np.where(hits[..., k], an[..., k], 0),
             np.where(hits[..., k], bn[..., k], 0), np.where(hits[..., k], ids[..., k], -1),
             hits[..., k] & back[..., k]) for k in (0, 1)]
    if use_eq3:
        return selector(t[0], t[1])
    second = pair_choice(hits[..., 0], hits[..., 1], a[..., 0], s[..., 1],
                         np.broadcast_to(fold, b.shape[:-1]), ids[..., 0], ids[..., 1])
    return _pick(~second, t[0], t[1])
