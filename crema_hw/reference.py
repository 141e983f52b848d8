"""Reference renderers on the unquantised mesh (not bit-exact; for accuracy and stability).

* :func:`render_float64` - closest hit by Moller-Trumbore in float64 with no epsilon other
  than ``det != 0`` and ``t > 0``: the "true" picture the quantised machine approximates.
* :func:`render_float32` - the usual software test: Moller-Trumbore in float32, with the
  determinant cut-off relative to the triangle's and the ray's scale
  (``|det| > 1e-7 |e1| |e2| |d|``, so the test means the same in any units) and ``t > 0``.

Both use the project's camera convention and write the same ``ids``/``depth``/``lit`` arrays
as the golden model. With shadows (a point light), :func:`shadow_float` casts one shadow ray
per hit:

* ``"light"`` (the reference): from the light ``L`` toward the hit point ``X``, any triangle
  other than the receiving one at ``1e-9 < t < 1 - 1e-9`` (``t = 1`` is ``X``) shadows it;
  float64 makes this the "true" shadow up to the mesh's own rounding.
* ``"epsilon"`` (the usual software practice, for the stability study): from ``X`` toward
  ``L`` with the ray's minimum distance ``SHADOW_EPS`` times the scene's diagonal (the
  common fixed shadow epsilon), no triangle excluded; float32 or float64.

``python -m crema_hw.reference [SCENE] --precision 64 --out ref.png``.
"""

import argparse

import numpy as np

from .scene import float_ray_directions
from .frames import add_frame_args, check_frame_args, write_frame
from .scene import load_scene
from .errors import run_cli

__all__ = ["intersect_mt", "trace_float", "shadow_float", "render_float64", "render_float32",
           "FLOAT32_EPS_DET", "SHADOW_EPS", "REFERENCE_GAP"]

#: The float32 test's determinant cut-off, relative to ``|e1| |e2| |d|``.
FLOAT32_EPS_DET = 1e-7

#: The usual shadow-ray epsilon of the ``"epsilon"`` shadow test, relative to the scene's
#: bounding-box diagonal.
SHADOW_EPS = 1e-4

#: The reference shadow test's gap at both ends of the segment from the light to the hit
#: point, in its parameter (the segment runs from 0 at the light to 1 at the hit point).
REFERENCE_GAP = 1e-9


def intersect_mt(orig, dirs, tris, dtype=np.float64, eps_det=0.0, eps_t=0.0, *,
                 relative=False):
    """Moller-Trumbore for every ray against every triangle in ``dtype``.

    ``orig`` (3,) or (R, 3), ``dirs`` (R, 3), ``tris`` (T, 3, 3). Returns ``t`` (R, T) with
    ``inf`` where there is no hit. A hit needs ``|det| > eps_det`` (with ``relative``:
    ``eps_det |e1| |e2| |d|``, the largest ``|det|`` can be, so the cut-off does not depend
    on the units) and ``t > eps_t``.
    """
    o = np.asarray(orig, dtype)
    d = np.asarray(dirs, dtype)
    tr = np.asarray(tris, dtype)
    v0, e1, e2 = tr[:, 0], tr[:, 1] - tr[:, 0], tr[:, 2] - tr[:, 0]
    if o.ndim == 1:
        o = np.broadcast_to(o, d.shape)
    pvec = np.cross(d[:, None, :], e2[None, :, :])
    det = (e1[None] * pvec).sum(-1)
    if relative:
        size = (np.linalg.norm(e1, axis=-1) * np.linalg.norm(e2, axis=-1))[None] \
            * np.linalg.norm(d, axis=-1)[:, None]
        ok = (np.abs(det) > dtype(eps_det) * size.astype(dtype)) & (det != 0)
    else:
        ok = np.abs(det) > dtype(eps_det)
    inv = np.where(ok, dtype(1) / np.where(ok, det, dtype(1)), dtype(0))
    tvec = o[:, None, :] - v0[None]
    u = (tvec * pvec).sum(-1) * inv
    qvec = np.cross(tvec, e1[None])
    v = (d[:, None, :] * qvec).sum(-1) * inv
    t = (e2[None] * qvec).sum(-1) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > dtype(eps_t))
    return np.where(hit, t.astype(np.float64), np.inf)


