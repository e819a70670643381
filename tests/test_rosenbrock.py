"""The Rosenbrock solver `jaxfil.Rodas5P`: order, stiff accuracy, the filament's Jacobian."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfil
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
