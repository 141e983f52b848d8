"""The streaming engine's golden twins: the culling changes no pixel (random scenes, eyes
anywhere in the camera box, every ray of every tile including the tiles' border rays),
keeps what touches a tile's plane and leaves out what lies strictly beyond it; the
engine's order (a fold of eq. 3) equals the tree. (The shadow pass's cull:
``test_model_shadowcull.py``.)"""

import functools

import numpy as np
from hypothesis import assume, given, settings, strategies as st

from crema_hw import model
from crema_hw.model.stream import (cluster_order, cull_masks, stream_reduce, tile_planes,
                                   trace_stream)
from crema_hw.scene import load_scene, quantise
from crema_hw.scene.records import RayBasis
from conftest import ON_PLANE_BASIS, slot_touching_the_plane, star_mesh, write_scene


@functools.lru_cache(maxsize=None)
def _scene(seed, subdivisions):
    import tempfile
    tmp = tempfile.mkdtemp()
    return quantise(load_scene(write_scene(tmp, star_mesh(seed, subdivisions=subdivisions),
                                           width=32, height=16, name=f"s{seed}")))


def _same(got, want):
    assert (got.valid == want.valid).all()
    v = want.valid
    for f, g in zip(got[1:], want[1:]):
        assert (f[v] == g[v]).all()


@functools.lru_cache(maxsize=None)
def _close_scene(seed, subdivisions, far):
    """A star mesh seen from close by (most rays hit it) or from farther away."""
    import tempfile
    tmp = tempfile.mkdtemp()
    eye = (0.5, -4.0, 1.8) if far else (0.2, -1.7, 0.4)
    return quantise(load_scene(write_scene(tmp, star_mesh(seed, subdivisions=subdivisions),
                                           eye=eye, width=32, height=16,
                                           name=f"c{seed}")))


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 11), st.sampled_from([4, 8, 16, 32]), st.sampled_from([1, 2, 4, 8]),
       st.tuples(*[st.integers(0, 512)] * 3), st.data())
