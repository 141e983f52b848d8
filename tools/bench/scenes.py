"""The benchmark scenes."""

import math
import os

import numpy as np
from crema_hw.meshes import bumpy_sphere
from crema_hw.scene import load_scene
from crema_hw.scene.schema import default_scene_path


def bench_scenes(tmp, quick):
    """The knot (``knot.toml``: the default scene without its ground and shadows), a
    bumpy sphere of a few hundred triangles, and thin geometry."""
    import trimesh
    knot_path = os.path.join(os.path.dirname(default_scene_path()), "knot.toml")
    knot = load_scene(knot_path, width=96 if quick else 256, height=48 if quick else 128)
    scenes = {f"knot ({len(knot.faces)} tris)": knot}
    bumpy = bumpy_sphere(seed=1, bumpiness=0.25, subdivisions=2 if quick else 3,
                         triangles=320 if quick else 400)
    p = os.path.join(tmp, "bumpy.obj")
    bumpy.export(p)
    scenes[f"bumpy sphere ({len(bumpy.faces)} tris)"] = load_scene(p, width=96 if quick else 256,
                                                              height=48 if quick else 128)
    # thin and grazing: a fan of slivers and a nearly edge-on plate over a floor
    verts, fcs = [], []
    for k in range(12):
        a = 2 * math.pi * k / 12
        base = len(verts)
        verts += [[0, 0, 0.2], [math.cos(a) * 1.5, math.sin(a) * 1.5, 0.2 + 0.01 * k],
                  [math.cos(a + 0.02) * 1.5, math.sin(a + 0.02) * 1.5, 0.2]]
        fcs.append([base, base + 1, base + 2])
    base = len(verts)
    verts += [[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]]
    fcs += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    base = len(verts)
    verts += [[-1.5, 0.5, 0.05], [1.5, 0.5, 0.05], [1.5, 1.5, 0.07], [-1.5, 1.5, 0.07]]
    fcs += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    p = os.path.join(tmp, "thin.obj")
    trimesh.Trimesh(np.array(verts), np.array(fcs), process=False).export(p)
    toml = os.path.join(tmp, "thin.toml")
    with open(toml, "w") as f:
        f.write(f"""[mesh]\npath = "thin.obj"\n[camera]\neye = [0.0, -4.0, 0.45]\n"""
                f"""target = [0.0, 0.0, 0.1]\nup = [0.0, 0.0, 1.0]\nfov = 45.0\n"""
                f"""width = {96 if quick else 256}\nheight = {48 if quick else 128}\n"""
                f"""[light]\ndirection = [0.2, -0.5, 1.0]\n""")
    scenes["thin and grazing"] = load_scene(toml)
    return scenes

