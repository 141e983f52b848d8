"""Shadows in the golden model (crema_hw.model.shadow): the exact rational oracle, the
float64 reference renderer, and the directed cases that break shadow rays (contact
shadows, terminators, shared edges of an occluder, self-shadowing, a light on a plane,
inside a closed mesh, at the eye)."""

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings, strategies as st

import oracle
from conftest import box_on_plane, fits, report_box_scene, star_mesh, write_scene
from crema_hw import model, reference
from crema_hw.errors import CremaError
from crema_hw.model.shadow import occluded_by, shadow_directions, trace_shadows
from crema_hw.model import edge_volumes, frame_setup
from crema_hw.scene import load_scene, quantise
from crema_hw.widths import derive_shadow_widths


def _scene(tmp_path, mesh, light, **kw):
    path = write_scene(tmp_path, mesh, light=f"position = {list(map(float, light))}", **kw)
    fs = load_scene(path)
    return fs, quantise(fs)


def _exact_lit(qs, frame, d):
    """The rational oracle's lit flags: hit point exactly ``P + (a/b) D``, shadowed when the
    open segment from the light meets any triangle."""
    tris = oracle.slot_triangles(qs.slots, qs.slot_ids)
    hit = frame.hit
    out = np.zeros(len(d), bool)
    for k in np.flatnonzero(hit.valid):
        x = oracle.hit_point(qs.eye, d[k], hit.a[k], hit.b[k])
        out[k] = not oracle.segment_blocked(qs.light, x, tris)
    return out


def test_shadow_direction_is_a_positive_multiple_of_x_minus_l():
    hit = model.Hit(np.array([True, True, False]), np.array([3, 5, 0]), np.array([4, 2, 0]),
                    np.array([0, 1, -1]), np.array([False, False, False]))
    d = np.array([[1, 2, 3], [-4, 0, 7], [9, 9, 9]])
    eye, light = np.array([10, -3, 2]), np.array([-1, 4, 6])
    ds = shadow_directions(hit, d, eye, light)
    for k in range(2):
        x = eye * hit.b[k] + hit.a[k] * d[k]                 # b X
        assert np.array_equal(ds[k], x - hit.b[k] * light)   # b (X - L)
    assert np.array_equal(ds[2], [0, 0, 0])


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10**6), st.integers(0, 2))
def test_lit_matches_the_rational_oracle(tmp_path_factory, seed, where):
    """Every pixel's lit flag equals the exact rational segment test (random closed
    meshes on a ground plane, random lights above, beside and inside the bounds)."""
    tmp = tmp_path_factory.mktemp("sh")
    rng = np.random.default_rng(seed)
    star = star_mesh(seed % 97, subdivisions=0)
    star.apply_translation((0, 0, 1.2))
    plane = trimesh.Trimesh(np.array([[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]], float),
                            np.array([[0, 1, 2], [0, 2, 3]]), process=False)
    mesh = trimesh.util.concatenate([star, plane])
    light = [(rng.uniform(-1, 1), rng.uniform(-1, 1), 3.0),
             (2.0, rng.uniform(-1, 1), rng.uniform(0.2, 2)),
             (0.0, 0.0, 1.2)][where]
    fs, qs = _scene(tmp, mesh, light, width=20, height=14, coord_bits=8, dir_bits=8,
                    eye=(1.5, -4, 3), target=(0, 0, 0.6))
    frame = model.render(qs)
    d = model.ray_directions(qs.rays)
    assert frame.hit.valid.sum() > 50
    want = _exact_lit(qs, frame, d)
    assert np.array_equal(frame.lit.ravel(), want)


def test_contact_shadow_of_a_box_on_a_plane(tmp_path):
    """The box's shadow reaches its foot; the model agrees with the float64 reference."""
    fs, qs = _scene(tmp_path, box_on_plane(), (-1.5, 1.0, 3.0), width=128, height=64,
                    coord_bits=10, dir_bits=10, eye=(3, -4, 3), target=(0, 0, 0.3))
    frame = model.render(qs)
    ids64, _, lit64 = reference.render_float64(fs)
    ground = frame.ids >= 12                       # the plane's two triangles come last
    shadow = ground & ~frame.lit
    assert shadow.sum() > 100
    # contact: a ground pixel in shadow next to a pixel of the box
    box = (frame.ids >= 0) & (frame.ids < 12)
    near_box = np.zeros_like(box)
    near_box[:, 1:] |= box[:, :-1]
    near_box[:, :-1] |= box[:, 1:]
    near_box[1:] |= box[:-1]
    near_box[:-1] |= box[1:]
    assert (shadow & near_box).sum() > 5
    both = (frame.ids == ids64) & (ids64 >= 0)
    assert (frame.lit[both] != lit64[both]).mean() < 0.02
    # shadowed pixels take the ambient colour, lit ones the full one
    k = np.flatnonzero(shadow.ravel())[0]
    tid, back = frame.hit.id[k], int(frame.hit.back[k])
    assert tuple(frame.rgb.reshape(-1, 3)[k]) == tuple(model.unpack_pixel(model.pack_pixel(
        qs.dark_colors[tid, back])))


