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


def _project_imports():
    """``{module: (project modules it imports at module level, imports inside functions)}``
    over crema_hw, boards, sim and tools, read from the sources."""
    top = os.path.dirname(ROOT)
    files = {}
    for pkg in ("crema_hw", "boards", "sim", "tools"):
        for d, _, names in os.walk(os.path.join(top, pkg)):
            for n in names:
                if n.endswith(".py"):
                    rel = os.path.relpath(os.path.join(d, n), top)[:-3].replace(os.sep, ".")
                    files[rel.removesuffix(".__init__")] = os.path.join(d, n)

    def resolve(mod, node, is_pkg):
        if isinstance(node, ast.Import):
            return [a.name for a in node.names if a.name in files]
        if node.level:
            base = mod.split(".")
            base = base[:len(base) - node.level + (1 if is_pkg else 0)]
            name = ".".join(base + ([node.module] if node.module else []))
        else:
            name = node.module
        return [m for m in [name] + [f"{name}.{a.name}" for a in node.names] if m in files]
    out = {}
    for mod, path in files.items():
        with open(path) as f:
            tree = ast.parse(f.read())
        is_pkg = path.endswith("__init__.py")
        top_level = {m for node in tree.body if isinstance(node, (ast.Import, ast.ImportFrom))
                     for m in resolve(mod, node, is_pkg)} - {mod}
        inner = [m for fn in ast.walk(tree) if isinstance(fn, (ast.FunctionDef,
                                                                ast.AsyncFunctionDef))
                 for node in ast.walk(fn) if isinstance(node, (ast.Import, ast.ImportFrom))
                 for m in resolve(mod, node, is_pkg)]
        out[mod] = (top_level, inner)
    return out


def test_no_import_cycle_and_no_project_import_inside_a_function():
    """Module-level imports between the project's modules form no cycle (a package and its
    own submodules aside), and no function imports a project module (imports say at the
    top what a module depends on)."""
    graph = _project_imports()
    assert not {m: inner for m, (_, inner) in graph.items() if inner}
    state, cycles = {}, []

    def visit(u, path):
        state[u] = 1
        for v in sorted(graph[u][0]):
            if v.startswith(u + "."):
                continue
            if state.get(v) == 1:
                loop = path[path.index(v):] + [v]
                if not any(a != b and b.startswith(a + ".") for a in loop for b in loop):
                    cycles.append(loop)
            elif not state.get(v):
                visit(v, path + [v])
        state[u] = 2
    for u in sorted(graph):
        if not state.get(u):
            visit(u, [u])
    assert not cycles, cycles
