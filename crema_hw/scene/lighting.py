"""Lit colours of the triangles: ambient plus Lambert for one light, both sides."""

import numpy as np

__all__ = ["lit_colors", "dark_colors"]


def lit_colors(scene, tri_float, normals):
    """(T, 2, 3) colours: index 0 seen against the slot normal (b<0), 1 from behind."""
    nf = len(scene.faces)
    out = np.zeros((nf, 2, 3), np.uint8)
    base = scene.face_colors.astype(float)
    if scene.shading == "depth":
        out[:] = 255
        return out
    for side, sign in ((0, 1.0), (1, -1.0)):
        n = normals * sign
        if scene.light_pos is not None:
            l = scene.light_pos[None, :] - tri_float.mean(axis=1)
            l /= np.maximum(np.linalg.norm(l, axis=1, keepdims=True), 1e-300)
        else:
            l = np.broadcast_to(scene.light_dir if scene.light_dir is not None
                                else np.array([0.0, 0.0, 1.0]), n.shape)
        lam = np.clip((n * l).sum(axis=1), 0.0, 1.0)
        inten = scene.ambient + (1.0 - scene.ambient) * lam
        out[:, side, :] = np.clip(np.rint(base * inten[:, None]), 0, 255).astype(np.uint8)
    return out


def dark_colors(scene):
    """(T, 2, 3) colours of points in shadow: the ambient term alone, both sides (the
    diffuse term of a shadowed point is zero)."""
    base = scene.face_colors.astype(float)
    dark = np.clip(np.rint(base * scene.ambient), 0, 255).astype(np.uint8)
    return np.repeat(dark[:, None, :], 2, axis=1)
