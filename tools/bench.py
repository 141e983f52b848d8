"""Measurements: ``python -m tools.bench [--quick]`` writes ``docs/results.md`` and, under
``docs/results/``, ``speed_accuracy``, ``scaling`` and ``stability`` as CSV and PNG.

Everything comes from measurements: place-and-route reports (``docs/results/grid-ecp5.json``,
written by ``python -m tools.grid_ecp5``; the full run adds missing configurations), clocks
per ray of the designs (K, checked in simulation by the tests), golden-model and reference
renders, and software timings on this machine. Modeled hardware speed is fmax from nextpnr
divided by K, with no board in the loop.
"""

import argparse
import csv
import json
import math
import os
import platform
import tempfile
import time

import numpy as np

from crema_hw.errors import CremaError, atomic_write, progress, run_cli
from crema_hw.flow import ROUTABLE_LUT_SHARE

RESULTS = os.path.join("docs", "results")
PROTOTYPE_RAYS = 0.44e6          # Virtex-E prototype: 28 MHz / 64 clocks per ray


# --------------------------------------------------------------------------- scenes

def bench_scenes(tmp, quick):
    """The default torus, a bumpy sphere of a few hundred triangles, and thin geometry."""
    import trimesh
    from crema_hw.scene import load_scene
    scenes = {"default torus": load_scene(width=96 if quick else 256, height=48 if quick else 128)}
    ico = trimesh.creation.icosphere(subdivisions=2 if quick else 3)
    rng = np.random.default_rng(1)
    v = ico.vertices * (1 + 0.25 * rng.uniform(-1, 1, (len(ico.vertices), 1)))
    faces = ico.faces[: (320 if quick else 400)]
    p = os.path.join(tmp, "bumpy.obj")
    trimesh.Trimesh(v, faces, process=False).export(p)
    scenes[f"bumpy sphere ({len(faces)} tris)"] = load_scene(p, width=96 if quick else 256,
                                                              height=48 if quick else 128)
    # thin and grazing: a fan of slivers and a nearly edge-on plate over a floor
    verts, fcs = [], []
    for k in range(12):
        a = 2 * math.pi * k / 12
        base = len(verts)
        verts += [[0, 0, 0.2], [math.cos(a) * 1.5, math.sin(a) * 1.5, 0.2 + 0.01 * k],
                  [math.cos(a + 0.02) * 1.5, math.sin(a + 0.02) * 1.5, 0.2]]
        fcs.append([base, base + 1, base + 2])
    base = len(verts)
    verts += [[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]]
    fcs += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    base = len(verts)
    verts += [[-1.5, 0.5, 0.05], [1.5, 0.5, 0.05], [1.5, 1.5, 0.07], [-1.5, 1.5, 0.07]]
    fcs += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    p = os.path.join(tmp, "thin.obj")
    trimesh.Trimesh(np.array(verts), np.array(fcs), process=False).export(p)
    toml = os.path.join(tmp, "thin.toml")
    with open(toml, "w") as f:
        f.write(f"""[mesh]\npath = "thin.obj"\n[camera]\neye = [0.0, -4.0, 0.45]\n"""
                f"""target = [0.0, 0.0, 0.1]\nup = [0.0, 0.0, 1.0]\nfov = 45.0\n"""
                f"""width = {96 if quick else 256}\nheight = {48 if quick else 128}\n"""
                f"""[light]\ndirection = [0.2, -0.5, 1.0]\n""")
    scenes["thin and grazing"] = load_scene(toml)
    return scenes


# --------------------------------------------------------------------------- fmax records

def load_records():
    path = os.path.join(RESULTS, "grid-ecp5.json")
    if not os.path.exists(path):
        return []
    with open(path) as f:
        return json.load(f)


def placed(records):
    """Records of grids that were placed and routed and fit their device."""
    return [r for r in records if r.get("fits", True) and r.get("fmax_mhz")]


