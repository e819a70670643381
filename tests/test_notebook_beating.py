"""Notebook 05 (beats: the limit cycle, inference from a movie, design of the rigidity profile)
runs top to bottom in test mode.

In a file of its own: it is the suite's longest test (a few minutes, most of it one compiled
program holding a limit-cycle solve and its forward-mode derivatives, and the evaluations of
that program), and pytest-xdist's `--dist loadfile` then gives it a worker while the other
files run on the other. The notebook asserts its own physics: the orbit closes under an
independent solve, one Floquet multiplier outside the unit circle with its vector out of the
plane, the fit at the noise floor with the truth inside its 95 % intervals, the design
gradient against central differences, and the fresh-run check of the design.
"""

import pathlib
import runpy

import pytest

NOTEBOOK = pathlib.Path(__file__).resolve().parents[1] / "notebooks" / "05_beating_design.py"


@pytest.mark.optimized  # its compiled programs run for minutes: full XLA optimisation
def test_beating_notebook_runs_in_test_mode(tmp_path, monkeypatch):
    monkeypatch.setenv("JAXFIL_TEST_MODE", "1")
    monkeypatch.setenv("JAXFIL_NOTEBOOK_OUTPUT", str(tmp_path))
    import matplotlib

    matplotlib.use("Agg")
    runpy.run_path(str(NOTEBOOK), run_name="__main__")
    for name in ("05_beat.png", "05_inference.png", "05_design.png"):
        assert (tmp_path / name).stat().st_size > 10_000, name
