"""Reading a mesh file (OBJ, STL, PLY, glTF, ... through trimesh)."""

import os

import numpy as np

from ..errors import CremaError

__all__ = ["load_mesh"]


def load_mesh(path, source):
    import trimesh
    if not os.path.exists(path):
        raise CremaError(f"{source}: mesh file {path!r} not found")
    if os.path.isdir(path):
        raise CremaError(f"{source}: mesh path {path!r} is a directory")
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CremaError(f"{path}: not a mesh trimesh can read ({msg})") from None
    if not isinstance(mesh, trimesh.Trimesh):
        raise CremaError(f"{path}: not a triangle mesh")
    vertices = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0 or len(vertices) == 0:
        raise CremaError(f"{path}: mesh is empty (no triangles)")
    if not np.all(np.isfinite(vertices)):
        raise CremaError(f"{path}: mesh has non-finite vertex coordinates")
    colors = None
    try:
        if mesh.visual.kind == "face":
            colors = np.asarray(mesh.visual.face_colors)[:, :3].astype(np.uint8)
    except Exception:
        colors = None
    return vertices, faces, colors