def trace_float(orig, dirs, tris, *, precision=64, chunk=None):
    """Closest hit per ray: ``(ids, t)`` with id -1 and t inf where nothing is hit."""
    dtype = np.float64 if precision == 64 else np.float32
    eps_det = 0.0 if precision == 64 else FLOAT32_EPS_DET
    chunk = chunk or max(64, (1 << 20) // max(1, len(tris)))
    ids = np.full(len(dirs), -1, np.int64)
    ts = np.full(len(dirs), np.inf)
    for start in range(0, len(dirs), chunk):
        o = orig if np.ndim(orig) == 1 else orig[start:start + chunk]
        t = intersect_mt(o, dirs[start:start + chunk], tris, dtype, eps_det, 0.0,
                         relative=precision != 64)
        k = np.argmin(t, axis=1)  # first minimum = lowest id on exact ties
        tk = t[np.arange(len(k)), k]
        hit = np.isfinite(tk)
        ids[start:start + chunk] = np.where(hit, k, -1)
        ts[start:start + chunk] = tk
    return ids, ts


def _any_hit(orig, dirs, tris, lo, hi, dtype, eps_det, relative, skip=None, chunk=None):
    """Per ray: some triangle (other than ``skip[ray]``) is hit at ``lo < t < hi``."""
    chunk = chunk or max(64, (1 << 20) // max(1, len(tris)))
    out = np.zeros(len(dirs), bool)
    for start in range(0, len(dirs), chunk):
        sl = slice(start, start + chunk)
        o = orig if np.ndim(orig) == 1 else orig[sl]
        t = intersect_mt(o, dirs[sl], tris, dtype, eps_det, 0.0, relative=relative)
        ok = (t > np.asarray(lo)[sl, None] if np.ndim(lo) else t > lo) \
            & (t < (np.asarray(hi)[sl, None] if np.ndim(hi) else hi))
        if skip is not None:
            k = np.asarray(skip)[sl]
            ok[np.arange(len(k)), np.maximum(k, 0)] &= k < 0
        out[sl] = ok.any(axis=1)
    return out


def shadow_float(eye, dirs, tris, ids, t, light, *, mode="light", precision=64):
    """In shadow, per ray (bool): one shadow ray for every hit (``ids >= 0``) at ``t``.

    ``mode="light"`` casts from the light toward the hit point and skips the receiving
    triangle (the reference); ``mode="epsilon"`` casts from the hit point toward the light
    with the usual minimum distance (:data:`SHADOW_EPS` of the scene's diagonal). See the
    module docstring."""
    dtype = np.float64 if precision == 64 else np.float32
    eps_det = 0.0 if precision == 64 else FLOAT32_EPS_DET
    hit = np.flatnonzero(ids >= 0)
    out = np.zeros(len(ids), bool)
    if len(hit) == 0:
        return out
    x = np.asarray(eye, float)[None, :] + t[hit, None] * np.asarray(dirs, float)[hit]
    lpos = np.asarray(light, float)
    if mode == "light":
        out[hit] = _any_hit(lpos, (x - lpos).astype(dtype), tris, REFERENCE_GAP,
                            1 - REFERENCE_GAP, dtype, eps_det, precision != 64,
                            skip=ids[hit])
    elif mode == "epsilon":
        flat = np.asarray(tris, float).reshape(-1, 3)
        diag = float(np.linalg.norm(flat.max(axis=0) - flat.min(axis=0)))
        to_light = lpos[None, :] - x
        lo = SHADOW_EPS * diag / np.maximum(np.linalg.norm(to_light, axis=1), 1e-300)
        out[hit] = _any_hit(x.astype(dtype), to_light.astype(dtype), tris, lo, 1.0, dtype,
                            eps_det, precision != 64)
    else:
        raise ValueError(f"mode must be 'light' or 'epsilon', not {mode!r}")
    return out


def _render(fscene, precision):
    cam = fscene.camera
    d = float_ray_directions(cam)
    ids, t = trace_float(np.asarray(cam.eye, float), d, fscene.triangles, precision=precision)
    depth = t * np.linalg.norm(d, axis=1)
    lit = ids >= 0
    if fscene.shadows:
        lit &= ~shadow_float(cam.eye, d, fscene.triangles, ids, t, fscene.light_pos,
                             mode="light" if precision == 64 else "epsilon",
                             precision=precision)
    shape = (cam.height, cam.width)
    return ids.reshape(shape), depth.reshape(shape), lit.reshape(shape)


def render_float64(fscene):
    """``(ids, depth, lit)`` of the float64 closest-hit render of the unquantised mesh,
    with the reference shadow test where the scene casts shadows."""
    return _render(fscene, 64)


def render_float32(fscene):
    """``(ids, depth, lit)`` of the float32 Moller-Trumbore render (shadows by the usual
    epsilon test)."""
    return _render(fscene, 32)


def main(argv=None):
    p = argparse.ArgumentParser(
        prog="python -m crema_hw.reference",
        description="Float reference render of the unquantised mesh (float64 closest hit, "
                    "or float32 Moller-Trumbore), in the scene's face colours (points in "
                    "shadow at the ambient level).")
    add_frame_args(p, default_out="reference.png")
    p.add_argument("--precision", type=int, choices=(32, 64), default=64,
                   help="64: float64 closest hit; 32: float32 Moller-Trumbore (default 64)")
    args = p.parse_args(argv)
    check_frame_args(args)
    fs = load_scene(args.scene, width=args.width, height=args.height)
    ids, depth, lit = _render(fs, args.precision)
    rgb = np.empty(ids.shape + (3,), np.uint8)
    rgb[:] = np.asarray(fs.background, np.uint8)
    rgb[ids >= 0] = fs.face_colors[ids[ids >= 0]]
    dark = (ids >= 0) & ~lit
    rgb[dark] = np.rint(fs.face_colors[ids[dark]] * fs.ambient).astype(np.uint8)
    write_frame(args.out, rgb, args.ids, ids, depth, lit)
    shadow = f", {np.count_nonzero(dark)} in shadow" if fs.shadows else ""
    print(f"float{args.precision}: {np.count_nonzero(ids >= 0)} pixels hit{shadow} -> "
          f"{args.out}")
    return 0


if __name__ == "__main__":
    run_cli(main)