def test_culled_frame_equals_unculled_for_every_eye_of_the_box(seed, units, cluster, half,
                                                               data):
    """The cull table is made for the eye box ``eye +- half`` (up to an eighth of the
    coordinate range on each axis); the frame from any eye of the box (drawn anywhere in
    it, corners included) is the unculled frame, bit for bit. Scenes where most rays hit
    and scenes seen from afar; clusters of 1 to 8 slots, tiles of 4 to 32 rays.

    Its power, checked by mutation: a cull that keeps a cluster only for the most
    favourable eye of the box (``max`` for ``min`` over the box's corners) fails it, and
    so does one that leaves out a cluster touching a tile's plane (``<=`` for ``<``)."""
    qs = _close_scene(seed % 4, seed // 4 % 3, seed >= 8)
    order = cluster_order(qs.slots, qs.slot_ids)
    slots, ids = qs.slots[order], qs.slot_ids[order]
    half = np.array(half)
    lim = (1 << (qs.quant.coord_bits - 1)) - 1
    lo = np.clip(qs.eye - half, -lim, lim)
    hi = np.clip(qs.eye + half, -lim, lim)
    masks = cull_masks(slots, ids, lo, hi, qs.rays, units, cluster)
    corner = data.draw(st.booleans())
    if corner:
        eye = np.array([data.draw(st.sampled_from([int(a), int(b)])) for a, b in zip(lo, hi)])
    else:
        eye = np.array([data.draw(st.integers(int(a), int(b))) for a, b in zip(lo, hi)])
    d = model.ray_directions(qs.rays)
    want = model.trace(qs.slots, qs.slot_ids, eye, d)
    _same(trace_stream(slots, ids, eye, d, masks, units, cluster), want)


def test_culling_property_scenes_are_mostly_hit():
    """The close scenes of the property above: most rays hit, so a wrong cull shows."""
    for seed in range(4):
        qs = _close_scene(seed, 1, False)
        hit = model.trace(qs.slots, qs.slot_ids, qs.eye, model.ray_directions(qs.rays))
        assert hit.valid.mean() > 0.5


def test_culling_leaves_out_most_of_a_mesh_for_small_tiles():
    qs = _scene(1, 2)
    order = cluster_order(qs.slots, qs.slot_ids)
    masks = cull_masks(qs.slots[order], qs.slot_ids[order], qs.eye, qs.eye, qs.rays, 8, 4)
    assert masks.mean() < 0.5 and masks.any(axis=1).sum() >= masks.shape[0] // 8


def test_tile_planes_hold_every_quantised_direction_of_their_tile():
    qs = _scene(2, 1)
    d = model.ray_directions(qs.rays).reshape(-1, 8, 3).astype(object)
    planes = tile_planes(qs.rays, 8)
    assert sum(len(p) for p in planes) >= 3 * len(planes)
    for t, tp in enumerate(planes):
        for n in tp:
            assert min(d[t] @ n) >= 0


# a hand-made camera: D(x, y) = ((-16 + 4x, 40, 8 - 4y)) >> 2, tiles of four rays (half rows)
RAYS = RayBasis(d0=(-16, 40, 8), du=(4, 0, 0), dv=(0, 0, -4), frac_bits=2, width=8,
                height=4)


def _mask_of(tri):
    slots = np.array([list(tri) + [tri[2]]], np.int64)     # one slot, one triangle
    ids = np.array([[0, -1]], np.int64)
    return cull_masks(slots, ids, (0, 0, 0), (0, 0, 0), RAYS, 4, 1)[:, 0]


def test_tile_zero_has_the_plane_of_the_row_above():
    """Tile 0 (y = 0, x = 0..3): the row plane of y = -1 through the eye is
    ``n = (0, 48, -160)``: every ray of the tile has ``n . D = 160``."""
    planes = tile_planes(RAYS, 4)
    assert any(list(n) == [0, 48, -160] for n in planes[0])


def test_a_triangle_touching_a_tile_plane_is_kept_and_one_beyond_it_is_left_out():
    """Conservative at equality: a vertex exactly on tile 0's upper plane (n . X = n . P)
    keeps the slot; the same triangle one unit beyond is left out of tile 0 (and of tile
    1, the other half of the row, whose upper plane is the same)."""
    touching = ((0, 30, 9), (-5, 30, 12), (5, 30, 12))      # n . X = 0, -480, -480
    beyond = ((0, 29, 9), (-5, 29, 12), (5, 29, 12))         # n . X = -48, ...
    assert _mask_of(touching)[0]
    m = _mask_of(beyond)
    assert not m[0] and not m[1]
    # and nothing that can be hit is ever left out: the frames agree
    for tri in (touching, beyond, ((-20, 40, 2), (20, 40, 2), (0, 40, -30))):
        slots = np.array([list(tri) + [tri[2]]], np.int64)
        ids = np.array([[0, -1]], np.int64)
        masks = cull_masks(slots, ids, (0, 0, 0), (0, 0, 0), RAYS, 4, 1)
        d = model.ray_directions(RAYS)
        _same(trace_stream(slots, ids, np.zeros(3, np.int64), d, masks, 4, 1),
              model.trace(slots, ids, np.zeros(3, np.int64), d))


# The camera of ON_PLANE_BASIS: every ray of tile 0 lies on that tile's upper plane.
ON_PLANE = RayBasis(**ON_PLANE_BASIS, height=4)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 3), st.integers(1, 40), st.tuples(st.integers(-6, 6), st.integers(-3, 3)),
       st.tuples(st.integers(-9, 9), st.integers(1, 30), st.integers(-9, 9)))
def test_a_ray_on_a_tile_plane_hits_what_touches_the_plane(x0, t, v, w):
    """Rays that lie exactly on their tile's side plane (``n . D = 0``) hit a triangle
    whose edge lies in that plane and whose third vertex lies behind it: the cull keeps the
    slot (``max n . X = n . P`` is not separation) and the culled frame is the unculled
    one. The property that fails a cull using ``<=`` for ``<``."""
    planes = tile_planes(ON_PLANE, 4)[0]
    d = model.ray_directions(ON_PLANE)
    assert any((d[:4].astype(object) @ n == 0).all() for n in planes)
    slots, ids = slot_touching_the_plane(t * d[x0], v, w)   # through a point of ray x0
    eye = np.zeros(3, np.int64)
    want = model.trace(slots, ids, eye, d)
    assume(want.valid[x0])                           # not parallel, not degenerate
    masks = cull_masks(slots, ids, eye, eye, ON_PLANE, 4, 1)
    assert masks[0, 0]
    _same(trace_stream(slots, ids, eye, d, masks, 4, 1), want)


