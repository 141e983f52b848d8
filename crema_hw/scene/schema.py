"""The scene file: a TOML scene (or a bare mesh) read into a :class:`FloatScene`, and the
precision limits."""

import math
import os
import tomllib
from importlib import resources

import numpy as np

from ..errors import CremaError
from .camera import Camera, framing_camera
from .mesh import load_mesh
from .records import FloatScene

__all__ = ["MIN_BITS", "MAX_COORD_BITS", "MAX_DIR_BITS", "default_scene_path", "load_scene"]

#: Smallest precision accepted for coordinates and directions.
MIN_BITS = 4
#: Largest coordinate precision: keeps every ROM field in one 32-bit word and the
#: golden model's per-ray values (edge volumes, denominators) inside int64.
MAX_COORD_BITS = 18
#: Largest direction precision (the ray generator's D0/DU/DV plus guard bits fit 32 bits).
MAX_DIR_BITS = 18


def default_scene_path():
    """Path of the embedded default scene (a 48-triangle torus)."""
    return str(resources.files("crema_hw").joinpath("scenes", "default.toml"))


def _vec3(value, what, source):
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CremaError(f"{source}: {what} must be three numbers") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise CremaError(f"{source}: {what} must be three finite numbers")
    return arr


def _transform_matrix(spec, source):
    if spec is None:
        return np.eye(4)
    if isinstance(spec, list):
        m = np.asarray(spec, dtype=float)
        if m.shape != (4, 4) or not np.all(np.isfinite(m)):
            raise CremaError(f"{source}: mesh.transform must be a 4x4 matrix or a table")
        return m
    if not isinstance(spec, dict):
        raise CremaError(f"{source}: mesh.transform must be a 4x4 matrix or a table")
    unknown = set(spec) - {"rotate", "scale", "translate"}
    if unknown:
        raise CremaError(f"{source}: unknown mesh.transform keys {sorted(unknown)}")
    rx, ry, rz = np.radians(_vec3(spec.get("rotate", [0, 0, 0]), "transform.rotate", source))
    s = spec.get("scale", 1.0)
    s = np.full(3, float(s)) if np.isscalar(s) else _vec3(s, "transform.scale", source)
    t = _vec3(spec.get("translate", [0, 0, 0]), "transform.translate", source)

    def rot(axis, a):
        c, si = math.cos(a), math.sin(a)
        m = np.eye(3)
        i, j = [(1, 2), (0, 2), (0, 1)][axis]
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -si, si, c
        if axis == 1:
            m[i, j], m[j, i] = si, -si
        return m

    r = rot(2, rz) @ rot(1, ry) @ rot(0, rx)
    out = np.eye(4)
    out[:3, :3] = r @ np.diag(s)
    out[:3, 3] = t
    return out


