"""Generated meshes: the parameterised mesh the tests, the benchmarks and the grid tool
use, and the trefoil knot of the embedded default scene.

:func:`bumpy_sphere` is an icosphere with random radial bumps (closed, usually
non-convex, every edge shared by two triangles), optionally stretched per axis and cut to
a triangle count (an open cut). The same arguments give the same mesh on every machine.
"""

import numpy as np

__all__ = ["bumpy_sphere", "subdivisions_for", "trefoil_knot"]


def subdivisions_for(triangles):
    """The fewest icosphere subdivisions (at least 1) with ``triangles`` faces or more
    (``20 * 4**s``)."""
    if triangles < 1:
        raise ValueError(f"a mesh needs at least one triangle, not {triangles!r}")
    s = 1
    while 20 * 4 ** s < triangles:
        s += 1
    return s


def bumpy_sphere(*, seed, bumpiness, subdivisions=None, triangles=None, stretch=None):
    """A bumpy icosphere as a :class:`trimesh.Trimesh` (unprocessed: face order kept).

    Parameters
    ----------
    seed : int
        Seed of the bumps (and the stretch).
    bumpiness : float
        Each vertex moves radially by a factor uniform in ``1 +- bumpiness``.
    subdivisions : int or None
        Icosphere subdivisions; by default the fewest that give ``triangles``.
    triangles : int or None
        Keep the first this many faces (None: the whole closed sphere).
    stretch : (float, float) or None
        Scale each axis by a factor uniform in this range, drawn after the bumps.
    """
    import trimesh
    if subdivisions is None:
        if triangles is None:
            raise ValueError("give subdivisions or triangles")
        subdivisions = subdivisions_for(triangles)
    ico = trimesh.creation.icosphere(subdivisions=subdivisions)
    rng = np.random.default_rng(seed)
    r = 1.0 + bumpiness * rng.uniform(-1, 1, len(ico.vertices))
    v = ico.vertices * r[:, None]
    if stretch is not None:
        v = v * rng.uniform(stretch[0], stretch[1], 3)
    faces = ico.faces if triangles is None else ico.faces[:triangles]
    return trimesh.Trimesh(v, faces, process=False)


def trefoil_knot(*, segments=72, sides=8, radius=0.28):
    """A closed tube around the trefoil knot, as a :class:`trimesh.Trimesh` (``2 * segments
    * sides`` triangles; every quad of the tube is two triangles sharing its diagonal, so
    the pairing is perfect). The centre line is ``(sin t + 2 sin 2t, cos t - 2 cos 2t,
    -sin 3t) / 3``; the tube follows a rotation-minimising frame, closed up by spreading the
    frame's twist over the loop, so the same arguments give the same mesh everywhere.
    """
    import trimesh
    if segments < 8 or sides < 3:
        raise ValueError("a knot tube needs at least 8 segments and 3 sides")
    t = np.arange(segments) * (2 * np.pi / segments)
    c = np.stack([np.sin(t) + 2 * np.sin(2 * t), np.cos(t) - 2 * np.cos(2 * t),
                  -np.sin(3 * t)], axis=1) / 3
    tan = np.roll(c, -1, axis=0) - np.roll(c, 1, axis=0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    normal = np.cross(tan[0], [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    frames = []
    for k in range(segments):                # parallel transport of the normal
        n = normal - tan[k] * (normal @ tan[k])
        normal = n / np.linalg.norm(n)
        frames.append(normal)
    n_end = frames[-1] - tan[0] * (frames[-1] @ tan[0])
    n_end /= np.linalg.norm(n_end)
    twist = np.arctan2(np.cross(n_end, frames[0]) @ tan[0], n_end @ frames[0])
    verts = []
    for k in range(segments):
        n = frames[k]
        b = np.cross(tan[k], n)
        a = twist * k / segments
        n, b = np.cos(a) * n + np.sin(a) * b, -np.sin(a) * n + np.cos(a) * b
        for j in range(sides):
            phi = 2 * np.pi * j / sides
            verts.append(c[k] + radius / 3 * (np.cos(phi) * n + np.sin(phi) * b))
    faces = []
    for k in range(segments):
        k2 = (k + 1) % segments
        for j in range(sides):
            j2 = (j + 1) % sides
            a, b_, c_, d = k * sides + j, k2 * sides + j, k2 * sides + j2, k * sides + j2
            faces += [[a, c_, b_], [a, d, c_]]
    return trimesh.Trimesh(np.array(verts), np.array(faces), process=False)
