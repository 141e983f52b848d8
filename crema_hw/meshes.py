"""Generated test meshes: the one parameterised mesh the tests, the benchmarks and the
grid tool use.

:func:`bumpy_sphere` is an icosphere with random radial bumps (closed, usually
non-convex, every edge shared by two triangles), optionally stretched per axis and cut to
a triangle count (an open cut). The same arguments give the same mesh on every machine.
"""

import numpy as np

__all__ = ["bumpy_sphere", "subdivisions_for"]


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
