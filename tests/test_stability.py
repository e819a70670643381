"""Linear stability: Jacobian vs finite differences, zero modes, passive relaxation rates against
Euler-Bernoulli theory, stationary states."""

import json

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import fd_jacobian

import jaxfil
from jaxfil._stability import _zero_mode_generators


@pytest.mark.parametrize("boundary", ["free", "tethered"])
def test_jacobian_equals_central_finite_differences(boundary):
    fil = jaxfil.ActiveFilament(n_beads=7, stresslet=0.3, boundary=boundary)
    r = jaxfil.straight(7, perturbation=0.7, seed=3)
    fd = fd_jacobian(eqx.filter_jit(fil.velocity), r).reshape(r.size, r.size)
    np.testing.assert_allclose(jaxfil.jacobian(fil, r), fd, rtol=1e-6, atol=1e-9 * np.abs(fd).max())


@pytest.fixture(scope="module")
def states():
    out = {}
    for boundary in ("free", "tethered", "clamped"):
        fil = jaxfil.ActiveFilament(n_beads=12, stresslet=0.3, boundary=boundary)
        out[boundary] = (fil, jaxfil.stationary_state(fil))
    return out


@pytest.mark.parametrize("boundary", ["free", "tethered", "clamped"])
def test_stationary_state_solves_the_dynamics_and_is_stretched(states, boundary):
    fil, st = states[boundary]
    assert float(st.residual) < 1e-13
    np.testing.assert_allclose(st.positions[:, 1:], 0.0, atol=1e-12)  # still straight
    bonds = np.diff(np.asarray(st.positions[:, 0]))
    assert np.all(bonds > float(fil.bond_length))  # extensile: every bond stretched
    assert np.ptp(bonds) > 1e-4  # ... and non-uniformly
    if boundary != "free":
        np.testing.assert_array_equal(st.positions[0], 0.0)


@pytest.mark.parametrize("boundary, expected", [("free", 5), ("tethered", 2), ("clamped", 0)])
def test_exactly_the_expected_rigid_zero_modes_are_removed(states, boundary, expected):
    fil, st = states[boundary]
    sp = jaxfil.spectrum(fil, st.positions)
    assert sp.n_zero_modes == expected
    n = fil.n_beads
    dof = 3 * (n - 1) if boundary != "free" else 3 * n
    assert sp.eigenvalues.shape == (dof - expected,)
    jac = np.asarray(jaxfil.jacobian(fil, st.positions))
    if boundary != "free":
        jac = jac[3:, 3:]
    gens = np.asarray(_zero_mode_generators(fil, st.positions))
    if expected:
        # the rigid motions are exact zero modes: J Z = 0
        assert np.abs(jac @ gens).max() < 1e-12 * np.abs(jac).max()
    # a bent (non-collinear) free or tethered filament has one more rigid rotation
    bent = jaxfil.ActiveFilament(n_beads=12, stresslet=0.0, boundary=boundary)
    assert jaxfil.count_zero_modes(bent, jaxfil.arc(12, 4.0, radius=30.0)) == expected + (
        expected > 0
    )


def test_passive_filament_is_stable_and_relaxes_at_euler_bernoulli_rates():
    n, b0, kbar = 32, 4.0, 0.4
    fil = jaxfil.ActiveFilament(n_beads=n, stresslet=0.0, hydrodynamics="local")
    st = jaxfil.stationary_state(fil)
    sp = jaxfil.spectrum(fil, st.positions)
    rates = np.sort(-np.asarray(sp.eigenvalues.real))
    assert rates.min() > 0
    np.testing.assert_allclose(np.asarray(sp.eigenvalues.imag), 0.0, atol=1e-15)
    # free-free beam: rate = EI q^4 / zeta, EI = kbar b0, zeta = 6 pi eta a / b0 per length,
    # cos(qL) cosh(qL) = 1; each transverse mode twice (two planes); L = N b0 for the chain
    ei, zeta, length = kbar * b0, np.pi / b0, n * b0
    q_l = np.array([4.730040745, 7.853204624, 10.99560784])
    theory = ei * (q_l / length) ** 4 / zeta
    slowest = rates[[0, 2, 4]]
    np.testing.assert_allclose(rates[[1, 3, 5]], slowest, rtol=1e-8)  # planar degeneracy
    # discretisation error grows with the mode number
    assert abs(slowest[0] / theory[0] - 1) < 0.003
    assert abs(slowest[1] / theory[1] - 1) < 0.006
    assert abs(slowest[2] / theory[2] - 1) < 0.02