def test_sphere_terminator_and_no_acne(tmp_path):
    """A convex sphere: every pixel whose triangle faces the light is lit (no acne); every
    pixel whose triangle faces away is in shadow (the near side blocks it)."""
    sphere = trimesh.creation.icosphere(subdivisions=2)
    fs, qs = _scene(tmp_path, sphere, (-3.0, -2.0, 2.0), width=64, height=48,
                    coord_bits=10, dir_bits=10, eye=(2, -4, 1), target=(0, 0, 0))
    tris = oracle.slot_triangles(qs.slots, qs.slot_ids)
    verts = np.unique(qs.slots.reshape(-1, 3), axis=0)
    # the quantised sphere is convex: every vertex on or inside every triangle's plane
    facing = {}
    for tid, (a, b, c) in tris.items():
        a, b, c = (np.array(x, np.int64) for x in (a, b, c))
        n = np.cross(b - a, c - a)
        side = (verts - a) @ n
        outward = 1 if side.max() <= 0 else -1
        assert (outward * side <= 0).all()
        facing[tid] = int(outward * n @ (qs.light - a))
    frame = model.render(qs)
    ids = frame.ids.ravel()
    lit = frame.lit.ravel()
    hit = ids >= 0
    toward = np.array([facing.get(i, 0) > 0 for i in ids]) & hit
    away = np.array([facing.get(i, 0) < 0 for i in ids]) & hit
    assert toward.sum() > 100 and away.sum() > 50
    assert lit[toward].all()            # 0 self-shadowed pixels facing the light
    assert not lit[away].any()          # the terminator: the far side is in shadow


def _octahedron(r):
    v = np.array([[r, 0, 0], [-r, 0, 0], [0, r, 0], [0, -r, 0], [0, 0, r], [0, 0, -r]],
                 np.int64)
    faces = [(0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4), (2, 0, 5), (1, 2, 5), (3, 1, 5),
             (0, 3, 5)]
    return v, faces


def test_no_light_leaks_through_the_shared_edges_of_a_closed_occluder():
    """Shadow rays aimed exactly through every shared edge (its midpoint and quarter
    points) and every vertex of a closed octahedron are stopped: 0 leaks."""
    from crema_hw.scene.pairing import pair_triangles
    v, faces = _octahedron(40)
    slots_list = pair_triangles(np.array(faces))
    corner = np.array([c for c, _ in slots_list]).reshape(-1, 4)
    ids = np.array([t for _, t in slots_list]).reshape(-1, 2)
    slots = v[corner]
    light = np.array([3, 5, 200], np.int64)
    targets = []
    edges = {tuple(sorted((f[i], f[(i + 1) % 3]))) for f in faces for i in range(3)}
    for i, j in edges:
        for w in (1, 2, 3):         # Q = V_i + w/4 (V_j - V_i); X = 2 Q - L, exact
            q4 = 4 * v[i] + w * (v[j] - v[i])
            targets.append((q4 * 2 - 4 * light, 4))
    for i in range(len(v)):
        targets.append((2 * v[i] - light, 1))
    # a ray P + (a/b) D with P = L, D = X - L (times the denominator), a = b = 1
    ds = np.array([x - s * light for x, s in targets])
    leaks = ~trace_shadows(slots, ids, light, ds, np.ones(len(ds), np.int64))
    # rays through the vertex opposite the light only touch it from outside the solid:
    # the top vertex (0, 0, 40) and the grazing ones are in the count too: each ray passes
    # the closed surface at its target point Q, so a triangle is met before X
    assert leaks.sum() == 0, f"{leaks.sum()} of {len(ds)} shadow rays leak"


