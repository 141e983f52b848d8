"""The scene in SPI flash: the loader that reads it (crema_hw.gateware.flashloader) against
the block-RAM loader of the same design and the image check's twin (crema_hw.rom), on the
gateware flash of the whole-machine simulations (sim.flashchip), which itself is checked
against the reader's twin and against the flash model that checks every bus rule."""

import numpy as np
import pytest
from amaranth import Module
from amaranth.sim import Simulator
from hypothesis import given, settings, strategies as st

from crema_hw.design import design_for_scene
from crema_hw.gateware.flashloader import (FLASH_SCENE_OFFSET, FlashSceneLoader,
                                           flash_half_period)
from crema_hw.gateware.loader import CAMERA_FIELDS, SceneLoader
from crema_hw.gateware.spiflash import READ, SPIFlashReader, read_words
from crema_hw.rom import rom_error
from crema_hw.romformat import HEADER_WORDS
from crema_hw.scene import load_scene
from crema_hw.spec import ROM_BAD_FORMAT, ROM_CORRUPT, ROM_OK, ROM_OTHER_DESIGN
from sim.flashchip import FlashChip
from sim.spiflash import SPIFlashModel

from conftest import TORUS, box_on_plane, write_scene


def words_bytes(words):
    return b"".join(int(w & 0xFFFFFFFF).to_bytes(4, "little") for w in words)


@settings(max_examples=6, deadline=None)
@given(data=st.data(), half_period=st.integers(1, 3))
def test_the_flash_chip_gives_the_readers_twin_its_words(data, half_period):
    """The gateware flash answers the reader as the twin says, bytes outside its image
    erased (0xFF), whatever the base and the run."""
    n = data.draw(st.integers(1, 12))
    words = data.draw(st.lists(st.integers(0, (1 << 32) - 1), min_size=n, max_size=n))
    base = 4 * data.draw(st.integers(0, 64))
    start = data.draw(st.integers(max(0, base - 8), base + 4 * n + 4))
    count = data.draw(st.integers(1, 4))
    flash = bytes([0xFF]) * base + words_bytes(words) + bytes([0xFF]) * (start + 4 * count)
    m = Module()
    m.submodules.rd = rd = SPIFlashReader(half_period=half_period, command=READ,
                                          count_width=4)
    m.submodules.chip = chip = FlashChip(words, base)
    m.d.comb += [chip.cs.eq(rd.cs), chip.sck.eq(rd.sck), chip.copi.eq(rd.copi),
                 rd.cipo.eq(chip.cipo)]
    got = []

    async def tb(ctx):
        ctx.set(rd.address, start)
        ctx.set(rd.count, count)
        ctx.set(rd.start, 1)
        await ctx.tick()
        ctx.set(rd.start, 0)
        for _ in range(rd.run_clocks(count) + 4 * half_period + 2):
            if ctx.get(rd.valid):
                got.append(ctx.get(rd.word))
            await ctx.tick()
    sim = Simulator(m)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    assert got == read_words(flash, start, count)


def test_flash_half_period_keeps_the_read_clock_within_its_limit():
    assert [flash_half_period(f) for f in (25, 75, 100, 101, 150, 200)] == [1, 1, 1, 2, 2, 2]
    with pytest.raises(ValueError, match="positive"):
        flash_half_period(0)


def _designs(tmp_path):
    """A grid design (the torus) and a streaming design with shadows (its dark table)."""
    grid = design_for_scene(load_scene(TORUS, width=8, height=4), scene_in="flash")
    scene = write_scene(tmp_path, box_on_plane(size=0.5, ground=2.0), width=8, height=4,
                        eye=(1.0, -2.5, 2.0), target=(0.0, 0.0, 0.2),
                        coord_bits=8, dir_bits=8, light="position = [-0.7, 0.4, 3.0]",
                        extra="[shading]\nshadows = true\n")
    stream = design_for_scene(load_scene(scene), engine="stream", units=4, scene_in="flash")
    return grid, stream


