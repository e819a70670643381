"""Brownian dynamics: Stokes-Einstein, RPY pair diffusion, Gibbs sampling, Ito drift.

Statistical tests use fixed seeds (no flakiness) and assert at a stated confidence level: each
estimate must lie within Z = 4 standard errors of the exact value (two-sided probability of a
false failure 6e-5 per check for a correct implementation), and a histogram's chi-square must be
below its 99.99 % quantile.
"""

import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import optimized_compilation

import jaxfil

Z = 4.0
A, ETA, KT = 1.0, 1.0 / 6.0, 0.5


def chi2_quantile_9999(dof):
    """Wilson-Hilferty approximation of the 99.99 % quantile of chi-square (error < 1 %)."""
    z = 3.719  # standard normal 99.99 % quantile
    return dof * (1 - 2 / (9 * dof) + z * math.sqrt(2 / (9 * dof))) ** 3


def rpy_noise(r):
    return jnp.linalg.cholesky(jaxfil.mobility_matrix(r, A, ETA))


def no_drift(r):
    return jnp.zeros_like(r)


def displacements(r0, t, n_samples, n_steps, seed):
    keys = jax.random.split(jax.random.key(seed), n_samples)

    def one(k):
        traj = jaxfil.brownian_dynamics(
            no_drift, rpy_noise, r0, t, temperature=KT, key=k, dt=t / n_steps, n_saves=2
        )
        return traj.positions[-1] - r0

    return np.asarray(jax.jit(jax.vmap(one))(keys))


def test_free_sphere_diffuses_with_stokes_einstein():
    t, m = 2.0, 16000
    d = displacements(jnp.zeros((1, 3)), t, m, 20, seed=0)[:, 0]
    diffusion = KT / (6 * np.pi * ETA * A)
    sq = np.sum(d**2, axis=1)
    estimate = sq.mean() / (6 * t)
    stderr = sq.std(ddof=1) / np.sqrt(m) / (6 * t)
    assert abs(estimate - diffusion) < Z * stderr
    assert Z * stderr < 0.03 * diffusion  # the test has the power to see a 3 % error
    np.testing.assert_array_less(np.abs(d.mean(axis=0)), Z * d.std(axis=0) / np.sqrt(m))
    # isotropic, uncorrelated components
    cov = np.cov(d.T) / (2 * t)
    np.testing.assert_allclose(np.diag(cov), diffusion, rtol=Z * np.sqrt(2 / m))
    off = cov[np.triu_indices(3, 1)]
    assert np.all(np.abs(off) < Z * diffusion / np.sqrt(m))


def test_two_spheres_relative_and_collective_diffusion_follow_rpy_pair_mobility():
    sep = 2.5 * A
    r0 = jnp.array([[0.0, 0.0, 0.0], [sep, 0.0, 0.0]])
    t, m = 0.02, 8000  # short: rms displacement 0.11 a, the pair mobility barely changes
    d = displacements(r0, t, m, 4, seed=1)
    mu = np.asarray(jaxfil.mobility_matrix(r0, A, ETA))
    self_, par, perp = mu[0, 0], mu[0, 3], mu[1, 4]
    rel = d[:, 1] - d[:, 0]
    col = 0.5 * (d[:, 1] + d[:, 0])
    predictions = {
        "relative, along the line of centres": (rel[:, 0], 2 * (self_ - par)),
        "relative, transverse": (rel[:, 1], 2 * (self_ - perp)),
        "collective, along": (col[:, 0], 0.5 * (self_ + par)),
        "collective, transverse": (col[:, 2], 0.5 * (self_ + perp)),
    }
    for name, (samples, mobility) in predictions.items():
        estimate = np.mean(samples**2) / (2 * KT * t)
        stderr = np.std(samples**2, ddof=1) / np.sqrt(m) / (2 * KT * t)
        assert abs(estimate - mobility) < Z * stderr, name
        # without hydrodynamic interactions the prediction would be clearly rejected
        bare = 2 * self_ if name.startswith("relative") else 0.5 * self_
        assert abs(estimate - bare) > 3 * Z * stderr, name


@pytest.fixture(scope="module")
def passive_samples():
    """64 independent free passive filaments (N = 4), 21 saves each after a burn-in."""
    fil = jaxfil.ActiveFilament(n_beads=4, stresslet=0.0, bending_rigidity=1.0)
    r0 = jaxfil.straight(4)

    def one(k):
        return jaxfil.simulate(fil, r0, 600.0, temperature=KT, key=k, dt=0.05, n_saves=25).positions

    keys = jax.random.split(jax.random.key(2), 64)
    with optimized_compilation():  # 64 x 12000 steps: run time dominates
        positions = np.asarray(jax.jit(jax.vmap(one))(keys))[:, 4:]  # drop t < 100 (burn-in)
    b = positions[:, :, 1:] - positions[:, :, :-1]
    lengths = np.linalg.norm(b, axis=-1)
    bh = b / lengths[..., None]
    cos = np.sum(bh[:, :, 1:] * bh[:, :, :-1], axis=-1)
    return fil, lengths, cos


