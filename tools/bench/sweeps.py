"""The sweeps: speed against accuracy, software scaling, stability where methods fail."""

import math
import os
import tempfile
import time

import numpy as np

from crema_hw.errors import progress
from crema_hw.design import STREAM_UNITS
from crema_hw.flow import met_mhz

from .records import fmax_holding, stream_holding
from crema_hw.errors import CremaError
from crema_hw.resources import check_fits
from tools import grid_ecp5
from crema_hw.design import design_for_scene
from .scenes import bench_scenes
from crema_hw import accuracy, model, reference
from crema_hw.scene import load_scene, quantise
from crema_hw.scene import float_ray_directions
from crema_hw.reference import FLOAT32_EPS_DET, intersect_mt
from crema_hw.model.shadow import trace_shadows

#: The paper's Virtex-E prototype: 28 MHz / 64 clocks per ray.
PROTOTYPE_RAYS = 0.44e6

# --------------------------------------------------------------------------- 1. speed/accuracy

#: The speed/accuracy sweep: (coord_bits, dir_bits, compare_bits, MACs per processor).
SA_CONFIGS = [(8, 8, None, 1), (10, 10, None, 1), (12, 12, None, 1), (10, 10, None, 3),
              (10, 10, 16, 1), (10, 10, 10, 1), (8, 10, None, 1), (12, 10, None, 3),
              (14, 14, None, 1)]

#: Slots of the grid placed for each speed/accuracy configuration when no bench scene fits
#: a grid at it (the logic of one configuration).
SA_SLOTS = 8


#: Each place-and-route run of the sweep is stopped after this long; its record then says
#: how far nextpnr got (the largest grids' routing stalls, see docs/results.md).
PNR_MINUTES = 60


def fits_85f(design):
    """The design fits the LFE5U-85F (``crema_hw.resources.check_fits``)."""
    try:
        check_fits(design, "85F")
    except CremaError:
        return False
    return True


def pnr_sweep(out):
    """Place and route what the results need (hours on two cores): on the 85F 8, 16, 48
    and 64 slots and the largest that fits, for 1 and 3 MACs (8 bits); on the smaller ULX3S
    variants 8, 16 and the largest that fits (1 MAC); and for every speed/accuracy
    configuration a grid of each bench scene's own slot count where it fits the 85F."""
    common = ["--out", out, "--append", "--pnr-minutes", str(PNR_MINUTES)]
    grid_ecp5.main(["--variant", "85F", "--macs", "1", "--slots", "8", "16", "48", "64",
                    "largest"] + common)
    grid_ecp5.main(["--variant", "12F", "25F", "45F", "--macs", "1", "--skip-unfit",
                    "--slots", "8", "16", "largest"] + common)
    grid_ecp5.main(["--variant", "85F", "--macs", "3", "--slots", "16", "8", "64",
                    "largest"] + common)
    with tempfile.TemporaryDirectory() as tmp:
        scenes = bench_scenes(tmp, False)
        for cb, db, cmp_bits, macs in SA_CONFIGS:
            sizes = set()
            for fs in scenes.values():
                fsc = type(fs)(**{**fs.__dict__, "coord_bits": cb, "dir_bits": db})
                d = design_for_scene(fsc, macs=macs, compare_bits=cmp_bits)
                if fits_85f(d):
                    sizes.add(d.config.n_slots)
            grid_ecp5.main(["--variant", "85F", "--macs", str(macs), "--slots",
                            *[str(n) for n in sorted(sizes or {SA_SLOTS})],
                            "--coord-bits", str(cb), "--dir-bits", str(db)]
                           + (["--compare-bits", str(cmp_bits)] if cmp_bits else []) + common)