def flash_loader(d, half_period=1):
    w = d.config.widths
    rows, wpr, _, _ = d.cull_shape
    return FlashSceneLoader(len(d.words), d.config.n_slots, w.coord, tag=d.tag,
                            colour_table=d.colour_table, colours=d.colour_entries,
                            dark_table=d.dark_table, id_width=w.id, m_width=d.m_width,
                            o_width=d.o_width, cull_words=rows * wpr,
                            half_period=half_period)


def rom_loader(d):
    w = d.config.widths
    rows, wpr, _, _ = d.cull_shape
    return SceneLoader(d.words, d.config.n_slots, w.coord, tag=d.tag, id_width=w.id,
                       m_width=d.m_width, o_width=d.o_width, cull_words=rows * wpr,
                       dark_table=d.dark_table)


def run_loader(ld, image=None, *, reads=(), starts=2, model=None):
    """Start ``ld`` ``starts`` times (the grid's setup answered at once); returns what it
    put on the load bus, its camera and shading outputs, the clock of each setup pulse
    from its start, its error, the flash's chip-select clocks and the colour words of
    ``reads`` ((id, dark) pairs). ``image``: the flash's words at the scene's offset
    (a flash loader); ``model``: a :class:`SPIFlashModel` in its place."""
    m = Module()
    m.submodules.ld = ld
    flash = isinstance(ld, FlashSceneLoader)
    if flash and model is None:
        m.submodules.chip = chip = FlashChip(image, FLASH_SCENE_OFFSET)
        m.d.comb += [chip.cs.eq(ld.flash.cs), chip.sck.eq(ld.flash.sck),
                     chip.copi.eq(ld.flash.copi), ld.flash.cipo.eq(chip.cipo)]
    out = {"writes": [], "cull": [], "setups": [], "selected": 0, "colours": []}
    lat = ld.colour_latency

    async def tb(ctx):
        for s in range(starts):
            ctx.set(ld.start, 1)
            await ctx.tick()
            ctx.set(ld.start, 0)
            t = 1
            while not ctx.get(ld.done) and not ctx.get(ld.error):
                if ctx.get(ld.load.en):
                    out["writes"].append((ctx.get(ld.load.slot), ctx.get(ld.load.word),
                                          ctx.get(ld.load.data)))
                if ctx.get(ld.load.cull_en):
                    out["cull"].append((ctx.get(ld.load.cull_addr), ctx.get(ld.load.data)))
                if ctx.get(ld.load.setup):
                    out["setups"].append(t)
                if flash and ctx.get(ld.flash.cs):
                    out["selected"] += 1
                await ctx.tick()
                t += 1
                assert t < 3_000_000
            await ctx.tick()
        out["error"] = ctx.get(ld.error)
        out["camera"] = {k: ctx.get(getattr(ld.camera, k)) for k in ("d0", "du", "dv")}
        out["shading"] = {k: ctx.get(getattr(ld.shading, k)) for k in
                          ("depth_mode", "background", "depth_m", "depth_o", "depth_g")}
        out["eye"] = [ctx.get(ld.load.eye[c]) for c in range(3)]
        out["light"] = [ctx.get(ld.load.light[c]) for c in range(3)]
        out["shadows"] = ctx.get(ld.load.shadows)
        for tid, dark in reads:
            ctx.set(ld.colours.addr, tid)
            ctx.set(ld.colours.dark, dark)
            for _ in range(lat):
                await ctx.tick()
            out["colours"].append(ctx.get(ld.colours.data))
    sim = Simulator(m)
    sim.add_clock(1e-8 if model is None else model.clock_ns * 1e-9)
    sim.add_testbench(tb)
    if model is not None:
        sim.add_testbench(model.process(ld.flash.cs, ld.flash.sck, ld.flash.copi,
                                        ld.flash.cipo), background=True)
    sim.run()
    return out


