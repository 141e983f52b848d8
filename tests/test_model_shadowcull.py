"""The shadow pass's per-tile cull (crema_hw.model.shadowcull): the culled shadow pass
changes no lit flag (random scenes on a ground of cells, lights anywhere, tiles and
clusters of several sizes), a hit point lies in its box, and the hull test is the exact
rational one-unknown linear program."""

import functools
from fractions import Fraction

import numpy as np
from hypothesis import given, settings, strategies as st

from crema_hw import model
from crema_hw.model.shadow import shadow_directions, trace_shadows
from crema_hw.model.shadowcull import (hit_offsets, hull_conditions, hull_keeps,
                                       tile_offsets, tile_shadow_masks)
from crema_hw.model.stream import cluster_boxes, cluster_order, trace_shadows_stream
from crema_hw.scene import load_scene, quantise
from crema_hw.widths import derive_shadow_widths
from conftest import star_mesh, write_scene


@functools.lru_cache(maxsize=None)
def _shadow_scene(seed, cells):
    """A star over a ground of ``cells`` x ``cells`` squares under a point light, in a
    spatial slot order."""
    import tempfile
    tmp = tempfile.mkdtemp()
    rng = np.random.default_rng(seed)
    star = star_mesh(seed % 5, subdivisions=1)
    light = [round(float(v), 3) for v in (rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5),
                                         rng.uniform(1.5, 3.0))]
    qs = quantise(load_scene(write_scene(
        tmp, star, width=32, height=16, name=f"sh{seed}", coord_bits=10, dir_bits=10,
        eye=(1.0, -2.6, 1.8), target=(0.0, 0.0, -0.6), light=f"position = {light}",
        extra=f"[ground]\ngap = 0.2\ncells = {cells}\n")))
    order = cluster_order(qs.slots, qs.slot_ids)
    return qs, qs.slots[order], qs.slot_ids[order]


def _culled_pass(qs, slots, ids, light, units, cluster, bits):
    d = model.ray_directions(qs.rays)
    hit = model.trace(slots, ids, qs.eye, d)
    ds = shadow_directions(hit, d, qs.eye, light)
    b_hit = np.where(hit.valid, hit.b, 0)
    h_lo, h_hi, tile_hit = tile_offsets(hit_offsets(ds, hit.b, hit.valid, bits), hit.valid,
                                        units)
    masks = tile_shadow_masks(cluster_boxes(slots, ids, cluster), light, h_lo, h_hi,
                              tile_hit)
    return hit, ds, b_hit, masks, tile_hit


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 30), st.sampled_from([1, 3, 6]), st.sampled_from([1, 8, 16]),
       st.sampled_from([1, 2, 4]), st.tuples(*[st.integers(-40, 40)] * 3))
def test_culled_shadow_pass_changes_no_lit_flag(seed, cells, units, cluster, move):
    """For the scene's light moved anywhere (the board's buttons), each tile's shadow
    pass over the clusters whose box meets the hull of the light and its hit points
    gives the unculled lit flags, bit for bit."""
    qs, slots, ids = _shadow_scene(seed, cells)
    light = qs.light + np.array(move)
    bits = derive_shadow_widths(qs).offset + 1      # the light may have moved away
    hit, ds, b_hit, masks, _ = _culled_pass(qs, slots, ids, light, units, cluster, bits)
    got = trace_shadows_stream(slots, ids, light, ds, b_hit, masks, units, cluster)
    want = trace_shadows(slots, ids, light, ds, b_hit)
    assert np.array_equal(got, want)
    assert hit.valid.sum() > 100 and want.sum() > 10       # hits, and some in shadow


