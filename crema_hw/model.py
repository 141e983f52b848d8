"""Bit-exact golden model of the CREMA machine, one function per hardware module.

Each function computes exactly what its gateware twin computes, on numpy int64 arrays:

==========================  ===============================  =========================
function                    hardware module                  paper
==========================  ===============================  =========================
:func:`frame_setup`         NanoProcessor, per-frame phase   eq. 1 edge terms, eq. 2 a
:func:`ray_directions`      RayGenerator                     camera
:func:`edge_volumes`        NanoProcessor, per-ray phase     eq. 1 (D . E)
:func:`denominators`        NanoProcessor                    eq. 2 (b = sum of s)
:func:`hit_flags`           NanoProcessor                    hit rule
:func:`closer`              Selector                         eq. 3
:func:`pair_choice`         NanoProcessor pair choice        eq. 3's outcome, no product
:func:`nano_processor`      NanoProcessor output             eqs. 1-3
:func:`selector`            Selector                         eq. 3
:func:`tree_reduce`         SelectorTree                     eq. 3, log2 stages
:func:`shade`               Shader                           depth / one light
:func:`pack_pixel`          frame buffer word (RGB565)
==========================  ===============================  =========================

Exactness: all values up to the ``s``, ``b`` and ``a`` widths fit int64 for every precision
the scene pipeline accepts (``crema_hw.widths.MODEL_INT64_BITS``). The eq. 3 products
``a_i * b_j`` reach past 64 bits; :func:`wide_mul` forms them exactly as two int64 limbs
(split 31-bit arithmetic), and the depth shader's ``a * M`` uses Python integers.

Run ``python -m crema_hw.model [SCENE] --out frame.png [--ids frame.npz]`` to render.
"""

import argparse
import sys
from typing import NamedTuple

import numpy as np

from .widths import EDGES

__all__ = ["Hit", "frame_setup", "ray_directions", "edge_volumes", "denominators",
           "hit_flags", "normalise", "slot_folds", "pair_choice", "wide_mul", "closer", "narrow", "nano_processor",
           "selector", "tree_reduce", "tree_shape", "nearest", "trace", "shade",
           "pack_pixel", "unpack_pixel", "render", "Frame", "depth_from_hits"]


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


def ray_directions(rays, xs=None, ys=None):
    """The RayGenerator: ``D(x, y) = (D0 + x*DU + y*DV) >> F`` (arithmetic shift).

    By default every pixel in raster order, shape (H*W, 3); or the given ``xs, ys``.
    """
    if xs is None:
        ys, xs = np.mgrid[0:rays.height, 0:rays.width]
    xs = np.asarray(xs, np.int64).reshape(-1, 1)
    ys = np.asarray(ys, np.int64).reshape(-1, 1)
    acc = (np.asarray(rays.d0, np.int64)[None] + xs * np.asarray(rays.du, np.int64)[None]
           + ys * np.asarray(rays.dv, np.int64)[None])
    return acc >> rays.frac_bits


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


def slot_folds(slots):
    """Sign of the fold of each slot, ``V(A, B, C, D) = (D - A) . ((B - A) x (C - A))``:
    -1, 0 (coplanar pair) or +1. It does not depend on the eye, so the scene ROM carries it."""
    v = np.asarray(slots, np.int64)
    n1 = _cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    return np.sign((n1 * (v[:, 3] - v[:, 0])).sum(-1))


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


