"""The re-measurement planner: one job per stale record, at that record's configuration,
balanced over the lanes; it runs only from a clean checkout."""

import json
import os
import shutil
import subprocess
import sys

import pytest

from crema_hw.errors import CremaError
from tools import remeasure


def _grid(**kw):
    rec = dict(engine="grid", device="LFE5U-85F", slots=14, macs_per_np=1, coord_bits=10,
               dir_bits=10, compare_bits="exact", target_mhz=75.0, router="router2",
               gateware="000000000000", fits=True, fmax_mhz=80.0, pnr_seconds=300.0,
               synth_seconds=60.0)
    rec.update(kw)
    return rec


def test_grid_job_repeats_the_records_configuration():
    job = remeasure.grid_job(_grid(device="LFE5U-25F", compare_bits=16, router="router1"))
    a = job.argv
    assert a[:2] == ["-m", "tools.grid_ecp5"]
    for flag, value in (("--variant", "25F"), ("--slots", "14"), ("--macs", "1"),
                        ("--coord-bits", "10"), ("--dir-bits", "10"), ("--router", "router1"),
                        ("--compare-bits", "16"), ("--target", "75"), ("--out", "{out}")):
        assert a[a.index(flag) + 1] == value, flag
    assert "--pnr-minutes" not in a and job.minutes == 6.0
    exact = remeasure.grid_job(_grid()).argv
    assert "--compare-bits" not in exact
    other = remeasure.grid_job(_grid(), router="router1").argv
    assert other[other.index("--router") + 1] == "router1"


def test_a_stopped_grid_is_stopped_again():
    """A record whose place and route was stopped is re-run with a time limit."""
    rec = _grid(fits=None, fmax_mhz=None, pnr_progress={"stage": "routing"})
    del rec["pnr_seconds"]
    job = remeasure.grid_job(rec)
    assert job.argv[job.argv.index("--pnr-minutes") + 1] == str(remeasure.STOPPED_PNR_MINUTES)
    assert job.minutes == remeasure.STOPPED_PNR_MINUTES + 5
    limited = remeasure.grid_job(_grid(), pnr_minutes=7)
    assert limited.argv[limited.argv.index("--pnr-minutes") + 1] == "7"


def test_build_job_runs_the_records_command_in_the_lane():
    rec = dict(command="python -m crema_hw.build --board ulx3s --scene s.toml --seed 2 "
                       "--out /tmp/old --record docs/results/x.json",
               times_s={"synth": 120.0, "pnr": 600.0})
    job = remeasure.build_job("docs/results/x.json", rec)
    assert job.argv == ["-m", "crema_hw.build", "--board", "ulx3s", "--scene", "s.toml",
                        "--seed", "2", "--out", "{build}", "--record", "docs/results/x.json"]
    assert job.minutes == 12.0 and job.record == "docs/results/x.json"
    with pytest.raises(CremaError, match="not a run of crema_hw.build, sim.frame, tools.unit_cost"):
        remeasure.build_job("docs/results/y.json", dict(command="rm -rf /"))


def test_build_job_reruns_a_simulation_record_into_the_lane():
    """A whole-frame simulation's record (``sim.frame --record``) is re-run by its own
    command, its picture and ids moved into the lane; its estimate is its total time."""
    rec = dict(kind="simulation", command="python -m sim.frame crema_hw/scenes/knot.toml "
               "--out /tmp/k.png --ids=/tmp/k.npz --record docs/results/sim.json",
               times_s={"design": 20.0, "ray_tracer_compile": 60.0, "total": 300.0})
    job = remeasure.build_job("docs/results/sim.json", rec, ray_mhz=60.0)
    assert job.argv == ["-m", "sim.frame", "crema_hw/scenes/knot.toml", "--out",
                        "{build}.png", "--record", "docs/results/sim.json"]
    assert job.minutes == 5.0 and job.kind == "build"


def test_build_job_reruns_a_unit_synthesis_record_into_the_lane():
    """A ray unit's synthesis record (``tools.unit_cost --record``) is re-run by its own
    command, its yosys folder in the lane; no ray clock applies to it."""
    rec = dict(kind="synthesis", command="python -m tools.unit_cost crema_hw/scenes/knot.toml "
               "--out=/tmp/u --record docs/results/unit-cost.json", times_s={"total": 30.0})
    job = remeasure.build_job("docs/results/unit-cost.json", rec, ray_mhz=60.0)
    assert job.argv == ["-m", "tools.unit_cost", "crema_hw/scenes/knot.toml", "--out",
                        "{build}", "--record", "docs/results/unit-cost.json"]
    assert job.minutes == 0.5 and job.kind == "build"


