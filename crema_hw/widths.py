"""Derived bit widths: "model no more than a scene needs".

Every intermediate of the nano processor is bounded by exact interval arithmetic over the
quantised scene and the camera's domain, and sized to the smallest two's-complement width
that holds its interval:

=============  =========================================  ==========================
name           value                                      computed
=============  =========================================  ==========================
``xp``         X' = X - P                                 per frame, subtract
``e_prod``     X'_i * Y'_j, a product of the cross        per frame, MAC (eq. 1)
``e``          E_XY = X' x Y'                             per frame, MAC (eq. 1)
``a_acc``      partial sums of a = E_AB . C'              per frame, MAC (eq. 2)
``a``          numerator a = det(A', B', C')              per frame
``d``          ray direction D                            per ray, ray generator
``s_acc``      partial sums of s = D . E                  per ray, MAC (eq. 1)
``s``          edge volume s_XY = D . E_XY                per ray
``b``          denominator b = N . D (and partial sums)   per ray, adds (eq. 2)
``cmp``        a_i * b_j after sign normalisation         per ray, MAC (eq. 3)
=============  =========================================  ==========================

With a fixed camera the eye ``P`` is one point, so ``X'``, ``E`` and ``a`` are exact values,
and over the box of directions (the component ranges of the image's rays) every linear
form in ``D`` reaches its interval's ends at a corner of the box: each width is attained
exactly by some input of the domain. With a declared eye box (``[camera] box``) the
intervals of products of intervals are bounds (still safe, no longer always attained), and
the direction domain becomes the whole ``dir_bits`` cube so the camera may turn freely.
"""

from dataclasses import dataclass, asdict

import numpy as np

from .errors import CremaError
from .spec import EDGES

__all__ = ["Widths", "ShadowWidths", "GridConfig", "signed_width", "derive_widths",
           "derive_shadow_widths", "capacity_widths", "direction_box"]

#: Largest width the golden model keeps in int64 (eq. 3 products use split arithmetic).
MODEL_INT64_BITS = 63


def signed_width(lo, hi):
    """Smallest two's-complement width holding every integer in ``[lo, hi]``."""
    lo, hi = int(lo), int(hi)
    if lo > hi:
        raise ValueError("empty interval")

    def w(v):
        return (v.bit_length() if v >= 0 else (-v - 1).bit_length()) + 1
    return max(w(lo), w(hi), 1)


@dataclass(frozen=True)
class Widths:
    """Signed widths of the geometry datapath (see the module table)."""
    coord: int
    xp: int
    e_prod: int
    e: int
    a_acc: int
    a: int
    d: int
    s_prod: int
    s_acc: int
    s: int
    b: int
    cmp: int
    id: int

    @property
    def mac_operand(self):
        """Widest multiplier operand over eq. 1, 2 and 3 (the shared MAC's input width)."""
        return max(self.xp, self.e, self.d, self.a, self.b)

    @property
    def mac_accumulator(self):
        """Widest accumulator over eq. 1, 2 and 3."""
        return max(self.e, self.a_acc, self.s_acc, self.b, self.cmp)

    def as_dict(self):
        return asdict(self)


@dataclass(frozen=True)
class GridConfig:
    """What the gateware needs to know of a scene: slot count and widths.

    Members
    -------
    n_slots : int
        Nano processors in the grid (one per slot of up to two triangles).
    widths : Widths
        Derived signed widths of every intermediate.
    coord_bits, dir_bits : int
        The scene's precision.
    """
    n_slots: int
    widths: Widths
    coord_bits: int
    dir_bits: int

    def __post_init__(self):
        if self.n_slots < 1:
            raise ValueError(f"n_slots must be at least 1, not {self.n_slots}")

    @property
    def n_triangles(self):
        return 2 * self.n_slots