def speed_accuracy(scenes, records, quick, stream=None):
    """Accuracy against the float64 reference and modeled speed for every scene at every
    configuration. Speed is charted only at the fmax of a grid that holds the scene (its
    own slot count or the nearest larger one placed at exactly that configuration,
    :func:`~tools.bench.records.fmax_holding`); a configuration whose grid does not fit the
    LFE5U-85F (``crema_hw.resources``) says so, and one that fits but was not placed at that
    size has no speed; a stale grid record (``current`` false) is marked so.
    ``stream``: the streaming engine's current build records
    (:func:`~tools.bench.records.stream_records`): each scene also gets a row for the
    streaming engine of ``crema_hw.design.STREAM_UNITS`` units (the build's default) at the default precision, its clocks a
    frame from the per-frame cull at its eye, charted at the fmax of the record whose design holds the
    scene (:func:`~tools.bench.records.stream_holding`), or with no speed."""
    configs = SA_CONFIGS
    if quick:
        configs = configs[:3] + configs[3:5]
    rows = []
    for name, fs in scenes.items():
        ids64, d64, _ = reference.render_float64(fs)
        for cb, db, cmp_bits, macs in configs:
            fsc = type(fs)(**{**fs.__dict__, "coord_bits": cb, "dir_bits": db})
            d = design_for_scene(fsc, macs=macs, compare_bits=cmp_bits)
            fr = model.render(d.qscene, compare_bits=cmp_bits)
            diff, rmax, rmean = accuracy.compare(fr.ids, fr.depth, ids64, d64)
            n = d.config.n_slots
            fits = fits_85f(d)
            rec = fmax_holding(records, macs, (cb, db, cmp_bits), n) if fits else None
            fmax = met_mhz(rec) if rec else None
            stale = rec is not None and rec.get("current") is False
            if rec:
                source = (f"grid of {rec['slots']} slots placed at this configuration"
                          + (" (stale)" if stale else ""))
            elif not fits:
                source = f"does not fit the LFE5U-85F as a grid ({n} slots)"
            else:
                source = f"not placed: no grid of {n} or more slots at this configuration"
            k = d.clocks_per_ray
            rows.append(dict(scene=name, engine="grid", slots=n, coord_bits=cb, dir_bits=db,
                             compare_bits=cmp_bits or "exact", macs_per_np=macs,
                             clocks_per_ray=k, clock_mhz=fmax, fmax_source=source,
                             rays_per_s=round(fmax * 1e6 / k) if fmax else None,
                             mismatch=round(diff, 6), depth_err_max=round(rmax, 6),
                             depth_err_mean=round(rmean, 7),
                             default=(cb, db, cmp_bits, macs) == (10, 10, None, 1)))
            progress(f"[bench] accuracy {name} c={cb} d={db} cmp={cmp_bits} macs={macs}: "
                     f"{diff:.4%}")
            if stream is not None and (cb, db, cmp_bits, macs) == (10, 10, None, 1):
                sd = design_for_scene(fsc, engine="stream", units=STREAM_UNITS)
                k = sd.frame_clocks / sd.pixels
                fmax_s, source = stream_clock(stream, sd, fits_85f(sd))
                rows.append(dict(rows[-1], engine="stream", slots=sd.config.n_slots,
                                 macs_per_np="", clocks_per_ray=round(k, 2),
                                 clock_mhz=fmax_s, fmax_source=source,
                                 rays_per_s=round(fmax_s * 1e6 / k) if fmax_s else None,
                                 default=False))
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

def stream_clock(stream, d, fits):
    """``(fmax_mhz, source)`` for the streaming-engine design ``d`` of a scene (``fits``:
    it fits the LFE5U-85F, :func:`fits_85f`): the fmax of the build record (of ``stream``)
    whose design holds it, or ``(None, why not)``: the design does not fit, or no placed
    design holds that many slots."""
    if not fits:
        return None, "does not fit the LFE5U-85F"
    rec = stream_holding(stream, d.config.n_slots, d.units)
    if rec is None:
        return None, (f"not placed: no streaming-engine build of {d.config.n_slots} or more "
                      f"slots on {d.units} units at this netlist")
    return met_mhz(rec), (f"streaming engine, {rec['units']} units: the clock the build of "
                          f"{rec['slots']} slots met ({rec['record']})")


def stream_modeled(fs, stream):
    """The streaming engine's modeled rays/s on a scene: the design's frame clocks (its
    per-frame cull at the scene's eye, ``Design.frame_clocks``) at the fmax of the build record that holds the
    design (:func:`stream_clock`; none, no speed), and whether the design fits the
    LFE5U-85F (``crema_hw.resources``)."""
    d = design_for_scene(fs, engine="stream", units=STREAM_UNITS)
    fits = fits_85f(d)
    fmax, source = stream_clock(stream, d, fits)
    return dict(stream_slots=d.config.n_slots,
                stream_rays_per_s=round(fmax * 1e6 * d.pixels / d.frame_clocks) if fmax
                else None,
                stream_fmax_mhz=fmax, stream_fmax_source=source,
                stream_fits_85f="yes" if fits else "does not fit the 85F",
                stream_cull_share=round(float(d.masks.mean()), 3),
                # tests against the scene's triangles; those against padding apart
                stream_tests_per_s=round(fmax * 1e6 * d.used_tests_per_frame / d.frame_clocks)
                if fmax else None,
                stream_padding_tests_per_s=round(
                    fmax * 1e6 * (d.tests_per_frame - d.used_tests_per_frame) / d.frame_clocks)
                if fmax else None)


