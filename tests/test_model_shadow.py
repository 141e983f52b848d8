"""Shadows in the golden model (crema_hw.model.shadow): the exact rational oracle, the
float64 reference renderer, and the directed cases that break shadow rays (contact
shadows, terminators, shared edges of an occluder, self-shadowing, a light on a plane,
inside a closed mesh, at the eye)."""

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings, strategies as st

import oracle
from conftest import box_on_plane, star_mesh, write_scene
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


def test_shadow_widths_hold_every_value(tmp_path):
    """The derived shadow widths bound the values the model forms on a real frame."""
    from crema_hw.widths import signed_width
    fs, qs = _scene(tmp_path, box_on_plane(), (-1.5, 1.0, 3.0), width=64, height=32,
                    coord_bits=10, dir_bits=10, eye=(3, -4, 3), target=(0, 0, 0.3))
    sw = derive_shadow_widths(qs)
    frame = model.render(qs)
    d = model.ray_directions(qs.rays)
    ds = shadow_directions(frame.hit, d, qs.eye, qs.light)
    assert signed_width(ds.min(), ds.max()) <= sw.light.d
    e, a = frame_setup(qs.slots, qs.light)
    assert signed_width(e.min(), e.max()) <= sw.light.e
    assert signed_width(a.min(), a.max()) <= sw.light.a
    s = edge_volumes(e, ds)
    assert signed_width(s.min(), s.max()) <= sw.light.s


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
