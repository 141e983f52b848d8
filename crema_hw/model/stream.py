"""Golden twins of the streaming engine (:class:`crema_hw.gateware.StreamEngine`): the
spatial order of the slots, the tiles' culling masks, and the engine's order of work.

The engine keeps one ray per ray unit: a *tile* is ``units`` consecutive rays in raster
order (tile ``n`` holds the pixels ``n * units .. n * units + units - 1``). For each tile
the slot tables of the *clusters* (``cluster`` consecutive slots in a spatial order) that
the tile's mask names stream past every unit; each unit folds the candidates into its
running nearest hit with eq. 3, one slot after another.

Culling changes no pixel (:func:`cull_masks`; the shadow pass's :func:`shadow_table` and
:func:`shadow_masks`): a cluster is left out of a tile only when a
plane through the eye proves that no ray of the tile can meet any of its triangles, for
every eye of the design's eye box, in exact integer arithmetic on the quantised directions
themselves (truncation included). The nearest hit under eq. 3 with the id tie-break is a
total order, so a subset of the slots that still holds every slot a ray can hit gives the
same nearest hit, in any order (:func:`trace_stream` equals :func:`crema_hw.model.trace`,
tested on random scenes and eyes).
"""

import numpy as np

from .nano import edge_volumes, frame_setup, nano_processor
from .select import Hit, selector
from ..spec import QueueTiming, slot_folds

__all__ = ["cluster_order", "tile_directions", "tile_planes", "cull_masks", "stream_reduce",
           "trace_stream", "PLANE_MARGINS", "cluster_boxes", "shadow_table", "hit_clusters",
           "shadow_masks", "trace_shadows_stream", "queue_delay",
           "stream_candidates", "stream_clocks"]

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
    from .render import ray_directions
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


def stream_reduce(hits):
    """One ray unit's running nearest hit: eq. 3's selector folded over the last axis in
    stream order, starting from no hit (twin of the unit's feedback selector)."""
    n = hits.valid.shape[-1]
    best = Hit(*(np.zeros_like(f[..., 0]) for f in hits))
    best = best._replace(id=np.full_like(hits.id[..., 0], -1))
    for k in range(n):
        best = selector(best, Hit(*(f[..., k] for f in hits)))
    return best


def trace_stream(slots, ids, eye, d, masks, units, cluster):
    """The streaming engine's result for rays ``d`` (raster order, whole tiles): per tile,
    the slots of the clusters its mask names, in order, folded by :func:`stream_reduce`.
    Equal to :func:`crema_hw.model.trace` when the masks come from :func:`cull_masks`."""
    e, a = frame_setup(slots, eye)
    fold = slot_folds(slots)
    ids = np.asarray(ids, np.int64)
    dirs = tile_directions(d, units)
    parts = []
    for t in range(dirs.shape[0]):
        sel = np.flatnonzero(np.repeat(masks[t], cluster)[:len(slots)])
        if len(sel) == 0:
            parts.append(Hit(np.zeros(units, bool), np.zeros(units, np.int64),
                             np.zeros(units, np.int64), np.full(units, -1, np.int64),
                             np.zeros(units, bool)))
            continue
        s = edge_volumes(e[sel], dirs[t])
        out = nano_processor(s, a[sel], ids[sel], fold[sel])
        parts.append(stream_reduce(out))
    return Hit(*(np.concatenate(f) for f in zip(*parts)))


# ----------------------------------------------------------------- three-MAC units' queues

