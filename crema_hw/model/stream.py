"""Golden twins of the streaming engine (:class:`crema_hw.gateware.StreamEngine`): the
spatial order of the slots, the tiles' culling masks, and the engine's order of work.

The engine keeps one ray per ray unit: a *tile* is ``units`` consecutive rays in the ray
generator's order (square blocks of pixels, :func:`crema_hw.scene.tiles.tile_pixels`;
strips of ``units`` pixels of a row where the ROM holds the cull table), so the rays ``d``
these functions take are in that order. For each tile
the slot tables of the *clusters* (``cluster`` consecutive slots in a spatial order) that
the tile's mask names stream past every unit; each unit folds the candidates into its
running nearest hit with eq. 3, one slot after another.

Culling changes no pixel (the per-frame cull's twin :func:`crema_hw.model.cull.frame_masks`,
the ROM table's :func:`cull_masks`; the shadow pass's
:func:`crema_hw.model.shadowcull.tile_shadow_masks` proves it by a hull instead): a cluster
is left out of a tile only when a
plane through the eye proves that no ray of the tile can meet any of its triangles, in
exact integer arithmetic on the quantised directions themselves (truncation included). The nearest hit under eq. 3 with the id tie-break is a
total order, so a subset of the slots that still holds every slot a ray can hit gives the
same nearest hit, in any order (:func:`trace_stream` equals :func:`crema_hw.model.trace`,
tested on random scenes and eyes).
"""

import numpy as np

from .nano import edge_volumes, frame_setup, nano_processor
from .select import Hit, selector
from ..scene.cull import (PLANE_MARGINS, cluster_boxes, cluster_order, cull_masks,
                          tile_directions, tile_planes)
from ..spec import slot_folds
from .shadow import occluded_by, shadow_edge_volumes

__all__ = ["stream_reduce", "trace_stream",
           "trace_shadows_stream", "queue_delay", "stream_candidates", "stream_clocks",
           # the scene compiler's culling, which the engine's twin streams
           "cluster_order", "tile_directions", "tile_planes", "cull_masks", "PLANE_MARGINS",
           "cluster_boxes"]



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

def trace_shadows_stream(slots, ids, light, ds, b_hit, masks, units, cluster):
    """The streaming engine's shadow pass: per tile, the slots of the clusters its
    shadow mask names (:func:`crema_hw.model.shadowcull.tile_shadow_masks`), each shadow
    ray's any-hit among them. Equal to :func:`crema_hw.model.trace_shadows` (tested)."""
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
