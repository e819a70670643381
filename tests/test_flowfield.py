"""Flow fields on planes: grids, plane choice, evaluation, masking, symmetry, and pictures."""

import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import matplotlib
import numpy as np
import pytest

import jaxfil
from jaxfil import (
    best_plane,
    flow_on_plane,
    plane_grid,
    plot_filament_flow,
    plot_flow,
    plot_single_sphere_modes,
)

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

N, B0, GRID = 12, 4.0, 15
PERMUTE = {"xy": [0, 1, 2], "xz": [0, 2, 1], "yz": [2, 0, 1]}  # columns putting xy into the plane


def levelled_arc(radius=30.0):
    """An arc in xy, centred on the origin, mirror-symmetric about x = 0 (chord along x)."""
    r = np.asarray(jaxfil.arc(N, B0, radius=radius))
    d = r[-1] - r[0]
    c, s = d[:2] / np.linalg.norm(d)
    r = r @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return r - 0.5 * (r.min(axis=0) + r.max(axis=0))


def s_shaped(theta0=0.5):
    """A chain in xy, point-symmetric about the origin: bond angles even about the middle bond."""
    k = np.arange(N - 1) + 0.5
    theta = theta0 * np.cos(2.0 * np.pi * k / (N - 1))
    bonds = B0 * np.stack([np.cos(theta), np.sin(theta), 0.0 * theta], axis=1)
    r = np.concatenate([np.zeros((1, 3)), np.cumsum(bonds, axis=0)])
    return r - 0.5 * (r[0] + r[-1])


@pytest.fixture(scope="module")
def extensile():
    return jaxfil.ActiveFilament(n_beads=N, stresslet=0.3)


def _filament_flow(filament, positions, points):
    return filament.flow(positions, points)


def test_plane_grid_covers_the_square_in_the_requested_plane():
    center = np.array([1.0, -2.0, 3.5])
    points, X, Y = plane_grid(center, (2, 0), 10.0, 6)
    assert points.shape == (36, 3) and X.shape == Y.shape == (6, 6)
    np.testing.assert_allclose(X[0], 3.5 + np.linspace(-5.0, 5.0, 6), rtol=0, atol=1e-14)
    np.testing.assert_allclose(Y[:, 0], 1.0 + np.linspace(-5.0, 5.0, 6), rtol=0, atol=1e-14)
    assert np.all(X == X[:1]) and np.all(Y == Y[:, :1])  # meshgrid ("xy") order
    np.testing.assert_array_equal(points[:, 2], X.ravel())  # horizontal axis is z
    np.testing.assert_array_equal(points[:, 0], Y.ravel())  # vertical axis is x
    np.testing.assert_array_equal(points[:, 1], -2.0)  # the plane goes through the centre
    assert len(np.unique(points, axis=0)) == 36
    assert points.dtype == np.float64


@pytest.mark.parametrize("plane", ["xy", "xz", "yz"])
def test_best_plane_picks_the_plane_of_a_planar_conformation(plane, rng):
    r = levelled_arc()
    angle = rng.uniform(0, 2 * np.pi)  # any orientation within the plane
    c, s = np.cos(angle), np.sin(angle)
    r = r @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    r[:, 2] += 1e-3 * rng.standard_normal(N)  # a little out-of-plane noise
    assert best_plane(r[:, PERMUTE[plane]]) == plane


def test_best_plane_breaks_ties_of_straight_filaments_in_a_fixed_order():
    along_x = np.asarray(jaxfil.straight(N, B0))
    assert best_plane(along_x) == "xy"
    assert best_plane(along_x[:, [1, 0, 2]]) == "xy"  # along y
    assert best_plane(along_x[:, [1, 2, 0]]) == "xz"  # along z