def test_build_job_at_another_ray_clock_replaces_the_commands_own():
    rec = dict(command="python -m crema_hw.build --scene s.toml --ray-mhz 50 "
                       "--out /tmp/old --record docs/results/x.json")
    job = remeasure.build_job("docs/results/x.json", rec, ray_mhz=75.0)
    assert job.argv == ["-m", "crema_hw.build", "--scene", "s.toml", "--ray-mhz", "75",
                        "--out", "{build}", "--record", "docs/results/x.json"]
    # without the option the command's own clock stays
    assert "50" in remeasure.build_job("docs/results/x.json", rec).argv


def test_lanes_take_the_longest_first_into_the_shortest_queue():
    jobs = [remeasure.Job(str(m), "grid", [], m) for m in (5, 60, 10, 30, 25, 5)]
    q = remeasure.lanes(jobs, 2)
    assert [[j.minutes for j in lane] for lane in q] == [[60, 5, 5], [30, 25, 10]]
    assert len(remeasure.lanes(jobs[:1], 4)) == 1       # no empty lanes


def test_plan_takes_only_the_stale_records(tmp_path):
    from crema_hw.provenance import netlist_digest
    from tools.grid_ecp5 import gateware_hash
    results = tmp_path / "docs" / "results"
    results.mkdir(parents=True)
    grid = [_grid(slots=8, gateware=gateware_hash()), _grid(slots=16)]
    (results / "grid-ecp5.json").write_text(json.dumps(grid))
    cmd = "python -m crema_hw.build --board ulx3s --record docs/results/{}.json"
    static = {"router": "router1", "placer": "static", "seed": 1}
    (results / "now.json").write_text(json.dumps(dict(netlist=netlist_digest(),
                                                      command=cmd.format("now"),
                                                      nextpnr=static)))
    (results / "old.json").write_text(json.dumps(dict(netlist="000000000000",
                                                      command=cmd.format("old"),
                                                      nextpnr=static)))
    # at today's netlist, but placed by heap (named, or before records named a placer)
    # while its command now places with the default, static: stale
    (results / "heap.json").write_text(json.dumps(dict(netlist=netlist_digest(),
                                                       command=cmd.format("heap"))))
    # heap asked for by the command itself: current
    (results / "heapcmd.json").write_text(json.dumps(dict(
        netlist=netlist_digest(), command=cmd.format("heapcmd") + " --placer heap",
        nextpnr=dict(static, placer="heap"))))
    (results / "table.json").write_text("[1, 2]")       # not a record: left alone
    # simulation records place nothing: stale by their netlist only
    sim = "python -m sim.frame --record docs/results/{}.json"
    (results / "simnow.json").write_text(json.dumps(dict(
        kind="simulation", netlist=netlist_digest(), command=sim.format("simnow"))))
    (results / "simold.json").write_text(json.dumps(dict(
        kind="simulation", netlist="000000000000", command=sim.format("simold"))))
    # nor do synthesis records
    syn = "python -m tools.unit_cost --record docs/results/{}.json"
    (results / "unitnow.json").write_text(json.dumps(dict(
        kind="synthesis", netlist=netlist_digest(), command=syn.format("unitnow"))))
    (results / "unitold.json").write_text(json.dumps(dict(
        kind="synthesis", netlist="000000000000", command=syn.format("unitold"))))
    names = [j.name for j in remeasure.plan(str(tmp_path))]
    assert names == ["grid LFE5U-85F 16 slots 1 MAC 10/10 bits", "build heap.json",
                     "build old.json", "build simold.json", "build unitold.json"]
    assert len(remeasure.plan(str(tmp_path), everything=True)) == 10
    assert [j.name for j in remeasure.plan(str(tmp_path), only=["build"])] == \
        ["build heap.json", "build old.json", "build simold.json", "build unitold.json"]


