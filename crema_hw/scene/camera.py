"""The pinhole camera in the project's convention, and its float64 pixel rays.

Forward ``f = normalize(target - eye)``, right ``r = normalize(f x up)``, up
``u = r x f``; pixel ``(x, y)`` counts from the top left and its ray goes through the
pixel centre. :func:`framing_camera` frames a bare mesh.
"""

import math
from dataclasses import dataclass

import numpy as np

from ..errors import CremaError

__all__ = ["Camera", "camera_basis", "pixel_affine", "float_ray_directions", "framing_camera"]


@dataclass(frozen=True)
class Camera:
    """A pinhole camera in the project's convention (vertical ``fov`` in degrees)."""
    eye: tuple
    target: tuple
    up: tuple
    fov: float
    width: int
    height: int
    box: tuple = None  # optional ((x0,y0,z0),(x1,y1,z1)) the eye may move in

    def __post_init__(self):
        if not (isinstance(self.width, int) and isinstance(self.height, int)):
            raise CremaError("camera width and height must be integers")
        if not (1 <= self.width <= 4096 and 1 <= self.height <= 4096):
            raise CremaError(f"camera size {self.width}x{self.height} out of range 1..4096")
        if not (0.0 < self.fov < 179.0):
            raise CremaError(f"camera fov {self.fov} must lie between 0 and 179 degrees")
        vals = np.array([*self.eye, *self.target, *self.up], dtype=float)
        if vals.shape != (9,) or not np.all(np.isfinite(vals)):
            raise CremaError("camera eye, target and up must be three finite numbers each")
        f = np.subtract(self.target, self.eye)
        if not np.any(self.up):
            raise CremaError("camera up is zero")
        if not np.any(f):
            raise CremaError("camera eye and target coincide")
        if not np.all(np.isfinite(f)):
            raise CremaError("camera eye and target are too far apart for float64")
        if np.linalg.norm(np.cross(unit(f), unit(self.up))) < 1e-9:
            raise CremaError("camera up is parallel to the view direction")

    def with_size(self, width, height):
        return Camera(self.eye, self.target, self.up, self.fov, width, height, self.box)


def unit(v):
    """``v / |v|`` without overflow for huge components (scaled by its largest first)."""
    v = np.asarray(v, float)
    v = v / np.abs(v).max()
    return v / np.linalg.norm(v)


def camera_basis(camera):
    """Return ``(f, r, u)``: forward, right and up unit vectors of the convention."""
    f = unit(np.asarray(camera.target, float) - np.asarray(camera.eye, float))
    r = unit(np.cross(f, unit(camera.up)))
    u = np.cross(r, f)
    return f, r, u


def pixel_affine(camera):
    """Float ``(d0, du, dv)`` with ``d(x, y) = d0 + x*du + y*dv`` (pixel-centre rays)."""
    f, r, u = camera_basis(camera)
    w, h = camera.width, camera.height
    th = math.tan(math.radians(camera.fov) / 2.0)
    aspect = w / h
    d0 = f + (1.0 / w - 1.0) * th * aspect * r + (1.0 - 1.0 / h) * th * u
    du = (2.0 * th * aspect / w) * r
    dv = (-2.0 * th / h) * u
    return d0, du, dv


def float_ray_directions(camera):
    """Float64 ray directions, shape ``(H*W, 3)``, row-major from the top-left pixel."""
    d0, du, dv = pixel_affine(camera)
    ys, xs = np.mgrid[0:camera.height, 0:camera.width]
    d = d0[None, :] + xs.reshape(-1, 1) * du[None, :] + ys.reshape(-1, 1) * dv[None, :]
    return d


#: The framing camera's view, from in front, to the right and above, in a z-up frame.
FRAMING_VIEW = (0.55, -0.8, 0.5)

#: Right-handed relabellings of the z-up frame for each up axis: component i of a z-up
#: vector goes to axis ``perm[i]`` with sign ``sign[i]``.
_UP_FRAMES = {"z": ((0, 1, 2), (1, 1, 1)), "y": ((0, 2, 1), (1, -1, 1)),
              "x": ((1, 2, 0), (1, 1, 1))}


def framing_camera(vertices, width=256, height=128, fov=40.0, *, up_axis=None, why=None):
    """A camera that frames the whole mesh, and a line saying which up axis it took.

    ``up_axis`` ("x", "y" or "z") is the mesh's up (from the scene's ``[mesh] up`` or the
    file format, ``why``); without one, a flat mesh is seen from the side of its thinnest
    axis and anything else with z up.
    """
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    center = lo / 2 + hi / 2
    half = float(np.max(hi / 2 - lo / 2)) or 1.0
    radius = max(half * float(np.linalg.norm((vertices - center) / half, axis=1).max()),
                 1e-300)
    if up_axis is None:
        extent = hi - lo
        axis = int(np.argmin(extent)) if extent.min() < 0.5 * extent.max() else 2
        how = ("the mesh is flat: up is its thinnest axis" if axis != 2 or
               extent.min() < 0.5 * extent.max() else "no up axis known: z, set "
               "[mesh] up in a scene file to change it")
        up_axis = "xyz"[axis]
    else:
        how = why or "given"
    perm, sign = _UP_FRAMES[up_axis]
    direction = np.zeros(3)
    for i, v in enumerate(FRAMING_VIEW):
        direction[perm[i]] = sign[i] * v
    direction /= np.linalg.norm(direction)
    dist = radius / math.sin(math.radians(fov) / 2) * 1.02
    eye = center + direction * dist
    up = np.zeros(3)
    up["xyz".index(up_axis)] = 1.0
    if np.linalg.norm(np.cross(unit(center - eye), up)) < 1e-6:
        up = np.array([0.0, 1.0, 0.0])
    return (Camera(tuple(eye), tuple(center), tuple(up), fov, width, height),
            f"framing camera, up axis {up_axis} ({how})")