def fmax_for(records, macs, widths_b, device="LFE5U-85F", config=None, slots=None):
    """The measured fmax for a configuration ``config = (coord_bits, dir_bits,
    compare_bits)``: a grid placed at exactly that configuration when there is one (with
    ``slots`` slots if measured, else the most), else the closest (same MACs per
    processor, nearest datapath width, exact compare preferred).
    Returns ``(fmax, record, exact)`` or ``(None, None, False)``."""
    cands = [r for r in placed(records) if r["macs_per_np"] == macs and r["device"] == device]
    if not cands:
        return None, None, False
    if config is not None:
        cb, db, cmp_bits = config
        same = [r for r in cands if (r["coord_bits"], r["dir_bits"],
                                     r.get("compare_bits", "exact")) == (cb, db, cmp_bits or "exact")]
        if same:
            r = max(same, key=lambda r: (r["slots"] == slots, r["slots"]))
            return r["fmax_mhz"], r, True
    r = min(cands, key=lambda r: (abs(r["widths"]["b"] - widths_b),
                                  r.get("compare_bits", "exact") != "exact", -r["slots"]))
    return r["fmax_mhz"], r, False


# --------------------------------------------------------------------------- 1. speed/accuracy

#: The speed/accuracy sweep: (coord_bits, dir_bits, compare_bits, MACs per processor).
SA_CONFIGS = [(8, 8, None, 1), (10, 10, None, 1), (12, 12, None, 1), (10, 10, None, 3),
              (10, 10, 16, 1), (10, 10, 10, 1), (8, 10, None, 1), (12, 10, None, 3),
              (14, 14, None, 1)]

#: Slots of the grid placed for each speed/accuracy configuration's fmax (the logic of
#: one configuration; larger grids add routing, see the scaling sweep).
SA_SLOTS = 8


#: Each place-and-route run of the sweep is stopped after this long; its record then says
#: how far nextpnr got (the largest grids' routing stalls, see docs/results.md).
PNR_MINUTES = 60


def pnr_sweep(out):
    """Place and route what the results need (hours on two cores): on the 85F 8, 16, 48
    and 64 slots and the largest that fits, for 1 and 3 MACs (8 bits); on the smaller ULX3S
    variants 8, 16 and the largest that fits (1 MAC); and an 8-slot grid for every
    speed/accuracy configuration."""
    from tools import grid_ecp5
    common = ["--out", out, "--append", "--pnr-minutes", str(PNR_MINUTES)]
    grid_ecp5.main(["--variant", "85F", "--macs", "1", "--slots", "8", "16", "48", "64",
                    "largest"] + common)
    grid_ecp5.main(["--variant", "12F", "25F", "45F", "--macs", "1", "--skip-unfit",
                    "--slots", "8", "16", "largest"] + common)
    grid_ecp5.main(["--variant", "85F", "--macs", "3", "--slots", "16", "8", "64",
                    "largest"] + common)
    for cb, db, cmp_bits, macs in SA_CONFIGS:
        if (cb, db, cmp_bits) != (8, 8, None):
            grid_ecp5.main(["--variant", "85F", "--macs", str(macs), "--slots", str(SA_SLOTS),
                            "--coord-bits", str(cb), "--dir-bits", str(db)]
                           + (["--compare-bits", str(cmp_bits)] if cmp_bits else []) + common)