def _bond_length_moments(k, b0):
    """Exact mean and variance of p(l) ~ l^2 exp(-k (l - b0)^2 / (2 kT)) on l > 0."""
    ell = np.linspace(1e-6, b0 + 20 * np.sqrt(KT / k), 200001)
    w = ell**2 * np.exp(-k * (ell - b0) ** 2 / (2 * KT))
    w /= np.trapezoid(w, ell)
    mean = np.trapezoid(ell * w, ell)
    return mean, np.trapezoid((ell - mean) ** 2 * w, ell)


def test_passive_filament_samples_gibbs_bond_lengths(passive_samples):
    fil, lengths, _ = passive_samples
    mean, var = _bond_length_moments(float(fil.spring_constant), float(fil.bond_length))
    # independent filaments: standard errors from the spread of per-filament averages
    per_mean = lengths.mean(axis=(1, 2))
    per_var = ((lengths - mean) ** 2).mean(axis=(1, 2))
    n = len(per_mean)
    assert abs(per_mean.mean() - mean) < Z * per_mean.std(ddof=1) / np.sqrt(n)
    # Euler-Maruyama biases the variance by O(dt): ~1.5 % here, well inside Z standard errors
    assert abs(per_var.mean() - var) < Z * per_var.std(ddof=1) / np.sqrt(n)
    assert var < KT / float(fil.spring_constant)  # the l^2 Jacobian narrows the distribution


def test_passive_filament_samples_gibbs_bending_angles(passive_samples):
    fil, _, cos = passive_samples
    kbar = float(fil.bending_rigidity)
    beta = kbar / KT
    exact_mean = 1 / np.tanh(beta) - 1 / beta
    per = cos.mean(axis=(1, 2))
    assert abs(per.mean() - exact_mean) < Z * per.std(ddof=1) / np.sqrt(len(per))
    # histogram of cos(phi) (p(cos phi) ~ exp(beta cos phi)), bins of equal probability,
    # one angle per filament every second save: nearly independent samples
    x = cos[:, ::2, 0].ravel()
    n_bins = 8
    u = np.linspace(0, 1, n_bins + 1)
    # inverse CDF of p(c) ~ exp(beta c) on [-1, 1]
    edges = np.log(np.exp(-beta) + u * (np.exp(beta) - np.exp(-beta))) / beta
    edges[0], edges[-1] = -1.0, 1.0
    counts, _ = np.histogram(x, bins=edges)
    expected = len(x) / n_bins
    chi2 = np.sum((counts - expected) ** 2 / expected)
    assert chi2 < chi2_quantile_9999(n_bins - 1), (chi2, counts)


def test_ito_drift_vanishes_for_free_filament_and_matches_finite_differences_when_tethered():
    r = jaxfil.straight(5, perturbation=0.6, seed=3)
    free = jaxfil.ActiveFilament(n_beads=5, stresslet=0.0)
    np.testing.assert_allclose(free.ito_drift(r, KT), 0.0)
    # the RPY mobility itself is divergence-free: its finite-difference divergence vanishes
    h = 1e-5
    flat = np.asarray(r).reshape(-1)

    def divergence(matrix_fn):
        div = np.zeros(flat.size)
        for j in range(flat.size):
            e = np.zeros(flat.size)
            e[j] = h
            d = (
                np.asarray(matrix_fn(jnp.asarray(flat + e).reshape(-1, 3)))
                - np.asarray(matrix_fn(jnp.asarray(flat - e).reshape(-1, 3)))
            ) / (2 * h)
            div += d[:, j]
        return div

    np.testing.assert_allclose(divergence(free.mobility), 0.0, atol=1e-9)
    tethered = jaxfil.ActiveFilament(n_beads=5, stresslet=0.0, boundary="tethered")

    def constrained(rr):
        b = tethered.noise_factor(rr)
        return b @ b.T

    drift = tethered.ito_drift(r, KT)
    np.testing.assert_allclose(
        drift.reshape(-1), KT * divergence(constrained), rtol=1e-6, atol=1e-12
    )
    assert np.abs(drift).max() > 1e-4  # a real effect, pointing away from the pivot
    assert float(drift[1, 0]) > 0


