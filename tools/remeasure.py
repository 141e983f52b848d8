"""``python -m tools.remeasure``: re-measure the records that are stale, from a clean tree.

A record is written by the tool that measured it, never by hand, and it names the digest of
the netlist it measured. When the gateware, the flow or the tools change, every record at
the old digest is stale. This tool re-runs them:

* a **grid record** (``docs/results/grid-ecp5.json``) by the grid tool at the same
  configuration (device, slots, MACs, precisions, compare width, router, target clock);
* a **build record** (``docs/results/*.json`` written by ``crema_hw.build --record``) by
  the record's own ``command``, with the build folder moved into the lane. A build record
  is also stale when its command would now place with another nextpnr placer than the
  one it names (records without one were placed by nextpnr's default, heap);
* a **simulation record** (written by ``sim.frame --record``, ``kind`` "simulation") the
  same way, its picture moved into the lane, and a **synthesis record** (written by
  ``tools.unit_cost --record``, ``kind`` "synthesis"), its yosys folder moved there.

Jobs go to ``--lanes`` git worktrees of ``HEAD`` (one heavy job per core), the longest
first, each lane to the shortest queue (the estimate is the record's own synthesis and
place-and-route seconds). Each job writes into its lane; at the end the grid records are
folded in with ``tools.grid_ecp5 --merge`` and the build records copied over. A build's
log and its nextpnr timing report (``.tim``, the critical paths) stay in the work
folder. Nothing is committed: ``git diff docs/results`` shows what changed.

A job that ends without a record (a tool that stopped with an error, such as a yosys
assertion) leaves the old record as it was, stale, and the summary names it.
"""

import argparse
import dataclasses
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import threading
import time

from crema_hw.errors import CremaError, progress, run_cli
from crema_hw.flow import ROUTERS
from tools.bench.records import RESULTS, build_record_current, build_records

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GRID_RECORDS = os.path.join(RESULTS, "grid-ecp5.json")

#: nextpnr's time limit for a grid whose record was itself stopped before routing ended.
STOPPED_PNR_MINUTES = 20
#: Estimate for a job whose record gives no times.
UNKNOWN_MINUTES = 30


@dataclasses.dataclass
class Job:
    """One re-measurement.

    Members
    -------
    name : what it measures, for progress lines and ``--only``
    kind : ``"grid"`` or ``"build"``
    argv : the tool's arguments after ``python``; ``{out}`` and ``{build}`` stand for the
        lane's record file and build folder
    minutes : the estimate the lanes are balanced by
    record : the build record's path under ``docs/results`` (build jobs)
    """
    name: str
    kind: str
    argv: list
    minutes: float
    record: str = None


def grid_job(rec, pnr_minutes=None, router=None):
    """The grid tool's job that re-measures ``rec`` at its own configuration (``router``,
    if given, in place of the record's)."""
    variant = rec["device"].removeprefix("LFE5U-")
    argv = ["-m", "tools.grid_ecp5", "--variant", variant, "--slots", str(rec["slots"]),
            "--macs", str(rec["macs_per_np"]), "--coord-bits", str(rec["coord_bits"]),
            "--dir-bits", str(rec["dir_bits"]),
            "--router", router or rec.get("router") or "router2",
            "--target", f"{rec.get('target_mhz', 75.0):g}", "--out", "{out}"]
    cmp_ = rec.get("compare_bits", "exact")
    if cmp_ != "exact":
        argv += ["--compare-bits", str(cmp_)]
    stopped = rec.get("fits") is None and "pnr_progress" in rec
    if pnr_minutes is None and stopped:
        pnr_minutes = STOPPED_PNR_MINUTES
    if pnr_minutes is not None:
        argv += ["--pnr-minutes", f"{pnr_minutes:g}"]
    if "pnr_seconds" in rec:
        minutes = (rec["pnr_seconds"] + rec.get("synth_seconds", 0)) / 60
    elif pnr_minutes is not None:
        minutes = pnr_minutes + 5
    else:
        minutes = UNKNOWN_MINUTES
    name = (f"grid {rec['device']} {rec['slots']} slots {rec['macs_per_np']} MAC "
            f"{rec['coord_bits']}/{rec['dir_bits']} bits"
            + ("" if cmp_ == "exact" else f" compare {cmp_}"))
    return Job(name, "grid", argv, round(minutes, 1))


