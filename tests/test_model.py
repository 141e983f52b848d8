"""The golden model against exact rational arithmetic, plus the directed cases that break
ray tracers: shared edges and vertices, parallel rays, degenerate triangles, exact ties."""

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from crema_hw import model
from crema_hw.scene import load_scene, quantise
from conftest import star_mesh, write_scene
import oracle

BIG = (1 << 62) - 1


@given(st.integers(0, BIG), st.integers(0, BIG))
def test_wide_mul_is_exact(x, y):
    hi, lo = model.wide_mul(np.array([x]), np.array([y]))
    assert (int(hi[0]) << 62) + int(lo[0]) == x * y
    assert 0 <= int(lo[0]) < 1 << 62


@given(st.integers(1, BIG), st.integers(1, BIG), st.integers(1, BIG), st.integers(1, BIG),
       st.integers(0, 9), st.integers(0, 9))
def test_closer_is_eq3_with_lower_id_on_ties(a1, b1, a2, b2, i1, i2):
    got = model.closer(np.array([a1]), np.array([b1]), np.array([i1]),
                       np.array([a2]), np.array([b2]), np.array([i2]))[0]
    f1, f2 = Fraction(a1, b1), Fraction(a2, b2)
    assert got == (f1 < f2 or (f1 == f2 and i1 < i2))


@given(st.integers(1, 1 << 40), st.integers(1, 1 << 40), st.integers(1, 64))
def test_narrow_keeps_ratio_roughly_and_is_exact_when_off(a, b, bits):
    an, bn = model.narrow(np.array([a]), np.array([b]), None)
    assert (an[0], bn[0]) == (a, b)
    an, bn = model.narrow(np.array([a]), np.array([b]), bits)
    assert max(int(an[0]), int(bn[0])).bit_length() <= bits
    sh = max(0, max(a, b).bit_length() - bits)
    assert (an[0], bn[0]) == (a >> sh, b >> sh)


coords = st.integers(-2000, 2000)
vec = st.tuples(coords, coords, coords)


weight = st.integers(0, 5)


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(vec, vec, vec, vec), min_size=1, max_size=5), vec,
       st.lists(st.tuples(st.integers(-300, 300), st.integers(-300, 300),
                          st.integers(-300, 300)), min_size=1, max_size=6),
       st.lists(st.tuples(st.integers(0, 4), st.booleans(), weight, weight, weight),
                min_size=1, max_size=6),
       st.booleans())
def test_trace_matches_rational_oracle(slot_list, eye, dirs, aims, lone_last):
    """Random rays and, as many, rays aimed at a point of a triangle (integer barycentric
    weights, vertices and edges included), so most cases hit something."""
    slots = np.array(slot_list, np.int64)
    n = len(slots)
    ids = np.array([[2 * i, 2 * i + 1] for i in range(n)], np.int64)
    if lone_last:
        ids[-1, 1] = -1
    aimed = []
    for k, second, w1, w2, w3 in aims:
        tri = slots[k % n][[2, 1, 3] if second else [0, 1, 2]]
        wsum = w1 + w2 + w3 or 1
        aimed.append(w1 * tri[0] + w2 * tri[1] + w3 * tri[2] - wsum * np.array(eye))
    d = np.array(list(dirs) + aimed, np.int64)
    hit = model.trace(slots, ids, np.array(eye), d)
    tree = model.trace(slots, ids, np.array(eye), d, mirror_tree=True)
    eq3 = model.trace(slots, ids, np.array(eye), d, use_eq3=True)
    for f, g, h in zip(hit, tree, eq3):
        assert np.array_equal(f, g) and np.array_equal(f, h)
    tris = oracle.slot_triangles(slots, ids)
    for k in range(len(d)):
        want = oracle.nearest(eye, d[k], tris)
        if want is None:
            assert not hit.valid[k]
        else:
            assert hit.valid[k] and hit.id[k] == want[0]
            assert Fraction(int(hit.a[k]), int(hit.b[k])) == want[1]


def test_tree_shape_counts_selectors_and_stages():
    for n in range(1, 70):
        stages = model.tree_shape(n)
        assert sum(k for k, _ in stages) == n - 1
        assert len(stages) == (n - 1).bit_length()


def _closed_scene(seed, coord_bits=12):
    fs = load_scene(write_scene_mem(seed))
    fs.coord_bits = coord_bits
    return quantise(fs)


def write_scene_mem(seed):
    import tempfile
    d = tempfile.mkdtemp()
    return write_scene(d, star_mesh(seed, subdivisions=1))


def _aim(qs, points2):
    """Directions from the eye through points given at twice their coordinates."""
    return np.asarray(points2, np.int64) - 2 * qs.eye