def test_every_build_of_a_lane_records_from_a_clean_tree(tmp_path):
    """Two build jobs in one lane: the first writes its record into the lane's tree; the
    lane takes it out and cleans the tree, so the second, which records only from a clean
    tree (as ``crema_hw.build --record`` does), records too."""
    import subprocess
    import sys
    tree = tmp_path / "tree"
    (tree / "docs" / "results").mkdir(parents=True)
    for name in ("a.json", "b.json"):
        (tree / "docs" / "results" / name).write_text('{"commit": "old"}')

    def git(*args):
        return subprocess.run(["git", *args], cwd=tree, check=True, capture_output=True,
                              text=True).stdout.strip()
    git("init", "-q")
    git("-c", "user.name=t", "-c", "user.email=t@t", "add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "records")
    head = git("rev-parse", "--short=12", "HEAD")
    writer = ("import json, subprocess, sys\n"
              "if subprocess.run(['git', 'status', '--porcelain'], capture_output=True,"
              " text=True).stdout.strip(): sys.exit(2)\n"
              f"json.dump({{'commit': '{head}'}}, open(sys.argv[1], 'w'))\n")
    jobs = [remeasure.Job(f"build {n}", "build", ["-c", writer, f"docs/results/{n}"], 1.0,
                          f"docs/results/{n}") for n in ("a.json", "b.json")]
    results = []
    remeasure._run_lane(0, jobs, str(tree), str(tmp_path), results, str(tmp_path), head)
    assert [(made, code) for _, _, made, code, *_ in results] == [(True, 0), (True, 0)]
    assert git("status", "--porcelain") == ""
    for _, path, *_ in results:
        assert json.loads(open(path).read())["commit"] == head


def test_run_refuses_a_dirty_checkout(monkeypatch):
    import crema_hw.provenance
    monkeypatch.setattr(crema_hw.provenance, "commit", lambda: "0123456789ab+dirty")
    with pytest.raises(CremaError, match="clean git checkout"):
        remeasure.run([])


def test_cli_dry_run_prints_the_plan_and_bad_lanes_are_one_line():
    r = subprocess.run([sys.executable, "-m", "tools.remeasure", "--dry-run"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "lane 0:" in r.stdout or "nothing to re-measure" in r.stdout
    r = subprocess.run([sys.executable, "-m", "tools.remeasure", "--lanes", "0"],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "--lanes" in r.stderr
    r = subprocess.run([sys.executable, "-m", "tools.remeasure", "--ray-mhz", "500",
                        "--dry-run"], capture_output=True, text=True)
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "--ray-mhz" in r.stderr


def _git(cwd, *args):
    subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=cwd,
                   check=True, capture_output=True)


def _project_copy(tmp_path):
    """This project's tracked code (crema_hw, boards, tools) copied to a new folder; its path."""
    repo = tmp_path / "repo"
    tracked = subprocess.run(["git", "ls-files", "crema_hw", "boards", "tools"],
                             cwd=remeasure.ROOT, capture_output=True, text=True,
                             check=True).stdout.split()
    for rel in tracked:
        (repo / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(os.path.join(remeasure.ROOT, rel), repo / rel)
    return repo


def _printed_in(repo, code):
    """What ``code`` prints when run by the copy's own packages."""
    return subprocess.run([sys.executable, "-c", code], cwd=repo, check=True,
                          capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(repo))).stdout.strip()


@pytest.mark.slow
def test_carry_over_keeps_grid_records_only_while_the_grid_builds_the_same(tmp_path):
    """A copy of this project in a fresh repository. An edit to the streaming engine
    (outside the grid tool's import closure) leaves the grid digest as it was. A new
    definition of the digest (bookkeeping) changes it: the records at the first commit's
    digest are carried to the new one by their sources, the others left. An edit to the
    grid that moves its code but builds the same (a line added on top) is carried by the
    build plans; one that changes the grid's netlist (a register renamed) leaves the
    record stale; one to the flow is refused, and so is an unclean checkout."""
    repo = _project_copy(tmp_path)
    (repo / remeasure.GRID_RECORDS).parent.mkdir(parents=True)
    digest = lambda: _printed_in(repo, "import tools.grid_ecp5 as g; "
                                       "print(g.gateware_hash())")
    records = lambda: json.loads((repo / remeasure.GRID_RECORDS).read_text())
    first = digest()
    grid = [_grid(slots=4, coord_bits=8, dir_bits=8, gateware=first), _grid(slots=16)]
    (repo / remeasure.GRID_RECORDS).write_text(json.dumps(grid))
    _git(repo, "init", "-q")
    _git(repo, "add", "-A")
    _git(repo, "commit", "-q", "-m", "one")
    stream = repo / "crema_hw" / "gateware" / "stream.py"
    stream.write_text(stream.read_text() + "\n# an edit the grid never reaches\n")
    assert digest() == first
    prov = repo / "crema_hw" / "provenance.py"
    text = prov.read_text()
    assert text.count("h.hexdigest()[:12]") == 1
    prov.write_text(text.replace("h.hexdigest()[:12]", "h.hexdigest()[1:13]"))
    _git(repo, "commit", "-q", "-am", "two")
    c = remeasure.carry_over("HEAD~1", root=str(repo))
    assert (c.carried, c.records, c.old, c.by, c.unequal) == (1, 2, first, "sources", 0)
    assert c.new == digest() != first
    carried = records()
    assert carried[0]["gateware"] == c.new and carried[0]["carried"]["from_gateware"] == first
    assert carried[0]["carried"]["by"] == "sources" and carried[1] == grid[1]
    _git(repo, "commit", "-q", "-am", "three: the records carried")
    grid_src = repo / "crema_hw" / "gateware" / "grid.py"
    grid_src.write_text("# a line on top: every line of the grid moves\n"
                        + grid_src.read_text())
    _git(repo, "commit", "-q", "-am", "four")
    second = digest()
    c = remeasure.carry_over("HEAD~1", root=str(repo))
    assert (c.carried, c.by, c.unequal, c.new) == (1, "build plans", 0, second)
    assert records()[0]["gateware"] == second and records()[0]["carried"]["by"] == "build plans"
    _git(repo, "commit", "-q", "-am", "five: carried by the build plans")
    text = grid_src.read_text()
    assert text.count('name="bcast"') == 1
    grid_src.write_text(text.replace('name="bcast"', 'name="broadcast"'))
    _git(repo, "commit", "-q", "-am", "six: the grid's netlist changes")
    before = (repo / remeasure.GRID_RECORDS).read_text()
    c = remeasure.carry_over("HEAD~1", root=str(repo))
    assert (c.carried, c.unequal) == (0, 1)
    assert (repo / remeasure.GRID_RECORDS).read_text() == before
    flow = repo / "crema_hw" / "flow.py"
    flow.write_text(flow.read_text() + "\n# an edit to the flow\n")
    _git(repo, "commit", "-q", "-am", "seven")
    with pytest.raises(CremaError, match="grid's flow changed since: crema_hw/flow.py"):
        remeasure.carry_over("HEAD~1", root=str(repo))
    assert (repo / remeasure.GRID_RECORDS).read_text() == before
    stream.write_text(stream.read_text() + "\n# uncommitted\n")
    with pytest.raises(CremaError, match="clean git checkout"):
        remeasure.carry_over("HEAD~1", root=str(repo))
    assert (repo / remeasure.GRID_RECORDS).read_text() == before
    stream.write_text(stream.read_text() + "\n# uncommitted\n")
    with pytest.raises(CremaError, match="clean git checkout"):
        remeasure.carry_over("HEAD~1", root=str(repo))


@pytest.mark.slow
def test_carry_designs_keeps_build_records_only_while_their_build_plans_stay(tmp_path):
    """A copy of this project in a fresh repository, with a build record of the torus on
    two ray units at its whole-design digest. A comment added to the streaming engine
    changes the digest but not the build: the record is carried, naming the commit and
    the digest it had. A delay line renamed changes the netlist: the record stays where it
    was. An edit to the flow is refused in one line, and so is an unclean checkout."""
    repo = _project_copy(tmp_path)
    digest = lambda: _printed_in(repo, "from crema_hw.provenance import netlist_digest; "
                                       "print(netlist_digest())")
    path = repo / remeasure.RESULTS / "torus-u2.json"
    path.parent.mkdir(parents=True)
    first = digest()
    record = {"engine": "stream", "units": 2, "netlist": first, "fmax_mhz": 90.0,
              "command": "python -m crema_hw.build --board ulx3s --scene "
                         "crema_hw/scenes/torus.toml --units 2 --record "
                         "docs/results/torus-u2.json"}
    path.write_text(json.dumps(record))
    _git(repo, "init", "-q")
    _git(repo, "add", "-A")
    _git(repo, "commit", "-q", "-m", "one")
    stream = repo / "crema_hw" / "gateware" / "stream.py"
    stream.write_text("# a line on top: the digest changes, the build does not\n"
                      + stream.read_text())
    _git(repo, "commit", "-q", "-am", "two")
    second = digest()
    assert second != first
    c = remeasure.carry_designs("HEAD~1", root=str(repo))
    assert (c.carried, c.records, c.old, c.new, c.by, c.unequal) == (
        1, 1, first, second, "build plans", 0)
    carried = json.loads(path.read_text())
    assert carried["netlist"] == second and carried["fmax_mhz"] == 90.0
    assert carried["carried"]["from_netlist"] == first
    assert carried["carried"]["by"] == "build plans"
    _git(repo, "commit", "-q", "-am", "three: carried")
    text = stream.read_text()
    assert text.count('name="meta_req"') == 1
    stream.write_text(text.replace('name="meta_req"', 'name="meta_request"'))
    _git(repo, "commit", "-q", "-am", "four: the engine's netlist changes")
    before = path.read_text()
    c = remeasure.carry_designs("HEAD~1", root=str(repo))
    assert (c.carried, c.records, c.unequal) == (0, 1, 1)
    assert path.read_text() == before
    flow = repo / "crema_hw" / "flow.py"
    flow.write_text(flow.read_text() + "\n# an edit to the flow\n")
    _git(repo, "commit", "-q", "-am", "five")
    with pytest.raises(CremaError, match="build's flow changed since: crema_hw/flow.py"):
        remeasure.carry_designs("HEAD~1", root=str(repo))
    stream.write_text(stream.read_text() + "\n# uncommitted\n")
    with pytest.raises(CremaError, match="clean git checkout"):
        remeasure.carry_designs("HEAD~1", root=str(repo))
    assert path.read_text() == before
