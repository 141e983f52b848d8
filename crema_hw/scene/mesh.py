"""Reading a mesh file (OBJ, STL, PLY, glTF, ... through trimesh)."""

import os

import numpy as np

from ..errors import CremaError

__all__ = ["load_mesh", "merge_vertices"]


def merge_vertices(vertices, faces):
    """Merge vertices with exactly equal coordinates (in the float input, -0.0 = 0.0).

    Formats that store a normal or a texture coordinate per face corner (STL always, OBJ
    and PLY often) repeat a position once per corner, so neighbouring triangles share no
    vertex index and could never be paired. Only exact equality merges: no tolerance, so
    no two distinct points become one. Face order and face ids are kept; the merged
    vertices keep the order of their first use.
    """
    v = np.asarray(vertices, float) + 0.0          # -0.0 becomes 0.0
    _, first, inverse = np.unique(v, axis=0, return_index=True, return_inverse=True)
    # renumber the unique vertices in the order of their first appearance
    order = np.argsort(first, kind="stable")
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order))
    return v[first[order]], rank[inverse.reshape(-1)][np.asarray(faces, np.int64)]


def load_mesh(path, shown=None):
    """``(vertices, faces, face colours or None)`` of a mesh file; every error is one line
    that starts with ``shown`` (how the user named the file; default ``path``)."""
    import trimesh
    shown = path if shown is None else shown
    if not os.path.exists(path):
        raise CremaError(f"{shown}: file not found")
    if os.path.isdir(path):
        raise CremaError(f"{shown}: is a folder, not a mesh")
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
    except ImportError as exc:
        need = exc.name or str(exc)
        raise CremaError(f"{shown}: reading this format needs the Python package {need} "
                         f"(pip install {need})") from None
    except Exception as exc:  # trimesh raises many types for unreadable files
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CremaError(f"{shown}: not a mesh trimesh can read ({msg})") from None
    if not isinstance(mesh, trimesh.Trimesh):
        raise CremaError(f"{shown}: not a triangle mesh")
    path = shown
    vertices = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0 or len(vertices) == 0:
        raise CremaError(f"{path}: mesh is empty (no triangles)")
    if not np.all(np.isfinite(vertices)):
        raise CremaError(f"{path}: mesh has non-finite vertex coordinates")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise CremaError(f"{path}: a face refers to a vertex the mesh does not have")
    vertices, faces = merge_vertices(vertices, faces)
    colors = None
    try:
        if mesh.visual.kind == "face":
            colors = np.asarray(mesh.visual.face_colors)[:, :3].astype(np.uint8)
    except Exception:
        colors = None
    return vertices, faces, colors