def software_scaling(quick, stream=None):
    """Golden model and Embree rays/s against triangle count on this machine; with
    ``stream`` (the streaming engine's build records) also the streaming engine's modeled
    rays/s on the same scenes (:func:`stream_modeled`). The largest size is the largest
    streaming design placed (4,000 triangles), so every size has a design that holds it."""
    import trimesh
    rows = []
    counts = [16, 64, 256] if quick else [16, 64, 256, 1024, 2048, 4000]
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
            row = dict(triangles=n, rays=w * h, model_rays_per_s=round(w * h / t_model),
                       camera="framing camera (the whole mesh in view)")
            scene = embree_scene(fs.vertices, fs.faces)
            if scene is not None:
                d = float_ray_directions(fs.camera)
                tnear = embree_nearest(scene, fs.camera.eye, d)   # builds the BVH
                t0 = time.perf_counter()
                reps = 20
                for _ in range(reps):
                    embree_nearest(scene, fs.camera.eye, d)
                row["embree_rays_per_s"] = round(reps * len(d) / (time.perf_counter() - t0))
                row["hit_share"] = round(float(np.isfinite(tnear).mean()), 3)
            else:
                row["embree_rays_per_s"] = None
            if stream is not None:
                row.update(stream_modeled(fs, stream))
            rows.append(row)
            progress(f"[bench] software {n} triangles: model {row['model_rays_per_s']} rays/s")
    return rows


# --------------------------------------------------------------------------- Embree

#: How the Embree baseline is called, for the results page.
EMBREE_CALL = ("Embree through embreex as its own users call it: one `EmbreeScene` with one "
               "`TriangleMesh` of the mesh's own float32 vertices (no moving or rescaling "
               "of the mesh), `scene.run(origins, directions, output=1)` with float32 rays "
               "from the camera, default scene and build flags, nearest hit (`tfar`, "
               "`geomID`); serial, one core.")


def embree_version():
    from importlib import metadata
    try:
        return f"embreex {metadata.version('embreex')}"
    except metadata.PackageNotFoundError:
        return None


def embree_scene(vertices, faces):
    """The embreex scene of a mesh, as a user builds it (float32, no rescaling); None
    without embreex."""
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except ImportError:
        return None
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene=scene, vertices=np.asarray(vertices, np.float32),
                 indices=np.asarray(faces, np.int32))
    return scene


def embree_nearest(scene, origin, dirs):
    """Ray parameter ``t`` of each ray's nearest hit (in units of its direction; inf for
    a miss)."""
    o = np.tile(np.asarray(origin, np.float32), (len(dirs), 1))
    r = scene.run(o, np.asarray(dirs, np.float32), output=1)
    return np.where(r["geomID"] >= 0, r["tfar"].astype(np.float64), np.inf)


# --------------------------------------------------------------------------- 3. stability

#: The float tests of the stability sweep: (label, dtype, (det cut-off, t cut-off),
#: cut-off relative to |e1| |e2| |d|). The absolute 1e-7 is the customary textbook
#: constant (meaningless at other scales, shown because it is what many codes do); the
#: relative one is what the reference renderer uses.
MT_VARIANTS = (("float64 Moller-Trumbore (det != 0)", np.float64, (0.0, 0.0), False),
               ("float32 Moller-Trumbore, absolute det > 1e-7", np.float32, (1e-7, 1e-6),
                False),
               ("float32 Moller-Trumbore, det relative to size", np.float32, (1e-7, 0.0),
                True))
EMBREE = "Embree (embreex, float32, mesh as given)"


def _behind_cause(any_behind, far, moved):
    """Why a method's nearest hits lie behind the aimed point: the rounding of t (a hair
    behind), the vertices float32 storage moved (``moved``, relative to the mesh's size:
    the stored surface is not where the aimed point is), or neither (the ray passed the
    surface)."""
    if not any_behind:
        return ""
    if far < 1e-3:
        return "rounding of t: the hit lies a hair behind the aimed point"
    if moved > 0:
        return (f"float32 storage moved the vertices by up to {moved:.2g} of the mesh's "
                "size: the stored surface is not where the aimed point is")
    return "the ray passed the aimed point's surface"


