"""Time the golden model: ``python -m tools.bench_model [--triangles N] [--repeat R]``.

Renders a 256x128 frame of an N-triangle closed mesh (default 1000) with the bit-exact
model and with the float references, on this machine, and writes
``docs/results/model_speed.json``. Wall times are measurements, never test assertions.
"""

import argparse
import json
import os
import platform
import tempfile
import time

import numpy as np
from crema_hw.meshes import bumpy_sphere
from crema_hw import model, reference
from crema_hw.errors import atomic_write
from crema_hw.scene import load_scene, quantise
from crema_hw.errors import CremaError, check_outputs
from crema_hw.errors import run_cli


def bench_mesh(n_triangles, seed=0):
    """The timed mesh: a bumpy icosphere cut to ``n_triangles``."""
    return bumpy_sphere(seed=seed, bumpiness=0.2, triangles=n_triangles)


def main(argv=None):
    p = argparse.ArgumentParser(
        prog="python -m tools.bench_model",
        description="Time the golden model (and the float64 reference) on a 256x128 frame "
                    "of a closed mesh, and write the timings.")
    p.add_argument("--triangles", type=int, default=1000,
                   help="triangles of the bumpy sphere rendered, 1 or more (default 1000)")
    p.add_argument("--repeat", type=int, default=3,
                   help="model renders to time, the best counts, 1 or more (default 3)")
    p.add_argument("--out", default=os.path.join("docs", "results", "model_speed.json"),
                   help="JSON record to write (default docs/results/model_speed.json)")
    args = p.parse_args(argv)
    for name in ("triangles", "repeat"):
        if getattr(args, name) < 1:
            raise CremaError(f"--{name} must be 1 or more, not {getattr(args, name)}")
    check_outputs(("--out", args.out, (".json",)))
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "bench.obj")
        bench_mesh(args.triangles).export(path)
        fs = load_scene(path, width=256, height=128)
    t0 = time.perf_counter()
    qs = quantise(fs)
    t_quant = time.perf_counter() - t0
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        frame = model.render(qs)
        times.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    reference.render_float64(fs)
    t64 = time.perf_counter() - t0
    best = min(times)
    rays = 256 * 128
    rec = dict(triangles=int(len(fs.faces)), slots=qs.n_slots, width=256, height=128,
               quantise_s=round(t_quant, 3), model_frame_s=round(best, 3),
               model_rays_per_s=round(rays / best), model_tests_per_s=round(rays * len(fs.faces) / best),
               float64_frame_s=round(t64, 3), pixels_hit=int((frame.ids >= 0).sum()),
               machine=f"{platform.machine()} {os.cpu_count()} cores, {platform.python_implementation()} {platform.python_version()}, numpy {np.__version__}")
    with atomic_write(args.out, "w") as f:
        json.dump(rec, f, indent=2)
    for k, v in rec.items():
        print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    run_cli(main)
