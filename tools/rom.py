"""Build a scene ROM image: ``python -m tools.rom [SCENE] -o scene.rom``.

Prints slots, pairing ratio, derived widths and the image size. ``-o x.hex`` writes the
``$readmemh`` form; ``--hex`` writes both.
"""

import argparse
import os

from crema_hw.errors import CremaError, run_cli


def main(argv=None):
    from crema_hw.rom import rom_from_scene, write_rom
    from crema_hw.scene import load_scene, quantise
    from crema_hw.widths import derive_widths
    p = argparse.ArgumentParser(prog="python -m tools.rom", description=__doc__.splitlines()[0])
    p.add_argument("scene", nargs="?", help="scene TOML or mesh (default: embedded torus)")
    p.add_argument("-o", "--out", default="scene.rom", help="output .rom or .hex")
    p.add_argument("--hex", action="store_true", help="also write the .hex beside the .rom")
    p.add_argument("--slots", type=int, help="pad to this many slots (capacity design)")
    p.add_argument("--coord-bits", type=int)
    p.add_argument("--dir-bits", type=int)
    p.add_argument("--swap", metavar="IN.bit",
                   help="replace the scene ROM of a built bitstream; -o names the new .bit")
    args = p.parse_args(argv)
    if args.swap:
        from crema_hw.swap import swap
        if args.scene is None:
            raise CremaError("--swap needs a SCENE")
        if not args.out.endswith(".bit"):
            raise CremaError("with --swap, -o must name the output .bit")
        design, words = swap(args.swap, args.scene, args.out)
        print(design.qscene.summary())
        print(f"swapped {len(words)} ROM words into {args.out} (verified by unpacking)")
        return 0
    if args.slots is not None and args.slots < 1:
        raise CremaError("--slots must be positive")
    fs = load_scene(args.scene, coord_bits=args.coord_bits, dir_bits=args.dir_bits)
    qs = quantise(fs, n_slots=args.slots)
    widths = derive_widths(qs)
    rom = rom_from_scene(qs, widths)
    inside = all(lo <= e <= hi for e, lo, hi in
                 zip(fs.camera.eye, fs.vertices.min(axis=0), fs.vertices.max(axis=0)))
    words = write_rom(args.out, rom)
    if args.hex and not args.out.endswith(".hex"):
        write_rom(os.path.splitext(args.out)[0] + ".hex", rom)
    print(qs.summary())
    if inside:
        print("note: the camera is inside the mesh bounds")
    print("widths: " + ", ".join(f"{k}={v}" for k, v in widths.as_dict().items()))
    print(f"wrote {args.out}: {len(words)} words ({4 * len(words)} bytes)")
    return 0


if __name__ == "__main__":
    run_cli(main)