def stability(quick):
    """Adversarial rays against closed meshes aimed at points on their surfaces: leaks (no
    hit at all) and wrong nearest hits (behind the aimed point), apart, with how far
    behind and its cause."""
    import trimesh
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
                # the aimed point is at t = 1/2 (targets are doubled) and lies on a closed
                # surface, so the ray must hit it or something nearer. A *leak* is a ray
                # with no hit at all (it passed through the surface); a *wrong nearest* is a
                # hit behind the aimed point (``behind``: how far, relative to t = 1/2),
                # which at a hair's distance is the rounding of t, not a hole
                res = {"integer (this design)": (hit.valid, np.where(
                    hit.valid, hit.a / np.maximum(hit.b, 1), np.inf))}
                fv = qs.quant.to_scene(qv)
                ftri = fv[faces]
                fo = qs.quant.to_scene(eye)
                fd = d.astype(np.float64) / qs.quant.scale
                for label, dtype, eps, rel in MT_VARIANTS:
                    t = intersect_mt(fo.astype(dtype), fd.astype(dtype), ftri, dtype, *eps,
                                     relative=rel)
                    near = t.min(axis=1)
                    res[label] = (np.isfinite(near), near)
                scene = embree_scene(fv, faces)
                if scene is not None:
                    tnear = embree_nearest(scene, fo, fd)
                    res[EMBREE] = (np.isfinite(tnear), tnear)
                # how far float32 storage moves the vertices, relative to the mesh's size
                size = float(np.ptp(fv, axis=0).max())
                moved = float(np.abs(fv.astype(np.float32).astype(np.float64) - fv).max()) / size
                stored32 = {EMBREE} | {v[0] for v in MT_VARIANTS if v[1] == np.float32}
                for kind in ("shared edge", "shared vertex"):
                    sel = np.array([k == kind for k in kinds])
                    for method in ("integer (this design)", *(v[0] for v in MT_VARIANTS),
                                   EMBREE):
                        if method not in res:
                            continue
                        found, t = res[method][0][sel], np.asarray(res[method][1], float)[sel]
                        if method == "integer (this design)":
                            behind = found & (2 * hit.a[sel] > hit.b[sel])    # exact
                        else:
                            behind = found & (t > 0.5 * (1 + 1e-6))
                        far = float(np.max((t[behind] - 0.5) / 0.5)) if behind.any() else 0.0
                        leaks = int((~found).sum())
                        rows.append(dict(offset=offset, scale=scale, target=kind, method=method,
                                         rays=int(sel.sum()), leaks=leaks,
                                         leak_share=round(leaks / max(1, sel.sum()), 5),
                                         wrong_nearest=int(behind.sum()),
                                         behind_max=float(f"{far:.3g}"),
                                         wrong_nearest_cause=_behind_cause(
                                             behind.any(), far,
                                             moved if method in stored32 else 0.0)))
                progress(f"[bench] stability offset {offset:g} scale {scale:g}")
    return rows




# --------------------------------------------------------------------------- 4. shadow stability

#: The float shadow tests: (label, dtype, shadow epsilon relative to the scene's diagonal).
#: The ray starts at the hit point and runs toward the light; a hit at ``eps < t < 1``
#: shadows it (``crema_hw.reference.shadow_float(mode="epsilon")``'s rule, at these
#: epsilons: 0 is no epsilon at all, 1e-4 the usual fixed one).
SHADOW_VARIANTS = (("float64 shadow ray, eps 0", np.float64, 0.0),
                   ("float64 shadow ray, eps 1e-4", np.float64, 1e-4),
                   ("float32 shadow ray, eps 0", np.float32, 0.0),
                   ("float32 shadow ray, eps 1e-4", np.float32, 1e-4))
SHADOW_EXACT = "integer (this design)"


def _float_shadowed(x, light, tris, dtype, eps):
    """Per point ``x`` (float64 rows): a triangle at ``eps' < t < 1`` on the ray from ``x``
    toward ``light`` (``eps'`` = ``eps`` times the diagonal over the ray's length)."""
    flat = np.asarray(tris, float).reshape(-1, 3)
    diag = float(np.linalg.norm(flat.max(axis=0) - flat.min(axis=0)))
    d = np.asarray(light, float)[None] - x
    lo = eps * diag / np.maximum(np.linalg.norm(d, axis=1), 1e-300)
    f32 = dtype == np.float32
    t = intersect_mt(x.astype(dtype), d.astype(dtype), np.asarray(tris, dtype), dtype,
                     FLOAT32_EPS_DET if f32 else 0.0, 0.0, relative=f32)
    return ((t > lo[:, None]) & (t < 1.0)).any(axis=1)


