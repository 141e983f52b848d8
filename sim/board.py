"""A simulated board on a pseudo-terminal: the ray tracer of a flash design in CXXRTL, its
serial link's UART bridged to a terminal at the board's own rate (25 clocks a bit at
75 MHz), beside a gateware flash with the boot scene, the staging area and the flash's
typical busy times; the host's tools talk to the terminal's other side as to a ULX3S on
``/dev/ttyUSB0`` (``tests/test_upload_board.py``). :func:`board_simulator` compiles it,
:func:`run_board` runs it until the host hangs up.

``python -m sim.board [SCENE] --out DIR`` runs one for a user: it prints the terminal to
give ``python -m crema_hw.upload --port``, runs until a host has connected and hung up
(or ``--frames``), and writes each new picture the board drew as a PNG. Its line runs at
4 clocks a bit and its flash is busy briefly, as the simulator is slow (a few thousand
clocks a second); the host's tools cannot tell.
"""

import argparse
import os
import pty
import subprocess
import tempfile

import numpy as np
from amaranth import ClockDomain, Module
from amaranth.back import rtlil
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from crema_hw.design import design_for_scene
from crema_hw.errors import CremaError, progress, run_cli
from crema_hw.frames import write_png
from crema_hw.gateware.flashloader import FLASH_SCENE_OFFSET
from crema_hw.gateware.linkport import FLASH_STAGING_OFFSET
from crema_hw.gateware.uart import divisor_for
from crema_hw.link import LINK_BAUD
from crema_hw.model import unpack_pixel
from crema_hw.scene import load_scene
from crema_hw.system import DEFAULT_RAY_MHZ, RayTracer

from .cxxrtl import build_cxxrtl
from .flashchip import FlashChip

__all__ = ["BoardTop", "BOARD_DRIVER", "board_simulator", "run_board", "main",
           "ERASE_CLOCKS", "PROGRAM_CLOCKS"]

#: The flash's busy times at the ray clock: the W25Q128JV's typical sector erase (45 ms)
#: and page program (0.4 ms) at 75 MHz.
ERASE_CLOCKS = round(45e-3 * DEFAULT_RAY_MHZ * 1e6)
PROGRAM_CLOCKS = round(0.4e-3 * DEFAULT_RAY_MHZ * 1e6)


class BoardTop(wiring.Component):
    """The ray tracer of a flash design with its flash (the boot image at
    :data:`FLASH_SCENE_OFFSET`, a staging area at :data:`FLASH_STAGING_OFFSET`, the busy
    times ``erase_clocks`` and ``program_clocks``) and its UART's lines as ports
    (``divisor`` clocks a bit), with the frame buffer's writes."""

    def __init__(self, design, *, divisor=None, erase_clocks=ERASE_CLOCKS,
                 program_clocks=PROGRAM_CLOCKS):
        if design.scene_in != "flash":
            raise CremaError("the simulated board needs a design with its scene in flash "
                             "(--scene-in flash): only those have the serial link")
        self.design = design
        self.divisor = (divisor_for(DEFAULT_RAY_MHZ * 1e6, LINK_BAUD) if divisor is None
                        else divisor)
        self.engine = RayTracer(design, uart_divisor=self.divisor)
        self.chip = FlashChip(design.words, FLASH_SCENE_OFFSET,
                              staging=(FLASH_STAGING_OFFSET, len(design.words)),
                              erase_clocks=erase_clocks, program_clocks=program_clocks)
        self.cd_sync = ClockDomain("sync")
        aw = len(self.engine.pixels.addr)
        super().__init__({"rx": In(1, init=1), "tx": Out(1), "frame_done": Out(1),
                          "fb_we": Out(1), "fb_addr": Out(aw), "fb_data": Out(16),
                          "violation": Out(1)})

    @property
    def ports(self):
        return [self.rx, self.tx, self.frame_done, self.fb_we, self.fb_addr, self.fb_data,
                self.violation, self.cd_sync.clk, self.cd_sync.rst]

    def elaborate(self, platform):
        m = Module()
        m.domains += self.cd_sync
        m.submodules.engine = eng = self.engine
        m.submodules.flash = chip = self.chip
        px = eng.pixels
        m.d.comb += [chip.cs.eq(eng.flash.cs), chip.sck.eq(eng.flash.sck),
                     chip.copi.eq(eng.flash.copi), eng.flash.cipo.eq(chip.cipo),
                     eng.rx.eq(self.rx), self.tx.eq(eng.tx), self.violation.eq(chip.violation),
                     self.frame_done.eq(eng.frame_done), self.fb_we.eq(px.en),
                     self.fb_addr.eq(px.addr), self.fb_data.eq(px.data)]
        return m