def test_light_on_a_triangle_plane_never_shadows_through_that_triangle():
    """A triangle whose plane holds the light has a' = 0: it never occludes, whatever the
    ray; a triangle off the plane does."""
    slots = np.array([[[0, 0, 0], [10, 0, 0], [0, 10, 0], [10, 10, 0]]], np.int64)
    ids = np.array([[0, 1]])
    e, a = frame_setup(slots, np.array([30, 30, 0]))
    assert (a == 0).all()
    rng = np.random.default_rng(1)
    ds = rng.integers(-50, 50, (200, 3))
    s = edge_volumes(e, ds)
    assert not occluded_by(s, a, np.ones(200, np.int64), ids).any()
    e, a = frame_setup(slots, np.array([3, 3, 20]))
    s = edge_volumes(e, np.array([[0, 0, -40]]))           # straight down through it
    assert occluded_by(s, a, np.ones(1, np.int64), ids).any()


def test_light_on_the_ground_plane_renders_and_matches_the_oracle(tmp_path):
    fs, qs = _scene(tmp_path, box_on_plane(), (-1.8, 0.3, 0.0), width=24, height=16,
                    coord_bits=8, dir_bits=8, eye=(3, -4, 3), target=(0, 0, 0.3))
    frame = model.render(qs)
    d = model.ray_directions(qs.rays)
    assert np.array_equal(frame.lit.ravel(), _exact_lit(qs, frame, d))
    ground = frame.ids >= 12
    assert ground.any()


def test_light_inside_a_closed_box(tmp_path):
    """The light inside a closed box over a ground plane: every ground pixel is in shadow
    (0 leaks), and the agreement with the rational oracle is exact."""
    fs, qs = _scene(tmp_path, box_on_plane(lift=0.3), (0.1, -0.05, 0.8), width=48,
                    height=32, coord_bits=9, dir_bits=9, eye=(3, -4, 3), target=(0, 0, 0.3))
    frame = model.render(qs)
    ground = frame.ids >= 12
    assert ground.sum() > 100
    assert not frame.lit[ground].any()
    d = model.ray_directions(qs.rays)
    assert np.array_equal(frame.lit.ravel(), _exact_lit(qs, frame, d))


def test_light_at_the_eye_casts_no_visible_shadow(tmp_path):
    fs, qs = _scene(tmp_path, box_on_plane(), (3.0, -4.0, 3.0), width=64, height=48,
                    coord_bits=10, dir_bits=10, eye=(3, -4, 3), target=(0, 0, 0.3))
    assert np.array_equal(qs.light, qs.eye)
    frame = model.render(qs)
    assert frame.hit.valid.sum() > 500
    assert np.array_equal(frame.lit, frame.ids >= 0)


def test_random_scenes_agree_with_the_float64_reference(tmp_path):
    """Across random scenes the exact shadows agree with the float64 reference on almost
    every pixel both see on the same triangle (the rest sit on shadow borders, moved by the
    quantisation of the vertices, the eye and the light)."""
    rates = []
    for seed in range(4):
        mesh = trimesh.util.concatenate([star_mesh(seed).apply_translation((0, 0, 1.2)),
                                         box_on_plane(size=0.01, ground=2.5)])
        rng = np.random.default_rng(seed)
        light = (rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5), 3.5)
        fs, qs = _scene(tmp_path, mesh, light, width=64, height=40, coord_bits=12,
                        dir_bits=12, eye=(1.5, -4, 3), target=(0, 0, 0.6), name=f"r{seed}")
        frame = model.render(qs)
        ids64, _, lit64 = reference.render_float64(fs)
        both = (frame.ids == ids64) & (ids64 >= 0)
        assert both.sum() > 300
        assert (~lit64[both]).sum() > 20           # shadows are there to compare
        rates.append((frame.lit[both] != lit64[both]).mean())
    assert max(rates) < 0.03, rates


def test_shadows_need_a_point_light(tmp_path):
    path = write_scene(tmp_path, box_on_plane(), extra="[shading]\nshadows = true\n")
    with pytest.raises(CremaError, match="needs a point light"):
        load_scene(path)
    path = write_scene(tmp_path, box_on_plane(), light="position = [0.0, 0.0, 3.0]",
                       extra="[shading]\nmode = \"depth\"\nshadows = true\n", name="d")
    with pytest.raises(CremaError, match="diffuse"):
        load_scene(path)
    path = write_scene(tmp_path, box_on_plane(), light="position = [0.0, 0.0, 3.0]",
                       extra="[shading]\nshadows = 1\n", name="b")
    with pytest.raises(CremaError, match="true or false"):
        load_scene(path)


