"""Notebooks run top to bottom in test mode; the console script answers --version and --help."""

import pathlib
import runpy
import subprocess
import sys

import h5py
import numpy as np
import pytest

import jaxfil
from jaxfil._cli import main

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.py"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_in_test_mode(path, tmp_path, monkeypatch):
    monkeypatch.setenv("JAXFIL_TEST_MODE", "1")
    monkeypatch.setenv("JAXFIL_NOTEBOOK_OUTPUT", str(tmp_path))
    import matplotlib

    matplotlib.use("Agg")
    runpy.run_path(str(path), run_name="__main__")
    assert list(tmp_path.glob("*.png")), "the notebook saves its figures"


def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert jaxfil.__version__ in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "run" in out and "usage: jaxfil" in out


def test_console_script_version():
    exe = pathlib.Path(sys.executable).with_name("jaxfil")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "jaxfil"]
    out = subprocess.run([*cmd, "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"jaxfil {jaxfil.__version__}"


def test_run_writes_trajectory_and_picture(tmp_path):
    out = tmp_path / "short.h5"
    code = main(
        ["run", "--output", str(out), "--n-beads", "8", "--t-final", "200", "--n-saves", "5", "-q"]
    )
    assert code == 0
    with h5py.File(out) as f:
        t, pos = f["t"][...], f["positions"][...]
        assert f.attrs["jaxfil_version"] == jaxfil.__version__
    assert t.shape == (5,) and pos.shape == (5, 8, 3)
    assert np.all(np.isfinite(pos))
    assert out.with_suffix(".png").stat().st_size > 1000


def test_run_rejects_bad_values(tmp_path, capsys):
    assert main(["run", "--output", str(tmp_path / "x.h5"), "--n-beads", "2", "-q"]) == 2
    assert "n_beads" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["run", "--t-final", "-1"])
    assert "--t-final" in capsys.readouterr().err


def test_readme_python_examples_run():
    text = (ROOT / "README.md").read_text()
    blocks = [b.split("```", 1)[0] for b in text.split("```python\n")[1:]]
    assert blocks
    for block in blocks:
        exec(compile(block, "README.md", "exec"), {})