def speed_accuracy(scenes, records, quick):
    from crema_hw import accuracy, model, reference
    from crema_hw.system import design_for_scene
    configs = SA_CONFIGS
    if quick:
        configs = configs[:3] + configs[3:5]
    rows = []
    for name, fs in scenes.items():
        ids64, d64 = reference.render_float64(fs)
        for cb, db, cmp_bits, macs in configs:
            fsc = type(fs)(**{**fs.__dict__, "coord_bits": cb, "dir_bits": db})
            d = design_for_scene(fsc, macs=macs, compare_bits=cmp_bits)
            fr = model.render(d.qscene, compare_bits=cmp_bits)
            diff, rmax, rmean = accuracy.compare(fr.ids, fr.depth, ids64, d64)
            fmax, rec, exact = fmax_for(records, macs, d.config.widths.b,
                                        config=(cb, db, cmp_bits), slots=SA_SLOTS)
            k = d.clocks_per_ray
            rows.append(dict(scene=name, coord_bits=cb, dir_bits=db,
                             compare_bits=cmp_bits or "exact", macs_per_np=macs,
                             clocks_per_ray=k, fmax_mhz=fmax,
                             fmax_source=(("placed at this configuration, "
                                           if exact else "nearest placed: ")
                                          + f"grid {rec['slots']} slots c={rec['coord_bits']} "
                                          f"d={rec['dir_bits']} b={rec['widths']['b']}"
                                          if rec else "none measured"),
                             fmax_from=("this configuration" if exact else "nearest")
                             if rec else "",
                             rays_per_s=round(fmax * 1e6 / k) if fmax else None,
                             mismatch=round(diff, 6), depth_err_max=round(rmax, 6),
                             depth_err_mean=round(rmean, 7),
                             default=(cb, db, cmp_bits, macs) == (10, 10, None, 1)))
            progress(f"[bench] accuracy {name} c={cb} d={db} cmp={cmp_bits} macs={macs}: "
                     f"{diff:.4%}")
    return rows


def pareto(rows):
    """Rows not dominated in (higher rays/s, lower mismatch), per scene."""
    out = set()
    for i, r in enumerate(rows):
        if r["rays_per_s"] is None:
            continue
        dominated = any(o["scene"] == r["scene"] and o["rays_per_s"] is not None
                        and o["rays_per_s"] >= r["rays_per_s"] and o["mismatch"] <= r["mismatch"]
                        and (o["rays_per_s"] > r["rays_per_s"] or o["mismatch"] < r["mismatch"])
                        for o in rows)
        if not dominated:
            out.add(i)
    return out


# --------------------------------------------------------------------------- 2. scaling

def software_scaling(quick):
    """Golden model and Embree rays/s against triangle count on this machine."""
    import trimesh
    from crema_hw import model
    from crema_hw.scene import load_scene, quantise
    try:
        import embreex  # noqa: F401
        from trimesh.ray.ray_pyembree import RayMeshIntersector
    except Exception:
        RayMeshIntersector = None
    rows = []
    counts = [16, 64, 256] if quick else [16, 64, 256, 1024, 4096]
    with tempfile.TemporaryDirectory() as tmp:
        for n in counts:
            sub = max(1, math.ceil(math.log(max(n, 20) / 20, 4)))
            ico = trimesh.creation.icosphere(subdivisions=sub)
            mesh = trimesh.Trimesh(ico.vertices, ico.faces[:n], process=False)
            p = os.path.join(tmp, f"s{n}.obj")
            mesh.export(p)
            w, h = (64, 32) if quick else (128, 64)
            fs = load_scene(p, width=w, height=h)
            qs = quantise(fs)
            t0 = time.perf_counter()
            model.render(qs)
            t_model = time.perf_counter() - t0
            row = dict(triangles=n, rays=w * h, model_rays_per_s=round(w * h / t_model))
            if RayMeshIntersector is not None:
                from crema_hw.scene import float_ray_directions
                d = float_ray_directions(fs.camera)
                o = np.tile(np.asarray(fs.camera.eye, float), (len(d), 1))
                inter = RayMeshIntersector(mesh)
                inter.intersects_first(o, d)        # build the BVH
                t0 = time.perf_counter()
                reps = 20
                for _ in range(reps):
                    inter.intersects_first(o, d)
                row["embree_rays_per_s"] = round(reps * len(d) / (time.perf_counter() - t0))
            else:
                row["embree_rays_per_s"] = None
            rows.append(row)
            progress(f"[bench] software {n} triangles: model {row['model_rays_per_s']} rays/s")
    return rows


# --------------------------------------------------------------------------- 3. stability

