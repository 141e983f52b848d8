"""CSV files and charts of the sweeps."""

import csv
import math
import os

from crema_hw.errors import atomic_write

from .sweeps import PROTOTYPE_RAYS, pareto


def write_csv(path, rows):
    keys = list(rows[0].keys()) if rows else []
    for r in rows:
        for k in r:
            if k not in keys:
                keys.append(k)
    with atomic_write(path, "w") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow(r)


def charts(sa, sw, hw, st, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    # 1. speed against accuracy
    fig, ax = plt.subplots(figsize=(7, 4.5))
    front = pareto(sa)
    for scene in sorted({r["scene"] for r in sa}):
        for engine, marker in (("grid", "o"), ("stream", "^")):
            pts = [(r["rays_per_s"], max(r["mismatch"], 1e-5), i) for i, r in enumerate(sa)
                   if r["scene"] == scene and r["rays_per_s"]
                   and r.get("engine", "grid") == engine]
            if not pts:
                continue
            ax.scatter([p[0] / 1e6 for p in pts], [p[1] * 100 for p in pts], marker=marker,
                       label=scene + ("" if engine == "grid" else ", streaming engine"))
            fr = sorted((p for p in pts if p[2] in front))
            ax.plot([p[0] / 1e6 for p in fr], [p[1] * 100 for p in fr], "--", alpha=0.5)
    for r in sa:
        if r["default"] and r["rays_per_s"]:
            ax.annotate("default", (r["rays_per_s"] / 1e6, max(r["mismatch"], 1e-5) * 100))
    ax.set_xlabel("modeled Mrays/s on LFE5U-85F (nextpnr fmax of a design that holds "
                  "the scene / clocks per ray)")
    ax.set_ylabel("pixels whose visible triangle differs from float64 (%)")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.set_title("Speed against accuracy (dashed: Pareto front)")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "speed_accuracy.png"), dpi=120)
    plt.close(fig)
    # 2. scaling
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    ax = axes[0]
    for dev in sorted({r["device"] for r in hw}):
        rs = sorted((r for r in hw if r["device"] == dev and r["macs_per_np"] == 1),
                    key=lambda r: r["slots"])
        if rs:
            ax.plot([r["triangles"] for r in rs], [r["lut"] for r in rs], "o-", label=f"{dev} LUT")
    ax2 = ax.twinx()
    for i, dev in enumerate(sorted({r["device"] for r in hw})):
        rd = sorted((r for r in hw if r["device"] == dev and r["macs_per_np"] == 1),
                    key=lambda r: r["slots"])
        if rd:
            ax2.plot([r["triangles"] for r in rd],
                     [r["clock_mhz"] / r["clocks_per_ray"] for r in rd], "s--",
                     color=f"C{i}", alpha=0.6, label=f"{dev} Mrays/s")
    ax2.set_ylabel("modeled Mrays/s (dashed)")
    ax2.set_ylim(bottom=0)
    ax2.legend(loc="lower right", fontsize=7)
    rs = sorted((r for r in hw if r["macs_per_np"] == 1 and r["device"] == "LFE5U-85F"),
                key=lambda r: r["slots"])
    ax.set_xlabel("triangles")
    ax.set_ylabel("LUTs")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("Area grows linearly; K stays, fmax falls with size")
    ax = axes[1]
    ax.plot([r["triangles"] for r in sw], [r["model_rays_per_s"] for r in sw], "o-",
            label="golden model (numpy, this machine)")
    if any(r.get("embree_rays_per_s") for r in sw):
        ax.plot([r["triangles"] for r in sw], [r["embree_rays_per_s"] for r in sw], "o-",
                label="Embree via embreex (this machine)")
    if rs:
        ax.plot([r["triangles"] for r in rs], [r["clock_mhz"] * 1e6 / r["clocks_per_ray"]
                                               for r in rs], "s-",
                label="CREMA grid modeled (LFE5U-85F, 1 MAC)")
    st_rows = [r for r in sw if r.get("stream_rays_per_s")]
    if st_rows:
        # only sizes a placed build holds have a speed (tools.bench.sweeps.stream_clock)
        ax.plot([r["triangles"] for r in st_rows], [r["stream_rays_per_s"] for r in st_rows],
                "D-", label="streaming engine modeled (LFE5U-85F, 16 units, the fmax of "
                            "the build that holds each size)")
        for r in sorted(st_rows, key=lambda r: r["triangles"]):
            if r.get("embree_rays_per_s") and r["stream_rays_per_s"] < r["embree_rays_per_s"]:
                ax.axvline(r["triangles"], color="grey", ls="--", lw=0.8)
                ax.annotate("crossover", (r["triangles"], r["embree_rays_per_s"]),
                            fontsize=7)
                break
    ax.axhline(PROTOTYPE_RAYS, color="k", ls=":", label="paper's prototype 0.44 Mrays/s")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("triangles")
    ax.set_ylabel("rays/s")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "scaling.png"), dpi=120)
    plt.close(fig)
    # 3. stability
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for method in sorted({r["method"] for r in st}):
        rs = [r for r in st if r["method"] == method and r["scale"] == 1.0]
        offs = sorted({r["offset"] for r in rs})
        share = [sum(r["leaks"] for r in rs if r["offset"] == o) /
                 max(1, sum(r["rays"] for r in rs if r["offset"] == o)) * 100 for o in offs]
        ax.plot([max(o, 1e-1) for o in offs], share, "o-", label=method)
    ax.set_xscale("log")
    ax.set_xlabel("offset of the closed mesh from the origin (scene units; 0 plotted at 0.1)")
    ax.set_ylabel("leaking rays at shared edges and vertices (%)")
    ax.legend(fontsize=8)
    ax.set_title("Stability where methods fail")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "stability.png"), dpi=120)
    plt.close(fig)