@pytest.mark.parametrize("which", ["grid", "stream with shadows"])
def test_the_flash_loader_loads_what_the_rom_loader_loads(tmp_path, which):
    """Same slot words, cull words, camera, shading, eye and light as the block-RAM
    loader of the same design, and the same colour for every id (front and back, and the
    dark table's); its setup pulse at :attr:`load_cycles`, and a second start (the camera
    moved) runs the setup alone, without selecting the flash."""
    d = _designs(tmp_path)[0 if which == "grid" else 1]
    assert (d.dark_table is not None) == (which != "grid")
    fl = flash_loader(d)
    rng = np.random.default_rng(3)
    n = d.colour_entries
    reads = [(int(i), int(k)) for i, k in zip(rng.integers(0, n, 24),
                                               rng.integers(0, 2 if d.shadows else 1, 24))]
    reads += [(0, 0), (n - 1, 0)] + ([(n - 1, 1)] if d.shadows else [])
    got = run_loader(fl, d.words, reads=reads + [(n, 0)])
    want = run_loader(rom_loader(d), reads=reads, starts=1)   # it loads again on a start
    # an id past the table (no slot names one) reads entry 0, as past the ROM's
    assert got["colours"].pop() == got["colours"][len(reads) - 2 - bool(d.shadows)]
    assert got["error"] == want["error"] == ROM_OK
    assert len(got["writes"]) == d.config.n_slots * 15 > 0
    for k in ("writes", "cull", "camera", "shading", "eye", "light", "shadows", "colours"):
        assert got[k] == want[k], k
    assert got["setups"][0] == fl.load_cycles
    assert got["setups"][1] == fl.setup_start_cycles
    assert 0 < got["selected"] <= fl.reader.run_clocks(len(d.words))


@pytest.mark.parametrize("damage,code", [
    ("blank", ROM_BAD_FORMAT), ("version", ROM_BAD_FORMAT), ("tag", ROM_OTHER_DESIGN),
    ("slot word", ROM_CORRUPT), ("colour", ROM_CORRUPT), ("crc", ROM_CORRUPT)])
def test_a_bad_image_in_flash_is_refused_as_the_twin_says(tmp_path, damage, code):
    """A blank flash, another format, another design's image, a damaged word anywhere:
    refused with the twin's code (no ``done``, no setup); a start reads the flash again."""
    d = _designs(tmp_path)[0]
    words = list(d.words)
    if damage == "blank":
        words = [0xFFFFFFFF] * len(words)
    elif damage == "version":
        words[1] ^= 1
    elif damage == "tag":
        words[2] ^= 1 << 7
    else:
        at = {"slot word": 40, "colour": d.colour_table + 2, "crc": len(words) - 1}[damage]
        words[at] ^= 1 << 13
    assert rom_error(words, d.tag) == code
    fl = flash_loader(d)
    got = run_loader(fl, words, starts=2)
    assert got["error"] == code and got["setups"] == []
    # each start read the whole image again
    assert got["selected"] > 2 * 32 * len(words) * 2 * fl.reader.half_period - 1


def test_the_flash_loader_keeps_every_bus_rule_at_the_ray_clock(tmp_path):
    """Against the flash model that checks every rule of the bus, at 75 MHz: no rule
    broken, and the same load as from the gateware flash."""
    d = _designs(tmp_path)[0]
    clock_ns = 1e3 / 75.0
    image = bytes([0xFF]) * FLASH_SCENE_OFFSET + words_bytes(d.words)
    model = SPIFlashModel(image, clock_ns=clock_ns)
    fl = flash_loader(d, half_period=flash_half_period(75.0))
    got = run_loader(fl, model=model, starts=1)
    want = run_loader(flash_loader(d), d.words, starts=1)
    assert model.violations == []
    assert got["error"] == ROM_OK and got["writes"] == want["writes"]
    assert [(c, a) for c, a, _ in model.reads] == [(READ, FLASH_SCENE_OFFSET)]


def test_flash_loader_parameters_are_checked():
    with pytest.raises(ValueError, match="do not fit an image"):
        FlashSceneLoader(100, 2, 10, tag=1, colour_table=90, colours=20)
    with pytest.raises(ValueError, match="24-bit addresses"):
        FlashSceneLoader(100, 2, 10, tag=1, colour_table=50, colours=20, offset=(1 << 24) - 8)
    assert CAMERA_FIELDS          # the header fields both loaders take