def stability(quick):
    """Adversarial rays against closed meshes: leaks, multiple hits, wrong nearest."""
    import trimesh
    from crema_hw import model
    from crema_hw.reference import intersect_mt
    from crema_hw.scene import load_scene, quantise
    try:
        import embreex  # noqa: F401
        from trimesh.ray.ray_pyembree import RayMeshIntersector
    except Exception:
        RayMeshIntersector = None
    rows = []
    offsets = [0.0, 1e2, 1e4] if quick else [0.0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6]
    with tempfile.TemporaryDirectory() as tmp:
        ico = trimesh.creation.icosphere(subdivisions=2)
        for offset in offsets:
            for scale in ([1.0] if quick else [1e-3, 1.0, 1e3]):
                v = ico.vertices * scale + offset
                mesh = trimesh.Trimesh(v, ico.faces, process=False)
                p = os.path.join(tmp, "closed.obj")
                mesh.export(p)
                fs = load_scene(p, width=8, height=4, coord_bits=14, dir_bits=14)
                qs = quantise(fs)
                # adversarial targets on the quantised mesh, doubled to stay integral
                tris = qs.slots
                targets, kinds = [], []
                faces = qs.float_scene.faces
                qv = qs.quant.to_grid(fs.vertices).astype(np.int64)
                edges = {tuple(sorted(e)) for f in faces for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
                for a, b in list(edges)[: (150 if quick else 600)]:
                    targets.append(qv[a] + qv[b])
                    kinds.append("shared edge")
                for a in range(min(len(qv), 80 if quick else 320)):
                    targets.append(2 * qv[a])
                    kinds.append("shared vertex")
                # grazing: aim just inside the silhouette along an edge
                targets = np.array(targets, np.int64)
                eye = qs.eye
                d = targets - 2 * eye
                hit = model.trace(qs.slots, qs.slot_ids, eye, d)
                # the aimed point is at t = 1/2 (targets are doubled). A leak: no hit, or a
                # nearest hit behind the aimed point (the ray passed through the surface).
                # Nearer hits (the point is occluded) are correct.
                leak_int = ~hit.valid | (2 * hit.a > hit.b)
                res = {"integer (this design)": leak_int}
                fv = qs.quant.to_scene(qv)
                ftri = fv[faces]
                fo = qs.quant.to_scene(eye)
                fd = d.astype(np.float64) / qs.quant.scale
                for label, dtype, eps in (("float64 Moller-Trumbore", np.float64, (0.0, 0.0)),
                                          ("float32 Moller-Trumbore", np.float32, (1e-7, 1e-6))):
                    t = intersect_mt(fo.astype(dtype), fd.astype(dtype), ftri, dtype, *eps)
                    near = t.min(axis=1)
                    res[label] = ~np.isfinite(near) | (near > 0.5 * (1 + 1e-6))
                if RayMeshIntersector is not None:
                    inter = RayMeshIntersector(trimesh.Trimesh(fv, faces, process=False))
                    locs, ray_idx, _ = inter.intersects_location(np.tile(fo, (len(fd), 1)), fd,
                                                                 multiple_hits=False)
                    tnear = np.full(len(fd), np.inf)
                    if len(ray_idx):
                        dist = np.linalg.norm(locs - fo, axis=1) / np.linalg.norm(fd[ray_idx], axis=1)
                        tnear[ray_idx] = dist
                    res["Embree (embreex)"] = ~np.isfinite(tnear) | (tnear > 0.5 * (1 + 1e-6))
                for kind in ("shared edge", "shared vertex"):
                    sel = np.array([k == kind for k in kinds])
                    for method in ("integer (this design)", "float64 Moller-Trumbore",
                                   "float32 Moller-Trumbore", "Embree (embreex)"):
                        if method not in res:
                            continue
                        leaks = int(res[method][sel].sum())
                        rows.append(dict(offset=offset, scale=scale, target=kind, method=method,
                                         rays=int(sel.sum()), leaks=leaks,
                                         leak_share=round(leaks / max(1, sel.sum()), 5)))
                progress(f"[bench] stability offset {offset:g} scale {scale:g}")
    return rows


# --------------------------------------------------------------------------- output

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
        pts = [(r["rays_per_s"], max(r["mismatch"], 1e-5), i) for i, r in enumerate(sa)
               if r["scene"] == scene and r["rays_per_s"]]
        if not pts:
            continue
        ax.scatter([p[0] / 1e6 for p in pts], [p[1] * 100 for p in pts], label=scene)
        fr = sorted((p for p in pts if p[2] in front))
        ax.plot([p[0] / 1e6 for p in fr], [p[1] * 100 for p in fr], "--", alpha=0.5)
    for r in sa:
        if r["default"] and r["rays_per_s"]:
            ax.annotate("default", (r["rays_per_s"] / 1e6, max(r["mismatch"], 1e-5) * 100))
    ax.set_xlabel("modeled Mrays/s on LFE5U-85F (nextpnr fmax / K)")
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
                     [r["fmax_mhz"] / r["clocks_per_ray"] for r in rd], "s--",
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
        ax.plot([r["triangles"] for r in rs], [r["fmax_mhz"] * 1e6 / r["clocks_per_ray"]
                                               for r in rs], "s-",
                label="CREMA-HW modeled (LFE5U-85F, 1 MAC)")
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


def table(rows, keys):
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        lines.append("| " + " | ".join("" if r.get(k) is None else str(r.get(k)) for k in keys) + " |")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m tools.bench", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="small sweep, a few minutes")
    p.add_argument("--out", default="docs", help="directory for results.md and results/")
    p.add_argument("--pnr", action="store_true",
                   help="first place and route the whole grid sweep into grid-ecp5.json "
                        "(hours)")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    out = os.path.join(args.out, "results")
    os.makedirs(out, exist_ok=True)
    records = load_records()
    if args.pnr:
        pnr_sweep(os.path.join(RESULTS, "grid-ecp5.json"))
        records = load_records()
    with tempfile.TemporaryDirectory() as tmp:
        scenes = bench_scenes(tmp, args.quick)
        sa = speed_accuracy(scenes, records, args.quick)
    sw = software_scaling(args.quick)
    # the scaling sweep: 8-bit grids, exact compare (other configurations are the
    # speed/accuracy sweep's fmax records); grids that do not fit stay in the table
    sweep = sorted((r for r in records if (r["coord_bits"], r["dir_bits"],
                                           r.get("compare_bits", "exact")) == (8, 8, "exact")),
                   key=lambda r: (r["device"], r["macs_per_np"], r["slots"]))
    hw = [dict(r, rays_per_s=round(r["fmax_mhz"] * 1e6 / r["clocks_per_ray"]),
               fps=round(r["fmax_mhz"] * 1e6 / r["clocks_per_ray"] / (256 * 128), 2))
          for r in placed(sweep)]
    scaling_rows = [dict(kind="hardware (nextpnr)", device=r["device"], slots=r["slots"],
                         triangles=r["triangles"], macs_per_np=r["macs_per_np"],
                         fits={True: "yes", False: "no"}.get(r.get("fits", True), "not routed"),
                         lut=r["lut"], ff=r["ff"], dsp=r["dsp"], ebr=r["ebr"],
                         fmax_mhz=r.get("fmax_mhz"), clocks_per_ray=r["clocks_per_ray"],
                         latency_clocks=r.get("latency_clocks"),
                         rays_per_s=(round(r["fmax_mhz"] * 1e6 / r["clocks_per_ray"])
                                     if r.get("fmax_mhz") else None),
                         fps_256x128=(round(r["fmax_mhz"] * 1e6 / r["clocks_per_ray"]
                                            / (256 * 128), 2) if r.get("fmax_mhz") else None),
                         note=r.get("reason") or ("largest that fits (planned from the "
                                                  "LUT and multiplier lines)"
                                                  if r.get("largest_fit") else ""))
                    for r in sweep]
    scaling_rows += [dict(kind="software (this machine)", triangles=r["triangles"],
                          model_rays_per_s=r["model_rays_per_s"],
                          embree_rays_per_s=r["embree_rays_per_s"]) for r in sw]
    st = stability(args.quick)
    write_csv(os.path.join(out, "speed_accuracy.csv"), sa)
    write_csv(os.path.join(out, "scaling.csv"), scaling_rows)
    write_csv(os.path.join(out, "stability.csv"), st)
    charts(sa, sw, hw, st, out)
    wall = time.perf_counter() - t0
    front = pareto(sa)
    md = [f"# CREMA-HW results{' (quick run)' if args.quick else ''}",
          "",
          f"Written by `python -m tools.bench{' --quick' if args.quick else ''}` in "
          f"{wall:.0f} s on {platform.machine()} ({os.cpu_count()} cores). Modeled hardware "
          "speed = fmax reported by nextpnr-ecp5 for the grid on LFE5U-85F divided by the "
          "clocks per ray K; no board was in the loop. fmax comes from "
          "`docs/results/grid-ecp5.json`: for each speed/accuracy configuration a "
          f"{SA_SLOTS}-slot grid placed at exactly that configuration where one was measured "
          "(else the nearest placed configuration; `fmax_source` in the CSV names which). "
          "Grid records list the gateware digest and commit they measured.",
          "",
          "## 1. Speed against accuracy", "",
          "![speed against accuracy](results/speed_accuracy.png)", "",
          table([dict(r, pareto="yes" if i in front else "") for i, r in enumerate(sa)],
                ["scene", "coord_bits", "dir_bits", "compare_bits", "macs_per_np",
                 "clocks_per_ray", "fmax_mhz", "fmax_from", "rays_per_s", "mismatch",
                 "depth_err_max",
                 "pareto", "default"]), "",
          "## 2. Cost against scene size", "",
          "![scaling](results/scaling.png)", "",
          "What fits is what nextpnr-ecp5 routes: the datasheet's LUTs, and no more than "
          f"{ROUTABLE_LUT_SHARE:.0%} of the die nextpnr places the variant on (the 12F is "
          "modeled on the 25F's die). Grids past that share placed, but router2's overuse "
          "stalled and router1 did no better ('not routed' below, with how far each got; "
          "the fmax of a placed grid is only nextpnr's post-placement estimate). The "
          "largest fit is planned from straight lines through the placed records (LUTs and "
          "multipliers against slots) within that budget.", "",
          table([r for r in scaling_rows if r["kind"].startswith("hardware")],
                ["device", "slots", "triangles", "macs_per_np", "fits", "lut", "ff", "dsp",
                 "ebr", "fmax_mhz", "clocks_per_ray", "latency_clocks", "rays_per_s",
                 "fps_256x128", "note"]),
          "",
          table([r for r in scaling_rows if r["kind"].startswith("software")],
                ["triangles", "model_rays_per_s", "embree_rays_per_s"]), "",
          f"Reference: the paper's prototype, {PROTOTYPE_RAYS / 1e6:.2f} Mrays/s.", "",
          "## 3. Stability where methods fail", "",
          "Rays aimed exactly at shared edges (through edge midpoints) and shared vertices of a "
          "closed icosphere (320 triangles), for several offsets of the mesh from the origin. "
          "A leak is a ray whose nearest hit is missing or lies behind the aimed point: it "
          "passed through the closed surface (a nearer hit, when the point is occluded, is "
          "correct). The integer test quantises relative to the scene's own bounds, so an "
          "offset does not change its input; the float tests see the offset.", "",
          "![stability](results/stability.png)", "",
          table(st, ["offset", "scale", "target", "method", "rays", "leaks", "leak_share"]),
          ""]
    with atomic_write(os.path.join(args.out, "results.md"), "w") as f:
        f.write("\n".join(md))
    print(f"wrote {os.path.join(args.out, 'results.md')} and {out}/*.csv, *.png "
          f"in {wall:.0f} s")
    return 0


if __name__ == "__main__":
    run_cli(main)
