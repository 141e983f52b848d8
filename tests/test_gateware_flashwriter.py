"""The SPI flash writer (crema_hw.gateware.flashwriter) against its twins (erase_twin,
program_twin) on the flash model that checks every rule of the bus and of the writes
(sim.spiflash)."""

import pytest
from amaranth.sim import Simulator
from hypothesis import given, settings, strategies as st

from crema_hw.gateware.flashwriter import (PAGE_BYTES, SECTOR_BYTES, SPIFlashWriter,
                                           erase_twin, program_twin)
from crema_hw.gateware.spiflash import read_words
from sim.spiflash import SPIFlashModel, SPIFlashViolation

SIZE = 2 * SECTOR_BYTES


async def write_op(ctx, wr, op, limit=100_000):
    """Drive writer ``wr`` through ``("erase", address)`` or ``("program", address, data)``,
    the page's bytes given a clock after their index (as a memory's read port); returns
    the clocks it took."""
    data = op[2] if op[0] == "program" else b"\0"
    ctx.set(wr.program, op[0] == "program")
    ctx.set(wr.address, op[1])
    ctx.set(wr.length, len(data))
    ctx.set(wr.start, 1)
    await ctx.tick()
    ctx.set(wr.start, 0)
    t = 0
    while not ctx.get(wr.done):
        ctx.set(wr.data, data[ctx.get(wr.index) % len(data)])
        await ctx.tick()
        t += 1
        assert t < limit, f"the writer never finished {op[0]}"
    assert not ctx.get(wr.busy)
    return t


def run_ops(ops, image, *, half_period=1, clock_ns=13.3, erase_clocks=300,
            program_clocks=90, strict=True):
    """Each op ``("erase", address)`` or ``("program", address, data)`` in turn on the
    checking model; returns ``(model, clocks of each op)``."""
    dut = SPIFlashWriter(half_period=half_period)
    flash = SPIFlashModel(image, clock_ns=clock_ns, erase_clocks=erase_clocks,
                          program_clocks=program_clocks, strict=strict)
    took = []

    async def bench(ctx):
        for op in ops:
            took.append(await write_op(ctx, dut, op))
    sim = Simulator(dut)
    sim.add_clock(clock_ns * 1e-9)
    sim.add_testbench(bench)
    sim.add_testbench(flash.process(dut.cs, dut.sck, dut.copi, dut.cipo), background=True)
    sim.run()
    return flash, took


def twin(ops, image):
    image = bytearray(image)
    for op in ops:
        if op[0] == "erase":
            erase_twin(image, op[1])
        else:
            program_twin(image, op[1], op[2])
    return image


