"""Frame files shared by every renderer: PNG pictures and ``ids``/``depth`` npz dumps.

The npz holds ``ids`` (int64, H x W, -1 = background) and ``depth`` (float64, distance from
the eye in scene units, inf = background), so frames from the golden model, the reference
renderers and the simulated hardware compare directly.
"""

import numpy as np

from .errors import CremaError, atomic_write

__all__ = ["write_png", "write_npz", "read_npz", "add_frame_args", "check_frame_args"]


def add_frame_args(parser, default_out="frame.png"):
    """The options every renderer shares: ``--out``, ``--ids``, ``--width``, ``--height``."""
    parser.add_argument("--out", default=default_out, help=f"PNG to write (default {default_out})")
    parser.add_argument("--ids", help="also write ids and depth to this .npz")
    parser.add_argument("--width", type=int)
    parser.add_argument("--height", type=int)


def check_frame_args(args):
    """Refuse bad output names and sizes before any work is done (nothing half-written)."""
    if args.ids and not args.ids.endswith(".npz"):
        raise CremaError(f"--ids file {args.ids!r} must end in .npz")
    if not args.out.lower().endswith(".png"):
        raise CremaError(f"--out file {args.out!r} must end in .png")
    for name in ("width", "height"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise CremaError(f"--{name} must be positive")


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
