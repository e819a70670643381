"""Run files other tools read (H5MD 1.1, extended XYZ, legacy VTK), and defaults that follow the
keys they depend on, through the command line."""

import contextlib
import io
import re
import tomllib
import warnings

import h5py
import numpy as np
import pytest

import jaxfil
from jaxfil import _h5md, _run
from jaxfil._cli import main
from jaxfil._io import resolve_config

# ----------------------------------------------------------------------------------------------
# Defaults that depend on other keys.


@pytest.mark.parametrize("n_saves, chunks", [(2, 1), (6, 5), (11, 10), (61, 10), (500, 10)])
def test_default_chunks_follow_n_saves(n_saves, chunks):
    assert resolve_config({"run": {"n_saves": n_saves}})["run"]["chunks"] == chunks


def test_chunks_set_by_the_user_are_kept_or_rejected_naming_the_key():
    assert resolve_config({"run": {"n_saves": 6, "chunks": 2}})["run"]["chunks"] == 2
    with pytest.raises(ValueError, match=r"`run.chunks` must be <= run.n_saves - 1 = 5.*got 10"):
        resolve_config({"run": {"n_saves": 6, "chunks": 10}})


def test_default_self_avoidance_range_is_the_bead_diameter():
    cfg = resolve_config({"filament": {"bead_radius": 0.5}})
    assert cfg["filament"]["self_avoidance_range"] == 1.0
    fil, _ = _run.build(cfg)
    assert float(fil.self_avoidance_range) == 2 * float(fil.bead_radius)  # as the model's own
    kept = resolve_config({"filament": {"bead_radius": 0.5, "self_avoidance_range": 3.0}})
    assert kept["filament"]["self_avoidance_range"] == 3.0
    # the resolved configuration stays a fixed point (stored runs resume with the same model)
    assert resolve_config(tomllib.loads(jaxfil._io.config_to_toml(cfg))) == cfg