def throughput_chart(rows, line, out, goal, die_luts, die_dsp, routable_share):
    """Executed tests a second (modeled) against LUTs and against multipliers: every
    measured design (:func:`tools.bench.throughput.throughput_rows`), the goal, the die,
    and the knot's ray units extrapolated along ``line``
    (:func:`tools.bench.throughput.unit_line`)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.4))
    kinds = (("streaming engine, 1 MAC a unit (build, met clock)",
              lambda r: r["engine"] == "stream" and not r["shadows"]
              and r.get("macs", 1) == 1, "^"),
             ("streaming engine, 3 MACs a unit (build, met clock)",
              lambda r: r["engine"] == "stream" and r.get("macs", 1) == 3, "s"),
             ("streaming engine with shadows (build, met clock)",
              lambda r: r["engine"] == "stream" and r["shadows"], "v"),
             ("CREMA grid alone (grid tool, fmax)", lambda r: r["engine"] != "stream", "o"))
    for ax, key, limit, what in ((axes[0], "lut", die_luts, "LUTs"),
                                 (axes[1], "dsp", die_dsp, "multipliers")):
        for label, pick, marker in kinds:
            pts = [r for r in rows if pick(r)]
            if pts:
                ax.scatter([r[key] for r in pts], [r["tests_per_s"] / 1e9 for r in pts],
                           marker=marker, label=label,
                           alpha=[0.4 if r["current"] == "stale" else 1.0 for r in pts])
        ax.axhline(goal / 1e9, color="C3", ls="--", lw=1, label="goal: 1 G tests/s")
        ax.axvline(limit, color="k", ls=":", lw=1,
                   label=f"LFE5U-85F: {die_luts:,} LUTs, {die_dsp} multipliers"
                   if key == "lut" else None)
        ax.set_xlabel(f"{what} used")
        ax.set_ylabel("executed ray-triangle tests/s, modeled (G)")
        ax.set_ylim(0, max(1.15 * goal / 1e9, ax.get_ylim()[1]))
    ax = axes[0]
    ax.axvline(routable_share * die_luts, color="grey", ls=":", lw=1,
               label=f"{routable_share:.0%} of the die (the fit check's budget)")
    if line is not None:
        per_unit, fixed, tests, ends = line
        reach = fixed + per_unit * math.ceil(goal / tests)      # whole units
        xs = [ends[0]["lut"], max(reach, die_luts)]
        ax.plot(xs, [(x - fixed) / per_unit * tests / 1e9 for x in xs], "--", color="C0",
                alpha=0.6, label=f"knot, more 1-MAC units (extrapolated: {per_unit:,.0f} LUTs, "
                                 f"{tests / 1e6:.1f} M tests/s a unit)")
        ax.annotate(f"1 G at {reach:,.0f} LUTs", (reach, goal / 1e9), fontsize=7,
                    xytext=(-90, 8), textcoords="offset points")
    ax.set_title("Tests per second against LUTs")
    axes[1].set_title("Tests per second against multipliers (limit dotted)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="lower center", ncol=2)
    fig.tight_layout(rect=(0, 0.2, 1, 1))
    fig.savefig(os.path.join(out, "throughput.png"), dpi=120)
    plt.close(fig)
