"""The main job: TOML configuration, `jaxfil run`, HDF5 output, pictures, interrupt and resume."""

import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time
import tomllib

import h5py
import numpy as np
import pytest

import jaxfil
from jaxfil import _run
from jaxfil._cli import main
from jaxfil._io import (
    _SCHEMA,
    DEFAULT_CONFIG,
    chunk_edges,
    config_to_toml,
    load_config,
    resolve_config,
)


def write(path, text):
    path.write_text(text)
    return path


# ----------------------------------------------------------------------------------------------
# Configuration.


def test_default_config_is_above_threshold_paper_filament():
    config = resolve_config()
    fil, r0 = _run.build(config)
    assert (fil.n_beads, float(fil.bond_length), float(fil.bending_rigidity)) == (32, 4.0, 0.4)
    assert fil.boundary == "free" and fil.hydrodynamics == "full"
    assert float(fil.activity_number) == pytest.approx(620.0)
    assert r0.shape == (32, 3)


def test_resolved_config_round_trips_through_toml():
    config = resolve_config({"activity": {"activity_number": 40.0}, "fluid": {"temperature": 0.1}})
    assert "stresslet" not in config["activity"]
    assert config["run"]["solver"] == "euler"
    again = resolve_config(tomllib.loads(config_to_toml(config)))
    assert again == config


@pytest.mark.parametrize(
    "user, where",
    [
        ({"filament": {"n_beeds": 10}}, "filament.n_beeds"),
        ({"fluids": {}}, "fluids"),
        ({"filament": {"n_beads": 2}}, "filament.n_beads"),
        ({"filament": {"n_beads": 10.5}}, "filament.n_beads"),
        ({"filament": {"boundary": "hinged"}}, "filament.boundary"),
        ({"filament": {"bead_radius": -1.0}}, "filament.bead_radius"),
        ({"fluid": {"viscosity": 0}}, "fluid.viscosity"),
        ({"fluid": {"temperature": -0.1}}, "fluid.temperature"),
        ({"activity": {"stresslet": "big"}}, "activity.stresslet"),
        ({"activity": {"stresslet": [0.1, 0.2]}}, "activity.stresslet"),
        ({"activity": {"stresslet": 0.1, "activity_number": 3.0}}, "activity.stresslet"),
        ({"initial": {"shape": "coil"}}, "initial.shape"),
        ({"initial": {"radius": 5.0}}, "initial.radius"),
        ({"run": {"t_final": 0.0}}, "run.t_final"),
        ({"run": {"n_saves": 1}}, "run.n_saves"),
        ({"run": {"solver": "rk4"}}, "run.solver"),
        ({"run": {"solver": "euler"}}, "run.solver"),
        ({"run": {"chunks": 100, "n_saves": 11}}, "run.chunks"),
        ({"output": {"movie": "yes"}}, "output.movie"),
        ({"run": {"root_find_kappa": 1.0}}, "run.root_find_kappa"),
        ({"run": {"root_find_max_steps": 0}}, "run.root_find_max_steps"),
        ({"run": {"solver": "tsit5", "root_find_kappa": 0.5}}, "run.root_find_kappa"),
        ({"fluid": {"temperature": 1.0}, "run": {"noise": "qr"}}, "run.noise"),
        ({"run": {"noise": "lanczos"}}, "run.noise"),  # deterministic run
        ({"fluid": {"temperature": 1.0}, "run": {"lanczos_iterations": 8}}, "run.lanczos_it"),
        (
            {"fluid": {"temperature": 1.0}, "run": {"noise": "lanczos", "lanczos_iterations": 0}},
            "run.lanczos_iterations",
        ),
    ],
)
def test_bad_config_is_an_error_naming_the_key(user, where):
    with pytest.raises(ValueError, match=f"`\\[?{where}"):
        resolve_config(user)


def test_config_file_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_config(tmp_path / "missing.toml")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_config(write(tmp_path / "bad.toml", "[filament\nn_beads = 3"))


def test_positions_file_sets_the_initial_shape(tmp_path):
    r = np.asarray(jaxfil.helix(6, 4.0, radius=5.0, pitch=20.0))
    np.save(tmp_path / "start.npy", r)
    cfg = write(
        tmp_path / "c.toml", '[filament]\nn_beads = 6\n[initial]\npositions_file = "start.npy"\n'
    )
    _, r0 = _run.build(load_config(cfg))
    np.testing.assert_array_equal(r0, r)
    np.save(tmp_path / "start.npy", r[:5])
    with pytest.raises(ValueError, match="initial.positions_file"):
        _run.build(load_config(cfg))
    # the model alone is rebuilt without reading the file (resume, `jaxfil flow`)
    (tmp_path / "start.npy").unlink()
    fil, none = _run.build(load_config(cfg), positions=False)
    assert none is None and fil.n_beads == 6


