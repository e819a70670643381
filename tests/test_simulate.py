"""Deterministic solves: stiffness handling, failure reporting, differentiability."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfil


def test_simulate_raises_on_failed_solve_naming_the_time_reached():
    fil = jaxfil.ActiveFilament(n_beads=6, stresslet=0.3)
    with pytest.raises(jaxfil.SolveError, match=r"t = .* of t_final = 10000"):
        jaxfil.simulate(fil, jaxfil.straight(6, perturbation=0.5), 1e4, max_steps=2)


def test_passive_filament_relaxes_monotonically_with_a_single_slowest_rate():
    fil = jaxfil.ActiveFilament(n_beads=6, stresslet=0.0)
    r0 = jaxfil.straight(6, perturbation=0.3, seed=2)
    traj = jaxfil.simulate(fil, r0, 3e3, n_saves=5, rtol=1e-8, atol=1e-10)
    energies = np.array([float(fil.energy(r)) for r in traj.positions])
    assert np.all(np.diff(energies) < 0)
    assert energies[-1] < 1e-8 * energies[0]
    # late times are dominated by the slowest relaxation mode: equal decay ratios per interval
    ratios = energies[1:-1] / energies[2:]
    np.testing.assert_allclose(ratios[1:], ratios[:-1], rtol=0.02)


def test_implicit_default_takes_few_steps_on_the_stiff_problem():
    # spring modes relax at rate ~1; an explicit method would need ~t_final steps
    fil = jaxfil.ActiveFilament(n_beads=8, stresslet=0.3)
    traj = jaxfil.simulate(fil, jaxfil.straight(8, perturbation=0.05), 2e4, n_saves=3)
    assert traj.stats["num_steps"] < 500
    assert np.all(np.isfinite(traj.positions))


def test_implicit_and_explicit_solvers_agree():
    # two routes to the same trajectory: the stiff default and an explicit Runge-Kutta method
    fil = jaxfil.ActiveFilament(n_beads=5, stresslet=0.3, boundary="tethered")
    r0 = jaxfil.straight(5, perturbation=0.5)
    kw = {"n_saves": 5, "rtol": 1e-10, "atol": 1e-12}
    implicit = jaxfil.simulate(fil, r0, 20.0, **kw)
    explicit = jaxfil.simulate(fil, r0, 20.0, solver=diffrax.Tsit5(), **kw)
    moved = np.abs(implicit.positions[-1] - r0).max()
    assert moved > 1e-2
    np.testing.assert_allclose(implicit.positions, explicit.positions, atol=1e-8 * moved)


def test_gradients_through_the_solve_match_finite_differences():
    r0 = jaxfil.straight(5, perturbation=0.4, seed=1)
    target = jaxfil.straight(5, 4.2)

    def loss(s0, kbar, positions0):
        fil = jaxfil.ActiveFilament(n_beads=5, stresslet=s0, bending_rigidity=kbar)
        traj = jaxfil.simulate(fil, positions0, 200.0, n_saves=3, rtol=1e-10, atol=1e-12)
        return jnp.sum((traj.positions[-1] - target) ** 2)

    g_s0, g_kbar, g_r0 = jax.grad(loss, argnums=(0, 1, 2))(0.3, 0.4, r0)
    h = 1e-5
    fd_s0 = (loss(0.3 + h, 0.4, r0) - loss(0.3 - h, 0.4, r0)) / (2 * h)
    fd_kbar = (loss(0.3, 0.4 + h, r0) - loss(0.3, 0.4 - h, r0)) / (2 * h)
    e = jnp.zeros_like(r0).at[3, 1].set(h)
    fd_r0 = (loss(0.3, 0.4, r0 + e) - loss(0.3, 0.4, r0 - e)) / (2 * h)
    np.testing.assert_allclose(g_s0, fd_s0, rtol=1e-5)
    np.testing.assert_allclose(g_kbar, fd_kbar, rtol=1e-5)
    np.testing.assert_allclose(g_r0[3, 1], fd_r0, rtol=1e-5)


def test_simulate_under_jit_does_not_retrace_for_new_parameters():
    traces = []

    @eqx.filter_jit
    def final(fil, r0):
        traces.append(1)
        return jaxfil.simulate(fil, r0, 50.0, n_saves=2).positions[-1]

    r0 = jaxfil.straight(5, perturbation=0.3)
    final(jaxfil.ActiveFilament(n_beads=5, stresslet=0.3), r0)
    final(jaxfil.ActiveFilament(n_beads=5, stresslet=0.2), r0 + 0.01)
    assert len(traces) == 1


def test_new_tolerances_and_durations_reuse_the_compiled_solve():
    from jax import monitoring

    traced = []

    def on_trace(event, duration, fun_name=None, **kwargs):
        if event == "/jax/core/compile/jaxpr_trace_duration" and fun_name == "_solve_ode":
            traced.append(fun_name)

    monitoring.register_event_duration_secs_listener(on_trace)
    try:
        fil = jaxfil.ActiveFilament(n_beads=4, stresslet=0.3, bending_rigidity=0.7)
        r0 = jaxfil.straight(4, perturbation=0.3)
        runs = [
            jaxfil.simulate(fil, r0, t, n_saves=3, rtol=rtol, atol=atol).positions
            for t, rtol, atol in ((30.0, 1e-6, 1e-8), (40.0, 1e-9, 1e-11), (30.0, 1e-9, 1e-11))
        ]
    finally:
        monitoring.unregister_event_duration_listener(on_trace)
    assert len(traced) <= 1  # one trace (none if an earlier test compiled this solve)
    np.testing.assert_allclose(runs[2], runs[0], rtol=1e-5)  # the tolerances were applied
    assert not np.array_equal(runs[2], runs[0])


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"t_final": -1.0}, "t_final"),
        ({"n_saves": 1}, "n_saves"),
        ({"rtol": 0.0}, "rtol"),
        ({"max_steps": 0}, "max_steps"),
    ],
)
def test_simulate_argument_errors(kwargs, name):
    fil = jaxfil.ActiveFilament(n_beads=4)
    args = {"t_final": 1.0, **kwargs}
    t_final = args.pop("t_final")
    with pytest.raises(ValueError, match=f"`{name}`"):
        jaxfil.simulate(fil, jaxfil.straight(4), t_final, **args)


@jax.custom_jvp
def _counted_matvec(matrix, y):
    return (matrix @ y.reshape(-1)).reshape(y.shape)


@_counted_matvec.defjvp
def _counted_matvec_jvp(primals, tangents):
    matrix, y = primals
    _, ty = tangents
    # runs once per linearisation of the vector field (i.e. per Jacobian materialised)
    jax.debug.callback(lambda: _JACOBIANS.append(1))
    return _counted_matvec(matrix, y), _counted_matvec(matrix, ty)


_JACOBIANS = []


class _Linear(eqx.Module):
    matrix: jax.Array

    def vector_field(self, t, y, args):
        return _counted_matvec(self.matrix, y)


@pytest.mark.parametrize("solver", [diffrax.Kvaerno5(), diffrax.Kvaerno3()], ids=["k5", "k3"])
def test_esdirk_steps_materialise_one_jacobian_not_two(solver):
    """diffrax's ESDIRK placeholder Newton matrix is not built (`_integrate`'s VeryChord):
    one Jacobian per step instead of two, with bit-for-bit the same solve."""
    from jaxfil._integrate import _solve_ode

    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.standard_normal((12, 12)))
    system = _Linear(jnp.asarray(q @ np.diag(-np.logspace(-3, 1, 12)) @ q.T))
    y0 = jnp.asarray(rng.standard_normal((4, 3)))
    ts = jnp.linspace(0.0, 50.0, 6)
    adjoint = diffrax.RecursiveCheckpointAdjoint()
    runs = {}
    for swap in (True, False):
        _JACOBIANS.clear()
        if swap:
            sol = _solve_ode(system, y0, ts, 1e-8, 1e-8, solver, 10_000, False, True, adjoint)
        else:  # the same solve through diffrax directly
            sol = diffrax.diffeqsolve(
                diffrax.ODETerm(system.vector_field),
                solver,
                t0=ts[0],
                t1=ts[-1],
                dt0=None,
                y0=y0,
                saveat=diffrax.SaveAt(ts=ts),
                stepsize_controller=diffrax.PIDController(
                    rtol=1e-8, atol=1e-8, pcoeff=0.3, icoeff=0.4
                ),
                max_steps=10_000,
            )
        jax.block_until_ready(sol.ys)
        runs[swap] = (sol.ys, int(sol.stats["num_steps"]), len(_JACOBIANS))
    (ys, steps, jacobians), (ys_plain, steps_plain, jacobians_plain) = runs[True], runs[False]
    np.testing.assert_array_equal(ys, ys_plain)
    assert steps == steps_plain > 10
    assert jacobians == steps
    assert jacobians_plain == 2 * steps


def test_default_adjoint_checkpoints_every_step_within_a_memory_budget():
    from jaxfil._integrate import CHECKPOINT_BUDGET_BYTES, default_checkpoints

    assert default_checkpoints(300, 3 * 12) == 300  # short solves: no recomputation
    assert default_checkpoints(20_000, 3 * 16) == 20_000  # nor ~1e4-step solves of small N
    # a large state or step budget: fewer checkpoints, bounded bytes (never fewer than 16)
    for n_values in (3 * 16, 3 * 4096):
        c = default_checkpoints(10**7, n_values)
        assert 16 <= c < 10**7
        assert c * 32 * n_values <= CHECKPOINT_BUDGET_BYTES
        assert (c + 1) * 32 * n_values > CHECKPOINT_BUDGET_BYTES  # the whole budget is used
    assert default_checkpoints(100_000, 3 * 10**6) == 16
