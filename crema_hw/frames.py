"""Frame files shared by every renderer: PNG pictures and ``ids``/``depth`` npz dumps.

The npz holds ``ids`` (int64, H x W, -1 = background) and ``depth`` (float64, distance from
the eye in scene units, inf = background), so frames from the golden model, the reference
renderers and the simulated hardware compare directly.
"""

import numpy as np

from .errors import CremaError, atomic_write

__all__ = ["write_png", "write_npz", "read_npz"]


def write_png(path, rgb):
    """Write an (H, W, 3) uint8 array as PNG (atomically)."""
    from PIL import Image
    img = Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), "RGB")
    with atomic_write(path) as f:
        img.save(f, format="PNG")


def write_npz(path, ids, depth):
    """Write the ids/depth dump (atomically)."""
    if not str(path).endswith(".npz"):
        raise CremaError(f"--ids file {path!r} must end in .npz")
    with atomic_write(path) as f:
        np.savez_compressed(f, ids=np.asarray(ids, np.int64), depth=np.asarray(depth, np.float64))


def read_npz(path):
    with np.load(path) as z:
        return z["ids"], z["depth"]
