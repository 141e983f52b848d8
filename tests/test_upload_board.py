"""End to end: the host's upload code talks through a pseudo-terminal to the whole ray
tracer of a flash design in the Amaranth simulator (its LinkPort's UART bridged to the
terminal, the gateware flash with the staging area beside it). A new scene goes in and
the frames after it equal the golden model's; a damaged image is refused with the new
scene kept on screen; a pose moves the eye as the model says."""

import dataclasses
import os
import pty
import select
import threading

import numpy as np
from amaranth import Module
from amaranth.sim import Simulator

from crema_hw import model
from crema_hw.design import design_for_scene
from crema_hw.errors import CremaError
from crema_hw.gateware.flashloader import FLASH_SCENE_OFFSET
from crema_hw.gateware.linkport import FLASH_STAGING_OFFSET
from crema_hw.scene import load_scene
from crema_hw.sidecar import BuiltDesign
from crema_hw.swap import fit_scene
from crema_hw.system import RayTracer
from crema_hw.upload import SerialLink, open_port, send_pose, upload_image
from sim.flashchip import FlashChip

from conftest import TORUS

DIV = 4                                   # clocks a bit on the simulated line
W, H = 16, 8
POSE_X = 3                                # the pose: the eye this far along +x (grid)


def other_scene(tmp_path):
    """The torus in other colours under another light: an image for the same design."""
    text = open(TORUS).read()
    mesh = os.path.join(os.path.dirname(TORUS), "torus.obj")
    text = (text.replace('path = "torus.obj"', f'path = "{mesh}"')
            .replace("[[230, 90, 60], [240, 190, 70]]", "[[60, 200, 90], [40, 80, 230]]")
            .replace("direction = [-0.4, -0.6, 1.0]", "direction = [0.7, -0.2, 1.0]"))
    p = tmp_path / "green.toml"
    p.write_text(text)
    return str(p)


class Host(threading.Thread):
    """The host's side: ``steps`` (callables taking the link) in turn, each one's result
    or error kept."""

    def __init__(self, fd, steps):
        super().__init__(daemon=True)
        self.link = SerialLink(fd, timeout=120.0, retries=2)
        self.steps, self.results = steps, []

    def run(self):
        for step in self.steps:
            try:
                self.results.append(step(self.link))
            except CremaError as exc:
                self.results.append(exc)


def test_upload_a_scene_a_bad_image_and_a_pose_to_the_simulated_board(tmp_path):
    d = design_for_scene(load_scene(TORUS, width=W, height=H), eye_range=0.5,
                         scene_in="flash")
    built = BuiltDesign.from_design(d)
    new_words, new_design = fit_scene(built, other_scene(tmp_path))
    assert new_words != list(d.words)
    bad = list(new_words)
    bad[len(bad) // 2] ^= 1 << 3                  # one bit: the CRC no longer holds
    rt = RayTracer(d, uart_divisor=DIV)
    top = Module()
    top.submodules.rt = rt
    top.submodules.chip = chip = FlashChip(d.words, FLASH_SCENE_OFFSET,
                                           staging=(FLASH_STAGING_OFFSET, len(d.words)))
    top.d.comb += [chip.cs.eq(rt.flash.cs), chip.sck.eq(rt.flash.sck),
                   chip.copi.eq(rt.flash.copi), rt.flash.cipo.eq(chip.cipo)]

    master, slave = pty.openpty()
    port = open_port(os.ttyname(slave), 3_000_000)
    os.set_blocking(master, False)
    marks = []                                    # frames done when each step ended
    frames = []

    def step(fn):
        def run(link):
            try:
                return fn(link)
            finally:
                marks.append(len(frames))
        return run
    host = Host(port, [step(lambda link: upload_image(link, new_words, d.tag, show=None)),
                       step(lambda link: upload_image(link, bad, d.tag, show=None)),
                       step(lambda link: send_pose(link, (POSE_X, 0, 0)))])

    async def bench(ctx):
        fb = [0] * (W * H)
        out_bits = []                             # the board's tx, a byte at a time
        inq = bytearray()
        bit_left, sending = 0, None
        tx_count = 0
        n = 0
        host.start()
        while True:
            n += 1
            assert n < 40_000_000, "the simulation ran too long"
            if ctx.get(rt.pixels.en):
                fb[ctx.get(rt.pixels.addr)] = ctx.get(rt.pixels.data)
            if ctx.get(rt.frame_done):
                frames.append(list(fb))
                if not host.is_alive() and len(frames) >= marks[-1] + 3:
                    break
            # the host's bytes onto rx, a bit each DIV clocks
            if n % 64 == 0 and select.select([master], [], [], 0)[0]:
                try:
                    inq += os.read(master, 4096)
                except BlockingIOError:
                    pass
            if bit_left == 0 and inq:
                b = inq.pop(0)
                sending = [0] + [b >> i & 1 for i in range(8)] + [1]
                bit_left = 10 * DIV
            if bit_left:
                ctx.set(rt.rx, sending[10 - (bit_left + DIV - 1) // DIV])
                bit_left -= 1
            else:
                ctx.set(rt.rx, 1)
            # the board's tx back to the host
            tx = ctx.get(rt.tx)
            if tx_count == 0 and tx == 0:
                tx_count = 1
                out_bits.clear()
            elif tx_count:
                tx_count += 1
                if tx_count % DIV == DIV // 2 and len(out_bits) < 9:
                    out_bits.append(tx)
                if tx_count == 10 * DIV - DIV // 2:
                    os.write(master, bytes([sum(b << i for i, b in enumerate(out_bits[1:9]))]))
                    tx_count = 0
            await ctx.tick()
    sim = Simulator(top)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()
    host.join(timeout=5)
    ok, refused, posed = host.results
    assert isinstance(ok, float), ok
    assert isinstance(refused, CremaError) and "bad image" in str(refused)
    assert posed is None
    uploaded, refused_at, _ = marks
    old = model.render(d.qscene).pixels
    new = model.render(new_design.qscene).pixels
    assert not np.array_equal(old, new)
    assert np.array_equal(np.reshape(frames[0], (H, W)), old)
    # two frames after the commit's reply the new scene is on screen, and it stays
    # there through the refused upload
    # (the pose was sent after frame ``refused_at`` began)
    assert refused_at >= uploaded + 2
    for k in range(uploaded + 2, refused_at + 1):
        assert np.array_equal(np.reshape(frames[k], (H, W)), new), k
    step = min(POSE_X, d.eye_range)
    moved = dataclasses.replace(new_design.qscene,
                                eye=new_design.qscene.eye + np.array([step, 0, 0]))
    assert np.array_equal(np.reshape(frames[-1], (H, W)), model.render(moved).pixels)
    assert not np.array_equal(model.render(moved).pixels, new)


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