#: The tools whose records :func:`build_job` re-runs, and where each one's ``--out`` goes
#: in the lane: a build's folder, a simulation's picture, the unit synthesis's folder.
RECORDING_TOOLS = {"crema_hw.build": "{build}", "sim.frame": "{build}.png",
                   "tools.unit_cost": "{build}"}


def build_job(record, rec, ray_mhz=None):
    """The job that re-records ``record`` (a path under ``docs/results``) by the record's
    own command - a build (``crema_hw.build``), a whole-frame simulation (``sim.frame``)
    or a ray unit's synthesis (``tools.unit_cost``)
    - its output moved into the lane (a build at ``ray_mhz``, if given, in place of the
    command's own ray clock)."""
    words = shlex.split(rec.get("command", ""))
    tool = words[2] if words[:2] == ["python", "-m"] and len(words) > 2 else None
    if tool not in RECORDING_TOOLS:
        raise CremaError(f"{record}: its command is not a run of "
                         f"{', '.join(RECORDING_TOOLS)}: {rec.get('command')!r}")
    argv, skip = [], False
    for w in words[1:]:
        if skip:
            skip = False
            continue
        if w in ("--out", "--record", "--ids") or (
                ray_mhz is not None and w == "--ray-mhz" and tool == "crema_hw.build"):
            skip = True
            continue
        if w.startswith(("--out=", "--record=", "--ids=")):
            continue
        argv.append(w)
    if ray_mhz is not None and tool == "crema_hw.build":
        argv += ["--ray-mhz", f"{ray_mhz:g}"]
    argv += ["--out", RECORDING_TOOLS[tool], "--record", record]
    times = rec.get("times_s") or {}
    seconds = times.get("total") or sum(v for v in times.values() if isinstance(v, (int, float)))
    minutes = seconds / 60 or UNKNOWN_MINUTES
    return Job(f"build {os.path.basename(record)}", "build", argv, round(minutes, 1), record)


def plan(root=ROOT, *, everything=False, only=(), pnr_minutes=None, router=None,
         ray_mhz=None):
    """Jobs for the stale records under ``root`` (every record with ``everything``),
    narrowed to the names containing one of ``only``."""
    from crema_hw.provenance import netlist_digest
    from tools.grid_ecp5 import gateware_hash
    grid_now, design_now = gateware_hash(), netlist_digest()
    jobs = []
    grid_path = os.path.join(root, GRID_RECORDS)
    if os.path.exists(grid_path):
        with open(grid_path) as f:
            for rec in json.load(f):
                if everything or rec.get("gateware") != grid_now:
                    jobs.append(grid_job(rec, pnr_minutes, router))
    for path, rec in build_records(os.path.join(root, RESULTS)):
        if "command" in rec and (everything or not build_record_current(rec, design_now)):
            jobs.append(build_job(os.path.relpath(path, root), rec, ray_mhz))
    if only:
        jobs = [j for j in jobs if any(o in j.name for o in only)]
    return jobs


#: The grid tool's entry files, whose import closure its records' digest reads
#: (:func:`tools.grid_ecp5.gateware_hash`).
GRID_ENTRIES = ("tools/grid_ecp5.py", "crema_hw/meshes.py")


def _git(*args, root=ROOT):
    r = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True)
    if r.returncode != 0:
        raise CremaError(f"git {' '.join(args)}: {r.stderr.strip().splitlines()[-1]}")
    return r.stdout


def _run_in_tree(tree, code, who, what, stdin=None):
    """``code`` run by ``python -c`` in the checkout or exported tree ``tree``, its own
    packages first on the path; its standard output, or CremaError naming ``who`` and
    what failed (``what``)."""
    r = subprocess.run([sys.executable, "-c", code], cwd=tree, input=stdin,
                       capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=tree))
    if r.returncode != 0:
        raise CremaError(f"{who}: {what} "
                         f"({(r.stderr.strip().splitlines() or ['no output'])[-1]})")
    return r.stdout


