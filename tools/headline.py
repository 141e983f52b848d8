"""``python -m tools.headline [--write README.md]``: the README's table of headline figures,
computed from the records' raw fields.

Each build record gives its design, its area (nextpnr's utilisation), the clock it runs at
(its target where timing was met, else nextpnr's fmax: the lower of the two) and, from the
modeled clocks of a frame, its frames and rays a second (modeled: no board in the loop).
Each simulation record gives whether its frame equals the golden model, and the
equivalence campaign how many of its frames do. Figures are recomputed here from
``target_mhz``, ``fmax_mhz``, ``frame_clocks`` and the frame's size, never copied from a
record's own derived fields; ``--write`` replaces the table between the README's
``<!-- headline -->`` markers.
"""

import argparse
import json
import os

from crema_hw.errors import CremaError, atomic_write, run_cli
from crema_hw.flow import met_mhz

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "docs", "results")
START, END = "<!-- headline -->", "<!-- /headline -->"

#: The build records the table shows, in order, with what each one is.
BUILDS = (
    ("default-build.json", "default build: the knot on a ground, shadows"),
    ("stream-1152.json", "knot alone, 16 units"),
    ("stream-1152-u16m4.json", "knot alone, 16 four-MAC units"),
    ("stream-4000.json", "4,000-triangle knot, 16 units"),
    ("stream-1152-320x240.json", "knot alone at 320x240, 16 units"),
    ("stream-5600-flash.json", "5,600-triangle knot at 12 bits, scene in flash, 16 units"),
    ("stream-bumpy1000-320x240.json", "1,000-triangle bumpy sphere at 320x240, 13/12 bits"),
    ("stream-bumpy1000-640x480.json", "the same at 640x480, 14/13 bits, frame in SDRAM"),
    ("stream-1152-640x480-m4.json", "knot alone at 640x480, frame in SDRAM"),
)
#: The simulation records the table shows.
SIMS = ("sim-default.json", "sim-knot640-sdram.json")


def _load(name, results):
    with open(os.path.join(results, name)) as f:
        return json.load(f)


def build_row(name, what, rec):
    mhz = met_mhz(rec)
    fps = mhz * 1e6 / rec["frame_clocks"]
    u = rec["utilisation"]
    rays = fps * rec["width"] * rec["height"]
    return (f"| {what} | {rec['scene_triangles']:,} | {rec['units']} x {rec['macs_per_np']} "
            f"| {u['lut']['used']:,} / {u['dsp']['used']} / {u['ebr']['used']} "
            f"| {mhz:.1f} (fmax {rec['fmax_mhz']:.1f}) | {fps:.1f} | {rays / 1e6:.2f} "
            f"| [{name}](docs/results/{name}) |")


def table(results=RESULTS):
    """The headline table (markdown lines) from the records under ``results``."""
    lines = ["| design | triangles | units x MACs | LUT / DSP / EBR | clock MHz | frames/s "
             "(modeled) | Mrays/s (modeled) | record |",
             "|---|---|---|---|---|---|---|---|"]
    for name, what in BUILDS:
        lines.append(build_row(name, what, _load(name, results)))
    lines += ["", "| simulated (CXXRTL, whole machine) | rays | clocks | golden model | record |",
              "|---|---|---|---|---|"]
    for name in SIMS:
        rec = _load(name, results)
        g = rec["golden_model"]
        verdict = ("equal (ids and lit flags too)" if g["equal"] else
                   f"{g['pixels_differ']} pixels differ")
        lines.append(f"| {rec['scene']} | {rec['rays']:,} | {rec['frame_cycles']:,} "
                     f"| {verdict} | [{name}](docs/results/{name}) |")
    eq = _load("equivalence.json", results)["summary"]
    lines.append(f"| equivalence campaign: {eq['cases']} random scenes, "
                 f"{eq['coord_bits'][0]}-{eq['coord_bits'][-1]} bits | "
                 f"{eq['pixels_compared']:,} | - | {eq['frames_equal']} of {eq['cases']} "
                 "equal | [equivalence.json](docs/results/equivalence.json) |")
    return lines


def replace_table(text, lines):
    """``text`` with the lines between its markers replaced by ``lines``."""
    if START not in text or END not in text:
        raise CremaError(f"the README has no {START} ... {END} markers")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    return head + START + "\n" + "\n".join(lines) + "\n" + END + tail


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m tools.headline", description=__doc__.split("\n")[0])
    p.add_argument("--write", metavar="README.md", help="replace the table in this file")
    args = p.parse_args(argv)
    lines = table()
    if args.write is None:
        print("\n".join(lines))
        return 0
    with open(args.write) as f:
        text = f.read()
    with atomic_write(args.write, "w") as f:
        f.write(replace_table(text, lines))
    print(f"wrote the headline table into {args.write}")
    return 0


if __name__ == "__main__":
    run_cli(main)
