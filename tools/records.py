"""``python -m tools.records``: which records are current, and re-running the stale ones.

Every record under ``docs/results`` names the ``command`` that measured it and the
``plan`` key of what the tools were given (:mod:`crema_hw.plan`). A record is **current**
when its command, elaborated at the checkout with ``--plan`` (no synthesis, no
simulation), gives the key it holds; otherwise it is **stale** (a record without a key is
stale too). ``python -m tools.records`` lists them all; ``--run`` re-runs the stale ones
(``--only TEXT`` picks some) from a clean checkout, ``--jobs`` at once, each in a git
worktree of ``HEAD``, and copies the new records into ``docs/results`` (the grid tool's
into its list with ``--merge``). Nothing is committed: ``git diff docs/results`` shows
what changed.
"""

import argparse
import dataclasses
import glob
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor

from crema_hw.errors import CremaError, progress, run_cli
from crema_hw.plan import clean_commit
from tools.grid_ecp5 import main as grid_main
from tools.grid_ecp5 import single_command

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join("docs", "results")
GRID_FILE = "grid-ecp5.json"

#: Options of a recorded command that name where its outputs went, with a value each:
#: dropped to elaborate the command, replaced to re-run it.
OUTPUT_OPTIONS = ("--record", "--out")


@dataclasses.dataclass
class Entry:
    """One record.

    Members
    -------
    name : the record's file under ``docs/results`` (a grid record: ``grid-ecp5.json[i]``)
    record : the record itself
    command : the command that measures it (``python -m TOOL ...``)
    key : the key it holds (None: none)
    current_key : its command's key at the checkout (:func:`current_keys`)
    """
    name: str
    record: dict
    command: str
    key: str = None
    current_key: str = None

    @property
    def current(self):
        return self.key is not None and self.key == self.current_key

    @property
    def minutes(self):
        """What its last measurement took, for the order of a re-run (longest first)."""
        t = self.record.get("times_s") or {}
        s = t.get("total") or sum(v for v in t.values() if isinstance(v, (int, float)))
        s = s or (self.record.get("pnr_seconds") or 0) + (self.record.get("synth_seconds") or 0)
        return s / 60


def entries(results=None):
    """Every record under ``results`` (default ``docs/results``) that names a command or
    is the grid tool's, by file name; files that are not records are left out."""
    results = results or os.path.join(ROOT, RESULTS)
    out = []
    for path in sorted(glob.glob(os.path.join(results, "*.json"))):
        name = os.path.basename(path)
        with open(path) as f:
            try:
                rec = json.load(f)
            except ValueError:
                continue
        if isinstance(rec, list) and name == GRID_FILE:
            for i, r in enumerate(rec):
                out.append(Entry(f"{name}[{i}]", r, r.get("command") or single_command(r),
                                 r.get("plan")))
        elif isinstance(rec, dict) and rec.get("command"):
            out.append(Entry(name, rec, rec["command"], rec.get("plan")))
    return out


def without_outputs(words):
    """``words`` (a command's arguments) without :data:`OUTPUT_OPTIONS` and their values."""
    out, skip = [], False
    for w in words:
        if skip:
            skip = False
            continue
        if w in OUTPUT_OPTIONS:
            skip = True
            continue
        if w.split("=", 1)[0] in OUTPUT_OPTIONS:
            continue
        out.append(w)
    return out


def plan_argv(command):
    """The arguments (after ``python``) that print ``command``'s key."""
    words = shlex.split(command)
    if words[:2] != ["python", "-m"]:
        raise CremaError(f"not a recorded command: {command!r}")
    return without_outputs(words[1:]) + ["--plan"]


def key_of(command, cwd=ROOT):
    """The key ``command`` gives at ``cwd`` (its tool run with ``--plan``); None when the
    tool refuses it (the command no longer exists as recorded)."""
    r = subprocess.run([sys.executable, *plan_argv(command)], cwd=cwd, capture_output=True,
                       text=True)
    lines = r.stdout.split()
    return lines[-1] if r.returncode == 0 and lines else None


def current_keys(items, jobs=2, cwd=ROOT):
    """Each entry's :attr:`Entry.current_key`, ``jobs`` commands at once (a command shared
    by several entries is elaborated once)."""
    commands = sorted({e.command for e in items})
    done = []

    def one(c):
        k = key_of(c, cwd)
        done.append(c)
        progress(f"[records] {len(done)}/{len(commands)} elaborated")
        return c, k
    with ThreadPoolExecutor(max(1, jobs)) as pool:
        keys = dict(pool.map(one, commands))
    for e in items:
        e.current_key = keys[e.command]
    return items


def run_argv(entry, lane_out):
    """The arguments (after ``python``) that re-measure ``entry``, writing into the
    folder ``lane_out``: the record under its own path in the lane's tree (a grid
    record: a file of its own there, merged afterwards)."""
    words = without_outputs(shlex.split(entry.command)[1:])
    tool = words[1]
    stem = _stem(entry)
    if tool == "tools.grid_ecp5":
        return words + ["--out", os.path.join(lane_out, f"{stem}.json")]
    record = ["--record", f"{RESULTS}/{entry.name}"]
    if tool == "crema_hw.build":
        return words + ["--out", os.path.join(lane_out, f"{stem}-build")] + record
    if tool == "sim.frame":
        return words + ["--out", os.path.join(lane_out, f"{stem}.png")] + record
    return words + record