@pytest.mark.parametrize("seed", range(5))
def test_rays_through_shared_edges_and_vertices_never_leak(seed):
    qs = _closed_scene(seed)
    tris = oracle.slot_triangles(qs.slots, qs.slot_ids)
    edges, verts = set(), set()
    for a, b, c in tris.values():
        for u, v in ((a, b), (b, c), (c, a)):
            edges.add(tuple(sorted((tuple(u), tuple(v)))))
        verts.update(map(tuple, (a, b, c)))
    # through edge midpoints (2*mid = u + v) and through edge points at 1/4, and vertices
    targets = []
    for u, v in edges:
        u, v = np.array(u), np.array(v)
        targets.append(u + v)                         # midpoint, doubled
        targets.append((3 * u + v) // 2 if np.all((3 * u + v) % 2 == 0) else u + v)
    targets += [2 * np.array(v) for v in verts]
    d = _aim(qs, targets)
    hit = model.trace(qs.slots, qs.slot_ids, qs.eye, d)
    assert hit.valid.all(), f"{np.count_nonzero(~hit.valid)} leaks"
    # and each such ray reports the exact nearest surface
    for k in range(0, len(d), 7):
        want = oracle.nearest(qs.eye, d[k], tris)
        assert hit.id[k] == want[0]


def test_rays_parallel_to_a_triangle_never_hit_it():
    slots = np.array([[[0, 0, 0], [100, 0, 0], [0, 100, 0], [100, 100, 0]]], np.int64)
    ids = np.array([[0, 1]])
    eye = np.array([-50, 30, 0])   # in the plane z = 0
    d = np.array([[1, 0, 0], [3, 1, 0], [1, 1, 0], [7, -2, 0]])
    hit = model.trace(slots, ids, eye, d)
    assert not hit.valid.any()
    eye = np.array([-50, 30, 5])    # above the plane, rays parallel to it
    assert not model.trace(slots, ids, eye, d).valid.any()


def test_degenerate_slots_never_hit():
    rng = np.random.default_rng(0)
    p = rng.integers(-100, 100, (3,))
    q = rng.integers(-100, 100, (3,))
    # collinear, repeated and all-equal vertices
    slots = np.array([[p, q, 2 * q - p, 3 * q - 2 * p], [p, p, q, q], [p, p, p, p]], np.int64)
    ids = np.array([[0, 1], [2, 3], [4, 5]])
    eye = np.array([300, -200, 150])
    d = rng.integers(-500, 500, (500, 3))
    d[:20] = (p + q) - 2 * eye   # aimed right at the degenerate segment
    assert not model.trace(slots, ids, eye, d).valid.any()


def test_exact_ties_pick_the_lower_id_whatever_the_slot_order():
    tri = [[0, 0, 0], [100, 0, 0], [0, 100, 0], [0, 100, 0]]
    slots = np.array([tri, tri, tri], np.int64)
    eye = np.array([10, 10, 50])
    d = np.array([[0, 0, -1], [1, 2, -10], [1, 0, -3]])
    for order in ([[7, -1], [3, -1], [5, -1]], [[3, -1], [5, -1], [7, -1]],
                  [[5, -1], [7, -1], [3, -1]]):
        ids = np.array(order)
        for mirror in (False, True):
            hit = model.trace(slots, ids, eye, d, mirror_tree=mirror)
            assert hit.valid.all() and (hit.id == 3).all()


def test_pair_choice_inside_one_processor_uses_eq3():
    # two triangles of one slot folded so the ray meets both; the nearer must win
    slots = np.array([[[0, 0, 0], [100, 0, 0], [0, 100, 0], [100, 100, 40]]], np.int64)
    eye = np.array([60, 60, 200])
    d = np.array([[0, 0, -1], [-1, -1, -4]])
    for ids in ([[0, 1]], [[1, 0]]):
        hit = model.trace(slots, np.array(ids), eye, d)
        tris = oracle.slot_triangles(slots, np.array(ids))
        for k in range(len(d)):
            assert hit.id[k] == oracle.nearest(eye, d[k], tris)[0]


def test_extreme_magnitudes_stay_exact():
    m = (1 << 17) - 1                      # 18-bit coordinates, the largest accepted
    slots = np.array([[[-m, -m, -m], [m, -m, -m], [-m, m, -m], [m, m, m]]], np.int64)
    ids = np.array([[0, 1]])
    eye = np.array([m, m, -m + 1])
    dm = (1 << 17) - 1
    d = np.array([[-dm, -dm, -1], [-dm, -dm + 1, -3], [-1, -dm, -7]])
    hit = model.trace(slots, ids, eye, d)
    tris = oracle.slot_triangles(slots, ids)
    for k in range(len(d)):
        want = oracle.nearest(eye, d[k], tris)
        assert (want is None) == (not hit.valid[k])
        if want:
            assert Fraction(int(hit.a[k]), int(hit.b[k])) == want[1] and hit.id[k] == want[0]


def test_ray_generator_uses_adders_only_form(default_scene):
    _, qs = default_scene
    r = qs.rays
    d = model.ray_directions(r).reshape(r.height, r.width, 3)
    # incremental accumulation (what the hardware does: a row register stepped by DV, a
    # pixel register stepped by DU) equals the closed form at every pixel
    du, dv = np.array(r.du, np.int64), np.array(r.dv, np.int64)
    row = np.array(r.d0, np.int64)
    walked = np.empty_like(d)
    for y in range(r.height):
        pix = row.copy()
        for x in range(r.width):
            walked[y, x] = pix >> r.frac_bits
            pix = pix + du
        row = row + dv
    assert np.array_equal(walked, d)
    assert np.abs(d).max() < 1 << (qs.quant.dir_bits - 1)


def test_pixel_pack_round_trip():
    words = np.arange(1 << 16, dtype=np.uint16)
    rgb = model.unpack_pixel(words)
    assert np.array_equal(model.pack_pixel(rgb), words)


def test_shade_depth_is_monotone_in_t():
    a = np.array([10, 20, 30, 40, 50], np.int64) * 1000
    b = np.full(5, 1000, np.int64)
    hit = model.Hit(np.ones(5, bool), a, b, np.zeros(5, np.int64), np.zeros(5, bool))
    out = model.shade(hit, np.zeros((1, 2, 3), np.uint8), (0, 0, 0), "depth", (25, 250, 0))
    grey = out[:, 0].astype(int)
    assert list(grey) == sorted(grey, reverse=True) and grey[0] == 255 and grey[-1] < 255


def test_shade_diffuse_picks_side_colour():
    colors = np.array([[[10, 20, 30], [40, 50, 60]]], np.uint8)
    hit = model.Hit(np.array([True, True, False]), np.ones(3, np.int64), np.ones(3, np.int64),
                    np.array([0, 0, -1]), np.array([False, True, False]))
    out = model.shade(hit, colors, (1, 2, 3))
    assert out.tolist() == [[10, 20, 30], [40, 50, 60], [1, 2, 3]]


@settings(max_examples=300, deadline=None)
@given(st.tuples(vec, vec, vec, vec), vec,
       st.lists(st.tuples(st.integers(-40, 40), st.integers(-40, 40), st.integers(-40, 40)),
                min_size=1, max_size=8), st.booleans())
def test_fold_rule_pair_choice_equals_eq3(slot, eye, dirs, swap):
    """Folded pairs seen from anywhere: the multiplication-free choice equals eq. 3."""
    slots = np.array([slot], np.int64)
    ids = np.array([[1, 0]] if swap else [[0, 1]])
    d = np.array(dirs, np.int64)
    # aim half of the rays at the two triangles' centroids so both get hit often
    a, b, c, dd = (np.array(v) for v in slot)
    d[::2] = 3 * (a + b + c) - 9 * np.array(eye) if len(d) > 1 else d[::2]
    d[1::4] = 3 * (c + b + dd) - 9 * np.array(eye) if len(d) > 2 else d[1::4]
    e, av = model.frame_setup(slots, eye)
    s = model.edge_volumes(e, d)
    fold = model.slot_folds(slots)
    h1 = model.nano_processor(s, av, ids, fold)
    h2 = model.nano_processor(s, av, ids, fold, use_eq3=True)
    for f, g in zip(h1, h2):
        assert np.array_equal(f, g)


def test_fold_rule_on_shared_edge_and_coplanar_pairs():
    # coplanar pair (fold 0) and a ray exactly through the shared edge of a folded pair
    flat = [[0, 0, 0], [100, 0, 0], [0, 100, 0], [100, 100, 0]]
    roof = [[0, 0, 0], [100, 0, 0], [0, 100, 0], [100, 100, 60]]
    for slot in (flat, roof):
        slots = np.array([slot], np.int64)
        eye = np.array([30, 20, 200])
        d = np.array([[100, 100, 0]]) - 2 * eye      # through the midpoint of BC, doubled
        for ids in ([[4, 2]], [[2, 4]]):
            hit = model.trace(slots, np.array(ids), eye, d)
            assert hit.valid[0] and hit.id[0] == 2
    assert list(model.slot_folds(np.array([flat, roof]))) == [0, 1]


def test_nearest_is_exact_among_float_ties():
    """Many hits of one ray whose t differ below float64 resolution: the float pre-choice
    keeps them all, eq. 3 picks the exact nearest (and the lower id on an exact tie)."""
    rng = np.random.default_rng(5)
    n = 48
    big = (1 << 60) + rng.integers(0, 1 << 20, n)
    a = big + rng.integers(-3, 4, n)          # t = a/b differ in the 18th digit
    b = big.copy()
    a[7], b[7] = 2 * b[3], 2 * b[3]           # t = 1 exactly, as two others
    a[3] = b[3]
    a[11], b[11] = 3 * b[20], 3 * b[20]
    ids = rng.permutation(n)
    hits = model.Hit(np.ones((1, n), bool), a[None], b[None], ids[None],
                     np.zeros((1, n), bool))
    got = model.nearest(hits)
    want = model.tree_reduce(hits)
    assert (got.a[0], got.b[0], got.id[0]) == (want.a[0], want.b[0], want.id[0])
    from fractions import Fraction
    best = min(range(n), key=lambda k: (Fraction(int(a[k]), int(b[k])), ids[k]))
    assert got.id[0] == ids[best]
