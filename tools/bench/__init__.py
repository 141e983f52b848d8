"""Measurements: ``python -m tools.bench [--quick]`` writes ``docs/results.md`` and, under
``docs/results/``, ``speed_accuracy``, ``scaling`` and ``stability`` as CSV and PNG.

Everything comes from measurements: place-and-route reports (``docs/results/grid-ecp5.json``,
written by ``python -m tools.grid_ecp5``; the full run adds missing configurations), clocks
per ray of the designs (K, checked in simulation by the tests), golden-model and reference
renders, and software timings on this machine. Modeled hardware speed is fmax from nextpnr
divided by K, with no board in the loop.

Modules: :mod:`.scenes` (the benchmark scenes), :mod:`.records` (fmax records of the grid
tool and of the streaming engine's builds), :mod:`.sweeps` (speed/accuracy, software
scaling, stability), :mod:`.charts` (CSV and PNG), :mod:`.report` (the results page);
:mod:`.__main__` runs them all.
"""

from .records import RESULTS, fmax_holding, load_records, placed, stream_holding, stream_records

__all__ = ["RESULTS", "fmax_holding", "load_records", "placed", "stream_holding",
           "stream_records"]
