"""The scene compiler's culling: the spatial order of the slots (clusters), each tile's
cull mask for the design's eye box and the shadow pass's cluster table for the light's box,
computed once when a design is made and written into its ROM.

Culling changes no pixel: a cluster is left out of a tile only when a plane through the
eye proves that no ray of the tile can meet any of its triangles, for every eye of the
design's eye box, in exact integer arithmetic on the quantised directions themselves
(truncation included); the shadow table leaves a cluster out for a point only when no
segment from the light's box to the point can meet it. The golden model of the streaming
engine (:mod:`crema_hw.model.stream`) streams what these tables name and equals the
unculled trace (tested on random scenes and eyes).
"""

import numpy as np

from ..spec import ray_directions

__all__ = ["cluster_order", "tile_directions", "tile_planes", "cull_masks", "PLANE_MARGINS",
           "cluster_boxes"]

#: Pixel margins tried for a tile's side planes, nearest first: a side plane passes
#: through the eye and the row (or column) ``margin`` pixels outside the tile; the first
#: margin at which every quantised direction of the tile lies on the plane's inner side is
#: used (truncation moves a direction by less than one unit per component).
PLANE_MARGINS = (1, 2, 4, 8, 16, 64, 256)


def _morton3(q):
    """Interleave the bits of three non-negative 10-bit integers (Z-order)."""
    out = np.zeros(q.shape[0], np.int64)
    for bit in range(10):
        for c in range(3):
            out |= ((q[:, c] >> bit) & 1) << (3 * bit + c)
    return out


def cluster_order(slots, ids):
    """A spatial order of the slots (Z-order of their centroids); empty slots last.

    Returns a permutation of ``range(len(slots))``. Any order gives the same frame; a
    spatial one makes clusters compact, so that culling leaves more of them out.
    """
    v = np.asarray(slots, np.int64)
    used = (np.asarray(ids) >= 0).any(axis=1)
    c = v.sum(axis=1)                                   # 4 x centroid, exact
    if len(c) == 0:
        return np.zeros(0, np.int64)
    lo, hi = c.min(axis=0), c.max(axis=0)
    span = np.maximum(hi - lo, 1)
    q = ((c - lo) * 1023) // span
    key = _morton3(q)
    return np.lexsort((np.arange(len(v)), key, ~used))


def tile_directions(d, units):
    """The directions of each tile, (T, units, 3), from the rays in raster order."""
    d = np.asarray(d, np.int64)
    if len(d) % units:
        raise ValueError(f"{len(d)} rays are not a whole number of {units}-ray tiles")
    return d.reshape(-1, units, 3)


def _verified(n, dirs):
    """``n`` oriented so every direction of the tile has ``n . D >= 0``, or None."""
    dots = dirs @ n
    if (dots >= 0).all():
        return n
    if (dots <= 0).all():
        return -n
    return None


def tile_planes(rays, units):
    """Side planes of every tile: a list (one per tile) of integer normals ``n`` with
    ``n . D >= 0`` for every quantised direction ``D`` of the tile (checked exactly on the
    directions themselves, so the truncation of ``>> F`` is covered).

    With ``G(x, y) = D0 + x DU + y DV`` (the direction before the shift), the plane through
    the eye containing row ``y`` of the image is spanned by ``DU`` and ``G(0, y)``; the
    column plane by ``DV`` and ``G(x, 0)``. A tile gets the row planes just above and below
    it and the column planes just left and right of it (:data:`PLANE_MARGINS`).
    """
    w = rays.width
    d = ray_directions(rays)
    dirs = tile_directions(d, units)
    d0, du, dv = (np.asarray(v, dtype=object) for v in (rays.d0, rays.du, rays.dv))
    out = []
    for t in range(dirs.shape[0]):
        pix = np.arange(t * units, (t + 1) * units)
        xs, ys = pix % w, pix // w
        tdirs = dirs[t].astype(object)
        planes = []
        for span, lo, hi in ((du, ys.min(), ys.max()), (dv, xs.min(), xs.max())):
            for edge, sign in ((lo, -1), (hi, 1)):
                for mgn in PLANE_MARGINS:
                    k = edge + sign * mgn
                    g = d0 + (dv if span is du else du) * k
                    n = np.array([span[1] * g[2] - span[2] * g[1],
                                  span[2] * g[0] - span[0] * g[2],
                                  span[0] * g[1] - span[1] * g[0]], dtype=object)
                    if not any(n):
                        continue
                    v = _verified(n, tdirs)
                    if v is not None:
                        planes.append(v)
                        break
        out.append(planes)
    return out