class _I:
    """Integer interval arrays of Python integers: exact at any magnitude.

    The bounds of the shadow pass (a shadow direction of about 48 bits times an edge term of
    about 25) pass 2^63; in int64 they wrapped without a word and the derived widths came
    out too narrow (the 12-bit shadow bug of ``docs/design.md``, "Widths"), so no bound here
    is ever held in a fixed-width integer."""

    def __init__(self, lo, hi=None):
        self.lo = _exact(lo)
        self.hi = self.lo if hi is None else _exact(hi)

    def __add__(self, o):
        return _I(self.lo + o.lo, self.hi + o.hi)

    def __sub__(self, o):
        return _I(self.lo - o.hi, self.hi - o.lo)

    def __neg__(self):
        return _I(-self.hi, -self.lo)

    def __mul__(self, o):
        c = np.stack([self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi])
        return _I(c.min(axis=0), c.max(axis=0))

    def __getitem__(self, k):
        return _I(self.lo[k], self.hi[k])

    def width(self):
        return signed_width(np.min(self.lo), np.max(self.hi))

    def absmax(self):
        return max(abs(int(np.min(self.lo))), abs(int(np.max(self.hi))))


def _exact(v):
    """``v`` as an array of Python integers (object dtype), whatever its integer dtype."""
    a = np.asarray(v)
    if a.dtype != object and not np.issubdtype(a.dtype, np.integer):
        raise TypeError(f"interval bounds must be integers, not {a.dtype}")
    return a.astype(object)


def _cross(x, y):
    """Interval cross product plus the interval of each of its six products."""
    prods = [x[..., 1] * y[..., 2], x[..., 2] * y[..., 1], x[..., 2] * y[..., 0],
             x[..., 0] * y[..., 2], x[..., 0] * y[..., 1], x[..., 1] * y[..., 0]]
    e = [prods[0] - prods[1], prods[2] - prods[3], prods[4] - prods[5]]
    return e, prods


def _dot_partials(d, e):
    """Partial sums d0*e0, d0*e0+d1*e1, full; plus the products."""
    p = [d[i] * e[i] for i in range(3)]
    return [p[0], p[0] + p[1], p[0] + p[1] + p[2]], p


def direction_box(qscene):
    """Per-component ``(lo, hi)`` of the direction domain, as two length-3 tuples."""
    if qscene.eye_box is not None:
        lim = (1 << (qscene.quant.dir_bits - 1)) - 1
        return (-lim,) * 3, (lim,) * 3
    corners = np.array(qscene.rays.corners())
    return tuple(corners.min(axis=0).tolist()), tuple(corners.max(axis=0).tolist())




def derive_widths(qscene):
    """Derive :class:`Widths` for a :class:`~crema_hw.scene.QuantisedScene`.

    Raises :class:`CremaError` when a width exceeds what the model keeps exact.
    """
    if qscene.eye_box is not None:
        plo, phi = (np.asarray(b, np.int64) for b in qscene.eye_box)
        plo = np.minimum(plo, qscene.eye)
        phi = np.maximum(phi, qscene.eye)
    else:
        plo = phi = qscene.eye.astype(np.int64)
    widths, _, _ = _origin_widths(qscene.slots, plo, phi, direction_box(qscene),
                                  qscene.id_bits)
    _check_model(widths, "")
    return widths


def _check_model(widths, what):
    too_wide = {k: w for k, w in widths.as_dict().items()
                if k != "cmp" and w > MODEL_INT64_BITS}
    if too_wide:
        raise CremaError(f"{what}widths {too_wide} exceed {MODEL_INT64_BITS} bits; lower "
                         f"coord_bits or dir_bits")


