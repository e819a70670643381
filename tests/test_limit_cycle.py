"""Periodic orbits by Newton shooting; their parameter derivatives by implicit differentiation."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfil


class StuartLandau(eqx.Module):
    r"""$\dot z = (\mu + i\omega)z - (1 + i\gamma)|z|^2 z$, $\dot w = -\lambda w$: a limit cycle of
    radius $\sqrt\mu$, period $2\pi/(\omega - \gamma\mu)$ and multipliers $1$, $e^{-2\mu T}$,
    $e^{-\lambda T}$, all in closed form."""

    mu: jax.Array
    omega: jax.Array
    gamma: jax.Array
    lam: jax.Array

    def __call__(self, y):
        x, v, w = y
        r2 = x * x + v * v
        dx = self.mu * x - self.omega * v - r2 * (x - self.gamma * v)
        dv = self.omega * x + self.mu * v - r2 * (v + self.gamma * x)
        return jnp.stack([dx, dv, -self.lam * w])


def _system(mu=0.5, omega=2.0, gamma=0.8, lam=0.3):
    return StuartLandau(*(jnp.asarray(v, jnp.float64) for v in (mu, omega, gamma, lam)))


def test_limit_cycle_of_the_stuart_landau_oscillator_has_its_closed_form_period_and_multipliers():
    sys = _system()
    mu, omega, gamma, lam = 0.5, 2.0, 0.8, 0.3
    period = 2 * np.pi / (omega - gamma * mu)
    cycle = jaxfil.limit_cycle(sys, jnp.array([0.75, 0.1, 0.05]), 1.1 * period, tol=1e-9)
    np.testing.assert_allclose(cycle.period, period, rtol=1e-7)
    np.testing.assert_allclose(jnp.sum(cycle.positions[:2] ** 2), mu, rtol=1e-7)
    np.testing.assert_allclose(cycle.positions[2], 0.0, atol=1e-8)
    expected = np.sort([1.0, np.exp(-2 * mu * period), np.exp(-lam * period)])[::-1]
    np.testing.assert_allclose(np.abs(cycle.multipliers), expected, rtol=1e-5, atol=1e-9)
    assert bool(cycle.stable)
    np.testing.assert_allclose(cycle.frequency, omega - gamma * mu, rtol=1e-7)


def test_period_and_orbit_derivatives_match_the_closed_form():
    guess = jnp.array([0.7, 0.0, 0.1])

    def observables(sys):
        cycle = jaxfil.limit_cycle(sys, guess, 4.0, tol=1e-10)
        return cycle.period, jnp.sum(cycle.positions[:2] ** 2)

    sys = _system()
    (d_period, d_radius2) = jax.jacrev(observables)(sys)
    mu, omega, gamma = 0.5, 2.0, 0.8
    freq = omega - gamma * mu
    np.testing.assert_allclose(d_period.mu, 2 * np.pi * gamma / freq**2, rtol=1e-6)
    np.testing.assert_allclose(d_period.omega, -2 * np.pi / freq**2, rtol=1e-6)
    np.testing.assert_allclose(d_period.gamma, 2 * np.pi * mu / freq**2, rtol=1e-6)
    np.testing.assert_allclose(d_period.lam, 0.0, atol=1e-8)
    # the orbit radius: r^2 = mu whatever the phase the Newton solve settled on
    np.testing.assert_allclose(d_radius2.mu, 1.0, rtol=1e-6)
    np.testing.assert_allclose(d_radius2.omega, 0.0, atol=1e-7)
    # forward mode gives the same
    _, tangent = jax.jvp(
        lambda m: observables(eqx.tree_at(lambda s: s.mu, sys, m))[0], (sys.mu,), (1.0,)
    )
    np.testing.assert_allclose(tangent, d_period.mu, rtol=1e-8)


def test_limit_cycle_reports_a_failed_newton_solve_and_bad_arguments():
    sys = _system()
    with pytest.raises(RuntimeError, match="did not converge: residual"):
        jaxfil.limit_cycle(sys, jnp.array([3.0, 0.0, 1.0]), 1.0, max_iterations=1)
    with pytest.raises(ValueError, match="`period_guess`"):
        jaxfil.limit_cycle(sys, jnp.array([1.0, 0.0, 0.0]), -1.0)
    with pytest.raises(ValueError, match="`max_iterations`"):
        jaxfil.limit_cycle(sys, jnp.array([1.0, 0.0, 0.0]), 1.0, max_iterations=0)
    fil = jaxfil.ActiveFilament(n_beads=5, boundary="tethered")
    with pytest.raises(ValueError, match="positions"):
        jaxfil.limit_cycle(fil, jnp.zeros((4, 3)), 1.0)