@st.composite
def operations(draw):
    ops = []
    for _ in range(draw(st.integers(1, 3))):
        if draw(st.booleans()):
            ops.append(("erase", draw(st.integers(0, SIZE - 1))))
        else:
            page = draw(st.integers(0, SIZE // PAGE_BYTES - 1)) * PAGE_BYTES
            start = draw(st.integers(0, PAGE_BYTES - 1))
            n = draw(st.integers(1, min(24, PAGE_BYTES - start)))
            ops.append(("program", page + start, bytes(draw(st.lists(
                st.integers(0, 255), min_size=n, max_size=n)))))
    return ops


@settings(max_examples=10, deadline=None)
@given(ops=operations(), half_period=st.integers(1, 2), seed=st.integers(0, 255))
def test_erases_and_programs_equal_the_twin_without_breaking_a_rule(ops, half_period, seed):
    image = bytes((seed * 7 + i * 13) & 0xFF for i in range(SIZE))
    flash, _ = run_ops(ops, image, half_period=half_period)
    assert flash.image == twin(ops, image)
    assert [(c, a) for c, a, _ in flash.writes] == [
        (0x20 if op[0] == "erase" else 0x02, op[1]) for op in ops]
    assert flash.violations == []


def test_a_whole_page_and_the_wait_for_the_busy_flash():
    """256 bytes in one program (the most a page takes); the writer waits out the flash's
    busy time, polling its status: a longer busy time makes the operation longer by as
    much (to within a status byte)."""
    data = bytes((i * 37 + 5) & 0xFF for i in range(PAGE_BYTES))
    image = b"\xff" * SIZE
    ops = [("erase", SECTOR_BYTES + 17), ("program", SECTOR_BYTES + PAGE_BYTES, data)]
    flash, took = run_ops(ops, image)
    assert flash.image == twin(ops, image)
    assert flash.image[SECTOR_BYTES + PAGE_BYTES:SECTOR_BYTES + 2 * PAGE_BYTES] == data
    slow, took_slow = run_ops(ops, image, erase_clocks=3000, program_clocks=900)
    assert slow.image == flash.image
    byte = SPIFlashWriter(half_period=1).command_clocks(1)
    assert abs((took_slow[0] - took[0]) - 2700) <= byte
    assert abs((took_slow[1] - took[1]) - 810) <= byte
    # the program's bytes read back through the reader's twin
    words = read_words(bytes(flash.image), SECTOR_BYTES + PAGE_BYTES, 4)
    assert words[0] == int.from_bytes(data[:4], "little")


def test_the_model_catches_a_program_without_write_enable():
    """The checking model's rules on a finished command: a program without Write
    Enable, an erase cut off inside a byte, a program past its page (so the test above
    can fail)."""
    flash = SPIFlashModel(b"\xff" * 512, clock_ns=13.3)
    with pytest.raises(SPIFlashViolation, match="without Write Enable"):
        flash._finish(0x02, 40, 0, [0x12], False, 1)
    with pytest.raises(SPIFlashViolation, match="cut off"):
        flash._finish(0x20, 31, 0, [], True, 1)
    with pytest.raises(SPIFlashViolation, match="leaves its page"):
        flash._finish(0x02, 32 + 8 * 3, 254, [1, 2, 3], True, 1)


def test_parameters_are_checked():
    with pytest.raises(ValueError, match="half_period"):
        SPIFlashWriter(half_period=0)


def test_the_gateware_flash_takes_the_writes_as_the_checking_model_does():
    """The whole-machine simulations' flash (sim.flashchip.FlashChip) with a staging area:
    the writer's erases and programs there, read back by the reader, equal the twin; the
    boot image beside it is untouched, and no write rule is flagged."""
    from amaranth import Module
    from crema_hw.gateware.spiflash import SPIFlashReader
    from sim.flashchip import FlashChip
    base, staging = 0x1000, 0x3000
    boot = [(i * 0x9E3779B1) & 0xFFFFFFFF for i in range(8)]
    ops = [("erase", staging + 5), ("program", staging + 0x104, bytes(range(40, 60))),
           ("program", staging + 0x1F8, bytes(range(200, 216))),     # wraps in its page
           ("program", staging + 0x104, b"\x0f" * 4)]
    m = Module()
    m.submodules.chip = chip = FlashChip(boot, base, staging=(staging, 256),
                                         erase_clocks=1100, program_clocks=70)
    m.submodules.wr = wr = SPIFlashWriter(half_period=1)
    m.submodules.rd = rd = SPIFlashReader(half_period=1, count_width=9)
    m.d.comb += [chip.cs.eq(wr.cs | rd.cs), chip.sck.eq(wr.sck | rd.sck),
                 chip.copi.eq(shared_copi(wr, rd)), wr.cipo.eq(chip.cipo), rd.cipo.eq(chip.cipo)]
    got = {}

    async def bench(ctx):
        for op in ops:
            await write_op(ctx, wr, op, limit=20_000)
        for name, address, count in (("staging", staging, 256), ("boot", base, 8)):
            while ctx.get(rd.busy):
                await ctx.tick()
            ctx.set(rd.address, address)
            ctx.set(rd.count, count)
            ctx.set(rd.start, 1)
            await ctx.tick()
            ctx.set(rd.start, 0)
            words = []
            for _ in range(200_000):
                if len(words) == count:
                    break
                await ctx.tick()
                if ctx.get(rd.valid):
                    words.append(ctx.get(rd.word))
            got[name] = words
        got["violation"] = ctx.get(chip.violation)
    sim = Simulator(m)
    sim.add_clock(13.3e-9)
    sim.add_testbench(bench)
    sim.run()
    image = twin([(op[0], op[1] - staging, *op[2:]) for op in ops], b"\xff" * SECTOR_BYTES)
    assert got["staging"] == read_words(bytes(image), 0, 256)
    assert got["boot"] == boot
    assert got["violation"] == 0


def shared_copi(wr, rd):
    """The shared data line: the one selected drives it."""
    return (wr.copi & wr.cs) | (rd.copi & rd.cs)
