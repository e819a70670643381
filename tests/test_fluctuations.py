"""Linearised Brownian fluctuations: the Lyapunov solve, the Gibbs covariance it equals without
activity, and the departure from it that activity makes, diverging at the threshold."""

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import jaxfil


def test_solve_lyapunov_matches_scipy_for_stable_matrices_with_complex_spectra():
    rng = np.random.default_rng(4)
    for n in (1, 7, 30):
        a = rng.standard_normal((n, n)) * 2.0 - 3.0 * np.sqrt(n) * np.eye(n)
        assert np.max(np.linalg.eigvals(a).real) < 0
        q = rng.standard_normal((n, n))
        q = q @ q.T
        x = np.asarray(jaxfil.solve_lyapunov(jnp.asarray(a), jnp.asarray(q)))
        ref = scipy.linalg.solve_continuous_lyapunov(a, -q)
        np.testing.assert_allclose(x, ref, rtol=0, atol=1e-13 * np.abs(ref).max())
        np.testing.assert_allclose(a @ x + x @ a.T + q, 0.0, atol=1e-12 * np.abs(q).max())


@pytest.mark.parametrize(
    "kwargs",
    [
        {"boundary": "free"},
        {"boundary": "tethered"},
        {"boundary": "clamped"},
    ],
    ids=["free", "tethered", "clamped"],
)
def test_without_activity_the_stationary_covariance_is_the_gibbs_covariance(kwargs):
    kwargs = {"n_beads": 6, **kwargs}
    fil = jaxfil.ActiveFilament(stresslet=0.0, **kwargs)
    r = jaxfil.stationary_state(fil).positions
    kt = 0.01
    c = jaxfil.stationary_covariance(fil, r, kt)
    g = jaxfil.gibbs_covariance(fil, r, kt)
    assert c.shape == g.shape == (3 * fil.n_beads, 3 * fil.n_beads)
    np.testing.assert_allclose(c, g, rtol=0, atol=1e-10 * float(jnp.max(jnp.abs(g))))
    np.testing.assert_allclose(c, c.T, atol=0)
    assert float(jnp.min(jnp.linalg.eigvalsh(g))) > -1e-12 * float(jnp.max(jnp.abs(g)))
    # bonds: the variance of a bond's length is kT / k (harmonic springs, small kT)
    if fil.boundary == "free":
        e = np.zeros(3 * fil.n_beads)
        e[0], e[3] = -1.0, 1.0  # x_2 - x_1, the first bond's stretch
        np.testing.assert_allclose(e @ np.asarray(c) @ e, kt / float(fil.spring_constant))
    if fil.boundary != "free":
        np.testing.assert_allclose(c[:3], 0.0, atol=0)  # the pinned bead does not move


def test_activity_breaks_the_gibbs_covariance_and_the_bending_variance_diverges_at_threshold():
    base = jaxfil.ActiveFilament(10, boundary="tethered", stresslet=0.0)
    threshold = jaxfil.stability_threshold(base, (0.0, 400.0), n_scan=17)
    a_c = threshold.activity_number
    r0 = jaxfil.straight_stationary_state(base).positions
    kt = 1e-3
    gibbs = np.asarray(jaxfil.gibbs_covariance(base, r0, kt))
    y = np.arange(1 + 3, 3 * 10, 3)  # the in-plane transverse coordinates, beads 2..N
    mode = np.asarray(threshold.mode)[1:]  # the critical mode, beads 2..N
    mode = mode / np.linalg.norm(mode)

    def variance(fraction):
        fil = jaxfil.with_parameters(
            base, stresslet=fraction * a_c * base.kappa / base.contour_length
        )
        r = jaxfil.straight_stationary_state(fil).positions
        c = np.asarray(jaxfil.stationary_covariance(fil, r, kt))
        return mode @ c[np.ix_(y, y)] @ mode

    var_gibbs = mode @ gibbs[np.ix_(y, y)] @ mode
    fractions = np.array([0.3, 0.6, 0.9, 0.99, 0.999])
    var = np.array([variance(f) for f in fractions])
    assert var[0] > 1.01 * var_gibbs  # extensile activity already softens the mode
    assert np.all(np.diff(var) > 0)
    # the critical mode's variance grows as 1 / (A_c - A_s): its rate vanishes linearly
    scaled = var[-2:] * (1.0 - fractions[-2:])
    np.testing.assert_allclose(scaled[1], scaled[0], rtol=0.05)
    assert var[-1] > 100 * var_gibbs


def test_stationary_covariance_refuses_unstable_or_moving_states_and_bad_temperatures():
    fil = jaxfil.ActiveFilament(10, boundary="tethered", stresslet=0.0)
    r = jaxfil.straight_stationary_state(fil).positions
    with pytest.raises(ValueError, match="temperature"):
        jaxfil.stationary_covariance(fil, r, 0.0)
    with pytest.raises(ValueError, match="not a stationary state"):
        jaxfil.stationary_covariance(fil, jaxfil.arc(10, 4.0, radius=20.0), 1.0)
    # above the threshold (175 at N = 10, `test_activity_breaks_...`)
    unstable = jaxfil.with_parameters(fil, stresslet=250.0 * fil.kappa / fil.contour_length)
    r = jaxfil.straight_stationary_state(unstable).positions
    with pytest.raises(ValueError, match="linearly unstable"):
        jaxfil.stationary_covariance(unstable, r, 1.0)


def test_entropy_production_vanishes_at_equilibrium_and_matches_a_rotating_ou_process():
    # d x = A x dt + sqrt(2) dW with A = [[-1, w], [-w, -1]]: C = I, Q = A + I, rate 2 w^2
    w = 0.7
    a = jnp.array([[-1.0, w], [-w, -1.0]])
    c = jaxfil.solve_lyapunov(a, 2.0 * jnp.eye(2))
    np.testing.assert_allclose(c, np.eye(2), atol=1e-14)
    rate = jaxfil._fluctuations._ou_entropy_production(a, jnp.eye(2), c)
    np.testing.assert_allclose(rate, 2 * w**2, rtol=1e-13)
    passive = jaxfil.ActiveFilament(10, boundary="tethered", stresslet=0.0)
    r = jaxfil.straight_stationary_state(passive).positions
    scale = float(jnp.max(jnp.abs(jaxfil.jacobian(passive, r))))
    assert abs(float(jaxfil.entropy_production_rate(passive, r, 1e-3))) < 1e-9 * scale
    active = jaxfil.with_parameters(
        passive, stresslet=100.0 * passive.kappa / passive.contour_length
    )
    r = jaxfil.straight_stationary_state(active).positions
    s1 = float(jaxfil.entropy_production_rate(active, r, 1e-3))
    s2 = float(jaxfil.entropy_production_rate(active, r, 1e-1))
    assert s1 > 1e-6 * scale
    np.testing.assert_allclose(s2, s1, rtol=1e-8)  # linear theory: independent of kT
