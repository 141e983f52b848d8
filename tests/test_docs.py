"""The documents say what the code and the records say: the README's headline figures are
recomputed from the records' raw fields (not matched as strings), its two commands are the
ones CI and the tests run, it stays short and free of commit hashes, and the ROM format
page lists the header the writer writes."""

import json
import os
import re

from crema_hw.rom import HEADER_FIELDS, VERSION
from tools import headline

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _text(rel):
    with open(os.path.join(ROOT, rel)) as f:
        return f.read()


def _record(name):
    with open(os.path.join(ROOT, "docs", "results", name)) as f:
        return json.load(f)


def test_readme_headline_table_is_the_records():
    """The table between the README's markers is what ``tools.headline`` computes from
    the records now: a figure edited in the README, or a record's derived field edited to
    match it, does not pass."""
    readme = _text("README.md")
    assert headline.replace_table(readme, headline.table()) == readme


def test_headline_figures_come_from_raw_fields(tmp_path):
    """Recomputed by hand from the default build's raw fields (clock met, frame clocks,
    frame size); a record whose derived ``fps`` says otherwise changes nothing."""
    rec = _record("default-build.json")
    mhz = min(rec["target_mhz"], rec["fmax_mhz"])
    fps = mhz * 1e6 / rec["frame_clocks"]
    row = headline.build_row("default-build.json", "x", rec)
    assert f"| {fps:.1f} |" in row and f"| {fps * rec['width'] * rec['height'] / 1e6:.2f} |" in row
    assert f"{rec['utilisation']['lut']['used']:,} / {rec['utilisation']['dsp']['used']}" in row
    assert headline.build_row("default-build.json", "x", dict(rec, fps=1.5, rays_per_s=1)) == row
    faster = dict(rec, frame_clocks=rec["frame_clocks"] // 2)
    assert headline.build_row("default-build.json", "x", faster) != row


def test_readme_is_short_and_runs_the_two_commands():
    readme = _text("README.md")
    assert len(readme.splitlines()) <= 200
    blocks = re.findall(r"```sh\n(.*?)\n```", readme, re.S)
    assert blocks[0] == "python -m pip install -e . && python -m crema_hw.build --board ulx3s"
    assert blocks[1] == 'python -m pip install -e ".[test]" && python -m pytest'
    assert blocks[1] in _text(".ci/run")            # CI proves the README's test command
    # no commit hashes, no history: those are in the changelog and git
    assert not re.search(r"\b[0-9a-f]{12}\b", readme)
    for heading in ("## Prerequisites", "## On the board", "## Scenes", "## Read more"):
        assert heading in readme


def test_rom_format_page_lists_the_header():
    """docs/rom-format.md names the version, the header's size and every field in order."""
    page = _text("docs/rom-format.md")
    assert f"# Scene ROM format (version {VERSION})" in page
    assert f"`version` is {VERSION}; `header_words` is {len(HEADER_FIELDS)}" in page
    rows = re.findall(r"^\| (\d+) \| `([a-z_0-9]+)` \| (signed|unsigned) \|$", page, re.M)
    kinds = {"s": "signed", "u": "unsigned"}
    assert [(int(i), n, k) for i, n, k in rows] == [
        (i, name, kinds[kind]) for i, (name, kind) in enumerate(HEADER_FIELDS)]


def test_no_source_file_is_over_about_500_lines():
    """Parts small enough to hold in the head: no Python source of the product or its tools
    is over about 500 lines."""
    long = []
    for top in ("crema_hw", "boards", "sim", "tools"):
        for d, _, names in os.walk(os.path.join(ROOT, top)):
            for n in names:
                if n.endswith(".py"):
                    with open(os.path.join(d, n)) as f:
                        lines = len(f.read().splitlines())
                    if lines > 520:
                        long.append((os.path.relpath(os.path.join(d, n), ROOT), lines))
    assert not long, long
