"""Notebooks run top to bottom in test mode; the console script answers --version and --help."""

import pathlib
import runpy
import subprocess
import sys

import pytest

import jaxfil
from jaxfil._cli import main

ROOT = pathlib.Path(__file__).resolve().parents[1]
# notebook 05 (beats) runs for minutes in test mode: it is tested in a file of its own
# (tests/test_notebook_beating.py), so that pytest-xdist's `--dist loadfile` gives it a worker
_OWN_FILE = {"05_beating_design"}
NOTEBOOKS = [
    p for p in sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.py")) if p.stem not in _OWN_FILE
]


# notebook 03's fits run for about a minute: their programs are compiled with full optimisation
# (tests/conftest.py: the others spend longer compiling than running)
_LONG_RUNNING = {"03_parameter_inference"}


@pytest.mark.parametrize(
    "path",
    [
        pytest.param(p, id=p.stem, marks=[pytest.mark.optimized] if p.stem in _LONG_RUNNING else [])
        for p in NOTEBOOKS
    ],
)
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


def test_readme_python_examples_run():
    text = (ROOT / "README.md").read_text()
    blocks = [b.split("```", 1)[0] for b in text.split("```python\n")[1:]]
    assert blocks
    for block in blocks:
        exec(compile(block, "README.md", "exec"), {})