def queue_delay(valid, timing):
    """Clocks a tile takes beyond its count without queues (:func:`tile_clocks` of the
    gateware), the twin of the units' hit queues and the source's hold: ``valid`` is a
    bool array (units, slots) of the units' candidates in stream order (the tile's
    clusters one after another), ``timing`` a :class:`crema_hw.spec.QueueTiming`.

    Each unit takes a queued candidate when its compare is free (one every
    ``timing.compare`` clocks); a unit whose queue holds ``hold_level`` entries holds
    the stream, seen by the source ``gather + 1`` clocks later, before a slot's first word;
    the tile's swap waits until every unit was idle ``gather + 1`` clocks before. Without
    a hold this is worked out per unit from its candidates' times; with one, clock by
    clock. ``timing.drain`` must be at least ``reach - clocks_per_slot + 2 + gather`` (the
    engine's is exactly that: a tile's last candidate then shows in ``busy`` by the end
    of the drain)."""
    valid = np.asarray(valid, bool)
    units, n = valid.shape
    if n == 0 or not valid.any():
        return 0
    t = timing
    least = t.reach - t.clocks_per_slot + 2 + t.gather
    if t.drain < least:
        raise ValueError(f"a drain of {t.drain} clocks ends before a tile's last candidate "
                         f"is seen busy (at least {least})")
    starts = [(k // t.cluster) * (1 + t.cluster * t.clocks_per_slot) + (k % t.cluster)
              * t.clocks_per_slot for k in range(n)]
    end = starts[-1] + t.clocks_per_slot - 1 + 1 + t.drain
    fast = _queues_unheld(valid, starts, t)
    if fast is not None:
        return max(0, fast - end)
    return _queues_by_clock(valid, t) - end


def _queues_unheld(valid, starts, t):
    """The swap's earliest clock if no queue reaches ``hold_level`` (None if one does)."""
    last_busy = -1
    for u in np.flatnonzero(valid.any(axis=1)):
        writes = [starts[k] + t.reach for k in np.flatnonzero(valid[u])]
        takes, prev = [], None
        for w in writes:
            prev = w + 1 if prev is None else max(w + 1, prev + t.compare)
            takes.append(prev)
        # the level at the clock after each write: writes so far less takes before it
        for i, w in enumerate(writes):
            if (i + 1) - sum(1 for x in takes if x < w + 1) >= t.hold_level:
                return None
        last_busy = max(last_busy, takes[-1] + t.compare - 1)
    return last_busy + 1 + t.gather + 1


def _queues_by_clock(valid, t):
    """The swap's clock, simulated clock by clock (source, queues, hold, busy)."""
    units, n = valid.shape
    cps, C = t.clocks_per_slot, t.cluster
    level = np.zeros(units, np.int64)
    wait = np.zeros(units, np.int64)
    writes = {}                  # clock -> units whose candidate enters then
    hold_hist, busy_hist = [], []   # per clock: some unit's hold / busy register input
    slot = step = 0
    gap = False                  # the clock between two clusters
    t_last = None
    clock = 0
    while True:
        # the source at this clock: the hold and busy seen are ``gather + 1`` clocks old
        seen = clock - t.gather - 1
        held = seen >= 0 and hold_hist[seen]
        if slot < n:
            if gap:
                gap = False
            elif step != 0 or not held:
                if step == 0:
                    w = clock + t.reach
                    for u in np.flatnonzero(valid[:, slot]):
                        writes.setdefault(w, []).append(u)
                step += 1
                if step == cps:
                    step, slot = 0, slot + 1
                    t_last = clock
                    gap = slot % C == 0
        elif clock >= t_last + 1 + t.drain and not (seen >= 0 and busy_hist[seen]):
            return clock
        # the units at this clock
        take = (level > 0) & (wait == 0)
        hold_hist.append(bool((level >= t.hold_level).any()))
        busy_hist.append(bool(((level != 0) | (wait != 0) | take).any()))
        wait = np.where(take, t.compare - 1, np.maximum(wait - 1, 0))
        level = level - take
        for u in writes.pop(clock, ()):
            level[u] += 1
        clock += 1


def stream_candidates(slots, ids, eye, d, masks, units, cluster):
    """Per tile, the units' candidates in stream order: a bool array (units, slots
    streamed) of whether the slot's pair choice is a hit (what a three-MAC unit queues)."""
    e, a = frame_setup(slots, eye)
    fold = slot_folds(slots)
    ids = np.asarray(ids, np.int64)
    dirs = tile_directions(d, units)
    for t in range(dirs.shape[0]):
        row = None if masks is None else masks[t if t < len(masks) else 0]
        keep = (np.ones(len(slots), bool) if row is None
                else np.repeat(row, cluster)[:len(slots)])
        sel = np.flatnonzero(keep)
        if len(sel) == 0:
            yield np.zeros((units, 0), bool)
            continue
        yield nano_processor(edge_volumes(e[sel], dirs[t]), a[sel], ids[sel],
                             fold[sel]).valid


def stream_clocks(slots, ids, eye, d, masks, units, cluster, timing):
    """The clocks the queues add to a frame of rays ``d`` (:func:`queue_delay` summed over
    the tiles of :func:`stream_candidates`)."""
    return sum(queue_delay(v, timing)
               for v in stream_candidates(slots, ids, eye, d, masks, units, cluster))


# ----------------------------------------------------------------- the shadow pass's cull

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


def shadow_table(slots, ids, cluster, light_lo, light_hi):
    """Which clusters can shadow a point of which: bool (n_clusters, n_clusters), row
    ``h`` True at ``c`` unless no triangle of cluster ``c`` can lie between any light of
    the box ``[light_lo, light_hi]`` and any point of cluster ``h``.

    The argument: a hit point ``X`` lies in its (closed) triangle, so in the box ``H`` of
    its cluster; the light ``L`` lies in the light box ``A``. A triangle that shadows
    ``X`` is met by the shadow ray at ``Y = L + t' Ds`` with ``0 < t' < 1/b``, a point of
    the segment from ``L`` to ``X``, so ``Y`` lies in the convex hull of ``A`` and ``H``;
    and ``Y`` lies in the triangle, so in the box ``C`` of its cluster. The hull is the set
    of ``(1 - s) a + s h`` (``a`` in A, ``h`` in H, ``0 <= s <= 1``), which for a fixed
    ``s`` is the box from ``(1 - s) A_lo + s H_lo`` to ``(1 - s) A_hi + s H_hi``; it meets
    ``C`` at that ``s`` when on every axis ``(1 - s) A_lo + s H_lo <= C_hi`` and
    ``(1 - s) A_hi + s H_hi >= C_lo``, six linear conditions ``k s <= m`` on one unknown.
    They have a common solution in ``[0, 1]`` exactly when every lower bound ``m_i / k_i``
    (``k_i < 0``) is at most every upper bound ``m_j / k_j`` (``k_j > 0``), with
    ``0 <= s <= 1`` as two more conditions and every ``k = 0`` condition holding:
    ``m_i k_j >= m_j k_i``, in exact integers. A cluster the table leaves out of row ``h``
    meets no such segment, so it cannot shadow any point of ``h``: leaving it out of the
    shadow pass of a ray that hit ``h`` changes no lit flag. Empty clusters shadow nothing
    and receive nothing (their rows and columns are False).
    """
    lo, hi, used = cluster_boxes(slots, ids, cluster)
    alo = np.asarray(light_lo, np.int64)
    ahi = np.asarray(light_hi, np.int64)
    n = len(lo)
    H_lo, H_hi = lo[:, None, :], hi[:, None, :]          # receiver h (rows)
    C_lo, C_hi = lo[None, :, :], hi[None, :, :]          # blocker c (columns)
    shape = (n, n, 3)
    # (1 - s) A_lo + s H_lo <= C_hi  ->  s (H_lo - A_lo) <= C_hi - A_lo
    # (1 - s) A_hi + s H_hi >= C_lo  ->  s (A_hi - H_hi) <= A_hi - C_lo
    k = np.concatenate([np.broadcast_to(H_lo - alo, shape), np.broadcast_to(ahi - H_hi, shape)],
                       axis=-1)
    m = np.concatenate([np.broadcast_to(C_hi - alo, shape), np.broadcast_to(ahi - C_lo, shape)],
                       axis=-1)
    ones = np.ones((n, n, 1), np.int64)
    k = np.concatenate([k, -ones, ones], axis=-1)        # -s <= 0, s <= 1
    m = np.concatenate([m, 0 * ones, ones], axis=-1)
    ok = ((k != 0) | (m >= 0)).all(axis=-1)
    ki, mi = k[..., :, None], m[..., :, None]            # lower bounds (k_i < 0)
    kj, mj = k[..., None, :], m[..., None, :]            # upper bounds (k_j > 0)
    pair = (ki < 0) & (kj > 0)
    ok &= (~pair | (mi * kj >= mj * ki)).all(axis=(-2, -1))
    return ok & used[:, None] & used[None, :]


def hit_clusters(hit, ids, cluster):
    """The cluster of each ray's nearest hit (its triangle's slot over ``cluster``), -1
    for a miss."""
    ids = np.asarray(ids, np.int64)
    n_ids = int(ids.max(initial=-1)) + 1
    where = np.full(max(n_ids, 1), -1, np.int64)
    slot = np.repeat(np.arange(len(ids)), 2)
    flat = ids.reshape(-1)
    where[flat[flat >= 0]] = slot[flat >= 0] // cluster
    valid = np.asarray(hit.valid, bool)
    return np.where(valid, where[np.where(valid, hit.id, 0)], -1)


def shadow_masks(table, clusters, units):
    """The shadow pass's clusters per tile: bool (tiles, n_clusters), the union of the
    :func:`shadow_table` rows of the clusters the tile's rays hit (``clusters`` from
    :func:`hit_clusters`, raster order, whole tiles); empty for a tile with no hit."""
    table = np.asarray(table, bool)
    hc = np.asarray(clusters, np.int64).reshape(-1, units)
    rows = np.concatenate([table, np.zeros((1, table.shape[1]), bool)])   # -1: no row
    return rows[np.where(hc >= 0, hc, len(table))].any(axis=1)


def trace_shadows_stream(slots, ids, light, ds, b_hit, masks, units, cluster):
    """The streaming engine's shadow pass: per tile, the slots of the clusters its
    shadow mask names (:func:`shadow_masks`), each shadow ray's any-hit among them. Equal
    to :func:`crema_hw.model.trace_shadows` when the masks come from the table of a light
    box holding ``light`` (tested)."""
    from .shadow import occluded_by, shadow_edge_volumes
    e, a = frame_setup(slots, light)
    ids = np.asarray(ids, np.int64)
    ds = np.asarray(ds).reshape(-1, units, 3)
    bh = np.asarray(b_hit, np.int64).reshape(-1, units)
    out = np.zeros(ds.shape[:2], bool)
    for t in range(ds.shape[0]):
        sel = np.flatnonzero(np.repeat(masks[t], cluster)[:len(slots)])
        if len(sel):
            s = shadow_edge_volumes(e[sel], ds[t])
            out[t] = occluded_by(s, a[sel], bh[t], ids[sel]).any(axis=-1)
    return out.reshape(-1)
