"""The house rules: one direction of imports, one place for each derived fact, the build's
sidecar as one checked record."""

import ast
import os

import pytest

import crema_hw
from crema_hw.errors import CremaError
from crema_hw.gateware.grid import Grid, GridTiming
from crema_hw.scene import load_scene
from crema_hw.sidecar import BuiltDesign, read_sidecars, write_sidecars
from crema_hw.spec import EMPTY_SLOT, SLOT_FOLD, SLOT_ID1, SLOT_ID2, SLOT_RECORD, SLOT_WORDS
from crema_hw.design import design_for_scene
from conftest import TORUS

ROOT = os.path.dirname(crema_hw.__file__)


def imports_of(folder):
    """Every module a folder's sources import (absolute, relative resolved to crema_hw)."""
    found = {}
    base = os.path.join(ROOT, folder)
    for dirpath, _, names in os.walk(base):
        for name in names:
            if not name.endswith(".py"):
                continue
            path = os.path.join(dirpath, name)
            pkg = os.path.relpath(dirpath, os.path.dirname(ROOT)).replace(os.sep, ".")
            tree = ast.parse(open(path).read())
            for node in ast.walk(tree):
                if isinstance(node, ast.ImportFrom):
                    if node.level:
                        parts = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                        mod = ".".join(parts + ([node.module] if node.module else []))
                    else:
                        mod = node.module or ""
                    found.setdefault(path, set()).add(mod)
                elif isinstance(node, ast.Import):
                    for a in node.names:
                        found.setdefault(path, set()).add(a.name)
    return found


def test_gateware_never_imports_the_model_and_the_model_never_imports_gateware():
    for path, mods in imports_of("gateware").items():
        assert not any(m.startswith("crema_hw.model") for m in mods), path
    for path, mods in imports_of("model").items():
        assert not any(m.startswith("crema_hw.gateware") or m.startswith("amaranth")
                       for m in mods), path


def test_rom_writer_does_not_import_the_model():
    mods = imports_of("")[os.path.join(ROOT, "rom.py")]
    assert not any(m.startswith("crema_hw.model") for m in mods)


def test_slot_record_table():
    assert SLOT_WORDS == len(SLOT_RECORD) == 15
    assert (SLOT_RECORD[SLOT_ID1], SLOT_RECORD[SLOT_ID2], SLOT_RECORD[SLOT_FOLD]) == \
        ("id1", "id2", "fold")
    assert EMPTY_SLOT[SLOT_ID1] == EMPTY_SLOT[SLOT_ID2] == -1
    assert sum(v != 0 for v in EMPTY_SLOT) == 2


@pytest.mark.parametrize("macs", [1, 3])
def test_grid_design_and_timing_agree(macs):
    d = design_for_scene(load_scene(TORUS, width=16, height=8), macs=macs)
    grid = Grid(d.config, macs=macs, tag_width=7)
    t = GridTiming.plan(d.config.n_slots, d.config.widths, macs=macs)
    assert grid.timing == t == d.timing
    assert grid.clocks_per_ray == d.clocks_per_ray == t.clocks_per_ray == (15 if macs == 1 else 5)
    assert t.broadcast == 2                  # 24 slots: a two-stage fan-out tree of 5, 24
    assert grid.latency == t.broadcast + t.nano.latency + t.tree_latency
    assert grid.selector_limbs.latency <= grid.clocks_per_ray
    single = GridTiming.plan(1, d.config.widths, macs=macs)
    assert single.limbs is None and single.tree_latency == 0


def test_sidecar_round_trip_and_refusals(tmp_path):
    d = design_for_scene(load_scene(TORUS, width=16, height=8))
    built = BuiltDesign.from_design(d)
    bit = str(tmp_path / "top.bit")
    write_sidecars(bit, built, d.words)
    again, words = read_sidecars(bit)
    assert again == built and words == d.words
    meta = tmp_path / "top.design.json"
    good = meta.read_text()
    for text, needle in [("{", "not JSON"), ("[]", "not a design record"),
                         (good.replace('"slots": ', '"slotz": '), "unknown field 'slotz'"),
                         (good.replace('"format": 3', '"format": 9'), "format"),
                         (good.replace(f'"slots": {built.slots}', '"slots": "many"'),
                          "field 'slots' must be a non-negative integer")]:
        meta.write_text(text)
        with pytest.raises(CremaError, match=needle):
            read_sidecars(bit)
    meta.write_text(good)
    (tmp_path / "top.rom.hex").write_text("zz\n")
    with pytest.raises(CremaError, match="top.rom.hex"):
        read_sidecars(bit)
    (tmp_path / "top.rom.hex").write_text("00000000\n")
    with pytest.raises(CremaError, match="holds 1 words"):
        read_sidecars(bit)
