"""Gradients through solves, shape losses and least-squares fits with Laplace uncertainties."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfil


def _rotation(rng):
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    return q * np.sign(np.linalg.det(q))


# ----------------------------------------------------------------------------------------------
# Gradients through solves.


@pytest.mark.slow
def test_gradients_through_an_unstable_run_match_finite_differences_for_every_parameter_kind():
    # tethered N = 10 at A_s = 300 (growth rate 1.3e-4): from a 5 % perturbation the buckling
    # grows (with a +/- 20 % activity profile) to a deflection of ~4 bead radii over the run
    n = 10
    base = jaxfil.ActiveFilament.from_activity_number(300.0, n_beads=n, boundary="tethered")
    rng = np.random.default_rng(0)
    # a per-bead profile (uniform values): the gradient is per bead, checked along a random
    # profile direction (with a +/-20 % non-uniform base profile AD and FD differed by 8.6e-5
    # for kbar at rtol 1e-8, the step-size effect described below)
    profile = jnp.full(n, float(base.stresslet))
    fil0 = jaxfil.with_parameters(base, stresslet=profile)
    r0 = jaxfil.straight(n, perturbation=0.05, seed=0)

    def observed(positions):
        return jnp.sum(positions[-1, :, 1] ** 2) + jnp.sum(positions[2, :, 0])

    # tighter tolerances: the reverse pass treats the adaptive step sizes as constants (diffrax
    # stops gradients through the controller), so it differs from the finite difference of the
    # adaptive solve by O(rtol) amplified by the instability (8.6e-5 relative at rtol = 1e-8)
    def run(fil, positions0):
        return jaxfil.simulate(fil, positions0, 4e4, n_saves=5, rtol=1e-8, atol=1e-10).positions

    def loss(fil, positions0):
        return observed(run(fil, positions0))

    run_jit = eqx.filter_jit(run)
    loss_jit = lambda fil, positions0: observed(run_jit(fil, positions0))  # noqa: E731
    deflection = run_jit(fil0, r0)
    # the instability has developed: the transverse deflection grew about 30-fold, to
    # about a bond length
    growth = np.abs(deflection[-1, :, 1]).max() / np.abs(deflection[0, :, 1]).max()
    assert growth > 20.0 and np.abs(deflection[-1, :, 1]).max() > 3.0

    # one compiled reverse pass for every parameter and the initial positions
    g_fil, g_r0 = eqx.filter_jit(eqx.filter_grad(lambda args: loss(*args)))((fil0, r0))

    def fd(direction_fn, h):
        return (loss_jit(*direction_fn(h)) - loss_jit(*direction_fn(-h))) / (2 * h)

    def shifted(name, delta):
        return lambda h: (
            eqx.tree_at(lambda f: getattr(f, name), fil0, getattr(fil0, name) + h * delta),
            r0,
        )

    checks = []
    for name in ("bending_rigidity", "spring_constant", "bond_length"):
        scale = float(getattr(fil0, name))
        checks.append((name, float(getattr(g_fil, name)), fd(shifted(name, 1.0), 1e-6 * scale)))
    # a uniform change of s0 (the scalar parameter) and a random change of the profile
    ones = jnp.ones(n)
    checks.append(
        ("stresslet (uniform)", float(g_fil.stresslet @ ones), fd(shifted("stresslet", ones), 1e-6))
    )
    v = jnp.asarray(rng.standard_normal(n))
    checks.append(
        ("stresslet (profile)", float(g_fil.stresslet @ v), fd(shifted("stresslet", v), 1e-6))
    )
    w = jnp.asarray(rng.standard_normal((n, 3)))
    checks.append(("positions0", float(jnp.sum(g_r0 * w)), fd(lambda h: (fil0, r0 + h * w), 1e-5)))
    for name, exact, approx in checks:
        assert abs(exact - float(approx)) <= 1e-5 * abs(float(approx)), (name, exact, approx)
        assert abs(exact) > 1e-3, name  # a meaningful, non-vanishing sensitivity


def test_checkpointed_reverse_and_forward_mode_adjoints_agree():
    # two routes to one derivative: reverse mode with only 4 checkpoints (recomputing the rest)
    # and forward mode (diffrax.ForwardMode, jax.jvp), both passed through `simulate`'s
    # `adjoint`. An explicit solver (this filament is not stiff over 200 time units: about 100
    # Tsit5 steps) keeps the two compiles short; the default implicit solver's derivatives in
    # both modes are checked in test_simulate.py and test_stage_tangents.py.
    fil0 = jaxfil.ActiveFilament(n_beads=5, stresslet=0.3, boundary="tethered")
    r0 = jaxfil.straight(5, perturbation=0.4, seed=1)
    w = jnp.linspace(-1.0, 1.0, 5)

    def final(s0, adjoint):
        fil = jaxfil.with_parameters(fil0, stresslet=s0)
        traj = jaxfil.simulate(
            fil, r0, 200.0, n_saves=3, rtol=1e-8, atol=1e-10, adjoint=adjoint,
            solver=diffrax.Tsit5(),
        )  # fmt: skip
        return traj.positions[-1, :, 1] @ w

    checkpointed = diffrax.RecursiveCheckpointAdjoint(checkpoints=4)
    reverse = jax.jit(jax.grad(lambda s: final(s, checkpointed)))(0.3)
    forward_mode = jax.jit(
        lambda s: jax.jvp(lambda s: final(s, diffrax.ForwardMode()), (s,), (1.0,))
    )
    _, forward = forward_mode(0.3)
    assert abs(float(reverse)) > 1e-2
    np.testing.assert_allclose(forward, reverse, rtol=1e-8)
    with pytest.raises(ValueError, match="`adjoint`"):
        jaxfil.simulate(fil0, r0, 1.0, adjoint="checkpoint")


def test_with_parameters_replaces_values_and_validates_names_and_shapes():
    fil = jaxfil.ActiveFilament(n_beads=6, boundary="clamped")
    new = jaxfil.with_parameters(fil, stresslet=jnp.linspace(0, 1, 6), bending_rigidity=2.0)
    assert new.boundary == "clamped" and float(new.bending_rigidity) == 2.0
    np.testing.assert_array_equal(new.stresslet, np.linspace(0, 1, 6))
    with pytest.raises(ValueError, match="unknown parameter `stiffness`"):
        jaxfil.with_parameters(fil, stiffness=1.0)
    with pytest.raises(ValueError, match="`stresslet` must have shape"):
        jaxfil.with_parameters(fil, stresslet=jnp.ones(5))
    with pytest.raises(ValueError, match="`spring_constant` must have shape"):
        jaxfil.with_parameters(fil, spring_constant=jnp.ones(6))


# ----------------------------------------------------------------------------------------------
# Shape losses.


def test_shape_losses_ignore_rigid_motions_and_see_deformations():
    rng = np.random.default_rng(3)
    r = np.asarray(jaxfil.arc(9, 4.0, radius=10.0)) + 0.3 * rng.standard_normal((9, 3))
    moved = r @ _rotation(rng).T + rng.standard_normal(3) * 10
    bent = r.copy()
    bent[-1] += [0.0, 1.0, 0.0]
    assert float(jaxfil.aligned_distance(moved, r)) < 1e-20
    assert float(jaxfil.pair_distance_distance(moved, r)) < 1e-20
    assert float(jaxfil.aligned_distance(bent, r)) > 1e-3
    assert float(jaxfil.pair_distance_distance(bent, r)) > 1e-3
    # a mirror image is a different shape for the alignment, the same for pair distances
    mirror = r * np.array([1.0, 1.0, -1.0])
    assert float(jaxfil.aligned_distance(mirror, r)) > 1e-3
    assert float(jaxfil.pair_distance_distance(mirror, r)) < 1e-20
    # batched over frames
    stack = np.stack([moved, bent])
    np.testing.assert_allclose(
        jaxfil.aligned_distance(stack, r),
        [jaxfil.aligned_distance(moved, r), jaxfil.aligned_distance(bent, r)],
        atol=1e-20,  # the rigid motion's distance is round-off (~1e-29), as asserted above
    )


def test_aligned_distance_gradient_matches_finite_differences_even_for_planar_shapes():
    # planar shapes make the SVD degenerate; the envelope-theorem gradient stays exact
    rng = np.random.default_rng(4)
    target = np.asarray(jaxfil.arc(7, 4.0, radius=8.0))
    x = target @ _rotation(rng).T + np.array([0.0, 0.0, 0.0])
    x = x + 0.2 * rng.standard_normal(x.shape) * np.array([1.0, 1.0, 0.0])
    g = jax.grad(jaxfil.aligned_distance)(jnp.asarray(x), target)
    assert np.all(np.isfinite(g))
    w = rng.standard_normal(x.shape)
    h = 1e-6
    fd = (
        jaxfil.aligned_distance(x + h * w, target) - jaxfil.aligned_distance(x - h * w, target)
    ) / (2 * h)
    np.testing.assert_allclose(float(jnp.sum(g * w)), float(fd), rtol=1e-6)


def test_turning_angles_measure_planar_curvature_and_ignore_in_plane_rigid_motion():
    radius, n, b = 20.0, 9, 4.0
    r = jaxfil.arc(n, b, radius=radius)  # an arc in the x-y plane
    psi = jaxfil.turning_angles(r, jnp.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(np.abs(psi), np.abs(psi[0]), rtol=1e-10)
    np.testing.assert_allclose(np.abs(psi[0]), 2 * np.arcsin(b / (2 * radius)), rtol=1e-3)
    c, s = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    moved = np.asarray(r) @ rot.T + np.array([3.0, -2.0, 1.0])
    np.testing.assert_allclose(
        jaxfil.turning_angles(moved, jnp.array([0.0, 0.0, 1.0])), psi, atol=1e-12
    )
    # seen from the other side of the plane, the sense of bending flips
    np.testing.assert_allclose(
        jaxfil.turning_angles(r, jnp.array([0.0, 0.0, -1.0])), -psi, atol=1e-12
    )


def test_beat_losses_are_phase_invariant():
    t = np.arange(64) / 64.0
    amplitudes = np.array([0.3, 0.1])
    beat = amplitudes * np.cos(2 * np.pi * 3 * t[:, None] + np.array([0.0, 1.0]))  # (T, 2)
    shifted = np.roll(beat, 11, axis=0)
    mags = np.asarray(jaxfil.fourier_magnitudes(beat, n_harmonics=5))
    np.testing.assert_allclose(mags[2], amplitudes, rtol=1e-12)
    np.testing.assert_allclose(mags[[0, 1, 3, 4]], 0.0, atol=1e-12)
    np.testing.assert_allclose(jaxfil.fourier_magnitudes(shifted, 5), mags, atol=1e-12)
    assert float(jaxfil.phase_shift_distance(shifted, beat)) < 1e-28
    assert float(jaxfil.phase_shift_distance(1.1 * shifted, beat)) > 1e-4
    with pytest.raises(ValueError, match="`n_harmonics`"):
        jaxfil.fourier_magnitudes(beat, n_harmonics=40)


# ----------------------------------------------------------------------------------------------
# Fits.


def test_fit_gives_the_exact_least_squares_covariance_for_a_linear_model():
    # independent truth: for r = X theta - y the Laplace covariance is sigma^2 (X^T X)^-1 exactly
    rng = np.random.default_rng(5)
    x = np.stack([np.ones(40), np.linspace(0, 1, 40), np.linspace(0, 1, 40) ** 2], axis=1)
    theta = np.array([1.0, -2.0, 0.5])
    y = x @ theta + 0.1 * rng.standard_normal(40)
    exact = np.linalg.lstsq(x, y, rcond=None)[0]
    sigma2 = np.sum((x @ exact - y) ** 2) / (40 - 3)
    for hessian, gradient in (
        ("finite-difference", "reverse"),
        ("autodiff", "reverse"),
        ("finite-difference", "forward"),
        ("autodiff", "forward"),
    ):
        res = jaxfil.fit(
            lambda p: x @ p["theta"] - y,
            {"theta": jnp.zeros(3)},
            hessian=hessian,
            gradient=gradient,
            max_steps=200,
        )
        assert res.converged
        np.testing.assert_allclose(res.params["theta"], exact, rtol=1e-6)
        np.testing.assert_allclose(res.noise_std**2, sigma2, rtol=1e-6)
        np.testing.assert_allclose(res.covariance, sigma2 * np.linalg.inv(x.T @ x), rtol=1e-5)
    res = jaxfil.fit(
        lambda p: x @ p - y,
        jnp.zeros(3),
        optimizer="adam",
        learning_rate=0.05,
        max_steps=3000,
        gtol=1e-7,
    )
    np.testing.assert_allclose(res.params, exact, rtol=1e-4)


def test_fit_argument_errors_name_the_argument():
    with pytest.raises(ValueError, match="`max_steps`"):
        jaxfil.fit(lambda p: p, jnp.ones(2), max_steps=0)
    with pytest.raises(ValueError, match="`optimizer`"):
        jaxfil.fit(lambda p: p, jnp.ones(2), optimizer="sgd")
    with pytest.raises(ValueError, match="`noise_std`"):
        jaxfil.fit(lambda p: p, jnp.ones(2), noise_std=-1.0)
    with pytest.raises(ValueError, match="`hessian`"):
        jaxfil.fit(lambda p: p, jnp.ones(2), hessian="exact")
    with pytest.raises(ValueError, match="`gradient`"):
        jaxfil.fit(lambda p: p, jnp.ones(2), gradient="adjoint")


@pytest.mark.slow
def test_refitting_new_data_through_args_does_not_recompile():
    traces = []
    x = jnp.linspace(0.0, 1.0, 20)

    def residuals(p, data):
        traces.append(1)
        return p["a"] * x + p["b"] - data

    first = jaxfil.fit(
        residuals, {"a": 0.0, "b": 0.0}, args=(2.0 * x + 1.0 + 0.01 * jnp.sin(9 * x),)
    )
    n_traces = len(traces)
    second = jaxfil.fit(residuals, {"a": 0.0, "b": 0.0}, args=(-x + 3.0 + 0.01 * jnp.cos(7 * x),))
    assert len(traces) == n_traces  # the compiled value-and-gradient was reused
    np.testing.assert_allclose([first.params["a"], first.params["b"]], [2.0, 1.0], atol=0.02)
    np.testing.assert_allclose([second.params["a"], second.params["b"]], [-1.0, 3.0], atol=0.02)
    with pytest.raises(ValueError, match="`args`"):
        jaxfil.fit(residuals, {"a": 0.0, "b": 0.0}, args=x)


def test_design_fits_with_a_valley_of_solutions_skip_the_uncertainty():
    # two parameters, one target: every (a, b) with a + b = 1 is optimal
    res = jaxfil.fit(lambda p: jnp.atleast_1d(p[0] + p[1] - 1.0), jnp.zeros(2), hessian=None)
    np.testing.assert_allclose(float(res.params.sum()), 1.0, atol=1e-8)
    assert np.all(np.isnan(res.std)) and np.isnan(res.covariance).all()
    with pytest.raises(ValueError, match="hessian=None"):
        jaxfil.fit(lambda p: jnp.atleast_1d(p[0] + p[1] - 1.0), jnp.zeros(2), noise_std=1.0)


def test_fit_at_the_noise_floor_of_the_loss_reports_convergence():
    """A loss smooth only to ~1e-9 relative (as through adaptive solves): with the gradient and
    loss tests disabled, L-BFGS stops when its line search finds no decrease, and that is the
    minimum to working precision, reported as converged."""
    data = jnp.asarray(np.random.default_rng(3).normal(0.0, 0.1, 50))

    def residuals(p):
        x = p["x"]
        jitter = jax.lax.stop_gradient(1e-9 * jnp.sin(1e9 * x))  # round-off-like, no gradient
        return 3.0 * (x - 2.0) + data * (1.0 + x**2) * 0.1 + jitter

    res = jaxfil.fit(residuals, {"x": jnp.asarray(0.5)}, gtol=0.0, ftol=0.0, hessian=None)
    assert res.converged and res.n_steps < 100
    # the minimiser of the smooth part, on a grid of spacing 2e-3
    xs = np.linspace(1.9, 2.1, 101)
    smooth = [float(jnp.sum((3.0 * (x - 2.0) + data * (1.0 + x**2) * 0.1) ** 2)) for x in xs]
    assert abs(float(res.params["x"]) - xs[int(np.argmin(smooth))]) < 3e-3
