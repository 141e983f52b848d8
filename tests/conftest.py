"""Shared helpers: small random closed meshes and scene files written to a temp dir."""

import os

import numpy as np
import pytest
import trimesh

from crema_hw.meshes import bumpy_sphere
from crema_hw.scene import load_scene, quantise


def star_mesh(seed, subdivisions=1, bumpiness=0.35):
    """A closed, usually non-convex mesh: a bumpy icosphere stretched per axis."""
    return bumpy_sphere(seed=seed, subdivisions=subdivisions, bumpiness=bumpiness,
                        stretch=(0.6, 1.4))


def write_scene(tmp_path, mesh, *, eye=(0.4, -3.5, 1.6), target=(0, 0, 0), width=48,
                height=32, coord_bits=12, dir_bits=12, extra="", name="scene",
                light="direction = [0.3, -0.5, 1.0]"):
    mesh_path = os.path.join(tmp_path, f"{name}.obj")
    mesh.export(mesh_path)
    toml = os.path.join(tmp_path, f"{name}.toml")
    with open(toml, "w") as f:
        f.write(f"""[mesh]
path = "{name}.obj"
[camera]
eye = {list(map(float, eye))}
target = {list(map(float, target))}
up = [0.0, 0.0, 1.0]
fov = 50.0
width = {width}
height = {height}
[light]
{light}
[precision]
coord_bits = {coord_bits}
dir_bits = {dir_bits}
{extra}
""")
    return toml


def box_on_plane(size=1.0, ground=2.0, lift=0.0):
    """A closed axis-aligned box standing (``lift`` above) on a square ground plane of two
    triangles: the contact-shadow scene."""
    box = trimesh.creation.box(extents=(size, size, size))
    box.apply_translation((0, 0, size / 2 + lift))
    g = ground
    plane = trimesh.Trimesh(np.array([[-g, -g, 0], [g, -g, 0], [g, g, 0], [-g, g, 0]], float),
                            np.array([[0, 1, 2], [0, 2, 3]]), process=False)
    return trimesh.util.concatenate([box, plane])


#: The torus scene (48 triangles, 24 slots): the small scene the CREMA grid holds, for the
#: grid's gateware simulations (the embedded default, a 1,152-triangle knot, streams).
TORUS = os.path.join(os.path.dirname(__file__), "..", "crema_hw", "scenes", "torus.toml")


@pytest.fixture(scope="session")
def default_scene():
    fs = load_scene()
    return fs, quantise(fs)


@pytest.fixture(scope="session")
def torus_scene():
    fs = load_scene(TORUS)
    return fs, quantise(fs)