def _own_digest(tree, who, module, call, what):
    """``module.call()`` of ``tree`` by its own code (checked to be the tree's module)."""
    code = f"import {module} as m; print(m.__file__); print(m.{call}())"
    where, digest = _run_in_tree(tree, code, who, what).split()
    if not os.path.realpath(where).startswith(os.path.realpath(tree) + os.sep):
        raise CremaError(f"{who}: its own code was not the one imported ({where})")
    return digest


def _tree_digest(tree, who):
    """The grid digest of the checkout or exported tree ``tree``, by its own code."""
    return _own_digest(tree, who, "tools.grid_ecp5", "gateware_hash",
                       "its grid digest could not be read")


def _exported_tree(full, root, tmp):
    """Commit ``full`` of the repository at ``root`` exported into ``tmp``; its path."""
    import tarfile
    archive = os.path.join(tmp, "tree.tar")
    with open(archive, "wb") as f:
        subprocess.run(["git", "archive", full], cwd=root, stdout=f, check=True)
    tree = os.path.join(tmp, "tree")
    with tarfile.open(archive) as t:
        t.extractall(tree, filter="data")
    return tree


#: Sources that decide how the grid tool runs yosys and nextpnr and what its records hold,
#: none of which the build plan shows: a carry across a change to one is refused.
CARRY_FIXED = ("crema_hw/flow.py", "tools/grid_ecp5.py")

#: Run in a tree by its own code: the build-plan digest of each grid configuration given
#: (a JSON object of key -> configuration on stdin), as :func:`tools.grid_ecp5.measure`
#: and :func:`crema_hw.flow.run_flow` prepare it, with the RTLIL's ``src`` attributes (the
#: source file paths and line numbers, which differ between trees and move when code
#: moves, and which the tools only carry into their reports) left out. Only names that commits measured with
#: already had are used, so an older tree runs it too.
_PLAN_SCRIPT = r"""
import hashlib, json, re, sys, tempfile
import tools.grid_ecp5 as g
from boards.ulx3s import platform_for
from crema_hw.flow import YOSYS_AFTER_READ
from crema_hw.widths import derive_widths
SRC = re.compile(r"^[ \t]*attribute \\src .*\n", re.M)
out = {}
for key, c in json.load(sys.stdin).items():
    with tempfile.TemporaryDirectory() as tmp:
        qs = g.bench_scene(c["slots"], c["coord_bits"], c["dir_bits"], tmp)
    harness = g.GridHarness(qs, derive_widths(qs), macs=c["macs"],
                            compare_bits=c["compare_bits"])
    plan = platform_for(c["variant"]).prepare(g.Top(harness, c["target"]), "top",
                                              script_after_read=YOSYS_AFTER_READ)
    h = hashlib.sha256()
    for name in sorted(plan.files):
        body = plan.files[name]
        if name.endswith(".il"):
            body = SRC.sub("", body)
        if isinstance(body, str):
            body = body.encode()
        h.update(name.encode() + b"\0" + body + b"\0")
    out[key] = h.hexdigest()
print(json.dumps(out))
"""


def plan_config(rec):
    """The configuration of grid record ``rec`` that its build plan depends on."""
    cmp_ = rec.get("compare_bits", "exact")
    return dict(variant=rec["device"].removeprefix("LFE5U-"), slots=rec["slots"],
                macs=rec["macs_per_np"], coord_bits=rec["coord_bits"],
                dir_bits=rec["dir_bits"], compare_bits=None if cmp_ == "exact" else cmp_,
                target=rec.get("target_mhz", 75.0))


def _plan_digests(tree, configs, who):
    """:data:`_PLAN_SCRIPT` run in ``tree`` on ``configs``: key -> build-plan digest."""
    out = _run_in_tree(tree, _PLAN_SCRIPT, who, "its grid build plans could not be made",
                       json.dumps(configs))
    return json.loads(out.strip().splitlines()[-1])


@dataclasses.dataclass
class Carry:
    """What :func:`carry_over` did: ``carried`` of ``records`` grid records moved from
    digest ``old`` to ``new``, ``by`` "sources" (none the grid tool imports changed) or
    "build plans" (some changed, and the records' build plans are identical), and
    ``unequal`` records at ``old`` left stale because their build plans differ."""
    carried: int
    records: int
    old: str
    new: str
    by: str
    unequal: int = 0


