"""The streaming engine's golden twins: the culling changes no pixel (random scenes, eyes
anywhere in the camera box, every ray of every tile including the tiles' border rays),
keeps what touches a tile's plane and leaves out what lies strictly beyond it; the
engine's order (a fold of eq. 3) equals the tree."""

import functools

import numpy as np
from hypothesis import given, settings, strategies as st

from crema_hw import model
from crema_hw.model.stream import (cluster_order, cull_masks, stream_reduce, tile_planes,
                                   trace_stream)
from crema_hw.scene import load_scene, quantise
from crema_hw.scene.records import RayBasis
from conftest import star_mesh, write_scene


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


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 7), st.sampled_from([4, 8, 16]), st.sampled_from([1, 2, 4]),
       st.tuples(*[st.integers(0, 60)] * 3), st.tuples(*[st.integers(-1, 1)] * 3))
def test_culled_frame_equals_unculled_for_every_eye_of_the_box(seed, units, cluster, half,
                                                               corner):
    """The cull table is made for the eye box ``eye +- half``; the frame from any eye in
    the box (a corner, the centre) is the unculled frame, bit for bit."""
    qs = _scene(seed % 4, 1 + seed // 4)
    order = cluster_order(qs.slots, qs.slot_ids)
    slots, ids = qs.slots[order], qs.slot_ids[order]
    lo, hi = qs.eye - np.array(half), qs.eye + np.array(half)
    masks = cull_masks(slots, ids, lo, hi, qs.rays, units, cluster)
    eye = qs.eye + np.array(corner) * np.array(half)
    d = model.ray_directions(qs.rays)
    _same(trace_stream(slots, ids, eye, d, masks, units, cluster),
          model.trace(qs.slots, qs.slot_ids, eye, d))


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