def cull_masks(slots, ids, eye_lo, eye_hi, rays, units, cluster):
    """Which clusters each tile must test: bool (T, n_clusters), True = stream it.

    Cluster ``c`` is slots ``c * cluster .. c * cluster + cluster - 1`` (in the given
    order). It is left out of tile ``t`` when some side plane ``n`` of the tile
    (:func:`tile_planes`, ``n . D >= 0`` for all its rays) has ``n . X < n . P`` for every
    vertex X of the cluster's used slots and every eye P of the box ``[eye_lo, eye_hi]``:
    a hit point ``H = P + t D`` (``t > 0``) lies in the convex hull of the cluster's
    vertices, so ``n . (H - P) < 0``, but ``n . (H - P) = t n . D >= 0``; no ray of the tile
    can hit the cluster from any eye of the box. Empty slots never hit, so a cluster of
    empty slots is always left out. Exact (Python integers).
    """
    v = np.asarray(slots, np.int64)
    used = (np.asarray(ids) >= 0).any(axis=1)
    n_clusters = -(-len(v) // cluster)
    planes = tile_planes(rays, units)
    n_t = len(planes)
    normals = np.zeros((n_t, 4, 3), dtype=object)
    have = np.zeros((n_t, 4), bool)
    for t, tp in enumerate(planes):
        for i, n in enumerate(tp[:4]):
            normals[t, i], have[t, i] = n, True
    lo, hi = np.asarray(eye_lo, np.int64), np.asarray(eye_hi, np.int64)
    corners = np.array([[(hi if (k >> c) & 1 else lo)[c] for c in range(3)]
                        for k in range(8)], np.int64)
    pad = n_clusters * cluster - len(v)
    verts = np.concatenate([v, np.zeros((pad, 4, 3), np.int64)]).reshape(-1, 3)
    live = np.concatenate([used, np.zeros(pad, bool)]).reshape(n_clusters, cluster)
    live = np.repeat(live, 4, axis=1)                       # (clusters, 4 * cluster)
    big = max([int(abs(x)) for x in normals.reshape(-1)] + [1])
    mag = max(int(np.abs(verts).max(initial=0)), int(np.abs(corners).max()), 1)
    dtype = np.int64 if 3 * big * mag < (1 << 62) else object   # exact either way
    nrm = normals.astype(dtype)
    masks = np.zeros((n_t, n_clusters), bool)
    has_used = live.any(axis=1)
    lowest = np.iinfo(np.int64).min if dtype is np.int64 else None
    step = max(1, (1 << 22) // max(1, verts.shape[0] * 4))
    for t0 in range(0, n_t, step):
        nb = nrm[t0:t0 + step]                              # (b, 4, 3)
        dots = np.einsum("vc,bpc->bpv", verts.astype(dtype), nb) if dtype is np.int64 \
            else np.array([[verts.astype(object) @ n for n in row] for row in nb])
        dots = dots.reshape(nb.shape[0], 4, n_clusters, 4 * cluster)
        if lowest is not None:
            vmax = np.where(live[None, None], dots, lowest).max(axis=-1)
        else:
            vmax = np.array([[[max([d for d, ok in zip(dc, lv) if ok], default=None)
                               for dc, lv in zip(dp, live)] for dp in db] for db in dots],
                            dtype=object)
        pmin = np.einsum("kc,bpc->bpk", corners.astype(dtype), nb).min(axis=-1)
        if lowest is not None:
            sep = vmax < pmin[..., None]
        else:
            sep = np.array([[[x is not None and x < pm for x in row] for row, pm in
                             zip(db, pb)] for db, pb in zip(vmax, pmin)], bool)
        sep &= have[t0:t0 + step, :, None]
        masks[t0:t0 + step] = has_used[None] & ~sep.any(axis=1)
    return masks


def cluster_boxes(slots, ids, cluster):
    """Integer bounding boxes of the clusters: ``(lo, hi, used)``, ``lo`` and ``hi``
    (n_clusters, 3) over the vertices of each cluster's used slots, ``used`` (n_clusters,)
    False for a cluster of empty slots (its box is then all zeros)."""
    v = np.asarray(slots, np.int64)
    n_clusters = -(-len(v) // cluster)
    pad = n_clusters * cluster - len(v)
    live = (np.asarray(ids) >= 0).any(axis=1)
    verts = np.concatenate([v, np.zeros((pad, 4, 3), np.int64)]).reshape(n_clusters, -1, 3)
    live = np.repeat(np.concatenate([live, np.zeros(pad, bool)]).reshape(n_clusters, cluster),
                     4, axis=1)[..., None]
    used = live[..., 0].any(axis=1)
    # dead vertices take the overall maximum (for the minimum) and minimum (for the
    # maximum), so they never win
    lo = np.where(live, verts, verts.max(initial=0)).min(axis=1)
    hi = np.where(live, verts, verts.min(initial=0)).max(axis=1)
    zero = ~used[:, None]
    return np.where(zero, 0, lo), np.where(zero, 0, hi), used