#: The board's driver: the UART bridged to file descriptor argv[1] (a terminal's master
#: side), each frame appended to argv[2]; once the far side has sent a byte and hung up,
#: argv[3] frames more; at most argv[4] clocks and argv[5] frames (0: no limit).
BOARD_DRIVER = r"""
#include <cstdio>
#include <cstdint>
#include <cstdlib>
#include <cerrno>
#include <deque>
#include <vector>
#include <unistd.h>
#include <fcntl.h>
#include "design.cc"

int main(int argc, char **argv) {
    cxxrtl_design::p_top top;
    const long pixels = %(pixels)d, divisor = %(divisor)d;
    int fd = atoi(argv[1]);
    FILE *out = fopen(argv[2], "wb");
    long after = atol(argv[3]), limit = atol(argv[4]), max_frames = atol(argv[5]);
    fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK);
    std::vector<uint16_t> buf(pixels, 0);
    std::deque<uint8_t> inq;
    top.p_rst.set<bool>(true);
    for (int i = 0; i < 4; i++) {
        top.p_clk.set<bool>(false); top.step(); top.p_clk.set<bool>(true); top.step();
    }
    top.p_rst.set<bool>(false); top.p_clk.set<bool>(false); top.step();
    long cycles = 0, frames = 0, left = -1, rx_t = 0, tx_t = 0;
    int rx_byte = -1, tx_byte = 0;
    bool hung_up = false, connected = false;
    while (true) {
        if (!hung_up && cycles %% 256 == 0) {
            uint8_t tmp[4096];
            ssize_t n = read(fd, tmp, sizeof tmp);
            if (n > 0) { inq.insert(inq.end(), tmp, tmp + n); connected = true; }
            else if (connected && (n == 0 || (errno != EAGAIN && errno != EWOULDBLOCK))) {
                hung_up = true; left = after;
            }
        }
        // the host's bytes onto rx: start bit, eight bits LSB first, stop bit
        if (rx_byte < 0 && !inq.empty()) { rx_byte = inq.front(); inq.pop_front(); rx_t = 0; }
        int bit = 1;
        if (rx_byte >= 0) {
            long k = rx_t / divisor;
            bit = k == 0 ? 0 : (k <= 8 ? (rx_byte >> (k - 1)) & 1 : 1);
            if (++rx_t == 10 * divisor) rx_byte = -1;
        }
        top.p_rx.set<bool>(bit);
        top.step();
        // the board's tx: a falling edge starts a byte, each bit sampled in its middle
        bool tx = top.p_tx.get<bool>();
        if (tx_t == 0) { if (!tx) { tx_t = 1; tx_byte = 0; } }
        else {
            tx_t++;
            long k = (tx_t - divisor / 2) / divisor;
            if ((tx_t - divisor / 2) %% divisor == 0 && k >= 1 && k <= 8) tx_byte |= tx << (k - 1);
            if (tx_t == 9 * divisor + divisor / 2) {
                uint8_t b = tx_byte;
                if (!hung_up && write(fd, &b, 1) < 0 && errno != EAGAIN) hung_up = true;
                tx_t = 0;
            }
        }
        if (top.p_fb__we.get<bool>()) {
            uint32_t a = top.p_fb__addr.get<uint32_t>();
            if (a < (uint32_t)pixels) buf[a] = top.p_fb__data.get<uint16_t>();
        }
        bool done = top.p_frame__done.get<bool>();
        top.p_clk.set<bool>(true); top.step(); top.p_clk.set<bool>(false);
        cycles++;
        if (done) {
            fwrite(&cycles, 8, 1, out);
            fwrite(buf.data(), 2, pixels, out);
            fflush(out);
            frames++;
            if (left > 0 && --left == 0) break;
            if (max_frames > 0 && frames >= max_frames) break;
        }
        if (cycles > limit) { fprintf(stderr, "the board ran %%ld cycles\n", cycles); return 3; }
    }
    fclose(out);
    printf("%%ld %%ld %%d\n", cycles, frames, (int)top.p_violation.get<bool>());
    return 0;
}
"""