def test_shadows_default_on_for_a_point_light_and_off_on_request(tmp_path):
    fs, qs = _scene(tmp_path, box_on_plane(), (0.0, 0.0, 3.0))
    assert fs.shadows and qs.shadows
    path = write_scene(tmp_path, box_on_plane(), light="position = [0.0, 0.0, 3.0]",
                       extra="[shading]\nshadows = false\n", name="off")
    off = quantise(load_scene(path))
    assert not off.shadows
    frame = model.render(off)
    assert np.array_equal(frame.lit, frame.ids >= 0)


def _exact_shadow_values(qs, frame, d):
    """Every value the shadow pass forms on a frame's real hits, in Python integers, by
    the width name that must hold it (the hardware's own order of sums)."""
    hit = frame.hit
    v = hit.valid
    ds = np.asarray(shadow_directions(hit, d, qs.eye, qs.light)).astype(object)[v]
    pl = (np.asarray(qs.eye, np.int64) - np.asarray(qs.light, np.int64)).astype(object)
    a = hit.a[v].astype(object)[:, None]
    b = hit.b[v].astype(object)[:, None]
    e, al = frame_setup(qs.slots, qs.light)
    e, al = e.astype(object), al.astype(object)
    prods = ds[:, None, None, :] * e[None]                      # (R, S, 5, 3)
    s = prods.sum(axis=-1)
    out = {
        "pl": pl, "d": ds,
        "ds_term": np.concatenate([b * pl[None, :], a * d[v].astype(object)]),
        "e": e, "a": al,
        "s_prod": prods, "s_acc": prods[..., 0] + prods[..., 1], "s": s,
        "b": np.stack([s[..., 0] + s[..., 1], s[..., 0] + s[..., 1] + s[..., 2],
                       s[..., 3] - s[..., 1], s[..., 3] - s[..., 1] + s[..., 4]]),
        "compare": np.abs(al)[None] * b[:, :, None],
    }
    return out


def _check_shadow_widths(qs):
    sw = derive_shadow_widths(qs)
    frame = model.render(qs)
    vals = _exact_shadow_values(qs, frame, model.ray_directions(qs.rays))
    for name, v in vals.items():
        width = getattr(sw, name) if name in ("pl", "ds_term", "compare") else \
            getattr(sw.light, name)
        assert fits(v, width), (name, width)
    # the units' hit-point dividers: every |X_c - L_c| = |Ds_c| // b within their bits
    hit = frame.hit
    ds = np.asarray(shadow_directions(hit, model.ray_directions(qs.rays), qs.eye, qs.light),
                    dtype=object)[hit.valid]
    q = np.abs(ds) // hit.b[hit.valid].astype(object)[:, None]
    assert all(int(x) < 1 << sw.offset for x in q.reshape(-1)), sw.offset
    return sw, frame


def test_shadow_widths_hold_the_values_of_a_12_bit_box_on_a_ground(tmp_path):
    """The regression of the 12-bit shadow bug: a box on a ground under a point light
    (the scene of the report). The bounds of the shadow edge volumes (a 48-bit direction
    times a 25-bit edge term) passed 2^63 and wrapped in int64, so the engine was built
    with 64-bit edge volumes where the frame forms 70-bit ones, and painted lit ground
    dark. Exact bounds hold every value."""
    sw, frame = _check_shadow_widths(quantise(load_scene(report_box_scene(tmp_path, 12))))
    assert sw.light.s >= 71                     # the frame's own values reach 70 bits
    assert (frame.lit != (frame.ids >= 0)).any()   # some of it is in shadow


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10**6), st.integers(8, 16), st.integers(8, 16),
       st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(0.05, 4)))
def test_shadow_widths_hold_every_value_at_every_precision(tmp_path_factory, seed, cb, db,
                                                             light):
    """Random closed meshes on a ground, lights anywhere above it (close to it too), 8 to
    16 bits: every value of the shadow pass fits its derived width, in exact integers."""
    tmp = tmp_path_factory.mktemp("sw")
    star = star_mesh(seed % 97, subdivisions=0)
    star.apply_translation((0, 0, 1.2))
    plane = trimesh.Trimesh(np.array([[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]], float),
                            np.array([[0, 1, 2], [0, 2, 3]]), process=False)
    path = write_scene(tmp, trimesh.util.concatenate([star, plane]), width=24, height=16,
                       light=f"position = {list(map(float, light))}", coord_bits=cb,
                       dir_bits=db, eye=(3.0, -4.0, 3.0), target=(0, 0, 0.5),
                       extra="[shading]\nshadows = true\n")
    _check_shadow_widths(quantise(load_scene(path)))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10**6))
