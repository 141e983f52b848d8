"""Frame files shared by every renderer: PNG pictures and ``ids``/``depth`` npz dumps.

The npz holds ``ids`` (int64, H x W, -1 = background), ``depth`` (float64, distance from
the eye in scene units, inf = background) and ``lit`` (bool, H x W: the pixel's ray hit a
triangle and the hit point is not in shadow), so frames from the golden model, the
reference renderers and the simulated hardware compare directly.
"""

import numpy as np

from .errors import CremaError, atomic_write, check_outputs

__all__ = ["write_png", "write_npz", "write_frame", "read_npz", "read_lit", "add_frame_args",
           "check_frame_args"]


def add_frame_args(parser, default_out="frame.png"):
    """The options every renderer shares: the scene, ``--out``, ``--ids``, ``--width``,
    ``--height``."""
    parser.add_argument("scene", nargs="?",
                        help="scene TOML or mesh file (default: the embedded scene)")
    parser.add_argument("--out", default=default_out,
                        help=f"PNG picture to write (default {default_out})")
    parser.add_argument("--ids", metavar="FILE.npz",
                        help="also write the triangle id, depth and lit flag of every pixel "
                             "(npz with ids: -1 = background, depth: inf = background, lit: "
                             "hit and not in shadow)")
    parser.add_argument("--width", type=int,
                        help="image width in pixels (default: the scene's, 256 for a mesh)")
    parser.add_argument("--height", type=int,
                        help="image height in pixels (default: the scene's, 128 for a mesh)")


def check_frame_args(args, *extra):
    """Refuse bad output names and sizes before any work is done: either every output is
    written or none is. ``extra`` are further outputs of the command, as
    :func:`~crema_hw.errors.check_outputs` takes them (checked with ``--out`` and
    ``--ids``, so no two name the same file)."""
    for name in ("width", "height"):
        v = getattr(args, name)
        if v is not None and not 1 <= v <= 4096:
            raise CremaError(f"--{name} must be positive (1 to 4096), not {v}")
    check_outputs(("--out", args.out, (".png",)), ("--ids", args.ids, (".npz",)), *extra)


def write_png(path, rgb):
    """Write an (H, W, 3) uint8 array as PNG (atomically)."""
    from PIL import Image
    img = Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), "RGB")
    with atomic_write(path) as f:
        img.save(f, format="PNG")


def _arrays(ids, depth, lit):
    ids = np.asarray(ids, np.int64)
    lit = ids >= 0 if lit is None else np.asarray(lit, bool)
    return dict(ids=ids, depth=np.asarray(depth, np.float64), lit=lit)


def write_npz(path, ids, depth, lit=None):
    """Write the ids/depth/lit dump (atomically); ``lit`` None: every hit is lit."""
    if not str(path).endswith(".npz"):
        raise CremaError(f"--ids file {path!r} must end in .npz")
    with atomic_write(path) as f:
        np.savez_compressed(f, **_arrays(ids, depth, lit))


def write_frame(out, rgb, ids_path=None, ids=None, depth=None, lit=None):
    """Write the PNG and (with ``ids_path``) the ids/depth/lit npz: both or neither. Each
    is staged in a temporary file beside its target; only when both are complete are they
    moved into place. ``lit`` None: every hit is lit (a frame without shadows)."""
    from contextlib import ExitStack
    from PIL import Image
    img = Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), "RGB")
    with ExitStack() as stack:
        f = stack.enter_context(atomic_write(out))
        img.save(f, format="PNG")
        if ids_path is not None:
            g = stack.enter_context(atomic_write(ids_path))
            np.savez_compressed(g, **_arrays(ids, depth, lit))


def read_npz(path):
    """``(ids, depth)`` of a frame dump (:func:`read_lit` for its lit flags)."""
    with np.load(path) as z:
        return z["ids"], z["depth"]


def read_lit(path):
    """The ``lit`` flags of a frame dump (hit and not in shadow)."""
    with np.load(path) as z:
        return z["lit"]