def board_simulator(design, *, divisor=None, erase_clocks=ERASE_CLOCKS,
                    program_clocks=PROGRAM_CLOCKS):
    """The compiled simulator of the board for ``design`` (cached as every CXXRTL one)."""
    top = BoardTop(design, divisor=divisor, erase_clocks=erase_clocks,
                   program_clocks=program_clocks)
    il = rtlil.convert(top, name="top", ports=top.ports)
    n = design.width * design.height
    return build_cxxrtl(il, BOARD_DRIVER % {"pixels": n, "divisor": top.divisor}, "board")


def run_board(exe, design, master_fd, *, frames_after=3, limit=2_000_000_000,
              max_frames=0):
    """Runs the board simulator ``exe`` on terminal ``master_fd`` until the far side, having
    sent something, hangs up and ``frames_after`` more frames are done (or ``max_frames``
    in all); returns ``(frames, stats)``: each frame as ``(clock it was done, pixels)``;
    the clocks, the frames and the flash's ``violation``."""
    n = design.width * design.height
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "frames.bin")
        r = subprocess.run([exe, str(master_fd), path, str(frames_after), str(limit),
                            str(max_frames)],
                           pass_fds=(master_fd,), capture_output=True, text=True)
        if r.returncode != 0:
            raise CremaError(f"the simulated board failed: {r.stderr.strip()}")
        raw = np.fromfile(path, np.uint8)
    rec = 8 + 2 * n
    frames = [(int(raw[i:i + 8].view(np.int64)[0]),
               raw[i + 8:i + rec].view(np.uint16).astype(np.int64).reshape(design.height,
                                                                            design.width))
              for i in range(0, len(raw), rec)]
    cycles, count, violation = (int(v) for v in r.stdout.split())
    return frames, {"cycles": cycles, "frames": count, "violation": violation}


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m sim.board",
                                description="A simulated board (CXXRTL) on a pseudo-terminal "
                                            "for python -m crema_hw.upload.")
    p.add_argument("scene", nargs="?", help="scene TOML or mesh (default: the embedded one)")
    p.add_argument("--out", default="board-frames",
                   help="directory for a PNG of each new picture (default board-frames)")
    p.add_argument("--frames", type=int, default=0,
                   help="stop after this many frames (default: when the host hangs up)")
    args = p.parse_args(argv)
    if args.frames < 0:
        raise CremaError(f"--frames must be 0 or more, not {args.frames}")
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise CremaError(f"--out {args.out}: not a directory")
    design = design_for_scene(load_scene(args.scene), scene_in="flash")
    exe = board_simulator(design, divisor=4, erase_clocks=4000, program_clocks=500)
    master, slave = pty.openpty()
    tty = os.ttyname(slave)
    os.close(slave)
    progress(f"[board] running; its serial port is {tty}: python -m crema_hw.upload SCENE "
             f"--bit BUILD/top.bit --port {tty} (BUILD of this scene with --scene-in flash)")
    frames, stats = run_board(exe, design, master, max_frames=args.frames)
    os.makedirs(args.out, exist_ok=True)
    last, written = None, 0
    for k, (clock, px) in enumerate(frames):
        if last is None or not np.array_equal(px, last):
            write_png(os.path.join(args.out, f"frame{k:05d}.png"), unpack_pixel(px))
            written += 1
        last = px
    print(f"{stats['frames']} frames in {stats['cycles']:,} clocks; {written} pictures in "
          f"{args.out}/")
    return 0


if __name__ == "__main__":
    run_cli(main)