def test_exact_integer_path_equals_the_limbs(seed):
    """The model's two shadow paths (int64 limbs; Python integers past them) give the
    same occlusion on random edge terms, directions and hits, ties included."""
    from crema_hw.model.shadow import _wide_edge_volumes, edge_volumes_exact
    rng = np.random.default_rng(seed)
    e = rng.integers(-(1 << 20), 1 << 20, (6, 5, 3))
    ds = rng.integers(-(1 << 40), 1 << 40, (9, 3))
    ds[0] = 0
    e[1, 2] = 0                                      # a zero edge volume: on the edge
    a = rng.integers(-(1 << 30), 1 << 30, (6, 2))
    ids = rng.integers(-1, 12, (6, 2))
    b_hit = rng.integers(0, 1 << 20, 9)
    s = edge_volumes_exact(e, ds)
    b1 = s[..., 0] + s[..., 1] + s[..., 2]
    b_hit[1] = 1
    a[2, 0] = int(b1[1, 2])                          # a' b = b': the tie never shadows
    want = occluded_by(_wide_edge_volumes(e, ds), a, b_hit, ids)
    assert np.array_equal(occluded_by(s, a, b_hit, ids), want)


def test_ground_plane_section(tmp_path):
    """[ground] adds two triangles under the mesh, perpendicular to the camera's up, in
    its colour; the shipped shadow scene casts the knot's shadow onto it."""
    mesh = star_mesh(2, subdivisions=0)
    path = write_scene(tmp_path, mesh, light="position = [0.0, 0.0, 3.0]",
                       extra="[ground]\ngap = 0.1\ncolor = [10, 20, 30]\n")
    fs = load_scene(path)
    n = len(mesh.faces)
    assert len(fs.faces) == n + 2
    ground = fs.vertices[fs.faces[n:]].reshape(-1, 3)
    assert np.allclose(ground[:, 2], mesh.vertices[:, 2].min() - 0.1)
    assert (fs.face_colors[n:] == [10, 20, 30]).all()
    path = write_scene(tmp_path, mesh, extra="[ground]\nsize = -1\n", name="bad")
    with pytest.raises(CremaError, match="size"):
        load_scene(path)
    from crema_hw.scene.schema import default_scene_path
    import os
    fs = load_scene(os.path.join(os.path.dirname(default_scene_path()), "shadows.toml"),
                    width=64, height=32)
    frame = model.render(quantise(fs))
    n_ground = 2 * 2 * 2                  # the shipped scene's ground: 2 x 2 cells
    on_ground = frame.ids >= len(fs.faces) - n_ground
    assert (on_ground & ~frame.lit).sum() > 20 and (on_ground & frame.lit).sum() > 20


def test_ground_cells_change_ids_not_pixels(tmp_path):
    """``cells = n`` makes the ground of n x n squares (2 n^2 triangles, one plane over
    the same square): what is hit and what is lit are those of the two-triangle ground;
    the ids of the ground pixels are the cells' own, and their colours (flat shading
    towards the point light from each triangle's centre) differ only on the ground."""
    mesh = star_mesh(3, subdivisions=0)
    frames = {}
    for cells in (1, 5):
        path = write_scene(tmp_path, mesh, light="position = [0.6, -0.4, 3.0]",
                           width=48, height=32, name=f"cells{cells}",
                           extra=f"[ground]\ngap = 0.05\ncells = {cells}\n")
        fs = load_scene(path)
        assert len(fs.faces) == len(mesh.faces) + 2 * cells * cells
        frames[cells] = model.render(quantise(fs))
    one, five = frames[1], frames[5]
    assert np.array_equal(one.lit, five.lit)
    on_ground = one.ids >= len(mesh.faces)
    assert np.array_equal(on_ground, five.ids >= len(mesh.faces))
    assert np.array_equal(one.ids[~on_ground], five.ids[~on_ground])
    assert np.array_equal(one.pixels[~on_ground], five.pixels[~on_ground])
    assert on_ground.sum() > 200 and (on_ground & ~one.lit).sum() > 20
    assert len(np.unique(five.ids[on_ground])) > 10       # many cells are seen
    path = write_scene(tmp_path, mesh, extra="[ground]\ncells = 0\n", name="bad")
    with pytest.raises(CremaError, match="cells"):
        load_scene(path)
