"""Records keyed by their build plan (crema_hw.plan) and the tool that lists and re-runs
stale ones (tools.records): a docstring edit in the gateware leaves a record current, a
width changed leaves it stale."""

import json
import os
import shutil
import subprocess
import sys

import pytest

from crema_hw.plan import KEY_LENGTH, plan_key, strip_src
from tools import records

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: A small grid's command: its key is made in seconds.
GRID = ("python -m tools.grid_ecp5 --variant 12F --slots 8 --macs 1 --coord-bits 8 "
        "--dir-bits 8 --target 75.0 --router router1")


def _tree_copy(tmp_path):
    """The checkout's files (tracked and new, as they are now) in a folder of their own."""
    listed = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT,
                            capture_output=True, text=True, check=True).stdout.split("\n")
    tree = tmp_path / "tree"
    for rel in filter(None, listed):
        src = os.path.join(ROOT, rel)
        if rel.startswith("docs/") or not os.path.isfile(src):
            continue
        dst = tree / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
    return tree


def _edit(path, old, new):
    text = path.read_text()
    assert text.count(old) == 1, old
    path.write_text(text.replace(old, new))


def _keys(tree, command):
    """``command``'s key in ``tree``, by its own code (imports from ``tree``)."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    r = subprocess.run([sys.executable, *records.plan_argv(command)], cwd=tree, env=env,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout.split()[-1]


def _docstring_edit(tree):
    """Prose only: a module docstring and a method's in the gateware the grid uses."""
    mac = tree / "crema_hw" / "gateware" / "mac.py"
    text = mac.read_text()
    assert text.startswith('"""')
    mac.write_text('"""Reworded: ' + text[3:])
    nano = tree / "crema_hw" / "gateware" / "nano.py"
    text = nano.read_text()
    i = text.index('"""', text.index("def ")) + 3
    nano.write_text(text[:i] + "A sentence added to a docstring. " + text[i:])


def _width_change(tree):
    """One bit more on eq. 3's compare width of every primary-pass design."""
    _edit(tree / "crema_hw" / "widths.py", "b=max(b_w, s_w), cmp=cmp_w, id=id_bits)",
          "b=max(b_w, s_w), cmp=cmp_w + 1, id=id_bits)")


@pytest.mark.parametrize("command", [
    GRID,
    pytest.param("python -m crema_hw.build --board ulx3s --out build/x --record r.json",
                 marks=pytest.mark.slow),
])
def test_a_docstring_edit_leaves_the_key_and_a_width_change_moves_it(tmp_path, command):
    tree = _tree_copy(tmp_path)
    before = _keys(tree, command)
    assert before == _keys(ROOT, command)          # the same code in another folder
    _docstring_edit(tree)
    assert _keys(tree, command) == before          # a record of it stays current
    _width_change(tree)
    assert _keys(tree, command) != before          # ... and is stale after this


def test_the_key_leaves_out_source_positions_only():
    il = "attribute \\src \"/a/b.py:3\"\nwire width 4 \\x\n"
    moved = "attribute \\src \"/elsewhere/c.py:90\"\nwire width 4 \\x\n"
    wider = "attribute \\src \"/a/b.py:3\"\nwire width 5 \\x\n"
    assert strip_src(il) == "wire width 4 \\x\n"
    k = plan_key({"top.il": il, "top.ys": "synth_ecp5"}, {"slots": 8})
    assert len(k) == KEY_LENGTH
    assert plan_key({"top.il": moved, "top.ys": "synth_ecp5"}, {"slots": 8}) == k
    assert plan_key({"top.il": wider, "top.ys": "synth_ecp5"}, {"slots": 8}) != k
    assert plan_key({"top.il": il, "top.ys": "synth_ecp5 -abc9"}, {"slots": 8}) != k
    assert plan_key({"top.il": il, "top.ys": "synth_ecp5"}, {"slots": 9}) != k
    # a part's src lines are left out only where the part is RTLIL
    assert plan_key({"top.ys": il}) != plan_key({"top.ys": moved})


def test_the_tool_lists_current_and_stale_records(tmp_path, monkeypatch, capsys):
    """``python -m tools.records``: a record whose key its command gives now is current;
    one with another key, or none, is stale; the grid tool's list counts record by
    record."""
    key = _keys(ROOT, GRID)
    results = tmp_path / "results"
    results.mkdir()
    grid = dict(device="LFE5U-12F", slots=8, macs_per_np=1, coord_bits=8, dir_bits=8,
                target_mhz=75.0, router="router1")
    (results / "grid-ecp5.json").write_text(json.dumps([dict(grid, plan=key),
                                                        dict(grid, plan="0" * 16)]))
    (results / "b.json").write_text(json.dumps(dict(command=GRID)))
    (results / "notes.json").write_text(json.dumps({"no": "command"}))
    found = {e.name: e for e in records.current_keys(records.entries(str(results)))}
    assert set(found) == {"grid-ecp5.json[0]", "grid-ecp5.json[1]", "b.json"}
    assert found["grid-ecp5.json[0]"].current
    assert not found["grid-ecp5.json[1]"].current and not found["b.json"].current
    listed = records.entries
    monkeypatch.setattr(records, "entries", lambda: listed(str(results)))
    assert records.main([]) == 0
    out = capsys.readouterr().out
    assert "1 of 3 record(s) current" in out and "stale (no key)  b.json" in out


def test_a_rerun_writes_each_record_where_it_belongs():
    """The re-run's commands: the record's own path in the lane's tree, outputs in the
    lane's folder; the grid tool's list by a file of its own, merged afterwards."""
    build = records.Entry("default-build.json", {}, "python -m crema_hw.build --board ulx3s "
                          "--out /tmp/old --record docs/results/default-build.json")
    assert records.run_argv(build, "/w") == [
        "-m", "crema_hw.build", "--board", "ulx3s", "--out", "/w/default-build-build",
        "--record", "docs/results/default-build.json"]
    sim = records.Entry("sim-knot.json", {}, "python -m sim.frame k.toml --out=/tmp/a.png")
    assert records.run_argv(sim, "/w") == ["-m", "sim.frame", "k.toml", "--out",
                                           "/w/sim-knot.png", "--record",
                                           "docs/results/sim-knot.json"]
    grid = records.Entry("grid-ecp5.json[3]", {}, GRID)
    assert records.run_argv(grid, "/w")[-2:] == ["--out", "/w/grid-ecp5-3.json"]
    assert records.plan_argv(build.command) == ["-m", "crema_hw.build", "--board", "ulx3s",
                                                "--plan"]