def _restaged(d):
    """Another image for design ``d``: its first colour changed, the CRC made anew."""
    import struct
    import zlib
    words = list(d.words[:-1])
    words[d.colour_table] ^= 0x1F
    return words + [zlib.crc32(struct.pack(f"<{len(words)}I", *words))]


@pytest.mark.parametrize("good", [True, False])
def test_a_check_pass_judges_the_staged_image_and_changes_nothing_then_replace_loads_it(
        tmp_path, good):
    """The link's check (``check``) of an image staged at ``staging``: ``checked`` with
    the twin's verdict, no load-bus write, the colours and camera kept, and a start that
    came during the pass kept for after it; then ``replace`` loads the staged image as a
    boot would (the same load-bus words and colours as a loader that boots from it)."""
    grid, _ = _designs(tmp_path)
    staged = _restaged(grid)
    if not good:
        staged[HEADER_WORDS + 3] ^= 1 << 9
    staging = 0x400000
    w = grid.config.widths
    rows, wpr, _, _ = grid.cull_shape
    ld = FlashSceneLoader(len(grid.words), grid.config.n_slots, w.coord, tag=grid.tag,
                          colour_table=grid.colour_table, colours=grid.colour_entries,
                          id_width=w.id, m_width=grid.m_width, o_width=grid.o_width,
                          cull_words=rows * wpr, half_period=1, staging=staging)
    m = Module()
    m.submodules.ld = ld
    m.submodules.chip = chip = FlashChip(grid.words, FLASH_SCENE_OFFSET,
                                         staging=(staging, len(staged)), staged=staged)
    m.d.comb += [chip.cs.eq(ld.flash.cs), chip.sck.eq(ld.flash.sck),
                 chip.copi.eq(ld.flash.copi), ld.flash.cipo.eq(chip.cipo)]
    out = {"writes": 0, "after": []}

    async def colour(ctx, tid):
        ctx.set(ld.colours.addr, tid)
        for _ in range(ld.colour_latency):
            await ctx.tick()
        return ctx.get(ld.colours.data)

    async def until(ctx, sig, limit=400_000, record=None):
        for _ in range(limit):
            await ctx.tick()
            if record is not None and ctx.get(ld.load.en):
                record.append((ctx.get(ld.load.slot), ctx.get(ld.load.word),
                               ctx.get(ld.load.data)))
            if ctx.get(sig):
                return
        raise AssertionError(f"{sig.name} never rose")

    async def tb(ctx):
        ctx.set(ld.start, 1)
        await ctx.tick()
        ctx.set(ld.start, 0)
        await until(ctx, ld.done)
        before = await colour(ctx, 0)
        camera = {k: ctx.get(getattr(ld.camera, k)) for k in ("d0", "du", "dv")}
        ctx.set(ld.check, 1)
        await ctx.tick()
        for _ in range(200):                 # a start (a camera move) during the pass
            await ctx.tick()
        ctx.set(ld.start, 1)
        await ctx.tick()
        ctx.set(ld.start, 0)
        writes = []
        await until(ctx, ld.checked, record=writes)
        out["good"] = ctx.get(ld.check_good)
        ctx.set(ld.check, 0)
        out["writes"] = len(writes)
        await until(ctx, ld.done)                # the start's setup, after the pass
        out["kept"] = (await colour(ctx, 0)) == before and camera == {
            k: ctx.get(getattr(ld.camera, k)) for k in ("d0", "du", "dv")}
        if out["good"]:
            ctx.set(ld.replace, 1)
            await ctx.tick()
            ctx.set(ld.replace, 0)
            await until(ctx, ld.done, record=out["after"])
            out["error"] = ctx.get(ld.error)
            out["colour"] = await colour(ctx, 0)
    sim = Simulator(m)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    assert out["good"] == (rom_error(staged, grid.tag) == ROM_OK) == good
    assert out["writes"] == 0 and out["kept"]
    if good:
        booted = run_loader(flash_loader(grid), staged, starts=1)
        assert out["after"] == booted["writes"] and out["error"] == 0
        assert out["colour"] == staged[grid.colour_table]