def carry_over(rev, root=ROOT, *, require_clean=True):
    """Carry the grid records made at commit ``rev`` over to the current digest, without
    rebuilding, where nothing they measured has changed since.

    The grid digest at ``rev`` is read by ``rev``'s own code (its tree exported to a
    temporary folder), the current one by the checkout's; the records bearing the first
    are the candidates. Both digests include the tools' versions, so a tool update is
    never carried. Then, by the sources of the grid tool's import closure
    (:func:`crema_hw.provenance.import_closure` at ``HEAD``):

    * none differs between ``rev`` and ``HEAD``: ``HEAD`` builds the same netlists, and
      every candidate is carried (``by`` "sources");
    * one of :data:`CARRY_FIXED` differs (how the tools run, what a record holds): refused
      in one line naming it;
    * others differ (the closure reaches code the grid does not use, or code moved): each
      candidate's build plan - the RTLIL, the yosys script, the constraints that nextpnr
      reads - is made by both trees' own code (:data:`_PLAN_SCRIPT`); a candidate whose
      plans are identical but for the RTLIL's ``src`` annotations is carried (``by``
      "build plans"), the others stay stale (``unequal``).

    A carried record gets the current digest and a ``carried`` entry naming ``rev``, the
    digest it had and how it was carried. An unclean checkout is refused. Returns a
    :class:`Carry`."""
    from crema_hw.errors import atomic_write
    from crema_hw.provenance import import_closure
    who = f"--carry-from {rev}"
    full = _carry_start(rev, root, require_clean)
    files = import_closure(GRID_ENTRIES, root=root)
    changed = _git("diff", "--name-only", full, "HEAD", "--", *files, root=root).split()
    fixed = [f for f in changed if f in CARRY_FIXED]
    if fixed:
        raise CremaError(f"{who}: the grid's flow changed since: " + ", ".join(fixed)
                         + " (re-measure instead)")
    path = os.path.join(root, GRID_RECORDS)
    with open(path) as f:
        records = json.load(f)
    with tempfile.TemporaryDirectory(prefix="crema-carry-") as tmp:
        tree = _exported_tree(full, root, tmp)
        old = _tree_digest(tree, who)
        new = _tree_digest(root, "HEAD")
        candidates = [i for i, rec in enumerate(records)
                      if rec.get("gateware") == old and old != new]
        by, same = "sources", set(candidates)
        if changed and candidates:
            by = "build plans"
            configs = {str(i): plan_config(records[i]) for i in candidates}
            progress(f"[carry] {len(configs)} grid build plan(s) at {rev} and at HEAD "
                     f"({', '.join(changed)} changed)")
            before = _plan_digests(tree, configs, who)
            after = _plan_digests(root, configs, "HEAD")
            same = {i for i in candidates if before[str(i)] == after[str(i)]}
    for i in sorted(same):
        records[i]["carried"] = {"from_gateware": old, "commit": full[:12], "by": by}
        records[i]["gateware"] = new
    if same:
        with atomic_write(path, "w") as f:
            json.dump(records, f, indent=1)
    return Carry(len(same), len(records), old, new, by, len(candidates) - len(same))


#: Run in a tree by its own code: for each build record's command given (a JSON object of
#: key -> command on stdin), the digest of what ``crema_hw.build`` would measure: the
#: build plan of its design (RTLIL without ``src`` attributes, the yosys script, the
#: constraints) and the design's report facts (``build_engine``'s, with the frame clocks
#: and tests a frame the record's modeled figures come from). The run of the flow itself
#: is left out (``build`` is replaced by a catcher), so nothing is synthesised.
_DESIGN_PLAN_SCRIPT = r"""
import hashlib, json, re, shlex, sys
from crema_hw import build as b
from crema_hw.flow import YOSYS_AFTER_READ
from boards.ulx3s import platform_for
SRC = re.compile(r"^[ \t]*attribute \\src .*\n", re.M)
out = {}
for key, command in json.load(sys.stdin).items():
    argv = shlex.split(command)[3:]
    for flag in ("--record", "--out"):
        if flag in argv:
            i = argv.index(flag)
            del argv[i:i + 2]
    caught = []
    b.build = caught.append
    b.main(argv)
    args = caught[0]
    args.macs = 1 if args.macs is None else args.macs
    top, facts = b.build_engine(args)
    plan = platform_for(args.variant).prepare(top, "top", script_after_read=YOSYS_AFTER_READ)
    h = hashlib.sha256()
    for name in sorted(plan.files):
        body = plan.files[name]
        if name.endswith(".il"):
            body = SRC.sub("", body)
        if isinstance(body, str):
            body = body.encode()
        h.update(name.encode() + b"\0" + body + b"\0")
    h.update(json.dumps(facts, sort_keys=True, default=str).encode())
    out[key] = h.hexdigest()
print(json.dumps(out))
"""

