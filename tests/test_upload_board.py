"""End to end: the host's upload code talks through a pseudo-terminal to the whole ray
tracer of a flash design in the Amaranth simulator (its LinkPort's UART bridged to the
terminal, the gateware flash with the staging area beside it). A new scene goes in and
the frames after it equal the golden model's; a damaged image is refused with the new
scene kept on screen; a pose moves the eye as the model says. (The Amaranth simulator
runs the whole machine at a few hundred clocks a second here: the test keeps to one
2 KiB image, one damaged kilobyte and a pose, about 300,000 clocks.)"""

import dataclasses
import os
import pty
import struct
import subprocess
import sys
import threading

import numpy as np
import pytest

from crema_hw import model
from crema_hw.design import design_for_scene
from crema_hw.errors import CremaError
from crema_hw.link import COMMIT, DATA, MAX_PAYLOAD
from crema_hw.scene import load_scene
from crema_hw.sidecar import BuiltDesign, write_sidecars
from crema_hw.swap import fit_scene
from crema_hw.system import RayTracer
from sim.board import board_simulator, run_board
from crema_hw.upload import SerialLink, open_port

from conftest import TORUS

DIV = 4                                   # clocks a bit on the simulated line
W, H = 16, 8
POSE_X = 3                                # the pose: the eye this far along +x (grid)


def torus_variant(tmp_path, name, changes):
    """The torus scene with each ``(old, new)`` of ``changes`` made (its mesh by absolute
    path), written as ``name``.toml."""
    mesh = os.path.join(os.path.dirname(TORUS), "torus.obj")
    text = open(TORUS).read().replace('path = "torus.obj"', f'path = "{mesh}"')
    for old, new in changes:
        assert old in text, old
        text = text.replace(old, new)
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return str(p)


def other_scene(tmp_path):
    """The torus in other colours under another light: an image for the same design."""
    return torus_variant(tmp_path, "green", [
        ("[[230, 90, 60], [240, 190, 70]]", "[[60, 200, 90], [40, 80, 230]]"),
        ("direction = [-0.4, -0.6, 1.0]", "direction = [0.7, -0.2, 1.0]")])


def test_the_board_top_of_a_flash_design_wires_the_link_to_the_ftdi_uart():
    """A flash design's board top requests the FTDI UART's rx and tx (the serial link)
    beside the flash; a block-RAM design's top requests neither."""
    from boards.ulx3s import ULX3STop, platform_for
    for scene_in, wired in (("flash", True), ("rom", False)):
        d = design_for_scene(load_scene(TORUS, width=W, height=H), scene_in=scene_in)
        plan = platform_for("85F").prepare(ULX3STop(ray_mhz=75.0, engine=RayTracer(d)),
                                           name="top")
        text, lpf = plan.files["top.il"], plan.files["top.lpf"]
        assert ("uart_0__rx" in text and "uart_0__tx" in text) == wired
        assert ('"M1"' in lpf and '"L4"' in lpf) == wired      # the FTDI's lines
        assert ("USRMCLK" in text) == wired


@pytest.mark.slow
def test_the_upload_tool_replaces_the_scene_of_the_cxxrtl_board(tmp_path):
    """The tools as a user runs them, on a pseudo-terminal, against the whole ray tracer
    in CXXRTL: ``crema_hw.upload SCENE`` replaces the scene, a
    damaged staged image is refused, ``--pose`` moves the eye. The pictures the board
    draws run old scene, new scene, moved eye, and nothing else: each equal to the
    golden model's, and no flash rule broken."""
    d = design_for_scene(load_scene(TORUS, width=W, height=H), eye_range=0.5,
                         scene_in="flash")
    bit = tmp_path / "top.bit"
    bit.write_bytes(b"")
    write_sidecars(str(bit), BuiltDesign.from_design(d), d.words)
    scene = other_scene(tmp_path)
    new_words, new_design = fit_scene(BuiltDesign.from_design(d), scene)
    # (the simulator runs this machine at a few thousand clocks a second: the line at 4
    # clocks a bit and the flash busy for short times keep the run to minutes)
    exe = board_simulator(d, divisor=DIV, erase_clocks=4000, program_clocks=500)
    master, slave = pty.openpty()
    tty = os.ttyname(slave)
    out = {}
    board = threading.Thread(target=lambda: out.update(run=run_board(exe, d, master)))
    board.start()
    try:
        tool = [sys.executable, "-m", "crema_hw.upload", "--port", tty, "--timeout", "20",
                "--retries", "3"]
        up = subprocess.run(tool + [scene, "--bit", str(bit)], capture_output=True,
                            text=True, timeout=600)
        port = open_port(tty, 3_000_000)
        link = SerialLink(port, timeout=20.0, retries=3)
        data = bytearray(struct.pack(f"<{len(new_words)}I", *new_words))
        data[MAX_PAYLOAD + 7] ^= 1 << 3
        link.request(DATA, struct.pack("<I", MAX_PAYLOAD) + data[MAX_PAYLOAD:2 * MAX_PAYLOAD])
        with pytest.raises(CremaError, match="bad image"):
            link.request(COMMIT, struct.pack("<I", len(new_words)))
        os.close(port)
        pose = subprocess.run(tool + ["--pose", str(POSE_X), "0", "0"], capture_output=True,
                              text=True, timeout=600)
    finally:
        os.close(slave)
        board.join(timeout=900)
    assert up.returncode == 0, up.stderr
    assert "uploaded" in up.stdout and pose.returncode == 0, pose.stderr
    frames, stats = out["run"]
    assert stats["violation"] == 0
    pictures = []
    for _, px in frames:
        if not pictures or not np.array_equal(px, pictures[-1]):
            pictures.append(px)
    moved = dataclasses.replace(new_design.qscene,
                                eye=new_design.qscene.eye + np.array([POSE_X, 0, 0]))
    want = [model.render(q).pixels for q in (d.qscene, new_design.qscene, moved)]
    assert len(pictures) == 3
    for got, w in zip(pictures, want):
        assert np.array_equal(got, w)


def small_torus(tmp_path):
    """The torus scene at 16x8."""
    return torus_variant(tmp_path, "small", [("width = 256", f"width = {W}"),
                                             ("height = 128", f"height = {H}")])


@pytest.mark.slow
def test_the_simulated_board_cli_draws_the_scene_it_boots(tmp_path):
    """``python -m sim.board SCENE --frames 2`` with no host: one picture, the golden
    model's of the scene it booted from its flash."""
    from crema_hw.model import unpack_pixel
    from PIL import Image
    scene = small_torus(tmp_path)
    out = tmp_path / "frames"
    r = subprocess.run([sys.executable, "-m", "sim.board", scene, "--frames", "2", "--out",
                        str(out)], capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, r.stderr
    assert "its serial port is /dev/pts/" in r.stderr and "2 frames" in r.stdout
    pngs = sorted(out.iterdir())
    assert len(pngs) == 1
    d = design_for_scene(load_scene(scene), scene_in="flash")
    want = unpack_pixel(model.render(d.qscene).pixels)
    assert np.array_equal(np.asarray(Image.open(pngs[0]).convert("RGB")), want)


def test_the_simulated_board_cli_refuses_bad_input_in_one_line(tmp_path):
    (tmp_path / "file").write_text("")
    for args, msg in ((["--frames", "-1"], "--frames must be 0 or more"),
                      (["--out", str(tmp_path / "file")], "not a directory")):
        r = subprocess.run([sys.executable, "-m", "sim.board", *args], capture_output=True,
                           text=True, timeout=120)
        assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and msg in lines[0], r.stderr