def _stem(entry):
    """A file name for ``entry``'s outputs in a lane (its record's name without
    ``.json``, a grid record's index after a dash)."""
    return entry.name.replace(".json", "").replace("[", "-").replace("]", "")


def _lane(k, queue, tree, lane_out, done):
    for entry in queue:
        try:
            _job(k, entry, tree, lane_out, done)
        except Exception as exc:        # one job's failure leaves the others to run
            done.append((entry, None, f"{type(exc).__name__}: {exc}", None))
            progress(f"[records] lane {k}: {entry.name}: stopped ({exc})")


def _job(k, entry, tree, lane_out, done):
    """Re-run ``entry`` in the lane's ``tree``; its new record (if any) saved beside the
    lane's outputs (``records/``), the lane's tree clean again after."""
    argv = run_argv(entry, lane_out)
    log = os.path.join(lane_out, f"{_stem(entry)}.log")
    progress(f"[records] lane {k}: {entry.name} (last time {entry.minutes:.0f} min; "
             f"log {log})")
    t0 = time.monotonic()
    with open(log, "w") as f:
        r = subprocess.run([sys.executable, *argv], cwd=tree, stdout=f,
                           stderr=subprocess.STDOUT)
    made = None
    if entry.name.startswith(GRID_FILE):
        path = argv[-1]
        made = path if os.path.exists(path) else None
    else:
        src = os.path.join(tree, RESULTS, entry.name)
        with open(src) as f:
            if json.load(f).get("commit") != entry.record.get("commit"):
                os.makedirs(os.path.join(lane_out, "records"), exist_ok=True)
                made = os.path.join(lane_out, "records", entry.name)
                shutil.copyfile(src, made)
        # the lane clean again: the next tool records only from a clean checkout
        subprocess.run(["git", "checkout", "-q", "--", RESULTS], cwd=tree)
    done.append((entry, made, r.returncode, log))
    progress(f"[records] lane {k}: {entry.name}: {'recorded' if made else 'no record'} "
             f"(exit {r.returncode}) in {(time.monotonic() - t0) / 60:.0f} min")


def rerun(stale, jobs=2, root=ROOT):
    """Re-measure ``stale`` entries in ``jobs`` worktrees of ``HEAD``; the new records go
    into ``root``'s ``docs/results``. Returns ``(entry, made, exit code, log)`` each."""
    clean_commit("tools.records --run")
    work = tempfile.mkdtemp(prefix="crema-records-")
    queues = [[] for _ in range(max(1, min(jobs, len(stale))))]
    for e in sorted(stale, key=lambda e: -e.minutes):
        min(queues, key=lambda q: sum(x.minutes for x in q)).append(e)
    done, threads, trees = [], [], []
    try:
        for k, queue in enumerate(queues):
            tree = os.path.join(work, f"lane{k}")
            subprocess.run(["git", "worktree", "add", "--detach", "-q", tree, "HEAD"],
                           cwd=root, check=True, capture_output=True)
            trees.append(tree)
            t = threading.Thread(target=_lane, args=(k, queue, tree, work, done), daemon=True)
            t.start()
            threads.append(t)
        for t in threads:
            t.join()
    finally:
        grids = [made for e, made, *_ in done if made and e.name.startswith(GRID_FILE)]
        if grids:
            grid_main(["--merge", *grids, "--out", os.path.join(root, RESULTS, GRID_FILE)])
        for e, made, *_ in done:
            if made and not e.name.startswith(GRID_FILE):
                shutil.copyfile(made, os.path.join(root, RESULTS, e.name))
        for tree in trees:
            subprocess.run(["git", "worktree", "remove", "--force", tree], cwd=root,
                           capture_output=True)
    return done


def main(argv=None):
    p = argparse.ArgumentParser(
        prog="python -m tools.records",
        description="List the records under docs/results as current or stale (each "
                    "record's command elaborated with --plan), and re-run the stale ones.")
    p.add_argument("--only", nargs="+", default=(), metavar="TEXT",
                   help="only the records whose name or command contains one of these")
    p.add_argument("--jobs", type=int, default=2,
                   help="commands elaborated or re-run at once (default 2: one per core)")
    p.add_argument("--run", action="store_true",
                   help="re-run the stale records' commands (clean checkout only)")
    args = p.parse_args(argv)
    if args.jobs < 1:
        raise CremaError(f"--jobs must be 1 or more, not {args.jobs}")
    items = [e for e in entries()
             if not args.only or any(t in e.name or t in e.command for t in args.only)]
    if not items:
        raise CremaError("no record matches" if args.only else f"no records in {RESULTS}")
    if args.run:
        clean_commit("tools.records --run")       # before minutes of elaboration
    current_keys(items, args.jobs)
    stale = [e for e in items if not e.current]
    for e in items:
        state = "current" if e.current else ("stale" if e.key else "stale (no key)")
        print(f"{state:15} {e.name:28} {e.command}")
    print(f"{len(items) - len(stale)} of {len(items)} record(s) current")
    if not args.run or not stale:
        return 0
    done = rerun(stale, args.jobs)
    missing = [(e, code, log) for e, made, code, log in done if not made]
    print(f"{len(done) - len(missing)} of {len(stale)} record(s) re-measured "
          f"(git diff {RESULTS} shows them)")
    for e, code, log in missing:
        print(f"  no record: {e.name} (exit {code}; {log}); it stays stale")
    return 1 if missing else 0


if __name__ == "__main__":
    run_cli(main)