@pytest.mark.parametrize(
    "user, message",
    [
        # the solver is a default here: the message says so and how to change it
        (
            {"fluid": {"temperature": 0.1}, "run": {"root_find_kappa": 0.5}},
            r"`run.root_find_kappa` applies to the solvers with a Newton root find .* 'euler' "
            r"\(the default solver when `fluid.temperature` > 0",
        ),
        (
            {"suspension": {"n_filaments": 2}, "run": {"root_find_max_steps": 20}},
            r"`run.root_find_max_steps` .* 'tsit5' \(the default solver of a `\[suspension\]` "
            r"run; set `run.solver`",
        ),
        # chosen by the user: no "default" in the message
        (
            {"run": {"solver": "tsit5", "root_find_kappa": 0.5}},
            r"the solver is 'tsit5'\.$",
        ),
        ({"run": {"dt": 0.01}}, r"`run.dt` is the Brownian step: .*`fluid.temperature` > 0"),
        (
            {"fluid": {"temperature": 0.1}, "run": {"t_final": 10.0, "n_saves": 11, "dt": 2.0}},
            r"`run.dt` must be <= the save interval .* = 1 .*got 2\.0",
        ),
        ({"output": {"length_unit": "um^2"}}, r"`output.length_unit` must be an H5MD"),
        ({"output": {"time_unit": "s-"}}, r"`output.time_unit` must be an H5MD unit string"),
    ],
)
def test_errors_about_dependent_keys_say_whether_a_default_is_involved(
    user, message, tmp_path, capsys
):
    with pytest.raises(ValueError, match=message):
        resolve_config(user)
    # the same through the command line: exit code 2, the message, no file
    cfg = tmp_path / "c.toml"
    cfg.write_text(jaxfil._io.config_to_toml(user))
    assert main(["run", str(cfg), "-o", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("jaxfil run: error: `")
    assert re.search(message.rstrip("$"), err), err
    assert not (tmp_path / "x.h5").exists()


def test_cli_names_a_too_small_suspension_spacing_and_the_default(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text(
        "[filament]\nn_beads = 6\n[suspension]\nn_filaments = 8\nspacing = 3.0\n"
        "[initial]\nperturbation = 0.0\n"
    )
    assert main(["run", str(cfg), "-o", str(tmp_path / "s.h5")]) == 2
    err = capsys.readouterr().err
    assert "`suspension.spacing` = 3 is too small to place 8 filaments" in err
    assert "the default, contour length + WCA cut-off = 22.2449" in err


class _Recorded(Exception):
    pass


@pytest.mark.parametrize("n_saves, dt, per_save", [(11, None, 16), (11, 0.3, 4), (3, 0.02, 250)])
def test_brownian_steps_fit_whole_save_intervals(n_saves, dt, per_save, monkeypatch):
    """Every saved frame of a Brownian run is a state of the Euler-Maruyama chain (no frame is
    an interpolation between steps): the step is rounded down to fit each save interval. The
    default step is 0.02 * 6 pi eta a / k = 0.02 pi here; t_final = 10."""
    seen = {}

    def spy(drift, factor, y0, ts, n_steps, *args):
        seen["n_steps"], seen["ts"] = n_steps, np.asarray(ts)
        raise _Recorded

    monkeypatch.setattr(jaxfil._integrate, "_solve_sde", spy)
    fil = jaxfil.ActiveFilament(n_beads=3, stresslet=0.0)
    with pytest.raises(_Recorded):
        jaxfil.simulate(
            fil, jaxfil.straight(3, 4.0), 10.0, temperature=0.1, key=0, dt=dt, n_saves=n_saves
        )
    assert seen["n_steps"] == (n_saves - 1) * per_save
    np.testing.assert_allclose(seen["ts"], np.linspace(0.0, 10.0, n_saves))


def test_picture_and_movie_of_the_smallest_run(tmp_path):
    """Two frames (n_saves = 2, the least a run saves) of an unperturbed straight filament, all
    in one line: the picture and the movie are still drawn."""
    import matplotlib

    matplotlib.use("Agg")
    from jaxfil._cli import _outputs

    config = resolve_config({"filament": {"n_beads": 4}, "run": {"n_saves": 2}})
    path = tmp_path / "tiny.h5"
    r = np.asarray(jaxfil.straight(4, 4.0))
    attrs = {"config": jaxfil._io.config_to_toml(config), "jaxfil_version": "0", "status": "x"}
    _h5md.create(path, r, {**attrs, "num_steps": 0, "wall_time_s": 0.0})
    _h5md.append(path, np.array([1.0]), r[None] * 1.01, 3, 0.0)
    written = _outputs(path, config, quiet=True)
    assert [p.suffix for p in written] == [".png", ".gif"]
    assert written[0].stat().st_size > 5000
    assert written[1].read_bytes()[:6] in (b"GIF89a", b"GIF87a")


# ----------------------------------------------------------------------------------------------
# One run through the command line, n_saves = 6 and no `chunks` (the default adapts).

RUN = """
[filament]
n_beads = 6
boundary = "tethered"
[activity]
stresslet = 0.4
[initial]
perturbation = 0.3
[run]
t_final = 300.0
n_saves = 6
[output]
movie = false
"""


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """`jaxfil run` of RUN: (exit code, path, config, stdout + stderr). Module-scoped, so the
    tests of its file share one solve (capsys is function-scoped: output is captured here)."""
    tmp = tmp_path_factory.mktemp("cli_run")
    cfg = tmp / "run.toml"
    cfg.write_text(RUN)
    out = tmp / "run.h5"
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(["run", str(cfg), "-o", str(out)])
    return code, out, jaxfil._io.load_config(cfg), stdout.getvalue() + stderr.getvalue()


def test_cli_run_with_few_saves_and_default_chunks_prints_the_state_once(cli_run):
    code, out, config, text = cli_run
    assert code == 0, text
    assert config["run"]["chunks"] == 5
    assert text.count("long-time state:") == 1, text
    assert "chunk 5/5 written" in text and "done in" in text
    with h5py.File(out) as f:
        assert f["t"].shape == (6,) and f.attrs["status"] == "complete"


def _assert_h5md_structure(f, group, n_frames, n_particles):
    """The parts of H5MD 1.1 a reader relies on (nongnu.org/h5md/h5md.html)."""
    h5md = f["h5md"]
    np.testing.assert_array_equal(h5md.attrs["version"], [1, 1])
    assert np.issubdtype(h5md.attrs["version"].dtype, np.integer)
    assert h5md["author"].attrs["name"]
    assert h5md["creator"].attrs["name"] == "jaxfil"
    assert h5md["creator"].attrs["version"] == jaxfil.__version__
    particles = f["particles"][group]
    assert int(particles["box"].attrs["dimension"]) == 3
    assert list(particles["box"].attrs["boundary"]) == ["none"] * 3
    assert "edges" not in particles["box"]  # an unbounded system
    position = particles["position"]
    assert position["value"].shape == (n_frames, n_particles, 3)
    assert position["time"].shape == (n_frames,) and position["time"].dtype.kind == "f"
    assert position["step"].dtype.kind == "i"
    np.testing.assert_array_equal(position["step"][...], np.arange(n_frames))
    bonds = f["connectivity/bonds"]
    assert f[bonds.attrs["particles_group"]].name == particles.name
    assert bonds.shape[1] == 2 and bonds[...].max() < n_particles


def test_run_file_is_h5md_with_jaxfil_names_as_links(cli_run):
    _, out, _, _ = cli_run
    with h5py.File(out) as f:
        _assert_h5md_structure(f, "filament", 6, 6)
        value = f["particles/filament/position/value"]
        # the same datasets, not copies
        assert (
            f["positions"].id == value.id and f["t"].id == f["particles/filament/position/time"].id
        )
        np.testing.assert_array_equal(f["t"][...], np.linspace(0.0, 300.0, 6))
        np.testing.assert_array_equal(f["connectivity/bonds"][...], [[i, i + 1] for i in range(5)])
        assert "unit" not in value.attrs  # the configuration's own units: no physical unit


def test_mdanalysis_reads_the_run(cli_run):
    pytest.importorskip("MDAnalysis")
    import MDAnalysis as mda

    _, out, _, _ = cli_run
    run = jaxfil.read_run(out)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mda.Universe.empty(6, trajectory=False)
        u.load_new(str(out), format="H5MD", convert_units=False)
        frames = np.array([u.atoms.positions.copy() for _ in u.trajectory])
        times = np.array([ts.time for ts in u.trajectory])
    assert u.trajectory.n_frames == 6
    np.testing.assert_array_equal(frames, run.positions.astype(np.float32))  # MDAnalysis: float32
    np.testing.assert_allclose(times, run.t)
    assert u.trajectory.ts.dimensions is None  # no periodic box


def test_read_run_returns_the_trajectory_and_configuration(cli_run):
    _, out, config, _ = cli_run
    run = jaxfil.read_run(out)
    assert run.positions.shape == (6, 6, 3) and run.config == config
    assert run.attrs["status"] == "complete" and run.attrs["state"] == "unclassified"
    with pytest.raises(ValueError, match="not a readable jaxfil run file"):
        jaxfil.read_run(out.with_name("missing.h5"))


def test_resume_continues_a_file_written_before_the_h5md_layout(cli_run, tmp_path):
    """An old file (real /t and /positions datasets only), stopped after 2 of 5 chunks, resumes
    to the same trajectory, in its own layout."""
    _, out, config, _ = cli_run
    run = jaxfil.read_run(out)
    old = tmp_path / "old.h5"
    with h5py.File(old, "w") as f:
        f.create_dataset("t", data=run.t[:3], maxshape=(None,), chunks=True)
        f.create_dataset(
            "positions", data=run.positions[:3], maxshape=(None, 6, 3), chunks=(1, 6, 3)
        )
        for key in ("config", "jaxfil_version", "num_steps", "wall_time_s"):
            f.attrs[key] = run.attrs[key]
        f.attrs["status"] = "running"
    _run.resume(old)
    with h5py.File(old) as f:
        assert f.attrs["status"] == "complete" and "particles" not in f
        np.testing.assert_array_equal(f["t"][...], run.t)
        np.testing.assert_allclose(f["positions"][...], run.positions, rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------------------------
# The writer on its own (no solve): suspensions and units.


def _write(path, frames, **units):
    attrs = {"config": "", "jaxfil_version": jaxfil.__version__, "num_steps": 0}
    attrs["wall_time_s"], attrs["status"] = 0.0, "running"
    _h5md.create(path, frames[0], attrs, **units)
    for k in range(1, len(frames), 2):
        _h5md.append(path, 10.0 * np.arange(k, min(k + 2, len(frames))), frames[k : k + 2], 7, 0.1)


def test_suspension_file_keeps_a_four_dimensional_view_over_the_flat_h5md_value(tmp_path, rng):
    frames = rng.standard_normal((5, 3, 4, 3))  # 5 frames of 3 filaments of 4 beads
    path = tmp_path / "s.h5"
    _write(path, frames)
    with h5py.File(path) as f:
        _assert_h5md_structure(f, "filaments", 5, 12)
        np.testing.assert_array_equal(
            f["particles/filaments/position/value"], frames.reshape(5, 12, 3)
        )
        assert f["positions"].is_virtual
        np.testing.assert_array_equal(f["positions"][...], frames)
        bonds = f["connectivity/bonds"][...]
        assert len(bonds) == 3 * 3 and not any(b[0] // 4 != b[1] // 4 for b in bonds)
        assert f.attrs["num_steps"] == 14
    moved = tmp_path / "elsewhere" / "moved.h5"
    moved.parent.mkdir()
    path.rename(moved)  # the view refers to its own file, not to a path
    with h5py.File(moved) as f:
        np.testing.assert_array_equal(f["positions"][...], frames)


def test_declared_units_are_written_and_converted_by_mdanalysis(tmp_path, rng):
    pytest.importorskip("MDAnalysis")
    import MDAnalysis as mda

    frames = rng.standard_normal((3, 5, 3))
    path = tmp_path / "u.h5"
    _write(path, frames, length_unit="nm", time_unit="ps")
    with h5py.File(path) as f:
        assert f["particles/filament/position/value"].attrs["unit"] == "nm"
        assert f["particles/filament/position/time"].attrs["unit"] == "ps"
        np.testing.assert_array_equal(f["h5md/modules/units"].attrs["version"], [1, 0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mda.Universe.empty(5, trajectory=False)
        u.load_new(str(path), format="H5MD")  # convert_units=True: nm -> Angstrom
        got = np.array([u.atoms.positions.copy() for _ in u.trajectory])
    np.testing.assert_allclose(got, 10.0 * frames, rtol=1e-6)


# ----------------------------------------------------------------------------------------------
# Export for viewers.


def _parse_legacy_vtk(path):
    """A strict reader of the legacy VTK POLYDATA subset jaxfil writes (VTK file formats,
    'Simple Legacy Formats'): points, polylines and point-data scalars."""
    lines = path.read_text().splitlines()
    assert lines[0] == "# vtk DataFile Version 3.0" and lines[2] == "ASCII"
    assert lines[3] == "DATASET POLYDATA"
    kind, n_points, dtype = lines[4].split()
    assert kind == "POINTS" and dtype == "double"
    n_points = int(n_points)
    points = np.array([[float(v) for v in ln.split()] for ln in lines[5 : 5 + n_points]])
    i = 5 + n_points
    kind, n_lines, size = lines[i].split()
    assert kind == "LINES"
    polylines = []
    for ln in lines[i + 1 : i + 1 + int(n_lines)]:
        ids = [int(v) for v in ln.split()]
        assert ids[0] == len(ids) - 1
        polylines.append(ids[1:])
    assert sum(len(p) + 1 for p in polylines) == int(size)
    i += 1 + int(n_lines)
    assert lines[i] == f"POINT_DATA {n_points}"
    i += 1
    data = {}
    while i < len(lines):
        kind, name, dtype, ncomp = lines[i].split()
        assert kind == "SCALARS" and ncomp == "1" and lines[i + 1] == "LOOKUP_TABLE default"
        cast = int if dtype == "int" else float
        data[name] = np.array([cast(v) for v in lines[i + 2 : i + 2 + n_points]])
        i += 2 + n_points
    return points, polylines, data


def test_export_xyz_is_read_back_by_ase(cli_run, tmp_path):
    ase_io = pytest.importorskip("ase.io")
    _, out, _, _ = cli_run
    run = jaxfil.read_run(out)
    xyz = tmp_path / "run.xyz"
    assert main(["export", str(out), "--format", "xyz", "-o", str(xyz)]) == 0
    frames = ase_io.read(xyz, index=":", format="extxyz")
    assert len(frames) == 6
    for k, atoms in enumerate(frames):
        np.testing.assert_array_equal(atoms.positions, run.positions[k])  # full precision
        assert atoms.info["Time"] == run.t[k] and atoms.info["frame"] == k
        np.testing.assert_array_equal(atoms.arrays["bead"], np.arange(6))
        np.testing.assert_array_equal(atoms.arrays["filament"], np.zeros(6))
        assert not atoms.pbc.any()


def test_export_vtk_per_frame_and_in_one_file(cli_run, tmp_path, capsys):
    _, out, _, _ = cli_run
    run = jaxfil.read_run(out)
    stem = tmp_path / "frames" / "f.vtk"
    stem.parent.mkdir()
    assert (
        main(["export", str(out), "-f", "vtk", "--per-frame", "--stride", "2", "-o", str(stem)])
        == 0
    )
    assert "3 files" in capsys.readouterr().out
    files = sorted(stem.parent.glob("f_*.vtk"))
    assert [p.name for p in files] == ["f_00000.vtk", "f_00002.vtk", "f_00004.vtk"]
    for p, k in zip(files, (0, 2, 4), strict=True):
        points, polylines, data = _parse_legacy_vtk(p)
        np.testing.assert_array_equal(points, run.positions[k])
        assert polylines == [list(range(6))]
        assert set(data["frame"]) == {k} and set(data["time"]) == {run.t[k]}
    one = tmp_path / "all.vtk"
    jaxfil.export_run(out, "vtk", one)
    points, polylines, data = _parse_legacy_vtk(one)
    np.testing.assert_array_equal(points, run.positions.reshape(-1, 3))
    assert polylines == [list(range(6 * k, 6 * k + 6)) for k in range(6)]
    np.testing.assert_array_equal(data["bead"], np.tile(np.arange(6), 6))


def test_export_of_a_suspension_keeps_filaments_apart(tmp_path, rng):
    ase_io = pytest.importorskip("ase.io")
    frames = rng.standard_normal((3, 2, 4, 3))
    path = tmp_path / "s.h5"
    _write(path, frames)
    with h5py.File(path, "a") as f:
        f.attrs["config"] = jaxfil._io.config_to_toml(
            resolve_config({"suspension": {"n_filaments": 2}, "filament": {"n_beads": 4}})
        )
    (xyz,) = jaxfil.export_run(path, "xyz")
    atoms = ase_io.read(xyz, index=-1, format="extxyz")
    np.testing.assert_array_equal(atoms.positions, frames[-1].reshape(8, 3))
    np.testing.assert_array_equal(atoms.arrays["filament"], [0] * 4 + [1] * 4)
    (vtk,) = jaxfil.export_run(path, "vtk", tmp_path / "s.vtk")
    _, polylines, data = _parse_legacy_vtk(vtk)
    assert len(polylines) == 3 * 2 and all(len(p) == 4 for p in polylines)
    np.testing.assert_array_equal(data["filament"][:8], [0] * 4 + [1] * 4)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--format", "pdb"], "invalid choice"),
        (["--format", "xyz", "--stride", "0"], "`stride` must be an integer >= 1"),
    ],
)
def test_export_rejects_bad_arguments(tmp_path, capsys, argv, message):
    path = tmp_path / "s.h5"
    _write(path, np.zeros((3, 4, 3)))
    try:
        code = main(["export", str(path), *argv])
    except SystemExit as e:  # argparse's own errors
        code = e.code
    assert code == 2 and message in capsys.readouterr().err
    assert main(["export", str(tmp_path / "none.h5"), "-f", "xyz"]) == 2
    assert "not a readable jaxfil run file" in capsys.readouterr().err
