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
        if np.linalg.norm(f) == 0:
            raise CremaError("camera eye and target coincide")
        if np.linalg.norm(np.cross(f, self.up)) < 1e-9 * np.linalg.norm(f) * np.linalg.norm(self.up):
            raise CremaError("camera up is parallel to the view direction")

    def with_size(self, width, height):
        return Camera(self.eye, self.target, self.up, self.fov, width, height, self.box)


def camera_basis(camera):
    """Return ``(f, r, u)``: forward, right and up unit vectors of the convention."""
    f = np.asarray(camera.target, float) - np.asarray(camera.eye, float)
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(camera.up, float))
    r /= np.linalg.norm(r)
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


def framing_camera(vertices, width=256, height=128, fov=40.0):
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    center = (lo + hi) / 2
    radius = max(float(np.linalg.norm(vertices - center, axis=1).max()), 1e-9)
    direction = np.array([0.55, -0.8, 0.5])
    direction /= np.linalg.norm(direction)
    dist = radius / math.sin(math.radians(fov) / 2) * 1.02
    eye = center + direction * dist
    extent = hi - lo
    up = np.zeros(3)
    up[int(np.argmin(extent)) if extent.min() < 0.5 * extent.max() else 2] = 1.0
    if np.linalg.norm(np.cross(center - eye, up)) < 1e-6 * dist:
        up = np.array([0.0, 1.0, 0.0])
    return Camera(tuple(eye), tuple(center), tuple(up), fov, width, height)
