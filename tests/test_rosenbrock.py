"""The Rosenbrock solver `jaxfil.Rodas5P`: order, stiff accuracy, the filament's Jacobian."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

import jaxfil
from jaxfil._rosenbrock import VariationalRodas5P, variational_term
from jaxfil._stage_tangents import StageTangentKvaerno5, _field_jacobian


def _decay_and_riccati(t, y, args):
    # non-autonomous and nonlinear: y0' = -2 t y0, y1' = -y1^2
    return jnp.stack([-2.0 * t * y[0], -(y[1] ** 2)])


def _exact(t):
    return jnp.stack([jnp.exp(-(t**2)), 1.0 / (1.0 + t)])


def test_rodas5p_is_fifth_order_with_an_accurate_dense_output():
    """Fixed steps on a non-autonomous problem with a closed form: the error at the end falls
    as h^5 (the df/dt term enters), and the dense output between the steps is as accurate."""
    ts = jnp.linspace(0.0, 1.5, 8)  # save times off the step grid (1.5 / 5 ... 1.5 / 40)
    end, dense = [], []
    for n in (5, 10, 20, 40):
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(_decay_and_riccati),
            jaxfil.Rodas5P(),
            0.0,
            1.5,
            jnp.asarray(1.5 / n),  # an array: one compiled solve for all four step sizes
            jnp.array([1.0, 1.0]),
            saveat=diffrax.SaveAt(ts=ts),
        )
        exact = jax.vmap(_exact)(ts)
        end.append(float(jnp.max(jnp.abs(sol.ys[-1] - exact[-1]))))
        dense.append(float(jnp.max(jnp.abs(sol.ys - exact))))
    end_order = np.log2(np.array(end[:-1]) / np.array(end[1:]))
    dense_order = np.log2(np.array(dense[:-1]) / np.array(dense[1:]))
    assert np.all(end_order > 4.6), end_order
    assert np.all(dense_order > 4.0), dense_order
    assert dense[-1] < 1e-8


def test_rodas5p_solves_the_stiff_robertson_problem_in_few_steps():
    """Robertson's chemical kinetics to t = 40 (rate constants 0.04, 1e4, 3e7): the reference
    values of Hairer & Wanner's test set, in a few hundred steps (an explicit method needs
    ~1e5, its steps bounded by the fast rate)."""

    def robertson(t, y, args):
        a = -0.04 * y[0] + 1e4 * y[1] * y[2]
        c = 3e7 * y[1] ** 2
        return jnp.stack([a, -a - c, c])

    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(robertson),
        jaxfil.Rodas5P(),
        0.0,
        40.0,
        1e-6,
        jnp.array([1.0, 0.0, 0.0]),
        stepsize_controller=diffrax.PIDController(rtol=1e-9, atol=1e-13),
        max_steps=1000,
    )
    expected = np.array([0.7158270687193135, 9.185534764557910e-6, 0.2841637457654627])
    np.testing.assert_allclose(sol.ys[-1], expected, rtol=1e-7)
    np.testing.assert_allclose(jnp.sum(sol.ys[-1]), 1.0, rtol=1e-12)  # mass is conserved
    assert int(sol.stats["num_steps"]) < 500


def test_rodas5p_uses_the_filament_jacobian_and_agrees_with_kvaerno5():
    fil = jaxfil.ActiveFilament.from_activity_number(400.0, n_beads=8, boundary="tethered")
    r0 = jaxfil.straight(8, float(fil.bond_length), perturbation=0.3, seed=2)
    term = diffrax.ODETerm(fil.vector_field)
    jacobian = _field_jacobian(term, None)
    structured = jacobian(0.0, r0)
    by_autodiff = jax.jacfwd(lambda y: fil.vector_field(0.0, y))(r0).reshape(24, 24)
    np.testing.assert_array_equal(structured, fil.vector_field_jacobian(0.0, r0).reshape(24, 24))
    np.testing.assert_allclose(structured, by_autodiff, rtol=1e-9, atol=1e-12)
    runs = [
        jaxfil.simulate(fil, r0, 2e4, n_saves=5, rtol=1e-10, atol=1e-12, solver=solver)
        for solver in (jaxfil.Rodas5P(), StageTangentKvaerno5())
    ]
    assert float(jnp.max(jnp.abs(runs[0].positions[-1] - r0))) > 1.0  # the shape moved
    np.testing.assert_allclose(runs[0].positions, runs[1].positions, atol=1e-7)


@pytest.mark.filterwarnings("ignore:.*is not marked as converging")  # diffrax, for the SDE
def test_rodas5p_names_what_it_cannot_solve():
    brownian = diffrax.VirtualBrownianTree(0.0, 1.0, tol=1e-3, shape=(2,), key=jax.random.key(0))
    terms = diffrax.MultiTerm(
        diffrax.ODETerm(lambda t, y, a: -y),
        diffrax.ControlTerm(lambda t, y, a: jnp.eye(2), brownian),
    )
    with pytest.raises(ValueError, match="ODETerm"):
        diffrax.diffeqsolve(terms, jaxfil.Rodas5P(), 0.0, 1.0, 0.1, jnp.ones(2))
    with pytest.raises(ValueError, match="one floating-point array"):
        diffrax.diffeqsolve(
            diffrax.ODETerm(lambda t, y, a: y), jaxfil.Rodas5P(), 0.0, 1.0, 0.1, (jnp.ones(2),)
        )


_SL = jnp.array([0.5, 2.0, 0.8])  # mu, omega, gamma


def _stuart_landau(t, y, args, p=_SL):
    # r' = r (mu - r^2), theta' = omega - gamma r^2 (mu = 1/2, omega = 2, gamma = 0.8), w' = -3 w
    mu, omega, gamma = p
    x, v, w = y
    r2 = x * x + v * v
    return jnp.stack(
        [
            mu * x - omega * v - r2 * (x - gamma * v),
            omega * x + mu * v - r2 * (v + gamma * x),
            -3.0 * w,
        ]
    )


def _stuart_landau_flow(y0, t, p=_SL):
    """The closed-form flow of `_stuart_landau`: r^2 = mu r0^2 / (r0^2 + (mu - r0^2) e^{-2 mu t}),
    theta = theta0 + omega t - (gamma / 2) log((r0^2 e^{2 mu t} + mu - r0^2) / mu)."""
    mu, omega, gamma = p
    x, v, w = y0
    r02 = x * x + v * v
    r2 = mu * r02 / (r02 + (mu - r02) * jnp.exp(-2 * mu * t))
    theta = (
        jnp.arctan2(v, x)
        + omega * t
        - 0.5 * gamma * jnp.log((r02 * jnp.exp(2 * mu * t) + mu - r02) / mu)
    )
    r = jnp.sqrt(r2)
    return jnp.stack([r * jnp.cos(theta), r * jnp.sin(theta), w * jnp.exp(-3.0 * t)])


def _variational_solve(
    field, y0, t1, dt0=None, rtol=1e-8, saveat=None, max_steps=100_000, forcing=None, tangents0=None
):
    term = diffrax.ODETerm(field)
    controller = (
        diffrax.ConstantStepSize()
        if dt0 is not None
        else diffrax.PIDController(rtol=rtol, atol=1e-2 * rtol, norm=lambda e: optx.rms_norm(e[0]))
    )
    return diffrax.diffeqsolve(
        variational_term(term, forcing),
        VariationalRodas5P(term, forcing),
        0.0,
        t1,
        dt0,
        (y0, jnp.eye(y0.size, dtype=y0.dtype) if tangents0 is None else tangents0),
        saveat=saveat or diffrax.SaveAt(t1=True),
        stepsize_controller=controller,
        max_steps=max_steps,
    )


def test_variational_rodas5p_carries_the_flow_derivative_at_fourth_order_in_the_step():
    """The state and its sensitivities dx(t)/dx0 over fixed steps against the closed-form flow
    of a Stuart-Landau oscillator and its `jax.jacfwd`: the state is Rodas5P's own (the same
    steps, to round-off), and the sensitivities' error falls at fourth order in the step (the
    cubic of the Jacobian in time); their dense output between steps is as accurate."""
    y0 = jnp.array([0.2, -0.1, 0.7])  # far from the cycle: a strongly varying Jacobian
    t1 = 3.0
    ts = jnp.array([0.37, 1.41, 2.23, t1])  # between steps, and the end
    exact = jax.vmap(lambda t: jax.jacfwd(_stuart_landau_flow)(y0, t))(ts)
    _assert_fourth_order_tangents(y0, t1, ts, exact)


def _assert_fourth_order_tangents(y0, t1, ts, exact, **kwargs):
    """Over 10, 20, 40 and 80 fixed steps of `_stuart_landau` from `y0` to `t1`: the state is
    Rodas5P's own, and the tangents' error against `exact` (at `ts`, the last `t1`) falls at
    fourth order in the step at the end and in the dense output (`kwargs`: the forcing and the
    start tangents of `_variational_solve`)."""
    errors, dense_errors = [], []
    for n in (10, 20, 40, 80):
        dt0 = jnp.asarray(t1 / n)  # an array: one compiled solve for all four step sizes
        sol = _variational_solve(
            _stuart_landau, y0, t1, dt0=dt0, saveat=diffrax.SaveAt(ts=ts), **kwargs
        )
        plain = diffrax.diffeqsolve(
            diffrax.ODETerm(_stuart_landau), jaxfil.Rodas5P(), 0.0, t1, dt0, y0
        )
        np.testing.assert_allclose(sol.ys[0][-1], plain.ys[-1], rtol=1e-13, atol=1e-15)
        errors.append(float(jnp.max(jnp.abs(sol.ys[1][-1] - exact[-1]))))
        dense_errors.append(float(jnp.max(jnp.abs(sol.ys[1][:-1] - exact[:-1]))))
    order = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    dense_order = np.log2(np.array(dense_errors[:-1]) / np.array(dense_errors[1:]))
    assert np.all(order > 3.6), (errors, order)
    assert np.all(dense_order > 3.6), (dense_errors, dense_order)
    assert errors[-1] < 1e-6, errors


def test_forced_variational_rodas5p_carries_the_parameter_derivative_at_fourth_order():
    """With the forcing B = df/dp (mu, omega and gamma of the Stuart-Landau oscillator) and
    zero tangents at the start, the tangents are dx(t)/dp: over fixed steps against the
    closed-form flow's `jax.jacfwd` in p, their error falls at fourth order in the step, at
    the end and in the dense output; the state is still Rodas5P's own."""
    y0 = jnp.array([0.2, -0.1, 0.7])
    t1 = 3.0
    ts = jnp.array([0.37, 1.41, 2.23, t1])
    exact = jax.vmap(lambda t: jax.jacfwd(_stuart_landau_flow, argnums=2)(y0, t, _SL))(ts)
    assert float(jnp.max(jnp.abs(exact[-1]))) > 0.5  # every parameter moves the state

    def forcing(x):
        return jax.jacfwd(lambda p: _stuart_landau(0.0, x, None, p))(_SL)

    _assert_fourth_order_tangents(y0, t1, ts, exact, forcing=forcing, tangents0=jnp.zeros((3, 3)))
    term = diffrax.ODETerm(_stuart_landau)
    with pytest.raises(ValueError, match=r"`forcing` B\(x\) has shape \(3, 3\)"):
        diffrax.diffeqsolve(
            variational_term(term),
            VariationalRodas5P(term, forcing),
            0.0,
            1.0,
            0.1,
            (y0, jnp.zeros((3, 2))),
        )


