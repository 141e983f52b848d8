"""The ULX3S board top, the PLL plan, and one real bitstream through the open flow."""

import json
import subprocess
import sys

import pytest

from boards.pll import plan_pll
from boards.ulx3s import VARIANTS, ULX3STop, platform_for


def test_pll_plans_exact_clocks():
    p = plan_pll(25.0, (125.0, 25.0, 75.0))
    assert [round(f, 6) for f in p.outputs] == [125.0, 25.0, 75.0]
    assert 400 <= p.f_vco <= 800
    p = plan_pll(25.0, (125.0, 25.0, 60.0), tolerance=0.05)
    assert p.outputs[2] <= 60.0 and p.outputs[2] >= 57.0     # never faster than asked
    with pytest.raises(ValueError):
        plan_pll(25.0, (1000.0,))


@pytest.mark.parametrize("variant", VARIANTS)
def test_board_top_elaborates_for_every_variant(variant, tmp_path):
    platform = platform_for(variant)
    plan = platform.prepare(ULX3STop(), "top")
    files = plan.files
    lpf = files["top.lpf"]
    lpf = lpf.decode() if isinstance(lpf, bytes) else lpf
    for pin in ("A16", "A14", "A12", "A17", "G2"):       # GPDI lanes, clock, 25 MHz osc
        assert f'SITE "{pin}"' in lpf
    il = files["top.il"]
    il = il.decode() if isinstance(il, bytes) else il
    assert "EHXPLLL" in il and "ODDRX1F" in il


def test_unknown_variant_is_a_clear_error():
    r = subprocess.run([sys.executable, "-m", "crema_hw.build", "--board", "ulx3s",
                        "--variant", "99F", "--pattern"], capture_output=True, text=True)
    assert r.returncode != 0 and "unknown --variant '99F'" in r.stderr
    assert "Traceback" not in r.stderr


def test_timing_failure_is_reported(monkeypatch):
    from crema_hw import build
    top = ULX3STop()
    result = {"fmax": {"$glbnet$pll_fast": (110.0, 125.0), "$glbnet$pll_pixel": (60.0, 25.0)},
              "utilisation": {k: {"used": 1, "available": 2} for k in ("lut", "ff", "dsp", "ebr")},
              "times": {"synth": 1.0}}
    rep = build._report(result, top, "85F", {"design": "test pattern"})
    assert rep["timing_met"] is False and rep["clocks"]["fast"]["fmax_mhz"] == 110.0


def test_pattern_bitstream_end_to_end(tmp_path):
    """The one real bitstream of the default suite: the video test pattern on ULX3S-85F."""
    out = tmp_path / "pattern"
    r = subprocess.run([sys.executable, "-m", "crema_hw.build", "--board", "ulx3s",
                        "--pattern", "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    rep = json.loads((out / "report.json").read_text())
    assert rep["timing_met"] is True
    assert rep["device"] == "LFE5U-85F"
    assert {"target_mhz", "fmax_mhz", "utilisation"} <= set(rep)
    for k in ("lut", "ff", "dsp", "ebr"):
        assert rep["utilisation"][k]["available"] > 0
    bit = (out / "top.bit").read_bytes()
    assert len(bit) > 100_000
    assert "[place and route" in r.stderr       # progress was shown
