"""The board's end of the serial link (crema_hw.gateware.linkport.LinkPort) against its
twin (crema_hw.link.LinkBoard): the same frames on its UART give the same replies, the
same staged image in the gateware flash (sim.flashchip), and a commit or a pose only
where the twin takes one; the loader's check is played by its twin (rom.rom_error)."""

import random
import struct
import zlib

from amaranth import Module
from amaranth.sim import Simulator
from hypothesis import given, settings, strategies as st

from crema_hw.gateware.linkport import LinkPort
from crema_hw.gateware.uart import uart_bits
from crema_hw.link import (COMMIT, DATA, HELLO, MAX_PAYLOAD, POSE, FrameDecoder, LinkBoard,
                           encode_frame)
from crema_hw.rom import rom_error
from crema_hw.romformat import HEADER_WORDS, MAGIC, VERSION
from crema_hw.spec import ROM_OK
from sim.flashchip import FlashChip

DIV = 4
STAGING = 0x4000
TAG = 0x1234ABCD


def image(words, rng, tag=TAG):
    """A scene image the loader's check takes: magic, version, tag, words, the CRC."""
    body = [MAGIC, VERSION, tag] + [rng.randrange(1 << 32) for _ in range(words - 4)]
    return body + [zlib.crc32(struct.pack(f"<{len(body)}I", *body))]