def _origin_widths(slots, plo, phi, dbox, id_bits):
    """Widths of one per-frame setup (origin in the box ``plo..phi``) and of the rays that
    leave it with directions in ``dbox = (lo, hi)``; also the largest ``|a|`` and ``|b|``
    of a triangle (for eq. 3 and the shadow compare)."""
    v = np.asarray(slots, np.int64)                         # (S, 4, 3)
    xp = _I(v - phi, v - plo)                               # X' = X - P
    coord = signed_width(min(v.min(), plo.min()), max(v.max(), phi.max()))
    edges, eprods = [], []
    for i, j in EDGES:
        e, pr = _cross(xp[:, i], xp[:, j])
        edges.append(e)
        eprods += pr
    e_w = max(c.width() for e in edges for c in e)
    e_prod_w = max(p.width() for p in eprods)
    # numerators a1 = E_AB . C', a2 = E_BD . C'
    a_parts = []
    a_prod_w = 0
    for k in (0, 3):
        parts, prods = _dot_partials(edges[k], [xp[:, 2, c] for c in range(3)])
        a_parts += parts
        a_prod_w = max(a_prod_w, max(p.width() for p in prods))
    a_final = [a_parts[2], a_parts[5]]
    a_w = max(p.width() for p in a_final)
    a_acc_w = max(a_prod_w, max(p.width() for p in a_parts))
    dlo, dhi = dbox
    d = [_I(np.int64(dlo[c]), np.int64(dhi[c])) for c in range(3)]
    d_w = max(signed_width(dlo[c], dhi[c]) for c in range(3))
    s_parts, s_prods = [], []
    for e in edges:
        parts, prods = _dot_partials(d, e)
        s_parts += parts
        s_prods += prods
    s_w = max(p.width() for p in s_parts[2::3])
    s_prod_w = max(p.width() for p in s_prods)
    s_acc_w = max(s_prod_w, max(p.width() for p in s_parts))
    # denominators: b1 = (s_AB + s_BC) + s_CA, b2 = (s_BD - s_BC) + s_DC, as N . D
    ex = edges

    def vsum(*terms):
        out = terms[0]
        for t in terms[1:]:
            out = [out[c] + t[c] for c in range(3)]
        return out

    def vneg(t):
        return [-c for c in t]
    b_forms = [vsum(ex[0], ex[1]), vsum(ex[3], vneg(ex[1]))]
    n1 = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])     # exact, independent of P
    n2 = np.cross(v[:, 1] - v[:, 2], v[:, 3] - v[:, 2])
    b_forms += [[_I(n1[:, c]) for c in range(3)], [_I(n2[:, c]) for c in range(3)]]
    b_vals = [_dot_partials(d, f)[0][2] for f in b_forms]
    b_w = max(p.width() for p in b_vals)
    # eq. 3 after sign normalisation: 0 < a, b; product a_i * b_j
    amax = max(p.absmax() for p in a_final)
    bmax = max(p.absmax() for p in b_vals[2:])
    cmp_w = signed_width(0, amax * bmax)
    widths = Widths(coord=coord, xp=xp.width(), e_prod=e_prod_w, e=e_w, a_acc=a_acc_w,
                    a=a_w, d=d_w, s_prod=s_prod_w, s_acc=s_acc_w, s=s_w,
                    b=max(b_w, s_w), cmp=cmp_w, id=id_bits)
    return widths, amax, bmax


@dataclass(frozen=True)
class ShadowWidths:
    """Signed widths of the shadow pass (:mod:`crema_hw.model.shadow`).

    Members
    -------
    light : Widths
        The light's per-frame setup (``xp``, ``e``, ``a``: eq. 1 and 2 with ``L`` as the
        origin) and the shadow rays' edge volumes and denominators (``d`` is the width of
        the shadow direction ``Ds``; ``s``, ``b``); its ``cmp`` is eq. 3 between two shadow
        hits, which the any-hit test never forms.
    ds_term : int
        The two products of a shadow direction's component, ``b (P - L)_c`` and
        ``a D_c``.
    compare : int
        The shadow compare's product ``a' b`` (light numerator times primary denominator),
        set against ``b'`` (``light.b`` wide).
    pl : int
        A component of ``P - L`` (eye minus light).
    offset : int
        Unsigned bits of ``|X_c - L_c|`` for a hit point ``X`` and the light: the quotient
        bits of the ray units' hit-point dividers (the shadow cull's,
        :func:`crema_hw.model.shadowcull.hit_offsets`).
    """
    light: Widths
    ds_term: int
    compare: int
    pl: int
    offset: int

    def as_dict(self):
        return {"light": self.light.as_dict(), "ds_term": self.ds_term,
                "compare": self.compare, "pl": self.pl, "offset": self.offset}