def tree_shape(n):
    """Selector tree of ``n`` leaves: per stage, the number of selectors and whether an odd
    record passes through (registered) to the next stage."""
    stages = []
    while n > 1:
        stages.append((n // 2, n % 2 == 1))
        n = n // 2 + n % 2
    return stages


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


def nearest(hits):
    """Exact nearest over the last axis without mirroring the tree (fast path).

    With exact eq. 3 the order (t, id) is total, so the tree's result does not depend on its
    shape: this equals :func:`tree_reduce` with ``compare_bits=None`` (tested).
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
    order = np.lexsort((ids, t, r_idx))
    r_sorted = r_idx[order]
    first = np.ones(len(order), bool)
    first[1:] = r_sorted[1:] != r_sorted[:-1]
    win = np.full(valid.shape[0], -1, np.int64)
    win[r_sorted[first]] = order[first]
    # exact fix-up: float t may misorder near-equal values; let any exactly nearer hit win
    for _ in range(64):
        w = win[r_idx]
        beats = closer(a, b, ids, a[w], b[w], ids[w]) & (np.arange(len(a)) != w)
        if not beats.any():
            break
        for k in np.flatnonzero(beats):
            wk = win[r_idx[k]]
            if closer(a[k:k + 1], b[k:k + 1], ids[k:k + 1], a[wk:wk + 1], b[wk:wk + 1],
                      ids[wk:wk + 1])[0]:
                win[r_idx[k]] = k
    rows = np.flatnonzero(win >= 0)
    sel = win[rows]
    out.a[rows], out.b[rows], out.id[rows], out.back[rows] = a[sel], b[sel], ids[sel], back[sel]
    return out


def trace(slots, ids, eye, d, *, compare_bits=None, chunk=None, mirror_tree=False,
          use_eq3=False):
    """Trace rays ``d`` (R, 3) from ``eye`` against ``slots``; one :class:`Hit` per ray."""
    e, a = frame_setup(slots, eye)
    fold = slot_folds(slots)
    d = np.asarray(d, np.int64)
    n_slots = max(1, e.shape[0])
    chunk = chunk or max(64, (1 << 21) // n_slots)
    parts = []
    for start in range(0, len(d), chunk):
        s = edge_volumes(e, d[start:start + chunk])
        np_out = nano_processor(s, a, ids, fold, use_eq3=use_eq3)
        if mirror_tree or compare_bits is not None:
            parts.append(tree_reduce(np_out, compare_bits))
        else:
            parts.append(nearest(np_out))
    return Hit(*(np.concatenate(f) for f in zip(*parts)))


def shade(hit, colors, background, mode="diffuse", depth_params=(1, 0, 0)):
    """The Shader: RGB888 (R, 3) uint8 per hit record.

    ``diffuse``: the triangle's precomputed lit colour for the side the ray met
    (``colors[id, back]``; one directional or point light, ambient + Lambert, flat).
    ``depth``: grey ``255 - clamp(((a*M)//b - O) >> g, 0, 255)`` with ``(M, O, g)`` from the
    scene, i.e. linear in view depth, near = bright.
    """
    n = hit.valid.shape[0]
    out = np.empty((n, 3), np.uint8)
    out[:] = np.asarray(background, np.uint8)
    v = hit.valid
    if mode == "depth":
        m, o, g = depth_params
        a = hit.a[v].astype(object)
        b = hit.b[v].astype(object)
        q = (a * m) // b - o
        code = np.array([min(max(int(x) >> g, 0), 255) for x in q], np.int64)
        grey = (255 - code).astype(np.uint8)
        out[v] = grey[:, None]
    else:
        out[v] = colors[hit.id[v], hit.back[v].astype(np.int64)]
    return out


def pack_pixel(rgb):
    """Frame buffer word: RGB565 (R5 G6 B5, red in the top bits), uint16."""
    rgb = np.asarray(rgb, np.uint16)
    return ((rgb[..., 0] >> 3) << 11) | ((rgb[..., 1] >> 2) << 5) | (rgb[..., 2] >> 3)


def unpack_pixel(word):
    """RGB565 word to RGB888 by bit replication (what the video output shows)."""
    w = np.asarray(word, np.uint16)
    r = (w >> 11) & 0x1F
    g = (w >> 5) & 0x3F
    b = w & 0x1F
    return np.stack([(r << 3) | (r >> 2), (g << 2) | (g >> 4), (b << 3) | (b >> 2)],
                    axis=-1).astype(np.uint8)


def depth_from_hits(hit, d, qscene):
    """Distance from the eye in scene units (inf = background): ``t * |D| / scale``."""
    depth = np.full(hit.valid.shape[0], np.inf)
    v = hit.valid
    t = hit.a[v].astype(np.float64) / hit.b[v].astype(np.float64)
    depth[v] = t * np.linalg.norm(d[v].astype(np.float64), axis=1) / qscene.quant.scale
    return depth


class Frame(NamedTuple):
    """A rendered frame: triangle ids (-1 background), depth (inf background), the frame
    buffer words (RGB565) and their RGB888 view, all H x W."""
    ids: np.ndarray
    depth: np.ndarray
    pixels: np.ndarray
    rgb: np.ndarray
    hit: Hit


def render(qscene, *, compare_bits=None, mirror_tree=False):
    """Render a :class:`~crema_hw.scene.QuantisedScene` exactly as the hardware would."""
    d = ray_directions(qscene.rays)
    hit = trace(qscene.slots, qscene.slot_ids, qscene.eye, d, compare_bits=compare_bits,
                mirror_tree=mirror_tree)
    h, w = qscene.height, qscene.width
    rgb = shade(hit, qscene.colors, qscene.background, qscene.shading, qscene.depth_params)
    pixels = pack_pixel(rgb)
    return Frame(hit.id.reshape(h, w), depth_from_hits(hit, d, qscene).reshape(h, w),
                 pixels.reshape(h, w), unpack_pixel(pixels).reshape(h, w, 3), hit)


# --------------------------------------------------------------------------- CLI

def main(argv=None):
    from .errors import CremaError
    from .frames import check_frame_args, write_png, write_npz
    from .scene import load_scene, quantise
    from .widths import derive_widths
    import time
    p = argparse.ArgumentParser(prog="python -m crema_hw.model",
                                description="Render a scene with the bit-exact golden model.")
    p.add_argument("scene", nargs="?", help="scene TOML or mesh file (default: embedded torus)")
    p.add_argument("--out", default="frame.png", help="PNG to write (default frame.png)")
    p.add_argument("--ids", help="also write ids and depth to this .npz")
    p.add_argument("--width", type=int)
    p.add_argument("--height", type=int)
    p.add_argument("--coord-bits", type=int)
    p.add_argument("--dir-bits", type=int)
    p.add_argument("--compare-bits", type=int, help="narrow eq. 3 operands (default exact)")
    args = p.parse_args(argv)
    check_frame_args(args)
    fs = load_scene(args.scene, width=args.width, height=args.height,
                    coord_bits=args.coord_bits, dir_bits=args.dir_bits)
    qs = quantise(fs)
    widths = derive_widths(qs)
    t0 = time.perf_counter()
    frame = render(qs, compare_bits=args.compare_bits)
    dt = time.perf_counter() - t0
    write_png(args.out, frame.rgb)
    if args.ids:
        write_npz(args.ids, frame.ids, frame.depth)
    print(qs.summary())
    print(f"widths: {widths.as_dict()}")
    print(f"rendered {qs.width}x{qs.height} in {dt:.2f} s "
          f"({qs.width * qs.height / dt / 1e6:.2f} Mrays/s, "
          f"{np.count_nonzero(frame.ids >= 0)} pixels hit) -> {args.out}")
    return 0


if __name__ == "__main__":
    from .errors import run_cli
    run_cli(main)


# --------------------------------------------------------------------------- video path
# Golden twins of crema_hw.gateware.video: the test pattern and the DVI 1.0 TMDS code.

#: TMDS control symbols for (c1, c0) = 0..3 (DVI 1.0 section 3.2.2), bit 0 sent first.
TMDS_CONTROL = (0b1101010100, 0b0010101011, 0b0101010100, 0b1010101011)


def tmds_encode(data, c, de, disparity):
    """One TMDS symbol: ``(word10, new_disparity)``. ``data`` 8 bits, ``c`` the two control
    bits (used when ``de`` is 0), ``disparity`` the running disparity (a signed count)."""
    if not de:
        return TMDS_CONTROL[c & 3], 0
    d = [(data >> i) & 1 for i in range(8)]
    n1 = sum(d)
    use_xnor = n1 > 4 or (n1 == 4 and d[0] == 0)
    q = [d[0]]
    for i in range(1, 8):
        q.append(1 - (q[-1] ^ d[i]) if use_xnor else q[-1] ^ d[i])
    q8 = 0 if use_xnor else 1
    ones = sum(q)
    zeros = 8 - ones
    qv = sum(b << i for i, b in enumerate(q))
    inv = (~qv) & 0xFF
    if disparity == 0 or ones == zeros:
        if q8:
            word, disparity = qv | (1 << 8), disparity + ones - zeros
        else:
            word, disparity = inv | (1 << 9), disparity + zeros - ones
    elif (disparity > 0 and ones > zeros) or (disparity < 0 and zeros > ones):
        word = inv | (q8 << 8) | (1 << 9)
        disparity += 2 * q8 + zeros - ones
    else:
        word = qv | (q8 << 8)
        disparity += -2 * (1 - q8) + ones - zeros
    return word, disparity


def tmds_decode(word):
    """Inverse of :func:`tmds_encode`: ``("data", byte)`` or ``("control", c)``."""
    if word in TMDS_CONTROL:
        return "control", TMDS_CONTROL.index(word)
    q = word & 0xFF
    if (word >> 9) & 1:
        q = ~q & 0xFF
    d = q & 1
    for i in range(1, 8):
        a, b = (q >> i) & 1, (q >> (i - 1)) & 1
        bit = a ^ b if (word >> 8) & 1 else 1 - (a ^ b)
        d |= bit << i
    return "data", d


#: The eight colour bars of the test pattern, left to right.
PATTERN_BARS = ((255, 255, 255), (255, 255, 0), (0, 255, 255), (0, 255, 0),
                (255, 0, 255), (255, 0, 0), (0, 0, 255), (0, 0, 0))


def pattern_pixel(x, y, frame, width=640, height=480):
    """The test pattern: eight colour bars, a grey ramp in the bottom eighth, and a 32x32
    square that moves 2 pixels a frame along the top and changes colour every 32 frames
    (so a frozen picture shows)."""
    bar = sum(1 for k in range(1, 8) if x >= (k * width) // 8)
    rgb = PATTERN_BARS[bar]
    if y >= height - height // 8:
        g = min(255, (x * 205) >> 9)
        rgb = (g, g, g)
    sx = (2 * frame) % (width - 32)
    if 16 <= y < 48 and sx <= x < sx + 32:
        rgb = (255, 255, 255) if (frame >> 5) & 1 == 0 else (255, 0, 255)
    return rgb
