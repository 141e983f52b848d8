"""Smoke test of the measurement script: quickest form, files and columns (no wall time)."""

import csv
import subprocess
import sys


def test_bench_quick_writes_results_and_charts(tmp_path):
    r = subprocess.run([sys.executable, "-m", "tools.bench", "--quick", "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    md = (tmp_path / "results.md").read_text()
    for section in ("Speed against accuracy", "Cost against scene size", "Stability",
                    "Shadow stability"):
        assert section in md
    res = tmp_path / "results"
    cols = {
        "speed_accuracy": {"scene", "coord_bits", "dir_bits", "compare_bits", "macs_per_np",
                           "clocks_per_ray", "fmax_mhz", "rays_per_s", "mismatch",
                           "depth_err_max", "default"},
        "scaling": {"kind", "triangles", "model_rays_per_s"},
        "stability": {"offset", "scale", "target", "method", "rays", "leaks", "leak_share"},
    }
    for name, want in cols.items():
        assert (res / f"{name}.png").stat().st_size > 1000
        with open(res / f"{name}.csv") as f:
            rows = list(csv.DictReader(f))
        assert rows and want <= set(rows[0])
    with open(res / "speed_accuracy.csv") as f:
        sa = list(csv.DictReader(f))
    assert len(sa) >= 8 and len({r["scene"] for r in sa}) >= 3
    with open(res / "stability.csv") as f:
        st = list(csv.DictReader(f))
    integer = [r for r in st if r["method"].startswith("integer")]
    assert integer and all(r["leaks"] == "0" for r in integer)


def test_fmax_for_prefers_the_configuration_placed_and_skips_unfit():
    from tools.bench import fmax_for

    def rec(slots, cb, fmax, b, fits=True, cmp="exact"):
        return dict(device="LFE5U-85F", macs_per_np=1, slots=slots, coord_bits=cb,
                    dir_bits=cb, compare_bits=cmp, fmax_mhz=fmax, fits=fits, widths={"b": b})
    recs = [rec(8, 8, 80.0, 22), rec(16, 10, 70.0, 30), rec(32, 10, 65.0, 30),
            rec(64, 10, None, 30, fits=False), rec(16, 10, 72.0, 30, cmp=16)]
    fmax, r, exact = fmax_for(recs, 1, 30, config=(10, 10, None))
    assert (fmax, r["slots"], exact) == (65.0, 32, True)       # most slots that fit
    fmax, r, exact = fmax_for(recs, 1, 30, config=(10, 10, None), slots=16)
    assert (fmax, r["slots"], exact) == (70.0, 16, True)       # the sweep's slot count
    fmax, r, exact = fmax_for(recs, 1, 30, config=(11, 11, None))
    assert r.get("compare_bits") == "exact" and not exact       # nearest: exact compare
    fmax, r, exact = fmax_for(recs, 1, 30, config=(10, 10, 16))
    assert (fmax, exact) == (72.0, True)
    fmax, r, exact = fmax_for(recs, 1, 23, config=(9, 9, None))  # none placed: nearest b
    assert (fmax, r["slots"], exact) == (80.0, 8, False)
    assert fmax_for(recs, 3, 30) == (None, None, False)


def test_shadow_stability_sweep_counts_failures_of_each_method():
    """The shadow sweep: the exact integer test leaks no light and has no acne; a float
    shadow ray with no epsilon shows acne (so the sweep can tell methods apart)."""
    from tools.bench.sweeps import SHADOW_EXACT, shadow_stability
    rows = shadow_stability(True)
    exact = [r for r in rows if r["method"] == SHADOW_EXACT]
    assert exact and all(r["failures"] == 0 and r["rays"] > 40 for r in exact)
    cases = {r["case"] for r in exact}
    assert {"leak: shared edge", "leak: shared vertex",
            "acne: convex, facing the light"} <= cases
    no_eps = [r for r in rows if r["method"] == "float64 shadow ray, eps 0"
              and r["case"].startswith("acne")]
    assert no_eps and all(r["failures"] > 0 for r in no_eps)
