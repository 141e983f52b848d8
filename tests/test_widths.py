"""Derived widths: nothing within the bounds overflows, and the bounds are attained."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from crema_hw import model
from crema_hw.scene import load_scene, quantise
from crema_hw.widths import (EDGES, capacity_widths, derive_widths, direction_box,
                             signed_width)
from conftest import fits, star_mesh, write_scene


def width_of(values):
    v = np.ravel(np.asarray(values))
    return signed_width(int(v.min()), int(v.max()))


def intermediates(qs, d):
    """Every value the datapath forms for rays ``d``, grouped by width name."""
    xp = qs.slots - qs.eye
    out = {"xp": xp}
    prods = []
    for i, j in EDGES:
        x, y = xp[:, i], xp[:, j]
        p = [x[:, 1] * y[:, 2], x[:, 2] * y[:, 1], x[:, 2] * y[:, 0], x[:, 0] * y[:, 2],
             x[:, 0] * y[:, 1], x[:, 1] * y[:, 0]]
        prods += p
    e, a = model.frame_setup(qs.slots, qs.eye)
    c = xp[:, 2]
    out["e_prod"] = np.stack(prods)
    out["e"] = e
    a_parts = [e[:, k, i] * c[:, i] for k in (0, 3) for i in range(3)]
    a_parts += [e[:, k, 0] * c[:, 0] + e[:, k, 1] * c[:, 1] for k in (0, 3)]
    out["a_acc"] = np.stack(a_parts + [a[:, 0], a[:, 1]])
    out["a"] = a
    out["d"] = d
    sp = d[:, None, None, :] * e[None]
    out["s_prod"] = sp
    s = model.edge_volumes(e, d)
    out["s_acc"] = np.concatenate([sp.reshape(-1), (sp[..., 0] + sp[..., 1]).reshape(-1),
                                   s.reshape(-1)])
    out["s"] = s
    b = model.denominators(s)
    out["b"] = np.stack([s[..., 0] + s[..., 1], s[..., 3] - s[..., 1], b[..., 0], b[..., 1]])
    return out, a, b


def random_scene(tmp, seed, coord_bits, dir_bits, eye):
    return quantise(load_scene(write_scene(tmp, star_mesh(seed, subdivisions=0),
                                           eye=eye, coord_bits=coord_bits,
                                           dir_bits=dir_bits, width=24, height=16)))


def box_corners(qs):
    lo, hi = direction_box(qs)
    return np.array(list(itertools.product(*zip(lo, hi))), np.int64)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 10_000), st.integers(6, 18), st.integers(6, 18),
       st.tuples(st.floats(-4, 4), st.floats(-5, -2.5), st.floats(-3, 3)))
def test_no_input_within_the_bounds_overflows_and_bounds_are_attained(tmp_path_factory, seed,
                                                                     cb, db, eye):
    qs = random_scene(tmp_path_factory.mktemp("w"), seed, cb, db, eye)
    w = derive_widths(qs)
    pix = model.ray_directions(qs.rays)
    corners = box_corners(qs)
    rng = np.random.default_rng(seed)
    lo, hi = (np.array(x) for x in direction_box(qs))
    inside = rng.integers(lo, hi + 1, (64, 3))
    for d in (pix, corners, inside):
        vals, a, b = intermediates(qs, d)
        for name, v in vals.items():
            assert fits(v, getattr(w, name)), name
    # tight: each width is reached exactly by some input of the domain (box corners)
    vals, a, b = intermediates(qs, corners)
    for name, v in vals.items():
        if name == "b":
            continue   # b's own width is reached through N . D (checked below)
        assert width_of(v) == getattr(w, name), name
    n_vals = np.concatenate([vals["b"].reshape(-1), vals["s"].reshape(-1)])
    assert width_of(n_vals) == w.b
    # eq. 3 products stay within cmp for every pair of possible operands
    amax = int(np.abs(a).max())
    bmax = int(np.abs(b).max())
    assert fits([amax * bmax], w.cmp) and not fits([amax * bmax], w.cmp - 1)


@pytest.mark.slow
def test_pixel_rays_reach_within_one_bit_on_the_default_scene(default_scene):
    _, qs = default_scene
    w = derive_widths(qs)
    vals, a, b = intermediates(qs, model.ray_directions(qs.rays))
    for name in ("xp", "e", "a", "d", "s", "b"):
        assert width_of(vals[name]) >= getattr(w, name) - 1, name


def test_capacity_widths_cover_any_scene_at_that_precision(default_scene):
    _, qs = default_scene
    cap = capacity_widths(qs.quant.coord_bits, qs.quant.dir_bits, qs.id_bits)
    w = derive_widths(qs)
    for name, v in w.as_dict().items():
        assert v <= getattr(cap, name), name


def test_eye_box_widens_the_bounds(tmp_path):
    base = write_scene(tmp_path, star_mesh(5), extra="")
    text = open(base).read().replace("fov = 50.0", "fov = 50.0\nbox = [[-1, -4, -1], [1, -3, 1]]")
    open(base, "w").write(text)
    qs = quantise(load_scene(base))
    w = derive_widths(qs)
    assert w.d == qs.quant.dir_bits
    rng = np.random.default_rng(1)
    lo, hi = (np.array(b) for b in qs.eye_box)
    lim = (1 << (qs.quant.dir_bits - 1)) - 1
    for _ in range(20):
        qs.eye = rng.integers(lo, hi + 1)
        d = rng.integers(-lim, lim + 1, (32, 3))
        vals, _, _ = intermediates(qs, d)
        for name, v in vals.items():
            assert fits(v, getattr(w, name)), name
