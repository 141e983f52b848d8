import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from conftest import star_mesh, write_scene


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True,
                          cwd=cwd)


def test_model_cli_renders_default_scene(tmp_path):
    png, npz = tmp_path / "f.png", tmp_path / "f.npz"
    r = run("crema_hw.model", "--out", str(png), "--ids", str(npz), "--width", "64",
            "--height", "32")
    assert r.returncode == 0, r.stderr
    assert Image.open(png).size == (64, 32)
    with np.load(npz) as z:
        ids, depth = z["ids"], z["depth"]
    assert ids.shape == (32, 64) and depth.shape == (32, 64)
    assert ((ids < 0) == np.isinf(depth)).all()
    assert (ids >= 0).any() and (ids < 0).any()
    assert "Mrays/s" in r.stdout


def test_model_cli_on_bare_mesh(tmp_path):
    mesh = tmp_path / "m.stl"
    star_mesh(0).export(mesh)
    r = run("crema_hw.model", str(mesh), "--out", str(tmp_path / "m.png"), "--width", "32",
            "--height", "16")
    assert r.returncode == 0, r.stderr
    # the picture is the model's frame of that mesh, pixel for pixel
    from crema_hw.model import render
    from crema_hw.scene import load_scene, quantise
    want = render(quantise(load_scene(mesh, width=32, height=16)))
    got = np.asarray(Image.open(tmp_path / "m.png").convert("RGB"))
    assert got.shape == (16, 32, 3) and np.array_equal(got, want.rgb)
    assert (want.ids >= 0).sum() > 50 and "40 slots, 40 pairs" in r.stdout


@pytest.mark.parametrize("args,needle", [
    (["nope.toml"], "not found"),
    (["--width", "0"], "--width must be positive"),
    (["--dir-bits", "2"], "--dir-bits 2 unsupported"),
    (["--ids", "x.txt"], "must end in .npz"),
])
def test_model_cli_errors(tmp_path, args, needle):
    r = run("crema_hw.model", *args, "--out", str(tmp_path / "o.png"), "--width", "16",
            "--height", "8", cwd=tmp_path) if "--width" not in args else \
        run("crema_hw.model", *args, "--out", str(tmp_path / "o.png"), cwd=tmp_path)
    assert r.returncode != 0
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o.png").exists()


def test_reference_cli(tmp_path):
    r = run("crema_hw.reference", "--precision", "32", "--out", str(tmp_path / "r.png"),
            "--ids", str(tmp_path / "r.npz"), "--width", "32", "--height", "16")
    assert r.returncode == 0, r.stderr
    assert Image.open(tmp_path / "r.png").size == (32, 16)
    with np.load(tmp_path / "r.npz") as z:
        ids, depth = z["ids"], z["depth"]
    # float32 Moller-Trumbore on the unquantised mesh sees what the exact model sees,
    # but for the pixels quantisation moves
    from crema_hw.model import render
    from crema_hw.scene import load_scene, quantise
    model_ids = render(quantise(load_scene(width=32, height=16))).ids
    assert ids.shape == (16, 32) and ((ids < 0) == np.isinf(depth)).all()
    assert (ids >= 0).sum() > 50 and np.mean(ids == model_ids) > 0.95
    assert f"{int((ids >= 0).sum())} pixels hit" in r.stdout


def test_model_and_reference_write_lit_flags_of_a_shadow_scene(tmp_path):
    """Both renderers' --ids files carry ``lit``: hit and not in shadow; with a point light
    the box shadows part of the ground in both, and the picture shows it."""
    from conftest import box_on_plane
    scene = write_scene(tmp_path, box_on_plane(), light="position = [-1.5, 1.0, 3.0]",
                        eye=(3, -4, 3), target=(0, 0, 0.3), width=48, height=32,
                        coord_bits=10, dir_bits=10)
    lits = {}
    for prog in ("crema_hw.model", "crema_hw.reference"):
        npz = tmp_path / f"{prog}.npz"
        r = run(prog, scene, "--out", str(tmp_path / f"{prog}.png"), "--ids", str(npz))
        assert r.returncode == 0, r.stderr
        with np.load(npz) as z:
            ids, lit = z["ids"], z["lit"]
        assert lit.dtype == bool and lit.shape == ids.shape == (32, 48)
        assert not lit[ids < 0].any()
        shadow = (ids >= 0) & ~lit
        assert shadow.sum() > 20
        assert f"{int(shadow.sum())} in shadow" in r.stdout
        rgb = np.asarray(Image.open(tmp_path / f"{prog}.png").convert("RGB")).astype(int)
        # a shadowed ground pixel is darker than a lit one of the same triangle
        both = [t for t in np.unique(ids[shadow]) if (lit & (ids == t)).any()]
        assert both, "no triangle is partly in shadow"
        g = ids == both[0]
        assert rgb[g & shadow].sum(axis=1).max() < rgb[g & lit].sum(axis=1).min()
        lits[prog] = lit
    assert np.mean(lits["crema_hw.model"] == lits["crema_hw.reference"]) > 0.95