def test_passive_filament_with_hydrodynamics_is_stable():
    fil = jaxfil.ActiveFilament(n_beads=16, stresslet=0.0)
    st = jaxfil.stationary_state(fil)
    assert float(jnp.max(jaxfil.spectrum(fil, st.positions).eigenvalues.real)) < 0


@pytest.mark.parametrize("boundary", ["free", "tethered"])
def test_no_instability_without_hydrodynamic_interactions(boundary):
    for activity in (0.0, 50.0, 200.0, 1000.0):
        fil = jaxfil.ActiveFilament.from_activity_number(
            activity, n_beads=16, boundary=boundary, hydrodynamics="local"
        )
        st = jaxfil.stationary_state(fil)
        assert float(jnp.max(jaxfil.spectrum(fil, st.positions).eigenvalues.real)) < 0


def test_hydrodynamics_destabilises_extensile_filaments_and_clamped_ones_oscillate():
    big = jaxfil.ActiveFilament(n_beads=32, stresslet=0.3)
    s_free = jaxfil.spectrum(big, jaxfil.stationary_state(big).positions)
    assert float(s_free.eigenvalues[0].real) > 0
    assert abs(float(s_free.eigenvalues[0].imag)) == 0.0  # simple instability, not Hopf
    clamped = jaxfil.ActiveFilament(n_beads=32, stresslet=0.3, boundary="clamped")
    s_cl = jaxfil.spectrum(clamped, jaxfil.stationary_state(clamped).positions)
    assert float(s_cl.eigenvalues[0].real) > 0
    assert abs(float(s_cl.eigenvalues[0].imag)) > 1e-2 * float(s_cl.eigenvalues[0].real)  # Hopf


@pytest.fixture(scope="module")
def tethered_threshold():
    fil = jaxfil.ActiveFilament(n_beads=12, boundary="tethered")
    return fil, jaxfil.stability_threshold(fil, (0.0, 400.0), n_scan=9, rtol=1e-9)


rate = eqx.filter_jit(lambda f, s0: jaxfil.growth_rate(eqx.tree_at(lambda g: g.stresslet, f, s0)))


def _root(fil, s0, tol=1e-12):
    """Secant refinement of growth_rate(s0) = 0 from a nearby s0 (independent of the API)."""
    a, b = s0 * (1 - 1e-3), s0 * (1 + 1e-3)
    ga, gb = float(rate(fil, jnp.asarray(a))), float(rate(fil, jnp.asarray(b)))
    for _ in range(30):
        c = b - gb * (b - a) / (gb - ga)
        a, ga = b, gb
        b = c
        gb = float(rate(fil, jnp.asarray(b)))
        if abs(b - a) < tol * abs(b):
            break
    return b


def test_threshold_is_a_root_and_its_implicit_derivatives_match_finite_differences(
    tethered_threshold,
):
    fil, th = tethered_threshold
    assert 0 < th.activity_number < 400
    assert th.kind == "simple"
    # a root: the growth rate vanishes there and changes sign across it
    assert abs(th.growth_rate) < 1e-12
    fil_c = eqx.tree_at(lambda f: f.stresslet, fil, jnp.asarray(th.stresslet))
    assert th.activity_number == pytest.approx(float(fil_c.activity_number), rel=1e-12)
    above, below = jnp.asarray(th.stresslet * 1.01), jnp.asarray(th.stresslet * 0.99)
    assert float(rate(fil, above)) > 0 > float(rate(fil, below))
    # implicit derivatives against central finite differences of the threshold
    n1 = fil.n_beads - 1
    for name, field, h in (
        ("dA_c/dkbar", "bending_rigidity", 4e-4),
        ("dA_c/db0", "bond_length", 4e-3),
    ):
        values = []
        for sign in (+1, -1):
            p = float(getattr(fil, field)) + sign * h
            # a strong float64 leaf like the filament's own: `rate` is not recompiled
            f = eqx.tree_at(
                lambda f, field=field: getattr(f, field), fil, jnp.asarray(p, jnp.float64)
            )
            s_c = _root(f, th.stresslet)
            values.append(n1 * float(f.bond_length) ** 2 * s_c / float(f.bending_rigidity))
        fd = (values[0] - values[1]) / (2 * h)
        np.testing.assert_allclose(th.derivatives[name], fd, rtol=1e-5)


