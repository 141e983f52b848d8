"""Render a scene with the bit-exact golden model:
``python -m crema_hw.model [SCENE] --out frame.png [--ids frame.npz]``."""

import argparse

import numpy as np

from ..errors import run_cli
from .render import render


def main(argv=None):
    from ..frames import check_frame_args, write_png, write_npz
    from ..scene import load_scene, quantise
    from ..widths import derive_widths
    import time
    p = argparse.ArgumentParser(prog="python -m crema_hw.model",
                                description="Render a scene with the bit-exact golden model.")
    p.add_argument("scene", nargs="?", help="scene TOML or mesh file (default: embedded torus)")
    p.add_argument("--out", default="frame.png", help="PNG to write (default frame.png)")
    p.add_argument("--ids", help="also write ids and depth to this .npz")
    p.add_argument("--width", type=int)
    p.add_argument("--height", type=int)
    p.add_argument("--coord-bits", type=int)
    p.add_argument("--dir-bits", type=int)
    p.add_argument("--compare-bits", type=int, help="narrow eq. 3 operands (default exact)")
    args = p.parse_args(argv)
    check_frame_args(args)
    fs = load_scene(args.scene, width=args.width, height=args.height,
                    coord_bits=args.coord_bits, dir_bits=args.dir_bits)
    qs = quantise(fs)
    widths = derive_widths(qs)
    t0 = time.perf_counter()
    frame = render(qs, compare_bits=args.compare_bits)
    dt = time.perf_counter() - t0
    write_png(args.out, frame.rgb)
    if args.ids:
        write_npz(args.ids, frame.ids, frame.depth)
    print(qs.summary())
    print(f"widths: {widths.as_dict()}")
    print(f"rendered {qs.width}x{qs.height} in {dt:.2f} s "
          f"({qs.width * qs.height / dt / 1e6:.2f} Mrays/s, "
          f"{np.count_nonzero(frame.ids >= 0)} pixels hit) -> {args.out}")
    return 0


if __name__ == "__main__":
    run_cli(main)
