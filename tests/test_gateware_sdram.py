"""The SDRAM controller (crema_hw.gateware.sdram) on a behavioural SDRAM that checks every
timing rule of the part (sim.sdram): random bursts against a plain memory (the twin), the
refresh interval, and controllers made to break one rule each, which the model catches."""

import dataclasses
import random

import pytest
from amaranth import Module
from amaranth.sim import Simulator
from hypothesis import given, settings, strategies as st

from crema_hw.gateware.sdram import SDRAMController
from crema_hw.sdram_timing import AS4C32M16SB_7, ULX3S_SDRAM
from sim.sdram import SDRAMModel, SDRAMViolation
from sim.sdramchip import SDRAMChip

POWER_UP_NS = 2_000        # 2 us instead of 200 (one test keeps the part's own)


def reference_bursts(ops, burst_length):
    """Twin: the words each read of ``ops`` returns from a plain memory (bytes under a set
    ``wmask`` bit are kept; unwritten words are 0)."""
    mem, out = {}, []
    for op in ops:
        if op[0] == "write":
            _, addr, words, masks = op
            for i, (w, mk) in enumerate(zip(words, masks)):
                keep = (0xFF if mk & 1 else 0) | (0xFF00 if mk & 2 else 0)
                mem[addr + i] = (mem.get(addr + i, 0) & keep) | (w & ~keep & 0xFFFF)
        else:
            out.append([mem.get(op[1] + i, 0) for i in range(burst_length)])
    return out


def run_ops(dut, ops, *, model_timing=None, idle_after=0, power_up_ns=POWER_UP_NS,
            strict=True, chip=False):
    """Run ``ops`` (("write", addr, words, masks) or ("read", addr)) through ``dut`` on a
    model of ``model_timing`` (default: the controller's own part), or with ``chip`` on
    the gateware part of the CXXRTL simulations (:class:`sim.sdramchip.SDRAMChip`, the
    model then idle); returns ``(read bursts, model, clock of each op's handshake, clocks
    run)``."""
    sdram = SDRAMModel(model_timing or dut.timing, clock_mhz=dut.clock_mhz,
                       power_up_ns=power_up_ns, strict=strict)
    reads, taken, total = [], [], [0]

    async def bench(ctx):
        t = 0
        while not ctx.get(dut.init_done):
            await ctx.tick()
            t += 1
        for op in ops:
            ctx.set(dut.req_valid, 1)
            ctx.set(dut.req_write, op[0] == "write")
            ctx.set(dut.req_addr, op[1])
            while not ctx.get(dut.req_ready):
                await ctx.tick()
                t += 1
            taken.append(t)
            words = list(zip(op[2], op[3])) if op[0] == "write" else []
            first = True
            got = []
            while True:
                if words:
                    ctx.set(dut.wdata, words[0][0])
                    ctx.set(dut.wmask, words[0][1])
                ready = ctx.get(dut.wdata_ready) if not first else False
                await ctx.tick()
                t += 1
                if first:
                    ctx.set(dut.req_valid, 0)
                    first = False
                elif ready and words:
                    words.pop(0)
                if ctx.get(dut.rvalid):
                    got.append(ctx.get(dut.rdata))
                if op[0] == "write" and not words:
                    break
                if op[0] == "read" and len(got) == dut.burst_length:
                    reads.append(got)
                    break
        for _ in range(idle_after):
            await ctx.tick()
            t += 1
        total[0] = t
    if chip:
        top = Module()
        top.submodules.dut = dut
        top.submodules.chip = part = SDRAMChip(dut, 1 << 16, delay=dut.read_delay)
        top.d.comb += [getattr(part, n).eq(getattr(dut, n)) for n in
                       ("cs_n", "ras_n", "cas_n", "we_n", "ba", "a", "dqm", "dq_o")]
        top.d.comb += dut.dq_i.eq(part.dq_i)
    sim = Simulator(top if chip else dut)
    sim.add_clock(1e-6 / dut.clock_mhz)
    sim.add_testbench(bench)
    if not chip:
        sim.add_testbench(sdram.process(dut), background=True)
    sim.run()
    if not chip:
        sdram.check_refresh_rate(total[0])
    return reads, sdram, taken, total[0]


def random_ops(rng, n, burst_length, span):
    ops = []
    for _ in range(n):
        addr = rng.randrange(0, span, burst_length)
        if rng.random() < 0.5 or not ops:
            ops.append(("write", addr, [rng.getrandbits(16) for _ in range(burst_length)],
                        [rng.choice([0, 0, 0, 1, 2, 3]) for _ in range(burst_length)]))
        else:
            ops.append(("read", rng.choice([o[1] for o in ops])))
    return ops


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), burst_length=st.sampled_from([1, 2, 4, 8]),
       clock_mhz=st.sampled_from([50.0, 100.0, 140.0]))
def test_random_bursts_read_back_what_the_twin_says_with_every_rule_kept(seed, burst_length,
                                                                          clock_mhz):
    """Writes (some bytes masked) and reads over a few rows of every bank, through the
    controller at 50, 100 and 140 MHz (CAS latency 2, 2 and 3): every read burst equals
    the plain memory's, and the part's rules hold throughout (the model raises on any)."""
    rng = random.Random(seed)
    dut = SDRAMController(clock_mhz=clock_mhz, burst_length=burst_length,
                          power_up_ns=POWER_UP_NS)
    span = 1 << (ULX3S_SDRAM.col_bits + ULX3S_SDRAM.bank_bits + 2)      # 4 rows a bank
    ops = random_ops(rng, 14, burst_length, span)
    reads, sdram, _, _ = run_ops(dut, ops)
    assert reads == reference_bursts(ops, burst_length)
    assert sdram.violations == [] and sdram.burst_length == burst_length
    assert sdram.cas_latency == (3 if clock_mhz > 100 else 2)