def shadow_stability(quick):
    """Shadow rays where methods fail: light leaks through the shared edges and vertices
    of a closed occluder, and acne (self-shadowing) on a convex mesh facing the light;
    the exact integer test against float shadow rays with and without the usual epsilon,
    at growing offsets of the scene from the origin."""
    import trimesh
    rows = []
    offsets = [0.0, 1e3] if quick else [0.0, 1e2, 1e3, 1e4, 1e5]
    ico = trimesh.creation.icosphere(subdivisions=2)
    with tempfile.TemporaryDirectory() as tmp:
        for offset in offsets:
            # leaks: rays from the light through every shared edge (midpoint) and vertex
            # of a closed occluder, ending beyond it: each must be stopped
            fsc = load_scene(_write_mesh(tmp, ico.vertices + offset, ico.faces), width=8,
                             height=4, coord_bits=14, dir_bits=14)
            qs = quantise(fsc)
            qv = qs.quant.to_grid(fsc.vertices).astype(np.int64)
            faces = fsc.faces
            light = qs.quant.to_grid(np.array([0.3, 0.2, 4.0]) + offset).astype(np.int64)
            edges = sorted({tuple(sorted(e)) for f in faces
                            for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))})
            edges = edges[: 150 if quick else 480]
            aims = ([(qv[a] + qv[b], "shared edge") for a, b in edges]
                    + [(2 * qv[a], "shared vertex") for a in range(len(qv))
                       if (2 * qv[a] - 2 * light)[2] < 0][: 60 if quick else 240])
            # X = 2 Q - L (Q the aimed point, doubled to stay integral): Ds = X - L
            ds = np.array([2 * q2 - 4 * light for q2, _ in aims])
            kinds = np.array([k for _, k in aims])
            blocked = {SHADOW_EXACT: trace_shadows(qs.slots, qs.slot_ids, light, ds,
                                                   np.ones(len(ds), np.int64))}
            fv = qs.quant.to_scene(qv)
            fl = qs.quant.to_scene(light)
            x = fl[None] + ds.astype(np.float64) / qs.quant.scale
            for label, dtype, eps in SHADOW_VARIANTS:
                blocked[label] = _float_shadowed(x, fl, fv[faces], dtype, eps)
            for kind in ("shared edge", "shared vertex"):
                sel = kinds == kind
                for method, b in blocked.items():
                    n = int(sel.sum())
                    rows.append(dict(case=f"leak: {kind}", offset=offset, method=method,
                                     rays=n, failures=int((~b[sel]).sum()),
                                     share=round(float((~b[sel]).mean()), 5)))
            # acne: a convex mesh, eye and light outside; every hit on a triangle that
            # faces the light must be lit
            fsa = load_scene(_write_mesh(tmp, ico.vertices + offset, ico.faces, "acne"),
                             width=48 if quick else 96, height=32 if quick else 64,
                             coord_bits=14, dir_bits=14)
            fsa.light_pos = np.array([-3.0, -2.0, 2.0]) + offset
            fsa.shadows = True
            fsa.light_dir = None
            qa = quantise(fsa)
            frame = model.render(qa)
            verts = qa.quant.to_grid(fsa.vertices).astype(np.int64)
            tri = verts[fsa.faces]
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            outward = np.sign(((tri[:, 0] - verts.mean(axis=0).round().astype(np.int64))
                               * n).sum(axis=1))
            facing = outward * ((qa.light[None] - tri[:, 0]) * n).sum(axis=1) > 0
            ids = frame.ids.ravel()
            seen = (ids >= 0) & facing[np.maximum(ids, 0)]
            acne = {SHADOW_EXACT: ~frame.lit.ravel()[seen]}
            cam = fsa.camera
            dirs = float_ray_directions(cam)[seen]
            fverts = fsa.vertices[fsa.faces]
            for label, dtype, eps in SHADOW_VARIANTS:
                f32 = dtype == np.float32
                t = intersect_mt(np.asarray(cam.eye, dtype), dirs.astype(dtype),
                                 fverts.astype(dtype), dtype, 1e-7 if f32 else 0.0, 0.0,
                                 relative=f32)
                k = np.argmin(t, axis=1)
                tk = t[np.arange(len(k)), k]
                ok = np.isfinite(tk)
                x = (np.asarray(cam.eye, dtype)[None] + (tk[:, None] * dirs).astype(dtype)
                     ).astype(np.float64)
                sh = np.zeros(len(k), bool)
                sh[ok] = _float_shadowed(x[ok], fsa.light_pos, fverts, dtype, eps)
                acne[label] = sh
            for method, a in acne.items():
                rows.append(dict(case="acne: convex, facing the light", offset=offset,
                                 method=method, rays=int(len(a)), failures=int(a.sum()),
                                 share=round(float(a.mean()), 5)))
            progress(f"[bench] shadow stability offset {offset:g}")
    return rows


def _write_mesh(tmp, vertices, faces, name="occluder"):
    import trimesh
    p = os.path.join(tmp, f"{name}.obj")
    trimesh.Trimesh(vertices, faces, process=False).export(p)
    return p
