"""Golden twins of the camera (RayGenerator), the whole grid (``trace``), the Shader and
the frame buffer word; ``render`` puts them together for one frame."""

import time
from typing import NamedTuple

import numpy as np

from ..errors import progress
from ..spec import ray_directions, slot_folds
from .nano import edge_volumes, frame_setup, nano_processor
from .select import Hit, nearest, tree_reduce
from .shadow import lit_flags

__all__ = ["ray_directions", "trace", "shade", "pack_pixel", "unpack_pixel",
           "depth_from_hits", "Frame", "render"]

def trace(slots, ids, eye, d, *, compare_bits=None, chunk=None, mirror_tree=False,
          use_eq3=False):
    """Trace rays ``d`` (R, 3) from ``eye`` against ``slots``; one :class:`Hit` per ray.
    A trace that runs longer than a few seconds reports its progress on stderr."""
    e, a = frame_setup(slots, eye)
    fold = slot_folds(slots)
    d = np.asarray(d, np.int64)
    n_slots = max(1, e.shape[0])
    chunk = chunk or max(64, (1 << 21) // n_slots)
    parts = []
    t_last = time.monotonic()
    for start in range(0, len(d), chunk):
        if time.monotonic() - t_last > 5:
            t_last = time.monotonic()
            progress(f"[model] {start * 100 // len(d)}% of {len(d)} rays against "
                     f"{n_slots} slots")
        s = edge_volumes(e, d[start:start + chunk])
        np_out = nano_processor(s, a, ids, fold, use_eq3=use_eq3)
        if mirror_tree or compare_bits is not None:
            parts.append(tree_reduce(np_out, compare_bits))
        else:
            parts.append(nearest(np_out))
    return Hit(*(np.concatenate(f) for f in zip(*parts)))


def shade(hit, colors, background, mode="diffuse", depth_params=(1, 0, 0), lit=None,
          dark_colors=None):
    """The Shader: RGB888 (R, 3) uint8 per hit record.

    ``diffuse``: the triangle's precomputed lit colour for the side the ray met
    (``colors[id, back]``; one directional or point light, ambient + Lambert, flat).
    ``depth``: grey ``255 - clamp(((a*M)//b - O) >> g, 0, 255)`` with ``(M, O, g)`` from the
    scene, i.e. linear in view depth, near = bright.
    With shadows, ``lit`` (R,) bool and ``dark_colors`` (T, 2, 3): a hit that is not lit
    takes ``dark_colors[id, back]`` (ambient plus diffuse times lit, with lit = 0 or 1).
    """
    n = hit.valid.shape[0]
    out = np.empty((n, 3), np.uint8)
    out[:] = np.asarray(background, np.uint8)
    v = hit.valid
    if mode == "depth":
        m, o, g = depth_params
        a = hit.a[v].astype(object)
        b = hit.b[v].astype(object)
        q = (a * m) // b - o
        code = np.array([min(max(int(x) >> g, 0), 255) for x in q], np.int64)
        grey = (255 - code).astype(np.uint8)
        out[v] = grey[:, None]
    else:
        side = hit.back.astype(np.int64)
        pick = colors[hit.id[v], side[v]]
        if lit is not None:
            dark = np.asarray(lit, bool)[v] == 0
            pick[dark] = dark_colors[hit.id[v][dark], side[v][dark]]
        out[v] = pick
    return out


def pack_pixel(rgb):
    """Frame buffer word: RGB565 (R5 G6 B5, red in the top bits), uint16."""
    rgb = np.asarray(rgb, np.uint16)
    return ((rgb[..., 0] >> 3) << 11) | ((rgb[..., 1] >> 2) << 5) | (rgb[..., 2] >> 3)


def unpack_pixel(word):
    """RGB565 word to RGB888 by bit replication (what the video output shows)."""
    w = np.asarray(word, np.uint16)
    r = (w >> 11) & 0x1F
    g = (w >> 5) & 0x3F
    b = w & 0x1F
    return np.stack([(r << 3) | (r >> 2), (g << 2) | (g >> 4), (b << 3) | (b >> 2)],
                    axis=-1).astype(np.uint8)


def depth_from_hits(hit, d, qscene):
    """Distance from the eye in scene units (inf = background): ``t * |D| / scale``."""
    depth = np.full(hit.valid.shape[0], np.inf)
    v = hit.valid
    t = hit.a[v].astype(np.float64) / hit.b[v].astype(np.float64)
    depth[v] = t * np.linalg.norm(d[v].astype(np.float64), axis=1) / qscene.quant.scale
    return depth


class Frame(NamedTuple):
    """A rendered frame: triangle ids (-1 background), depth (inf background), the frame
    buffer words (RGB565) and their RGB888 view, and ``lit`` (hit and not in shadow), all
    H x W."""
    ids: np.ndarray
    depth: np.ndarray
    pixels: np.ndarray
    rgb: np.ndarray
    hit: Hit
    lit: np.ndarray


def render(qscene, *, compare_bits=None, mirror_tree=False):
    """Render a :class:`~crema_hw.scene.QuantisedScene` exactly as the hardware would
    (with its shadows, :mod:`.shadow`, when the scene casts them)."""
    d = ray_directions(qscene.rays)
    hit = trace(qscene.slots, qscene.slot_ids, qscene.eye, d, compare_bits=compare_bits,
                mirror_tree=mirror_tree)
    h, w = qscene.height, qscene.width
    lit = lit_flags(qscene, hit, d)
    rgb = shade(hit, qscene.colors, qscene.background, qscene.shading, qscene.depth_params,
                lit if qscene.shadows else None, qscene.dark_colors)
    pixels = pack_pixel(rgb)
    return Frame(hit.id.reshape(h, w), depth_from_hits(hit, d, qscene).reshape(h, w),
                 pixels.reshape(h, w), unpack_pixel(pixels).reshape(h, w, 3), hit,
                 lit.reshape(h, w))