def load_scene(path=None, *, width=None, height=None, coord_bits=None, dir_bits=None):
    """Load a scene TOML (or a bare mesh file) into a :class:`FloatScene`.

    ``path=None`` loads the embedded default scene. ``width``/``height``/``coord_bits``/
    ``dir_bits`` override what the file says.
    """
    path = default_scene_path() if path is None else os.fspath(path)
    if not os.path.exists(path):
        raise CremaError(f"scene file {path!r} not found")
    source = os.path.basename(path)
    if path.lower().endswith(".toml"):
        try:
            with open(path, "rb") as f:
                doc = tomllib.load(f)
        except tomllib.TOMLDecodeError as exc:
            raise CremaError(f"{source}: not valid TOML ({exc})") from None
        unknown = set(doc) - {"mesh", "camera", "light", "materials", "precision", "shading"}
        if unknown:
            raise CremaError(f"{source}: unknown sections {sorted(unknown)}")
        mesh_doc = doc.get("mesh")
        if not isinstance(mesh_doc, dict) or "path" not in mesh_doc:
            raise CremaError(f"{source}: [mesh] path is required")
        mesh_path = os.path.join(os.path.dirname(os.path.abspath(path)), mesh_doc["path"])
        vertices, faces, colors = load_mesh(mesh_path, source)
        m = _transform_matrix(mesh_doc.get("transform"), source)
        vertices = vertices @ m[:3, :3].T + m[:3, 3]
        if not np.all(np.isfinite(vertices)):
            raise CremaError(f"{source}: transformed mesh has non-finite coordinates")
        cam_doc = doc.get("camera")
        if cam_doc is None:
            camera = framing_camera(vertices)
        else:
            try:
                box = cam_doc.get("box")
                if box is not None:
                    box = (tuple(_vec3(box[0], "camera.box[0]", source)),
                           tuple(_vec3(box[1], "camera.box[1]", source)))
                camera = Camera(
                    tuple(_vec3(cam_doc["eye"], "camera.eye", source)),
                    tuple(_vec3(cam_doc["target"], "camera.target", source)),
                    tuple(_vec3(cam_doc.get("up", [0, 0, 1]), "camera.up", source)),
                    float(cam_doc.get("fov", 40.0)),
                    int(cam_doc.get("width", 256)), int(cam_doc.get("height", 128)), box)
            except KeyError as exc:
                raise CremaError(f"{source}: [camera] needs {exc.args[0]!r}") from None
            except CremaError as exc:
                raise CremaError(f"{source}: {exc}") from None
        light = doc.get("light", {})
        light_dir = light_pos = None
        if "position" in light:
            light_pos = _vec3(light["position"], "light.position", source)
        elif "direction" in light:
            light_dir = _vec3(light["direction"], "light.direction", source)
            if np.linalg.norm(light_dir) == 0:
                raise CremaError(f"{source}: light.direction is zero")
            light_dir = light_dir / np.linalg.norm(light_dir)
        shading_doc = doc.get("shading", {})
        shading = shading_doc.get("mode", "diffuse" if light else "depth")
        if shading not in ("diffuse", "depth"):
            raise CremaError(f"{source}: shading.mode must be 'diffuse' or 'depth'")
        ambient = float(shading_doc.get("ambient", 0.18))
        mat = doc.get("materials", {})
        nf = len(faces)
        if colors is None:
            palette = np.asarray(mat.get("palette", [mat.get("color", [200, 200, 200])]))
            if palette.ndim != 2 or palette.shape[1] != 3 or len(palette) == 0:
                raise CremaError(f"{source}: materials.palette must be a list of [r, g, b]")
            colors = palette[np.arange(nf) % len(palette)]
        colors = np.clip(np.asarray(colors), 0, 255).astype(np.uint8)
        background = tuple(int(c) for c in mat.get("background", (20, 24, 48)))
        prec = doc.get("precision", {})
        cb = int(prec.get("coord_bits", 12))
        db = int(prec.get("dir_bits", 12))
    else:
        vertices, faces, colors = load_mesh(path, source)
        camera = framing_camera(vertices)
        light_dir = np.array([-0.4, -0.6, 1.0]) / np.linalg.norm([-0.4, -0.6, 1.0])
        light_pos = None
        shading, ambient, background = "diffuse", 0.18, (20, 24, 48)
        if colors is None:
            colors = np.full((len(faces), 3), 200, np.uint8)
        cb, db = 12, 12
    if width is not None or height is not None:
        camera = camera.with_size(width or camera.width, height or camera.height)
    cb = coord_bits if coord_bits is not None else cb
    db = dir_bits if dir_bits is not None else db
    if not (MIN_BITS <= cb <= MAX_COORD_BITS):
        raise CremaError(f"coord_bits {cb} unsupported: choose {MIN_BITS}..{MAX_COORD_BITS}")
    if not (MIN_BITS <= db <= MAX_DIR_BITS):
        raise CremaError(f"dir_bits {db} unsupported: choose {MIN_BITS}..{MAX_DIR_BITS}")
    return FloatScene(vertices, faces, camera, light_dir, light_pos, shading, ambient,
                      colors, background, cb, db, source)