def derive_shadow_widths(qscene):
    """Derive :class:`ShadowWidths` for a scene with shadows (``qscene.light`` set).

    With ``qscene.light_box`` the light may move within that box (like the eye within
    ``eye_box``). A shadow direction is ``Ds = b (X - L)`` with ``0 < b <= max |b|`` of the primary pass
    and ``X`` on a triangle, so inside the slots' bounding box: its interval is
    ``[0, bmax] * [vmin - L, vmax - L]`` per component. The light's setup is the primary
    setup's derivation with ``L`` as the origin. Every bound is an exact integer (the
    shadow edge volumes' pass 2^63 from 12-bit scenes on). Raises :class:`CremaError`
    when the light's setup exceeds the model's int64 (the shadow rays' own values are
    exact at any width there).
    """
    if qscene.light is None:
        raise ValueError("the scene casts no shadows")
    v = np.asarray(qscene.slots, np.int64)
    if qscene.eye_box is not None:
        plo, phi = (np.asarray(b, np.int64) for b in qscene.eye_box)
        plo, phi = np.minimum(plo, qscene.eye), np.maximum(phi, qscene.eye)
    else:
        plo = phi = qscene.eye.astype(np.int64)
    primary, amax, bmax = _origin_widths(v, plo, phi, direction_box(qscene), qscene.id_bits)
    lpos = np.asarray(qscene.light, np.int64)
    llo = lhi = lpos
    if getattr(qscene, "light_box", None) is not None:
        llo, lhi = (np.asarray(b, np.int64) for b in qscene.light_box)
        llo, lhi = np.minimum(llo, lpos), np.maximum(lhi, lpos)
    used = v[(np.asarray(qscene.slot_ids) >= 0).any(axis=1)].reshape(-1, 3)
    if len(used) == 0:
        used = v.reshape(-1, 3)
    vlo, vhi = used.min(axis=0), used.max(axis=0)
    b = _I(np.int64(0), np.int64(bmax))
    ds = [b * _I(np.int64(vlo[c] - lhi[c]), np.int64(vhi[c] - llo[c])) for c in range(3)]
    dbox = (tuple(int(x.lo) for x in ds), tuple(int(x.hi) for x in ds))
    dlo, dhi = direction_box(qscene)
    a = _I(np.int64(0), np.int64(amax))
    terms = [b * _I(np.int64(plo[c] - lhi[c]), np.int64(phi[c] - llo[c])) for c in range(3)]
    terms += [a * _I(np.int64(dlo[c]), np.int64(dhi[c])) for c in range(3)]
    light, amax_l, _ = _origin_widths(v, llo, lhi, dbox, qscene.id_bits)
    pl = max(_I(np.int64(plo[c] - lhi[c]), np.int64(phi[c] - llo[c])).width()
             for c in range(3))
    # a hit point lies in the slots' box: |X_c - L_c| is at most the box's reach from the
    # light box on that axis
    reach = max(max(abs(int(vlo[c]) - int(lhi[c])), abs(int(vhi[c]) - int(llo[c])))
                for c in range(3))
    out = ShadowWidths(light=light, ds_term=max(t.width() for t in terms),
                       compare=signed_width(0, amax_l * bmax), pl=pl,
                       offset=max(1, reach.bit_length()))
    # the light's setup is int64 in the model (as the eye's); the shadow directions and
    # edge volumes are exact at any width there (limbs, else Python integers)
    limits = {"xp": MODEL_INT64_BITS, "e_prod": MODEL_INT64_BITS, "e": MODEL_INT64_BITS,
              "a_acc": MODEL_INT64_BITS, "a": MODEL_INT64_BITS}
    over = {k: getattr(light, k) for k, lim in limits.items() if getattr(light, k) > lim}
    if over:
        raise CremaError(f"shadows need wider values than the model holds ({over}); lower "
                         f"coord_bits or dir_bits, or set [shading] shadows = false")
    return out


def capacity_widths(coord_bits, dir_bits, id_bits):
    """Worst-case widths for any scene at this precision and any eye on the grid.

    Used for a capacity design into which any scene that fits can be swapped later. With
    ``|X'| < 2^c`` (both X and P are ``c``-bit) and ``|D| < 2^(d-1)``, this is the interval
    bound (``docs/design.md``, Widths) evaluated at its exact extremes.
    """
    c, dbits = coord_bits, dir_bits
    xpm = (1 << c) - 1             # |X - P| for two c-bit signed values (at most 2^c - 1)
    dm = (1 << (dbits - 1)) - 1
    e_prod = xpm * xpm
    em = 2 * e_prod
    am = 3 * em * xpm
    sm = 3 * dm * em
    bm = 3 * sm
    return Widths(coord=c, xp=signed_width(-xpm, xpm), e_prod=signed_width(-e_prod, e_prod),
                  e=signed_width(-em, em), a_acc=signed_width(-am, am), a=signed_width(-am, am),
                  d=dbits, s_prod=signed_width(-dm * em, dm * em),
                  s_acc=signed_width(-sm, sm), s=signed_width(-sm, sm),
                  b=signed_width(-bm, bm), cmp=signed_width(0, am * bm), id=id_bits)