def test_run_help_documents_every_config_key(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = capsys.readouterr().out
    for section, keys in _SCHEMA.items():
        assert f"[{section}]" in text
        for key in keys:
            assert key in text, f"{section}.{key} undocumented"
    assert "--resume" in text and "--quiet" in text and "--output" in text


# ----------------------------------------------------------------------------------------------
# Running.

SMALL = """
[filament]
n_beads = 6
boundary = "tethered"
[activity]
stresslet = 0.4
[initial]
perturbation = 0.3
[run]
t_final = 300.0
n_saves = 13
chunks = 4
"""


def test_run_writes_trajectory_picture_movie_and_resolved_config(tmp_path, capsys):
    cfg = write(tmp_path / "small.toml", SMALL)
    out = tmp_path / "out" / "small.h5"
    assert main(["run", str(cfg), "--output", str(out), "-q"]) == 0
    assert capsys.readouterr().out == ""  # quiet
    with h5py.File(out) as f:
        t, pos = f["t"][...], f["positions"][...]
        attrs = dict(f.attrs)
    assert t.shape == (13,) and pos.shape == (13, 6, 3)
    np.testing.assert_allclose(t, np.linspace(0, 300, 13))
    assert np.all(np.isfinite(pos))
    assert np.abs(pos[:, 0]).max() < 1e-12  # tethered (implicit-solver round-off only)
    assert attrs["jaxfil_version"] == jaxfil.__version__ and attrs["status"] == "complete"
    assert attrs["state"] == "unclassified"  # 13 frames are too few to call a state
    assert resolve_config(tomllib.loads(attrs["config"])) == load_config(cfg)
    assert out.with_suffix(".png").stat().st_size > 5000
    assert out.with_suffix(".gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    # the chunked run equals one direct solve to solver tolerance
    fil, r0 = _run.build(load_config(cfg))
    direct = jaxfil.simulate(fil, r0, 300.0, n_saves=13)
    np.testing.assert_allclose(pos, direct.positions, atol=1e-5 * np.abs(pos).max())


def test_failed_run_reports_error_and_keeps_completed_chunks(tmp_path, capsys):
    cfg = write(tmp_path / "c.toml", SMALL + "atol = 1e-8\n")
    config = load_config(cfg)
    out = tmp_path / "f.h5"
    calls = []
    real = _run.simulate

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise jaxfil.SolveError("the solve failed (test): last finite saved state at t = 150")
        return real(*args, **kwargs)

    _run.simulate = failing
    try:
        with pytest.raises(jaxfil.SolveError):
            _run.run(config, out)
    finally:
        _run.simulate = real
    with h5py.File(out) as f:
        assert f.attrs["status"] == "running"
        assert f["t"].shape == (7,)  # chunks 1 and 2 of 4 (edges 0, 3, 6, 9, 12)
        assert np.all(np.isfinite(f["positions"][...]))
    # and resuming finishes it, identical to an uninterrupted run
    _run.resume(out)
    ref = tmp_path / "ref.h5"
    _run.run(config, ref)
    with h5py.File(out) as a, h5py.File(ref) as b:
        assert a.attrs["status"] == "complete"
        np.testing.assert_allclose(a["positions"][...], b["positions"][...], rtol=1e-12)
        np.testing.assert_array_equal(a["t"][...], b["t"][...])


BROWNIAN = """
[filament]
n_beads = 8
[fluid]
temperature = 0.2
[activity]
stresslet = 0.3
[run]
t_final = 400.0
n_saves = 17
chunks = 8
dt = 0.02
[output]
movie = false
picture = false
"""


def _cli():
    exe = pathlib.Path(sys.executable).with_name("jaxfil")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "jaxfil"]


@pytest.mark.slow
def test_killed_run_resumes_to_the_same_trajectory(tmp_path):
    cfg = write(tmp_path / "bd.toml", BROWNIAN)
    killed, whole = tmp_path / "killed.h5", tmp_path / "whole.h5"
    proc = subprocess.Popen(
        [*_cli(), "run", str(cfg), "--output", str(killed)],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    deadline = time.monotonic() + 300
    buffer = ""
    while "chunk 2/8 written" not in buffer:
        char = proc.stderr.read(1)
        assert char and time.monotonic() < deadline, f"no progress: {buffer[-500:]}"
        buffer += char
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    with h5py.File(killed) as f:
        assert f.attrs["status"] == "running"
        n_frames = f["t"].shape[0]
    assert 5 <= n_frames < 17  # killed mid-run, with at least two chunks safe on disk
    subprocess.run([*_cli(), "run", "--resume", str(killed), "-q"], check=True)
    subprocess.run([*_cli(), "run", str(cfg), "--output", str(whole), "-q"], check=True)
    with h5py.File(killed) as a, h5py.File(whole) as b:
        assert a.attrs["status"] == "complete"
        np.testing.assert_array_equal(a["t"][...], b["t"][...])
        np.testing.assert_allclose(a["positions"][...], b["positions"][...], rtol=1e-12)
        assert np.abs(a["positions"][-1] - a["positions"][0]).max() > 0.5  # it really moved


def test_resume_of_a_complete_run_changes_nothing(tmp_path):
    out = tmp_path / "r.h5"
    config = resolve_config(tomllib.loads(SMALL))
    _run.run(config, out)
    with h5py.File(out) as f:
        before = f["positions"][...]
    _run.resume(out)
    with h5py.File(out) as f:
        np.testing.assert_array_equal(f["positions"][...], before)


def test_resume_rejects_foreign_files(tmp_path):
    bogus = tmp_path / "x.h5"
    with h5py.File(bogus, "w") as f:
        f["t"] = np.zeros(3)
    assert main(["run", "--resume", str(bogus), "-q"]) == 2


def test_root_finder_settings_reach_the_implicit_solver():
    from jaxfil._run import _solver

    implicit = {"solver": "kvaerno5"}
    run_cfg = resolve_config(
        {"run": {**implicit, "root_find_kappa": 0.5, "root_find_max_steps": 30}}
    )["run"]
    solver = _solver(run_cfg)
    assert solver.root_find_max_steps == 30 and solver.root_finder.kappa == 0.5
    default = _solver(resolve_config({"run": implicit})["run"])
    assert default.root_find_max_steps == 10 and default.root_finder.kappa == 1e-2
    # the default solver is the linearly implicit one, which has no root finder to set
    assert isinstance(_solver(resolve_config({})["run"]), jaxfil.Rodas5P)
    with pytest.raises(
        ValueError,
        match=r"applies to the solvers with a Newton root find .* 'rodas5p' \(the default\)",
    ):
        resolve_config({"run": {"root_find_kappa": 0.5}})


def test_default_config_keys_match_schema():
    for section, entries in DEFAULT_CONFIG.items():
        assert set(entries) <= set(_SCHEMA[section])


# ----------------------------------------------------------------------------------------------
# Suspensions.

SUSPENSION = """
[filament]
n_beads = 5
[activity]
stresslet = 0.3
[suspension]
n_filaments = 3
spacing = 14.0
seed = 2
[run]
t_final = 10.0
n_saves = 5
chunks = 2
"""


@pytest.mark.parametrize(
    "user, where",
    [
        ({"suspension": {"n_filamants": 4}}, "suspension.n_filamants"),
        ({"suspension": {"spacing": 10.0}}, "suspension.n_filaments"),
        ({"suspension": {"n_filaments": 0}}, "suspension.n_filaments"),
        ({"suspension": {"n_filaments": 2, "spacing": -1.0}}, "suspension.spacing"),
        ({"suspension": {"n_filaments": 2}, "filament": {"boundary": "clamped"}}, "filament.bo"),
        ({"suspension": {"n_filaments": 2}, "initial": {"shape": "helix"}}, "initial.shape"),
        ({"suspension": {"n_filaments": 2}, "output": {"movie": True}}, "output.movie"),
    ],
)
def test_bad_suspension_config_is_an_error_naming_the_key(user, where):
    with pytest.raises(ValueError, match=f"`{where}"):
        resolve_config(user)


def test_suspension_run_writes_all_filaments_and_picture(tmp_path):
    cfg = load_config(write(tmp_path / "s.toml", SUSPENSION))
    assert cfg["run"]["solver"] == "tsit5" and cfg["output"]["movie"] is False
    assert resolve_config(tomllib.loads(config_to_toml(cfg))) == cfg
    sus, r0 = _run.build(cfg)
    assert isinstance(sus, jaxfil.Suspension) and r0.shape == (3, 5, 3)
    out = tmp_path / "s.h5"
    assert main(["run", str(tmp_path / "s.toml"), "--output", str(out), "-q"]) == 0
    with h5py.File(out) as f:
        assert f["positions"].shape == (5, 3, 5, 3)
        assert f.attrs["status"] == "complete"
        np.testing.assert_allclose(f["positions"][0], r0)
    assert out.with_suffix(".png").exists() and not out.with_suffix(".gif").exists()


def test_a_run_killed_in_the_middle_of_an_append_resumes_from_the_chunks_before_it(tmp_path):
    """`append` writes the times last: a kill after a chunk's positions but before its times
    leaves a file whose times say what is done; `read_run` sees only those frames, `resume`
    rewrites the rest, and the run is the uninterrupted one."""
    whole = tmp_path / "whole.h5"
    config = resolve_config(tomllib.loads(SMALL))
    _run.run(config, whole)
    ref = jaxfil.read_run(whole)
    edges = chunk_edges(config["run"]["n_saves"], config["run"]["chunks"])
    assert len(edges) >= 4
    cut = tmp_path / "cut.h5"
    shutil.copy(whole, cut)
    with h5py.File(cut, "a") as f:  # the state of a kill inside the third chunk's append
        f["t"].resize((edges[2] + 1,))
        f.attrs["status"] = "running"
    part = jaxfil.read_run(cut)
    assert part.positions.shape[0] == part.t.shape[0] == edges[2] + 1
    _run.resume(cut)
    done = jaxfil.read_run(cut)
    assert done.attrs["status"] == "complete"
    np.testing.assert_array_equal(done.t, ref.t)
    np.testing.assert_allclose(done.positions, ref.positions, rtol=1e-12)