@pytest.mark.slow
def test_sim_frame_writes_the_lit_flags_of_a_shadow_scene(tmp_path):
    """sim.frame on a shadow scene: the simulated picture is the golden model's and its
    --ids file carries the engine's own hit records (ids and lit flags), equal to the
    model's."""
    import trimesh
    from conftest import box_on_plane
    from crema_hw import model
    from crema_hw.scene import load_scene, quantise
    mesh = trimesh.util.concatenate([star_mesh(5, subdivisions=0).apply_translation(
        (0, 0, 1.3)), box_on_plane(size=0.01, ground=2.0)])
    scene = write_scene(tmp_path, mesh, width=8, height=4, eye=(1.0, -2.5, 2.0),
                        target=(0.3, -0.2, 0.0), coord_bits=9, dir_bits=9,
                        light="position = [-0.7, 0.4, 3.0]")
    r = run("sim.frame", scene, "--engine", "pysim", "--out", str(tmp_path / "s.png"),
            "--ids", str(tmp_path / "s.npz"))
    assert r.returncode == 0, r.stderr
    want = model.render(quantise(load_scene(scene)))
    got = np.asarray(Image.open(tmp_path / "s.png").convert("RGB"))
    assert np.array_equal(got, want.rgb)
    with np.load(tmp_path / "s.npz") as z:
        assert np.array_equal(z["lit"], want.lit) and np.array_equal(z["ids"], want.ids)
    assert ((want.ids >= 0) & ~want.lit).any()


@pytest.mark.slow
def test_sim_frame_records_what_it_simulated_only_from_a_clean_checkout(tmp_path, monkeypatch,
                                                                         capsys):
    """``sim.frame --record``: the record holds its build-plan key (what ``--plan``
    prints) and names the commit, the design
    simulated and its clocks (the simulated frame's against the design's modeled count),
    and the seconds of each step; from an unclean checkout it is refused in one line
    before any work, and nothing is written."""
    import json
    import crema_hw.plan as prov
    from crema_hw.errors import CremaError
    from sim.frame import main
    scene = write_scene(tmp_path, star_mesh(3, subdivisions=0), width=8, height=4)
    png, record = tmp_path / "f.png", tmp_path / "sim.json"
    monkeypatch.setattr(prov, "commit", lambda: "0123456789ab+dirty")
    with pytest.raises(CremaError, match="--record needs a clean git checkout"):
        main([scene, "--engine", "pysim", "--out", str(png), "--record", str(record)])
    assert not png.exists() and not record.exists()
    monkeypatch.setattr(prov, "commit", lambda: "0123456789ab")
    assert main([scene, "--engine", "pysim", "--out", str(png), "--record", str(record)]) == 0
    rec = json.loads(record.read_text())
    assert rec["kind"] == "simulation" and rec["simulator"] == "pysim"
    assert rec["commit"] == "0123456789ab"
    capsys.readouterr()
    assert main([scene, "--engine", "pysim", "--plan", "--out", str(png)]) == 0
    assert rec["plan"] == capsys.readouterr().out.strip()
    assert rec["command"].startswith("python -m sim.frame ") and "--record" in rec["command"]
    assert (rec["width"], rec["height"], rec["rays"]) == (8, 4, 32)
    # the simulated frame includes the ROM check, the load and the setup
    assert rec["frame_cycles"] > rec["modeled_frame_clocks"] > 0
    t = rec["times_s"]
    assert t["total"] >= t["simulate"] > 0 and t["total"] >= t["design"]
    assert rec["machine"]["cores"] >= 1 and rec["tools"]["amaranth"]
    # what was compared with the golden model, and that it was equal
    assert rec["golden_model"] == {"pixels_compared": 32, "pixels_differ": 0, "ids_differ": 0,
                                   "lit_differ": 0, "records_not_once": 0, "equal": True}
    # a frame whose hit records differ (one id, the pixels equal) is refused, and the
    # record says what differed
    import sim.frame as sf
    real = sf.simulate

    def wrong_id(*a, **k):
        res = real(*a, **k)
        res["ids"] = res["ids"].copy()
        res["ids"][0, 0] += 1
        return res
    monkeypatch.setattr(sf, "simulate", wrong_id)
    png.unlink()
    with pytest.raises(CremaError, match="1 triangle ids of 32"):
        main([scene, "--engine", "pysim", "--out", str(png), "--record", str(record)])
    assert not png.exists()
    rec = json.loads(record.read_text())
    assert rec["golden_model"]["ids_differ"] == 1 and not rec["golden_model"]["equal"]