def test_flow_on_plane_components_are_the_filament_flow_at_the_grid_points():
    # Tethered, so the constraint force on bead 1 is part of the flow; conformation in xz.
    filament = jaxfil.ActiveFilament(n_beads=N, stresslet=0.3, boundary="tethered")
    positions = jnp.asarray(levelled_arc()[:, PERMUTE["xz"]])
    center = np.array([2.0, 1.5, -3.0])  # off the conformation's plane: v_y != 0
    X, Y, U, V, speed = flow_on_plane(
        jtu.Partial(_filament_flow, filament, positions), center, "xz", 60.0, GRID
    )
    points, X_ref, Y_ref = plane_grid(center, (0, 2), 60.0, GRID)
    reference = jax.jit(lambda r, p: filament.flow(r, p))  # an independent compiled path
    v = np.asarray(reference(positions, jnp.asarray(points)))
    np.testing.assert_array_equal(X, X_ref)
    np.testing.assert_array_equal(Y, Y_ref)
    np.testing.assert_allclose(U, v[:, 0].reshape(GRID, GRID), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(V, v[:, 2].reshape(GRID, GRID), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(
        speed, np.linalg.norm(v, axis=1).reshape(GRID, GRID), rtol=1e-12, atol=1e-15
    )
    assert np.max(np.abs(v[:, 1])) > 1e-3 * np.max(speed)  # speed counts the normal component


def test_points_inside_beads_are_masked_and_the_rest_is_finite(extensile):
    positions = np.asarray(jaxfil.straight(N, B0))
    center = positions[N // 2]  # a grid point sits exactly on a bead centre (odd n)
    exclude = 1.7
    _, _, U, V, speed = flow_on_plane(
        jtu.Partial(_filament_flow, extensile, positions),
        center,
        "xy",
        20.0,
        GRID,
        beads=positions,
        exclude=exclude,
    )
    points, _, _ = plane_grid(center, (0, 1), 20.0, GRID)
    dist = np.min(np.linalg.norm(points[:, None] - positions[None], axis=-1), axis=1)
    inside = (dist < exclude).reshape(GRID, GRID)
    assert inside[GRID // 2, GRID // 2] and 1 < inside.sum() < GRID * GRID // 2
    for field in (U, V, speed):
        np.testing.assert_array_equal(np.isnan(field), inside)
        assert np.all(np.isfinite(field[~inside]))


def test_flow_of_a_symmetric_extensile_arc_has_its_mirror_symmetry(extensile):
    positions = levelled_arc()
    assert np.allclose(np.sort(positions[:, 0]), np.sort(-positions[:, 0]), atol=1e-12)
    _, _, U, V, speed = flow_on_plane(
        jtu.Partial(_filament_flow, extensile, positions),
        np.zeros(3),
        "xy",
        60.0,
        GRID,
        beads=positions,
        exclude=1.0,
    )
    # Mirror x -> -x (column reversal of a centred grid): v_x is odd, v_y even.
    scale = np.nanmax(speed)
    np.testing.assert_allclose(U[:, ::-1], -U, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(V[:, ::-1], V, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(speed[:, ::-1], speed, rtol=0, atol=1e-10 * scale)
    assert np.nanmax(np.abs(U)) > 0.1 * scale  # not trivially symmetric


def test_flow_of_an_antisymmetric_conformation_is_point_symmetric(extensile):
    positions = s_shaped()
    np.testing.assert_allclose(positions[::-1], -positions, atol=1e-12)
    _, _, U, V, speed = flow_on_plane(
        jtu.Partial(_filament_flow, extensile, positions), np.zeros(3), "xy", 60.0, GRID
    )
    # Inversion through the midpoint (in the plane: rotation by pi) reverses v.
    scale = np.max(speed)
    np.testing.assert_allclose(U[::-1, ::-1], -U, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(V[::-1, ::-1], -V, rtol=0, atol=1e-10 * scale)


def test_flow_on_plane_compiles_once_for_a_pytree_flow_function(extensile):
    traces = []

    def counted(filament, positions, points):
        traces.append(None)
        return filament.flow(positions, points)

    contractile = jaxfil.ActiveFilament(n_beads=N, stresslet=-0.2)
    for filament, positions in ((extensile, levelled_arc()), (contractile, s_shaped())):
        flow_on_plane(jtu.Partial(counted, filament, positions), np.zeros(3), "xy", 50.0, GRID)
    assert len(traces) == 1


def test_bad_arguments_raise_value_errors_that_name_the_parameter(extensile):
    positions = np.asarray(jaxfil.straight(N, B0))
    flow = jtu.Partial(_filament_flow, extensile, positions)
    for plane in ("xx", "auto", "XY"):
        with pytest.raises(ValueError, match=r"`plane` must be one of \('xy', 'xz', 'yz'\)"):
            flow_on_plane(flow, np.zeros(3), plane, 10.0, GRID)
    with pytest.raises(ValueError, match="`plane`.*'auto'"):
        plot_filament_flow(extensile, positions, plane="zx")
    for extent in (0.0, -1.0, np.nan, "10", [1.0, 2.0], True):
        with pytest.raises(ValueError, match="`extent`"):
            plane_grid(np.zeros(3), (0, 1), extent, GRID)
    for n in (1, 2.5, True, "10"):
        with pytest.raises(ValueError, match="`n` must be an integer >= 2"):
            plane_grid(np.zeros(3), (0, 1), 10.0, n)
    for axes in ((0, 0), (0, 3), (1,), 2):
        with pytest.raises(ValueError, match="`axes`"):
            plane_grid(np.zeros(3), axes, 10.0, GRID)
    with pytest.raises(ValueError, match="`center`"):
        plane_grid(np.zeros(2), (0, 1), 10.0, GRID)
    with pytest.raises(ValueError, match="both `beads` and `exclude`"):
        flow_on_plane(flow, np.zeros(3), "xy", 10.0, GRID, beads=positions)
    with pytest.raises(ValueError, match="`exclude`"):
        flow_on_plane(flow, np.zeros(3), "xy", 10.0, GRID, beads=positions, exclude=-1.0)


def test_single_sphere_modes_figure_has_three_panels_with_colorbars():
    fig = plot_single_sphere_modes(a=1.5, eta=0.3, n=GRID)
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert len(fig.axes) == 6 and len(panels) == 3  # three panels, three colour bars
    assert [ax.get_title()[:3] for ax in panels] == ["(a)", "(b)", "(c)"]
    for ax in panels:
        (sphere,) = ax.collections[-1].get_paths()  # one bead, drawn at its true radius a
        np.testing.assert_allclose(np.ptp(sphere.vertices, axis=0), 3.0, rtol=1e-2)
        assert ax.get_xlim() == (-9.0, 9.0)  # default extent 12 a
    plt.close(fig)


def test_filament_flow_figure_uses_the_conformations_plane_and_draws_every_bead(extensile):
    positions = levelled_arc()[:, PERMUTE["xz"]]
    fig = plot_filament_flow(extensile, positions, n=GRID, title="arc")
    (ax, bar) = fig.axes
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_title()) == ("x / a", "z / a", "arc")
    assert "log" in bar.get_ylabel()
    beads = ax.collections[-1]
    assert len(beads.get_paths()) == N
    # Default extent: 1.3 x the in-plane size with the beads.
    size = np.ptp(positions[:, 0]) + 2.0
    np.testing.assert_allclose(np.diff(ax.get_xlim()), 1.3 * size, rtol=1e-12)
    plt.close(fig)


def test_plot_flow_draws_on_a_given_axis_and_returns_its_artists(extensile):
    positions = s_shaped()
    field = flow_on_plane(
        jtu.Partial(_filament_flow, extensile, positions),
        np.zeros(3),
        "xy",
        60.0,
        GRID,
        beads=positions,
        exclude=1.0,
    )
    fig, ax = plt.subplots()
    mesh, streams, circles, bar = plot_flow(ax, *field, colorbar=False)
    assert circles is None and bar is None and len(fig.axes) == 1
    assert len(streams.lines.get_segments()) > 0
    log_speed = np.asarray(mesh.get_array()).reshape(GRID, GRID)
    np.testing.assert_allclose(log_speed, np.log10(field[4]), rtol=1e-12)
    np.testing.assert_array_equal(np.isnan(log_speed), np.isnan(field[4]))
    assert plot_filament_flow(extensile, positions, n=GRID, ax=ax) is fig
    plt.close(fig)


def test_flow_cli_draws_a_saved_frame_and_rejects_bad_input(tmp_path, capsys):
    import h5py

    from jaxfil._cli import main
    from jaxfil._io import config_to_toml, resolve_config

    config = resolve_config({"filament": {"n_beads": 10}, "activity": {"stresslet": 0.3}})
    path = tmp_path / "run.h5"
    frames = np.stack([np.asarray(jaxfil.arc(10, 4.0, radius=r)) for r in (60.0, 30.0)])
    with h5py.File(path, "w") as f:
        f["t"], f["positions"] = np.array([0.0, 1.0]), frames
        f.attrs["config"] = config_to_toml(config)
    assert main(["flow", str(path), "--frame", "1", "--plane", "xy", "--grid", "30"]) == 0
    out = tmp_path / "run_flow_1.png"
    assert out.stat().st_size > 10_000 and str(out) in capsys.readouterr().out
    assert main(["flow", str(path), "--frame", "5"]) == 2
    assert "--frame must be in [-2, 1]" in capsys.readouterr().err
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    assert main(["flow", str(tmp_path / "junk.h5")]) == 2
    assert "not a jaxfil run output file" in capsys.readouterr().err