#: Sources that decide how a build runs the flow and what its record holds beyond its
#: design's plan and facts: a design carry across a change to one is refused.
DESIGN_CARRY_FIXED = ("crema_hw/flow.py",)


def _design_digest(tree, who):
    """The whole-design digest (:func:`crema_hw.provenance.netlist_digest`) of ``tree``, by
    its own code."""
    return _own_digest(tree, who, "crema_hw.provenance", "netlist_digest",
                       "its design digest could not be read")


def _design_plans(tree, commands, who):
    """:data:`_DESIGN_PLAN_SCRIPT` run in ``tree`` on ``commands``: key -> digest."""
    out = _run_in_tree(tree, _DESIGN_PLAN_SCRIPT, who, "its design build plans could not be made",
                       json.dumps(commands))
    return json.loads(out.strip().splitlines()[-1])


def _carry_start(rev, root, require_clean):
    """The full commit of ``rev`` for a carry; refused in one line on an unclean checkout
    (with ``require_clean``) or an unknown commit."""
    who = f"--carry-from {rev}"
    if require_clean and _git("status", "--porcelain", "--untracked-files=no",
                              root=root).strip():
        raise CremaError(f"{who} needs a clean git checkout (commit first)")
    r = subprocess.run(["git", "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
                       cwd=root, capture_output=True, text=True)
    if r.returncode != 0:
        raise CremaError(f"{who}: no such commit")
    return r.stdout.strip()


def carry_designs(rev, root=ROOT, *, require_clean=True):
    """Carry the build records (``crema_hw.build --record``) made at commit ``rev``'s
    whole-design digest over to the current one, without rebuilding, where what they
    measured is unchanged: each record's command makes the same build plan (RTLIL but
    for its ``src`` annotations, yosys script, constraints) and the same design facts (the
    frame clocks, tests a frame and the rest its modeled figures come from) by ``rev``'s
    own code and by the checkout's. An edit to :data:`DESIGN_CARRY_FIXED` is refused in
    one line; simulation and synthesis records are never carried (re-measure them). A
    carried record gets the current digest and a ``carried`` entry naming ``rev``, the
    digest it had and ``by`` "build plans". Returns a :class:`Carry`."""
    from crema_hw.errors import atomic_write
    who = f"--carry-from {rev}"
    full = _carry_start(rev, root, require_clean)
    changed = _git("diff", "--name-only", full, "HEAD", "--", *DESIGN_CARRY_FIXED,
                   root=root).split()
    if changed:
        raise CremaError(f"{who}: the build's flow changed since: " + ", ".join(changed)
                         + " (re-measure instead)")
    with tempfile.TemporaryDirectory(prefix="crema-carry-") as tmp:
        tree = _exported_tree(full, root, tmp)
        old = _design_digest(tree, who)
        new = _design_digest(root, "HEAD")
        records = [(path, rec) for path, rec in build_records(os.path.join(root, RESULTS))
                   if rec.get("netlist") == old and old != new and "crema_hw.build"
                   in rec.get("command", "") and rec.get("kind") is None]
        same = []
        if records:
            commands = {os.path.basename(p): rec["command"] for p, rec in records}
            progress(f"[carry] {len(commands)} design build plan(s) at {rev} and at HEAD")
            before = _design_plans(tree, commands, who)
            after = _design_plans(root, commands, "HEAD")
            same = [(p, rec) for p, rec in records
                    if before[os.path.basename(p)] == after[os.path.basename(p)]]
    for path, rec in same:
        rec = dict(rec, netlist=new, carried={"from_netlist": old, "commit": full[:12],
                                              "by": "build plans"})
        with atomic_write(path, "w") as f:
            json.dump(rec, f, indent=2)
    return Carry(len(same), len(records), old, new, "build plans", len(records) - len(same))


def lanes(jobs, n):
    """``jobs`` in ``n`` queues: the longest first, each to the shortest queue."""
    queues = [[] for _ in range(max(1, n))]
    for job in sorted(jobs, key=lambda j: -j.minutes):
        min(queues, key=lambda q: sum(j.minutes for j in q)).append(job)
    return [q for q in queues if q]


def _run_lane(k, queue, tree, work, results, log_dir, head):
    for i, job in enumerate(queue):
        out = os.path.join(work, f"lane{k}-job{i}.json")
        build = os.path.join(work, f"lane{k}-build{i}")
        argv = [a.replace("{out}", out).replace("{build}", build) for a in job.argv]
        log = os.path.join(log_dir, f"lane{k}-job{i}.log")
        progress(f"[remeasure] lane {k}, {i + 1}/{len(queue)}: {job.name} "
                 f"(about {job.minutes:.0f} min; log {log})")
        t0 = time.monotonic()
        with open(log, "w") as f:
            r = subprocess.run([sys.executable, *argv], cwd=tree, stdout=f,
                               stderr=subprocess.STDOUT)
        minutes = (time.monotonic() - t0) / 60
        if job.kind == "grid":
            made = os.path.exists(out)
        else:       # the lane's copy of the old record until the build writes its own
            with open(os.path.join(tree, job.record)) as f:
                made = json.load(f).get("commit") == head
            # the record out of the lane, and the lane's tree clean again: the next build
            # records only from a clean checkout
            shutil.copyfile(os.path.join(tree, job.record), out)
            subprocess.run(["git", "checkout", "-q", "--", RESULTS], cwd=tree,
                           capture_output=True)
            subprocess.run(["git", "clean", "-qfd", "--", RESULTS], cwd=tree,
                           capture_output=True)
        results.append((job, out, made, r.returncode, minutes, log))
        progress(f"[remeasure] lane {k}: {job.name}: "
                 f"{'recorded' if made else 'no record'} (exit {r.returncode}) in "
                 f"{minutes:.0f} min")
        # nextpnr's timing report (the critical paths) beside the log; the rest goes
        tim = os.path.join(build, "work", "top.tim")
        if os.path.exists(tim):
            shutil.copyfile(tim, os.path.join(log_dir, f"lane{k}-job{i}.tim"))
        shutil.rmtree(build, ignore_errors=True)


def run(queues, root=ROOT, keep=False, log_dir=None):
    """Run each queue of jobs (:func:`lanes`) in its own worktree of HEAD; fold the
    records into ``root``."""
    from crema_hw.provenance import clean_commit
    c = clean_commit("tools.remeasure")
    work = tempfile.mkdtemp(prefix="remeasure-")
    log_dir = log_dir or work
    os.makedirs(log_dir, exist_ok=True)
    trees, threads, results = [], [], []
    try:
        for k, queue in enumerate(queues):
            tree = os.path.join(work, f"lane{k}")
            subprocess.run(["git", "worktree", "add", "--detach", "-q", tree, "HEAD"],
                           cwd=root, check=True, capture_output=True)
            trees.append(tree)
            t = threading.Thread(target=_run_lane, args=(k, queue, tree, work, results,
                                                         log_dir, c), daemon=True)
            t.start()
            threads.append(t)
        for t in threads:
            t.join()
    finally:
        grid_files = [path for job, path, made, *_ in results if job.kind == "grid" and made]
        if grid_files:
            from tools.grid_ecp5 import main as grid_main
            grid_main(["--merge", *grid_files, "--out", os.path.join(root, GRID_RECORDS)])
        for job, path, made, *_ in results:
            if job.kind == "build" and made:
                shutil.copyfile(path, os.path.join(root, job.record))
        if not keep:
            for tree in trees:
                subprocess.run(["git", "worktree", "remove", "--force", tree], cwd=root,
                               capture_output=True)
    return results


def main(argv=None):
    p = argparse.ArgumentParser(
        prog="python -m tools.remeasure",
        description="Re-measure the records at a stale netlist digest (or all of them) "
                    "from a clean checkout, in parallel git worktrees, and fold the new "
                    "records into docs/results.")
    p.add_argument("--all", action="store_true", help="every record, stale or not")
    p.add_argument("--only", nargs="+", default=(), metavar="TEXT",
                   help="only the jobs whose name contains one of these (see --dry-run)")
    p.add_argument("--lanes", type=int, default=2,
                   help="jobs at once, each in its own worktree (default 2: one per core)")
    p.add_argument("--pnr-minutes", type=float, default=None,
                   help="stop every grid's place and route after this long (default: none, "
                        f"or {STOPPED_PNR_MINUTES} for a grid whose record was stopped)")
    p.add_argument("--router", choices=ROUTERS, default=None,
                   help="route every grid with this router (default: each record's own)")
    p.add_argument("--ray-mhz", type=float, default=None,
                   help="build the build records' designs at this ray clock (the target "
                        "nextpnr times them against; the new records' commands name it) "
                        "in place of each command's own")
    p.add_argument("--carry-from", metavar="REV",
                   help="instead of measuring: give the grid records made at commit REV "
                        "the current digest, where no source the grid tool reaches by its "
                        "imports has changed since REV, or the records' build plans are "
                        "identical at REV and now; and the build records at REV's "
                        "whole-design digest, where their commands' build plans and "
                        "design facts are identical")
    p.add_argument("--dry-run", action="store_true", help="print the plan and stop")
    p.add_argument("--keep", action="store_true", help="keep the lanes' worktrees")
    args = p.parse_args(argv)
    if args.lanes < 1:
        raise CremaError(f"--lanes must be 1 or more, not {args.lanes}")
    if args.pnr_minutes is not None and not args.pnr_minutes > 0:
        raise CremaError(f"--pnr-minutes must be positive, not {args.pnr_minutes}")
    if args.ray_mhz is not None:
        from crema_hw.build import check_ray_mhz
        check_ray_mhz(args.ray_mhz)
    if args.carry_from is not None:
        _carry_start(args.carry_from, ROOT, True)       # clean, before either writes
        c = carry_over(args.carry_from, require_clean=False)
        why = ("the sources the grid tool imports are unchanged since" if c.by == "sources"
               else "their build plans are identical")
        print(f"{c.carried} of {c.records} grid records carried from {c.old} (at "
              f"{args.carry_from}) to {c.new}: {why}")
        if c.unequal:
            print(f"  {c.unequal} record(s) at {c.old} left stale: their build plans differ")
        d = carry_designs(args.carry_from, require_clean=False)
        print(f"{d.carried} of {d.records} build records carried from {d.old} to {d.new}: "
              f"their build plans and design facts are identical")
        if d.unequal:
            print(f"  {d.unequal} build record(s) left stale: their plans or facts differ")
        return 0
    jobs = plan(everything=args.all, only=args.only, pnr_minutes=args.pnr_minutes,
                router=args.router, ray_mhz=args.ray_mhz)
    if not jobs:
        print("nothing to re-measure: every record is at the current digest")
        return 0
    queues = lanes(jobs, args.lanes)
    for k, queue in enumerate(queues):
        total = sum(j.minutes for j in queue)
        print(f"lane {k}: {len(queue)} job(s), about {total:.0f} min")
        for j in queue:
            print(f"  {j.minutes:6.1f} min  {j.name}:  python "
                  + " ".join(shlex.quote(a) for a in j.argv))
    if args.dry_run:
        return 0
    results = run(queues)
    missing = [(job, code, log) for job, _, made, code, _, log in results if not made]
    print(f"{len(results) - len(missing)} of {len(jobs)} record(s) re-measured "
          f"(git diff {RESULTS} shows them)")
    for job, code, log in missing:
        print(f"  no record: {job.name} (exit {code}; {log}); its old record stays stale")
    return 1 if missing else 0


if __name__ == "__main__":
    run_cli(main)