def test_a_triangle_in_a_plane_through_the_eye_is_kept():
    """All three vertices on the plane: seen edge-on, never hit, but the rule keeps it."""
    assert _mask_of(((-10, 30, 9), (10, 30, 9), (0, 60, 18)))[0]


def test_empty_clusters_are_always_left_out():
    slots = np.zeros((2, 4, 3), np.int64)
    ids = np.full((2, 2), -1, np.int64)
    assert not cull_masks(slots, ids, (0, 0, 0), (0, 0, 0), RAYS, 4, 1).any()


def test_stream_order_equals_the_tree_on_ties():
    """Exact ties (same t) resolved by the lower id in any stream order."""
    h = model.Hit(np.array([[True, True, True, False]]), np.array([[6, 3, 9, 0]]),
                  np.array([[4, 2, 6, 1]]), np.array([[7, 5, 2, -1]]),
                  np.array([[False, True, False, False]]))
    for perm in ([0, 1, 2, 3], [3, 2, 1, 0], [1, 3, 0, 2]):
        hp = model.Hit(*(f[:, perm] for f in h))
        got = stream_reduce(hp)
        assert int(got.id[0]) == 2 and int(got.a[0]) == 9
    assert int(model.tree_reduce(h).id[0]) == 2


def test_cluster_order_is_a_permutation_with_empty_slots_last():
    qs = _scene(3, 1)
    ids = qs.slot_ids.copy()
    ids[[0, 5]] = -1
    order = cluster_order(qs.slots, ids)
    assert sorted(order) == list(range(len(ids)))
    assert set(order[-2:]) == {0, 5}


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 6), st.integers(1, 12), st.sampled_from([1, 2, 4]),
       st.floats(0.0, 0.6), st.integers(0, 2 ** 32 - 1))
def test_queue_twin_by_candidates_equals_clock_by_clock(units, slots, cluster, rate, seed):
    """The golden twin of the three-MAC units' hit queues (at timings of the engine's
    kind: the drain long enough for a tile's last candidate to be seen busy): where no
    queue reaches the hold level, the swap worked out from each unit's candidates is the clock-by-clock
    simulation's; with a hold level of one, every second candidate of a unit holds the
    stream, and the tile takes at least as long as without holds (a hold only delays)."""
    from crema_hw.model.stream import _queues_by_clock, _queues_unheld, queue_delay
    from crema_hw.spec import QueueTiming
    rng = np.random.default_rng(seed)
    valid = rng.random((units, slots)) < rate
    t = QueueTiming(clocks_per_slot=5, cluster=cluster, reach=19, gather=2,
                    hold_level=1000, compare=12, drain=19 - 5 + 2 + 2)
    starts = [(k // cluster) * (1 + cluster * 5) + (k % cluster) * 5 for k in range(slots)]
    end = starts[-1] + 5 + t.drain
    free = queue_delay(valid, t)
    assert free >= 0
    if valid.any():
        fast = _queues_unheld(valid, starts, t)
        assert fast is not None and max(0, fast - end) == free
        assert _queues_by_clock(valid, t) - end == free
    else:
        assert free == 0
    held = queue_delay(valid, t._replace(hold_level=1))
    assert held >= free
    if (valid.sum(axis=1) >= 2).any():
        assert _queues_unheld(valid, starts, t._replace(hold_level=1)) is None


def test_queue_twin_refuses_a_drain_shorter_than_the_candidates_way():
    from crema_hw.model.stream import queue_delay
    from crema_hw.spec import QueueTiming
    t = QueueTiming(clocks_per_slot=5, cluster=2, reach=19, gather=2, hold_level=8,
                    compare=12, drain=17)
    import pytest
    with pytest.raises(ValueError, match="drain of 17 clocks"):
        queue_delay(np.ones((2, 3), bool), t)
