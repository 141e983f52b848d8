"""The quantised golden model against the float64 render of the unquantised mesh."""

import numpy as np
import pytest

from crema_hw import accuracy, model, reference
from crema_hw.scene import load_scene, quantise
from conftest import star_mesh, write_scene


def check(fs, qs, min_agree=0.99):
    frame = model.render(qs)
    ids64, d64, _ = reference.render_float64(fs)
    diff, rel_max, rel_mean = accuracy.compare(frame.ids, frame.depth, ids64, d64)
    assert 1 - diff >= min_agree
    dis, ok = accuracy.explain(fs, qs, frame.ids, ids64, d64, frame.depth)
    assert ok.all(), f"{np.count_nonzero(~ok)} of {len(ok)} disagreements unexplained"
    return diff, rel_max


@pytest.mark.slow
@pytest.mark.parametrize("which,min_agree", [("torus", 0.99), ("default", 0.975)])
def test_embedded_scenes_agree_with_float64(which, min_agree, torus_scene, default_scene):
    """Both embedded scenes at 10 bits: the knot's 1,152 small triangles have more edge
    pixels, so a larger share moves with quantisation; every disagreement is explained."""
    fs, qs = torus_scene if which == "torus" else default_scene
    check(fs, qs, min_agree)
    # every depth difference on an agreeing pixel is within the quantisation bound,
    # stretched by the obliquity of the surface
    from crema_hw.scene import float_ray_directions
    frame = model.render(qs)
    ids64, d64, _ = reference.render_float64(fs)
    same = (frame.ids == ids64) & (ids64 >= 0)
    off, slope = accuracy.tolerance(fs, qs)
    d = float_ray_directions(fs.camera)[same.reshape(-1)]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    tri = fs.triangles[ids64[same]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    cos = np.abs((n * d).sum(1)) / np.linalg.norm(n, axis=1)
    err = np.abs(frame.depth[same] - d64[same])
    bound = 2 * (off + slope * d64[same]) / np.maximum(cos, 1e-3)
    assert (err <= bound).all()


@pytest.mark.parametrize("seed", range(4))
def test_random_meshes_agree_with_float64(tmp_path, seed):
    rng = np.random.default_rng(seed)
    eye = (rng.uniform(-2, 2), rng.uniform(-4.5, -3), rng.uniform(-2, 2))
    fs = load_scene(write_scene(tmp_path, star_mesh(seed, subdivisions=2), eye=eye,
                                width=96, height=64))
    check(fs, quantise(fs))


def test_coarse_precision_disagreements_are_still_explained(tmp_path):
    fs = load_scene(write_scene(tmp_path, star_mesh(7, subdivisions=2), coord_bits=7,
                                dir_bits=7, width=64, height=48))
    qs = quantise(fs)
    frame = model.render(qs)
    ids64, d64, _ = reference.render_float64(fs)
    dis, ok = accuracy.explain(fs, qs, frame.ids, ids64, d64, frame.depth)
    assert dis.sum() > 0          # coarse enough to differ somewhere
    assert ok.all()


@pytest.mark.slow
def test_explain_rejects_an_unjustified_difference(default_scene):
    fs, qs = default_scene
    frame = model.render(qs)
    ids64, d64, _ = reference.render_float64(fs)
    fake = frame.ids.copy()
    from crema_hw.scene import float_ray_directions
    hits = np.flatnonzero(ids64.reshape(-1) >= 0)
    d = float_ray_directions(fs.camera)[hits]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dist, _ = accuracy._boundary_distance(np.asarray(fs.camera.eye), d,
                                          fs.triangles[ids64.reshape(-1)[hits]])
    centre = hits[np.argmax(dist)]             # the pixel farthest inside its face
    fake.reshape(-1)[centre] = -1   # a miss in the middle of a face is not quantisation
    dis, ok = accuracy.explain(fs, qs, fake, ids64, d64, frame.depth)
    assert not ok.all()