def test_shadow_cull_leaves_out_most_clusters_and_tiles_without_hits():
    """On a ground of cells most clusters cannot shadow a tile's hit points, a tile that
    hits nothing streams none, and every tile with a hit keeps a cluster it hit (its
    own hit points lie in that cluster's box)."""
    qs, slots, ids = _shadow_scene(3, 6)
    bits = derive_shadow_widths(qs).offset
    hit, _, _, masks, tile_hit = _culled_pass(qs, slots, ids, qs.light, 8, 1, bits)
    assert (~tile_hit).any() and not masks[~tile_hit].any()
    assert masks[tile_hit].any(axis=1).all()
    assert masks[tile_hit].mean() < 0.2       # measured 0.153 (the old cluster table: 0.26)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(-(1 << 40), 1 << 40), min_size=3, max_size=3),
       st.integers(1, (1 << 40)), st.integers(1, 20))
def test_hit_offsets_bound_the_hit_point(ds, b, spare):
    """``X - L = Ds / b`` lies in ``[lo, lo + 1]`` on every axis, for any signs and
    magnitudes with enough quotient bits; a miss gives zeros."""
    bits = max(1, max(abs(v) // b for v in ds).bit_length()) + spare % 3
    lo = hit_offsets(np.array([ds], dtype=object), np.array([b]), np.array([True]), bits)[0]
    for c in range(3):
        assert lo[c] <= Fraction(ds[c], b) <= lo[c] + 1
    assert not hit_offsets(np.array([ds], dtype=object), np.array([b]), np.array([False]),
                           bits).any()


def _brute_keeps(k, m):
    """Exact rational check: some s in [0, 1] has k s <= m for all six conditions."""
    lo, hi = Fraction(0), Fraction(1)
    for kq, mq in zip(k, m):
        if kq == 0:
            if mq < 0:
                return False
        elif kq > 0:
            hi = min(hi, Fraction(int(mq), int(kq)))
        else:
            lo = max(lo, Fraction(int(mq), int(kq)))
    return lo <= hi


@settings(max_examples=400, deadline=None)
@given(st.lists(st.integers(-40, 40), min_size=12, max_size=12))
def test_hull_test_is_the_exact_linear_program(v):
    """For random boxes (touching, flat and apart) relative to the light, the hull test
    is the exact rational feasibility of its six conditions on ``s`` in ``[0, 1]``, and
    a box that only touches the hull is kept."""
    pts = np.array(v, np.int64).reshape(4, 3)
    h_lo, h_hi = np.minimum(pts[0], pts[1]), np.maximum(pts[0], pts[1]) + 1
    c_lo, c_hi = np.minimum(pts[2], pts[3]), np.maximum(pts[2], pts[3])
    k, m = hull_conditions(h_lo, h_hi, c_lo, c_hi)
    assert bool(hull_keeps(k, m)) == _brute_keeps(k, m)


def test_hull_test_touching_and_just_apart():
    """Directed: from the light at the origin to the hit box at z = -10, a box whose
    corner lies on the hull's edge is kept; one unit further out it is left out."""
    h_lo, h_hi = np.array([0, 0, -10]), np.array([2, 1, -9])
    for shift, keep in ((0, True), (1, False)):
        # at z = -5 (s from 1/2 to 5/9) the hull reaches x = 10/9
        c_lo, c_hi = np.array([1 + shift, 0, -5]), np.array([3, 1, -5])
        k, m = hull_conditions(h_lo, h_hi, c_lo, c_hi)
        assert bool(hull_keeps(k, m)) == keep == _brute_keeps(k, m)


def test_the_shadow_cull_comes_with_the_per_frame_cull(default_scene):
    """The shadow cull reads the per-frame cull's cluster boxes: a shadow design without
    the per-frame cull streams every cluster in its shadow pass too, and the default
    design's ROM carries no cull table at all (its shadow table is gone)."""
    from crema_hw.design import design_for_scene
    fs, _ = default_scene
    unculled = design_for_scene(fs, engine="stream", cull=False)
    assert unculled.shadow_cluster_masks.all() and unculled.planes is None
    d = design_for_scene(fs, engine="stream")
    assert d.shadows and d.cull_shape[0] == 0
    assert d.shadow_tile_hits.any() and (~d.shadow_tile_hits).any()
    assert d.shadow_cluster_masks[~d.shadow_tile_hits].sum() == 0