@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), burst_length=st.sampled_from([1, 2, 8]),
       clock_mhz=st.sampled_from([75.0, 140.0]), read_delay=st.sampled_from([0, 2]))
def test_the_gateware_chip_of_the_cxxrtl_simulations_answers_as_the_twin(seed, burst_length,
                                                                         clock_mhz, read_delay):
    """The gateware SDRAM part that stands for the board's in CXXRTL (which checks no
    rule) gives every read burst of random writes and reads the plain memory's, at CAS
    latency 2 and 3, through the same controller, with and without the board's read
    delay on both sides."""
    rng = random.Random(seed)
    dut = SDRAMController(clock_mhz=clock_mhz, burst_length=burst_length,
                          power_up_ns=POWER_UP_NS, read_delay=read_delay)
    ops = random_ops(rng, 14, burst_length, 1 << 16)
    reads, _, _, _ = run_ops(dut, ops, chip=True)
    assert reads == reference_bursts(ops, burst_length)


def test_back_to_back_bursts_take_the_modeled_clocks():
    """Requests waiting one after another: each ACTIVE follows the last by the burst's
    modeled clocks (read_burst_clocks, write_burst_clocks)."""
    dut = SDRAMController(clock_mhz=100.0, burst_length=8, power_up_ns=POWER_UP_NS)
    ops = [("write", 8 * k, list(range(8 * k, 8 * k + 8)), [0] * 8) for k in range(4)]
    ops += [("read", 8 * k) for k in range(4)]
    reads, sdram, _, _ = run_ops(dut, ops)
    assert reads == [list(range(8 * k, 8 * k + 8)) for k in range(4)]
    acts = [t for t, cmd, _, _ in sdram.commands if cmd == "ACTIVE"]
    gaps = [b - a for a, b in zip(acts, acts[1:])]
    assert gaps[:3] == [dut.write_burst_clocks] * 3
    assert gaps[4:] == [dut.read_burst_clocks] * 3
    # 100 MHz, bursts of 8: the figures the bandwidth budget uses
    assert (dut.read_burst_clocks, dut.write_burst_clocks) == (14, 15)


def test_refresh_keeps_its_interval_over_idle_time_and_between_bursts():
    dut = SDRAMController(clock_mhz=100.0, power_up_ns=POWER_UP_NS)
    rng = random.Random(5)
    ops = random_ops(rng, 6, 8, 1 << 12)
    _, sdram, _, total = run_ops(dut, ops, idle_after=4 * dut.refi)
    regular = [t for t in sdram.refreshes[2:]]
    assert len(regular) >= 4
    gaps = [b - a for a, b in zip(sdram.refreshes, sdram.refreshes[1:])]
    assert max(gaps[1:]) <= sdram.refi_clocks       # (checked by the model as it runs too)


def test_the_parts_own_200_us_power_up():
    dut = SDRAMController(clock_mhz=50.0, burst_length=4)
    ops = [("write", 64, [1, 2, 3, 4], [0, 0, 0, 0]), ("read", 64)]
    reads, sdram, taken, _ = run_ops(dut, ops, power_up_ns=None)
    assert reads == [[1, 2, 3, 4]]
    assert taken[0] >= dut.init_clocks >= 10_000
    first = sdram.commands[0]
    assert first[1] == "PRECHARGE" and first[0] >= 10_000


@pytest.mark.parametrize("field, value, rule", [
    ("t_rcd", 40.0, "tRCD"),
    ("t_rp", 50.0, "tRP"),
    ("t_ras", 120.0, "tRAS"),
    ("t_rc", 200.0, "tRC"),
    ("t_rfc", 150.0, "tRFC"),
    ("t_mrd", 50.0, "tMRD"),
    ("t_wr", 40.0, "tWR|tRP"),
    ("t_refi", 3_000.0, "tREFI"),
])
def test_a_controller_that_breaks_one_rule_is_caught(field, value, rule):
    """The controller made for the ULX3S part, run against a model of a part that needs
    one figure longer (tREFI shorter) than it allows for: the model refuses it, naming
    the rule."""
    strict = dataclasses.replace(ULX3S_SDRAM, **{field: value})
    dut = SDRAMController(clock_mhz=100.0, power_up_ns=POWER_UP_NS)
    rng = random.Random(1)
    ops = random_ops(rng, 8, 8, 1 << 12)
    with pytest.raises(SDRAMViolation, match=rule):
        run_ops(dut, ops, model_timing=strict, idle_after=3 * dut.refi)


def test_parameters_are_checked():
    with pytest.raises(ValueError, match="burst_length"):
        SDRAMController(clock_mhz=100.0, burst_length=3)
    with pytest.raises(ValueError, match="at most 143 MHz"):
        SDRAMController(clock_mhz=200.0)
    with pytest.raises(ValueError, match="read_delay"):
        SDRAMController(clock_mhz=100.0, read_delay=-1)
    assert SDRAMController(clock_mhz=140.0).cas_latency == 3
    assert AS4C32M16SB_7.words == 2 * ULX3S_SDRAM.words == 1 << 25
