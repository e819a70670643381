"""The Lanczos route to the correlated Brownian noise: `B xi` with `B = P mu^(1/2)` (the symmetric
square root of the mobility by Lanczos steps) instead of the Cholesky factor, checked against
the exact square root (eigendecomposition), the pin's constraint, finite differences, and one
Euler-Maruyama step of `simulate` written out by hand."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfil
from jaxfil._model import _lanczos_sqrt


def _sqrt(matrix):
    lam, q = np.linalg.eigh(np.asarray(matrix))
    return q @ np.diag(np.sqrt(lam)) @ q.T


def test_lanczos_noise_is_the_symmetric_square_root_and_keeps_the_pin():
    fil = jaxfil.ActiveFilament(n_beads=16, stresslet=0.0)
    r = jaxfil.straight(16, perturbation=0.5, seed=3)
    xi = jax.random.normal(jax.random.key(0), (48,))
    exact = _sqrt(fil.mobility(r)) @ np.asarray(xi)
    for m, tol in ((24, 1e-10), (16, 1e-6)):
        got = np.asarray(fil.noise_displacement(r, xi, "lanczos", m)).ravel()
        assert np.linalg.norm(got - exact) / np.linalg.norm(exact) < tol, m
    chol = np.asarray(fil.noise_displacement(r, xi)).ravel()
    np.testing.assert_allclose(chol, np.asarray(fil.noise_factor(r)) @ np.asarray(xi), rtol=1e-12)

    # tethered: bead 1 never moves, and B B^T is the constrained mobility P mu P^T
    teth = jaxfil.ActiveFilament(n_beads=12, boundary="tethered", stresslet=0.0)
    r = jaxfil.straight(12, perturbation=0.5, seed=4)
    cols = jax.vmap(lambda e: teth.noise_displacement(r, e, "lanczos", 30).ravel())(jnp.eye(36))
    b = np.asarray(cols).T  # column i is B e_i
    assert np.max(np.abs(b[:3])) < 1e-14 * np.max(np.abs(b))
    chol_b = np.asarray(teth.noise_factor(r))
    np.testing.assert_allclose(b @ b.T, chol_b @ chol_b.T, atol=1e-10 * np.max(np.abs(b @ b.T)))

    # an invariant subspace reached at once (a multiple of the identity) is exact, not NaN
    z = jnp.arange(1.0, 7.0)
    np.testing.assert_allclose(_lanczos_sqrt(4.0 * jnp.eye(6), z, 5), 2.0 * z, rtol=1e-14)


def test_lanczos_noise_derivative_matches_finite_differences():
    fil = jaxfil.ActiveFilament(n_beads=10, stresslet=0.0)
    r = jaxfil.straight(10, perturbation=0.5, seed=5)
    xi = jax.random.normal(jax.random.key(1), (30,))
    d = jax.random.normal(jax.random.key(2), r.shape)

    def f(x):
        return fil.noise_displacement(x, xi, "lanczos", 24)

    _, tangent = jax.jvp(f, (r,), (d,))
    h = 1e-4
    central = (f(r + h * d) - f(r - h * d)) / (2 * h)
    np.testing.assert_allclose(tangent, central, rtol=1e-6, atol=1e-8 * float(jnp.abs(f(r)).max()))


def test_a_lanczos_brownian_step_is_drift_plus_the_square_root_noise():
    fil = jaxfil.ActiveFilament(n_beads=8, boundary="tethered", stresslet=0.2)
    r0 = jaxfil.straight(8, perturbation=0.3, seed=6)
    kt, dt, key = 0.5, 0.05, jax.random.key(7)
    run = jaxfil.simulate(
        fil, r0, dt, temperature=kt, dt=dt, key=key, n_saves=2, noise="lanczos",
        lanczos_iterations=20,
    )  # fmt: skip
    xi = jax.random.normal(jax.random.fold_in(key, 0), (24,))
    drift = fil.velocity(r0) + fil.ito_drift(r0, kt)
    want = r0 + dt * drift + jnp.sqrt(2 * kt * dt) * fil.noise_displacement(r0, xi, "lanczos", 20)
    np.testing.assert_allclose(run.positions[1], want, rtol=0, atol=1e-12)
    assert float(jnp.max(jnp.abs(run.positions[1, 0] - r0[0]))) < 1e-14  # the pin holds


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(noise="qr"), "`noise` must be one of"),
        (dict(noise="lanczos", lanczos_iterations=0), "`lanczos_iterations` must be an integer"),
        (dict(noise="lanczos", lanczos_iterations=19), "from 1 to 3N = 18"),
    ],
)
def test_bad_noise_arguments_are_named(kwargs, match):
    fil = jaxfil.ActiveFilament(n_beads=6)
    r0 = jaxfil.straight(6)
    with pytest.raises(ValueError, match=match):
        jaxfil.simulate(fil, r0, 1.0, temperature=1.0, key=0, **kwargs)
    local = jaxfil.ActiveFilament(n_beads=6, hydrodynamics="local")
    with pytest.raises(ValueError, match="needs the RPY mobility"):
        local.noise_displacement(r0, jnp.zeros(18), "lanczos")