def test_scan_is_vmapped_and_agrees_with_spectrum():
    fil = jaxfil.ActiveFilament(n_beads=10)
    res = jaxfil.scan(fil, jnp.array([0.0, 100.0, 600.0]))
    assert res.eigenvalues.shape[0] == 3
    assert np.all(np.asarray(res.residuals) < 1e-12)
    assert np.all(np.asarray(res.longitudinal_max) < 0)  # stretching modes are stable
    fil600 = jaxfil.ActiveFilament.from_activity_number(600.0, n_beads=10)
    st = jaxfil.stationary_state(fil600)
    full = np.asarray(jaxfil.spectrum(fil600, st.positions).eigenvalues)
    transverse = np.asarray(res.eigenvalues[2])
    # each transverse eigenvalue appears twice (y and z) in the full spectrum
    for lam in transverse[:4]:
        assert np.sum(np.abs(full - lam) < 1e-10 * np.abs(full).max()) == 2


def _cli_json(capsys, *argv):
    from jaxfil._cli import main

    assert main(["stability", *argv]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    return out, json.loads(out[-1])


def test_stability_cli_reports_the_threshold_as_json_and_plots(
    tethered_threshold, capsys, tmp_path
):
    _, th = tethered_threshold
    png = tmp_path / "eig.png"
    args = ("--n-beads", "12", "--boundary", "tethered", "--activity-range", "0", "400")
    out, report = _cli_json(capsys, *args, "--n-scan", "9", "--json", "--plot", str(png))
    assert report["activity_threshold"] == pytest.approx(th.activity_number, rel=1e-6)
    assert report["stresslet_threshold"] == pytest.approx(th.stresslet, rel=1e-6)
    assert report["unstable_mode"]["kind"] == "simple"
    assert len(report["unstable_mode"]["shape"]) == 12
    assert abs(report["eigenvalue"]["real"]) < 1e-12 and report["eigenvalue"]["imag"] == 0.0
    assert report["filament"]["boundary"] == "tethered" and report["activity_range"] == [0, 400]
    assert "unstable beyond A_c" in out[1]
    assert png.stat().st_size > 10_000


def test_stability_cli_without_hydrodynamics_finds_nothing_and_says_where_it_looked(capsys):
    args = (
        "--n-beads",
        "10",
        "--no-hydrodynamics",
        "--activity-range",
        "0",
        "600",
        "--n-scan",
        "7",
    )
    out, report = _cli_json(capsys, *args, "--json")
    for key in ("stresslet_threshold", "activity_threshold", "unstable_mode", "eigenvalue"):
        assert report[key] is None
    assert report["activity_range"] == [0, 600] and report["growth_rate"] < 0
    assert report["fluid"]["hydrodynamics"] == "local"
    assert "no instability for A_s in [0, 600]" in out[-2]


def test_stability_cli_rejects_bad_parameters_by_name(capsys):
    from jaxfil._cli import main

    assert main(["stability", "--n-beads", "2"]) == 2
    assert "filament.n_beads" in capsys.readouterr().err
    assert main(["stability", "--bending-rigidity", "-1"]) == 2
    assert "filament.bending_rigidity" in capsys.readouterr().err


@pytest.mark.parametrize("boundary", ["free", "tethered", "clamped"])
@pytest.mark.parametrize("method", ["newton", "chord"])
def test_straight_stationary_state_equals_the_general_solve(states, boundary, method):
    fil, st = states[boundary]
    straight = jaxfil.straight_stationary_state(fil, method=method)
    assert float(straight.residual) < 1e-13
    np.testing.assert_allclose(straight.positions, st.positions, rtol=0, atol=1e-11)