def run_port(words, frames, *, gap_clocks=200, gaps=None):
    """Each frame of ``frames`` (line bytes) into a LinkPort's UART in turn, each after the
    previous reply has gone out (or ``gap_clocks`` of silence); returns the reply bytes,
    the staged words, the commits and the poses seen (``pose_valid``, taken at once)."""
    m = Module()
    m.submodules.port = port = LinkPort(TAG, words, divisor=DIV, half_period=1,
                                        coord_width=12, staging=STAGING)
    m.submodules.chip = chip = FlashChip([0], 0, staging=(STAGING, words),
                                         erase_clocks=1100, program_clocks=40)
    m.d.comb += [chip.cs.eq(port.flash.cs), chip.sck.eq(port.flash.sck),
                 chip.copi.eq(port.flash.copi), port.flash.cipo.eq(chip.cipo)]
    out = {"tx": [], "commits": 0, "poses": [], "checks": 0}
    staged_mem = chip.staging_memory

    async def loader(ctx):                 # the loader's check, played by its twin
        while True:
            await ctx.tick()
            ctx.set(port.flash_free, 1)
            ctx.set(port.checked, 0)
            ctx.set(port.pose_taken, 0)
            ctx.set(port.replaced, 0)
            if ctx.get(port.check):
                staged = [ctx.get(staged_mem.data[i]) for i in range(words)]
                out["checks"] += 1
                for _ in range(50):          # a while later, as a pass over the flash
                    await ctx.tick()
                ctx.set(port.checked, 1)
                ctx.set(port.check_good, rom_error(staged, TAG) == ROM_OK)
            if ctx.get(port.pose_valid):
                out["poses"].append(tuple(ctx.get(port.eye[c]) for c in range(3)) +
                                    tuple(ctx.get(port.light[c]) for c in range(3)))
                ctx.set(port.pose_taken, 1)
            if ctx.get(port.replace):
                out["commits"] += 1
                ctx.set(port.replaced, 1)

    async def line(ctx):                   # the host's bytes onto rx, the replies off tx
        ctx.set(port.rx, 1)
        for k, frame in enumerate(frames):
            for b in uart_bits(frame):
                ctx.set(port.rx, b)
                await ctx.tick().repeat(DIV)
            ctx.set(port.rx, 1)
            quiet = 0
            while quiet < (gap_clocks if gaps is None else gaps[k]):
                await ctx.tick()
                quiet = 0 if ctx.get(port.tx) == 0 or ctx.get(port.writer.busy) else quiet + 1

    async def listen(ctx):                 # the UART's bits back to bytes
        while True:
            await ctx.tick()
            if ctx.get(port.tx) == 0:
                await ctx.tick().repeat(DIV + DIV // 2 - 1)
                b = 0
                for k in range(8):
                    b |= ctx.get(port.tx) << k
                    await ctx.tick().repeat(DIV)
                out["tx"].append(b)
    sim = Simulator(m)
    sim.add_clock(1e-8)
    sim.add_testbench(line)
    sim.add_testbench(loader, background=True)
    sim.add_testbench(listen, background=True)
    sim.run()
    return bytes(out["tx"]), out


def twin_replies(words, frames, board=None):
    board = board or LinkBoard(TAG, words)
    return b"".join(board.receive(f) for f in frames), board


def data_frames(img, seq0=1):
    data = struct.pack(f"<{len(img)}I", *img)
    return [encode_frame(DATA, seq0 + k, struct.pack("<I", off) + data[off:off + MAX_PAYLOAD])
            for k, off in enumerate(range(0, len(data), MAX_PAYLOAD))]


def decoded(replies):
    return FrameDecoder().feed(replies)


@settings(max_examples=3, deadline=None)
@given(seed=st.integers(0, 1 << 16), words=st.integers(HEADER_WORDS + 4, 300))
def test_an_upload_and_a_pose_give_the_twins_replies_and_staged_image(seed, words):
    rng = random.Random(seed)
    img = image(words, rng)
    pose = [rng.randrange(-2000, 2000) for _ in range(6)]
    frames = ([encode_frame(HELLO, 0)] + data_frames(img) +
              [encode_frame(COMMIT, 100, struct.pack("<I", words)),
               encode_frame(POSE, 101, struct.pack("<6i", *pose))])
    hw, seen = run_port(words, frames)
    want, board = twin_replies(words, frames)
    assert decoded(hw) == decoded(want) and hw == want
    assert board.scene == img and seen["commits"] == 1 and seen["checks"] == 1
    assert seen["poses"] == [tuple(pose)]


def test_refusals_equal_the_twins_and_leave_the_scene():
    """Short, unaligned, too long and unknown frames, a damaged frame (no reply), another
    design's image and a damaged one at commit (a NAK, no replace), then a good one."""
    words = 200
    rng = random.Random(5)
    good = image(words, rng)
    other = image(words, rng, tag=TAG ^ 1)
    damaged = list(good)
    damaged[40] ^= 1 << 7
    bad_crc = bytearray(encode_frame(HELLO, 9))
    bad_crc[3] ^= 0x40
    frames = [encode_frame(DATA, 1, b"\x00\x01"),                       # short
              encode_frame(DATA, 2, struct.pack("<I", 0x80) + b"\x11"),  # off a page
              encode_frame(DATA, 3, struct.pack("<I", 512) + bytes(300)),
              encode_frame(0x7E, 4), bytes(bad_crc),
              encode_frame(POSE, 5, bytes(10)),
              *data_frames(other, 10), encode_frame(COMMIT, 20, struct.pack("<I", words)),
              *data_frames(damaged, 30), encode_frame(COMMIT, 40, struct.pack("<I", words)),
              encode_frame(COMMIT, 41, struct.pack("<I", words + 1)),
              *data_frames(good, 50), encode_frame(COMMIT, 60, struct.pack("<I", words))]
    hw, seen = run_port(words, frames)
    want, board = twin_replies(words, frames)
    assert hw == want
    kinds = [(k, s, p[:1]) for k, s, p in decoded(hw)]
    assert (0x82, 2, b"\x05") in kinds and (0x82, 3, b"\x02") in kinds
    assert (0x82, 20, b"\x03") in kinds and (0x82, 40, b"\x03") in kinds
    assert 9 not in [s for _, s, _ in kinds]              # the damaged frame: no reply
    assert seen["commits"] == 1 and board.commits == 1 and board.scene == good


def test_a_frame_that_comes_during_a_write_is_dropped_and_the_reply_keeps_its_number():
    """A HELLO (sequence 77) sent while a DATA chunk (sequence 5) is being programmed:
    the HELLO is dropped unanswered (its first bytes came while the port was busy), and
    the DATA's ACK still carries 5, not the number of the frame that came after it."""
    words = 200
    img = image(words, random.Random(9))
    data = struct.pack(f"<{words}I", *img)
    frames = [encode_frame(DATA, 5, struct.pack("<I", 0) + data[:MAX_PAYLOAD]),
              encode_frame(HELLO, 77)]
    hw, _ = run_port(words, frames, gaps=[0, 200])
    assert decoded(hw) == [(0x81, 5, b"\x00")]