def test_variational_rodas5p_carries_a_filaments_symmetries_and_velocity_to_their_images():
    """Adaptive steps on a free filament (its structured Jacobian): the sensitivities map every
    generator of a rigid motion at the start to the same generator at the end, M g(x) =
    g(phi_t(x)) (exact for the flow), and the velocity to the velocity, M V(x) = V(phi_t(x)),
    to the solve's tolerance (rtol 1e-9; measured: 5e-10 of the generators, 6e-11 of the
    velocity); the state follows the steps of a plain Rodas5P solve."""
    from jaxfil._limit_cycle import _generators

    fil = jaxfil.ActiveFilament.from_activity_number(400.0, n_beads=6, boundary="free")
    x = jaxfil.straight(6, float(fil.bond_length), perturbation=0.3, seed=1)
    t1 = 3e3
    sol = _variational_solve(fil.vector_field, x, t1, rtol=1e-9)
    end, tangents = sol.ys[0][-1], sol.ys[1][-1]
    assert float(jnp.max(jnp.abs(end - x))) > 1e-2  # the state moves
    assert float(jnp.max(jnp.abs(tangents - jnp.eye(18)))) > 0.1  # and the flow is not trivial
    gens = _generators(fil, x)
    for g, g_end in zip(gens, _generators(fil, end, jnp.mean(x, axis=0)), strict=True):
        image = (tangents @ g.reshape(-1)).reshape(g.shape)
        np.testing.assert_allclose(image, g_end, atol=1e-7 * float(jnp.max(jnp.abs(g))))
    # the velocity contracts by seven orders of magnitude here (the shape relaxes): its image
    # is measured against the vector mapped, |M v - w| <= rtol |v|
    v0, v_end = fil.velocity(x), fil.velocity(end)
    assert float(jnp.max(jnp.abs(v_end))) < 1e-5 * float(jnp.max(jnp.abs(v0)))
    image = (tangents @ v0.reshape(-1)).reshape(x.shape)
    np.testing.assert_allclose(image, v_end, rtol=0, atol=1e-9 * float(jnp.max(jnp.abs(v0))))
    plain = diffrax.diffeqsolve(
        diffrax.ODETerm(fil.vector_field),
        jaxfil.Rodas5P(),
        0.0,
        t1,
        None,
        x,
        stepsize_controller=diffrax.PIDController(rtol=1e-9, atol=1e-11),
    )
    np.testing.assert_allclose(end, plain.ys[-1], rtol=1e-12, atol=1e-12)
    assert int(sol.stats["num_steps"]) == int(plain.stats["num_steps"])


def test_variational_rodas5p_names_a_wrong_tangent_shape():
    term = diffrax.ODETerm(_stuart_landau)
    with pytest.raises(ValueError, match=r"shape \(x.size, m\) = \(3, m\)"):
        diffrax.diffeqsolve(
            variational_term(term),
            VariationalRodas5P(term),
            0.0,
            1.0,
            0.1,
            (jnp.ones(3), jnp.eye(2)),
        )