@pytest.mark.parametrize("boundary", ["tethered", "clamped"])
def test_closed_form_ito_drift_equals_forward_mode_divergence_also_for_overlapping_beads(boundary):
    fil = jaxfil.ActiveFilament(n_beads=6, stresslet=0.1, boundary=boundary)
    # beads 2 and 4 overlap the pin (r < 2a): the overlap-corrected RPY form enters
    r = jnp.array(
        [[0, 0, 0], [1.5, 0, 0], [2.2, 1.4, 0], [0.6, 1.0, 0.3], [2, 3.5, 1], [4.5, 4, 2.2]],
        dtype=jnp.float64,
    )

    def constrained(flat):
        mu = fil._mobility_impl(flat.reshape(-1, 3))
        p = fil._constraint_projection(mu)
        return p @ mu @ p.T

    div = jnp.einsum("ijj->i", jax.jacfwd(constrained)(r.reshape(-1))).reshape(-1, 3)
    dist = np.linalg.norm(np.asarray(r[1:] - r[0:1]), axis=1)
    assert dist.min() < 2.0  # some bead overlaps the pin: the corrected RPY form enters
    np.testing.assert_allclose(fil.ito_drift(r, 0.3), 0.3 * div, rtol=1e-12, atol=1e-15)


def test_pinned_bead_never_moves_under_noise():
    fil = jaxfil.ActiveFilament(n_beads=5, stresslet=0.2, boundary="tethered")
    traj = jaxfil.simulate(fil, jaxfil.straight(5), 20.0, temperature=KT, key=7, n_saves=5)
    np.testing.assert_array_equal(traj.positions[:, 0], 0.0)
    assert np.abs(traj.positions[-1, 1:, 1:]).max() > 0.1  # the others fluctuate


def test_brownian_runs_are_reproducible_from_the_key():
    fil = jaxfil.ActiveFilament(n_beads=4, stresslet=0.1)
    r0 = jaxfil.straight(4)
    a = jaxfil.simulate(fil, r0, 5.0, temperature=KT, key=3, n_saves=3).positions
    b = jaxfil.simulate(fil, r0, 5.0, temperature=KT, key=jax.random.key(3), n_saves=3).positions
    c = jaxfil.simulate(fil, r0, 5.0, temperature=KT, key=4, n_saves=3).positions
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_step_increments_are_keyed_by_step_index_not_by_the_bits_of_the_step_times():
    from jaxfil._integrate import _StepBrownianPath

    key = jax.random.key(7)
    shape = jax.ShapeDtypeStruct((6,), jnp.float64)
    path = _StepBrownianPath(1.0, 3.0, 40, shape, key)  # steps of 0.05
    dt = 0.05
    for k in (0, 1, 17, 39):
        t0 = 1.0 + k * dt
        expected = jax.random.normal(jax.random.fold_in(key, k), (6,), jnp.float64) * dt**0.5
        # the step times of a solve carry round-off; the increment must not depend on it
        for jitter in (0.0, 3e-15, -3e-15):
            got = path.evaluate(t0 + jitter, t0 + dt)
            np.testing.assert_allclose(got, expected, rtol=1e-12)
    # distinct steps are independent draws
    a, b = path.evaluate(1.0, 1.05), path.evaluate(1.05, 1.1)
    assert not np.allclose(a, b)
    with pytest.raises(NotImplementedError, match="one step"):
        path.evaluate(1.0)


def test_gradient_of_a_brownian_run_matches_finite_differences_in_both_modes():
    # the same noise for a fixed key: the loss is a smooth function of the parameters
    fil = jaxfil.ActiveFilament(n_beads=4, stresslet=0.2)
    r0 = jaxfil.straight(4, perturbation=0.2, seed=1)

    def loss(s0, adjoint=None):
        f = jaxfil.with_parameters(fil, stresslet=s0)
        traj = jaxfil.simulate(f, r0, 1.0, temperature=KT, key=5, dt=0.02, adjoint=adjoint)
        return jnp.sum(traj.positions[-1] ** 2)

    s0 = jnp.asarray(0.2, jnp.float64)
    reverse = jax.grad(loss)(s0)
    forward = jax.jacfwd(lambda s: loss(s, diffrax.ForwardMode()))(s0)
    h = 1e-5
    central = (loss(s0 + h) - loss(s0 - h)) / (2 * h)
    np.testing.assert_allclose(reverse, central, rtol=1e-6)
    np.testing.assert_allclose(forward, reverse, rtol=1e-10)


def test_brownian_argument_errors():
    fil = jaxfil.ActiveFilament(n_beads=4)
    r0 = jaxfil.straight(4)
    with pytest.raises(ValueError, match="`key`"):
        jaxfil.simulate(fil, r0, 1.0, temperature=0.1)
    with pytest.raises(ValueError, match="`temperature`"):
        jaxfil.simulate(fil, r0, 1.0, temperature=-0.1, key=0)
    with pytest.raises(ValueError, match="`temperature`"):
        jaxfil.simulate(
            jaxfil.ActiveFilament(n_beads=4, faxen=False), r0, 1.0, temperature=0.1, key=0
        )
