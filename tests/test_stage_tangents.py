"""The default solver's tangent rule (`jaxfil._stage_tangents`): the same derivative of a
Kvaerno5 step as diffrax's own stage-by-stage differentiation, in forward and reverse mode,
for the filament (structured stage Jacobians) and for a generic vector field (`jax.jacfwd`)."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from diffrax._term import WrapTerm

import jaxfil
from jaxfil._integrate import _without_placeholder_jacobian, default_solver
from jaxfil._stage_tangents import StageTangentKvaerno5

# the chord tolerances `simulate`'s controller hands the root finder by default
_ROOT = diffrax.VeryChord(rtol=1e-6, atol=1e-8, norm=optx.rms_norm)
# diffrax's own route: its stage loop as a scan, so that `jax.jvp` can go through it
_REFERENCE = _without_placeholder_jacobian(diffrax.Kvaerno5(root_finder=_ROOT, scan_kind="bounded"))
_RULE = _without_placeholder_jacobian(StageTangentKvaerno5(root_finder=_ROOT))


def _step(solver, vector_field, t0, t1, y0, args, f0, first_step, direction=1):
    term = WrapTerm(diffrax.ODETerm(vector_field), direction)
    state = (jnp.asarray(first_step), f0)
    y1, y_error, dense, (_, f1), result = solver.step(term, t0, t1, y0, args, state, False)
    return (y1, y_error, dense["k"], f1), result


def _compare_tangents(primals, tangents, vector_field_of, rtol, direction=1):
    """Tangents of one step by the rule and by diffrax's own route, on the first step
    (`first_step=True`: the explicit stage evaluated) and after it (the FSAL stage taken from
    the state), in one compilation each."""
    model, t0, t1, y0, args, f0 = primals
    primal_step = eqx.filter_jit(
        lambda model, t0, t1, y0, args, f0, first_step: _step(
            _RULE, vector_field_of(model), t0, t1, y0, args, f0, first_step, direction
        )
    )
    for first_step in (True, False):
        _, result = primal_step(model, t0, t1, y0, args, f0, jnp.asarray(first_step))
        # (a failed step is linearised elsewhere on purpose: see test_a_failed_step_...)
        assert result == diffrax.RESULTS.successful
    outs = {}
    for name, solver in (("reference", _REFERENCE), ("rule", _RULE)):

        def fn(model, t0, t1, y0, args, f0, first_step, solver=solver):
            vf = vector_field_of(model)
            return _step(solver, vf, t0, t1, y0, args, f0, first_step, direction)[0]

        @eqx.filter_jit
        def jvp(primals, tangents, first_step, fn=fn):
            return eqx.filter_jvp(lambda *p: fn(*p, first_step), primals, tangents)

        outs[name] = [jvp(primals, tangents, jnp.asarray(first)) for first in (True, False)]
    for (p_ref, t_ref), (p_rule, t_rule) in zip(outs["reference"], outs["rule"], strict=True):
        k_scale = float(jnp.max(jnp.abs(t_ref[2])))
        for name, a, b in zip(("y1", "y_error", "k", "f1"), t_ref, t_rule, strict=True):
            assert float(jnp.max(jnp.abs(a))) > 0, name  # a vanishing tangent tests nothing
            # y_error = sum_j (b_j - b^_j) k_j cancels: its round-off is that of the k tangents
            scale = k_scale if name == "y_error" else float(jnp.max(jnp.abs(a)))
            np.testing.assert_allclose(b, a, rtol=0, atol=rtol * scale, err_msg=name)
        for name, a, b in zip(("y1", "y_error", "k", "f1"), p_ref, p_rule, strict=True):
            np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-14, err_msg=name)


def test_filament_step_tangents_equal_diffrax_stagewise_differentiation():
    n = 10
    fil = jaxfil.ActiveFilament.from_activity_number(400.0, n_beads=n, boundary="tethered")
    fil = jaxfil.with_parameters(fil, stresslet=fil.stresslet * (1.0 + 0.1 * jnp.arange(n) / n))
    y0 = jaxfil.straight(n, perturbation=0.1, seed=3)
    f0 = fil.velocity_unchecked(y0)
    key1, key2 = jax.random.split(jax.random.PRNGKey(0))
    t_fil = jax.tree_util.tree_map(jnp.zeros_like, fil)
    t_fil = eqx.tree_at(
        lambda f: (f.stresslet, f.bending_rigidity, f.spring_constant),
        t_fil,
        (jnp.linspace(1.0, -2.0, n), jnp.asarray(30.0), jnp.asarray(-5.0)),
    )
    tangents = (
        t_fil,
        jnp.asarray(0.3),  # t0
        jnp.asarray(0.7),  # t1
        1e-2 * jax.random.normal(key1, y0.shape),
        None,
        1e-3 * jax.random.normal(key2, y0.shape),  # the FSAL stage carried in the state
    )
    primals = (fil, jnp.asarray(2.0), jnp.asarray(2.5), y0, None, f0)
    _compare_tangents(primals, tangents, lambda f: f.vector_field, rtol=1e-11)


class _Forced(eqx.Module):
    """A stiff, non-autonomous, nonlinear system without a structured Jacobian:
    dy/dt = A y - c y^3 + sin(w t) args."""

    matrix: jax.Array
    c: jax.Array

    def vector_field(self, t, y, args):
        return (self.matrix @ y) - self.c * y**3 + jnp.sin(args["w"] * t) * args["b"]


def _forced_system(rng):
    """A `_Forced` system with rates 0.1 to 100 in random directions, and its `args`."""
    q, _ = np.linalg.qr(rng.standard_normal((5, 5)))
    model = _Forced(jnp.asarray(q @ np.diag(-np.logspace(-1, 2, 5)) @ q.T), jnp.asarray(0.5))
    return model, {"w": jnp.asarray(1.3), "b": jnp.asarray(rng.standard_normal(5))}


def test_generic_vector_field_tangents_include_time_and_args():
    rng = np.random.default_rng(4)
    model, args = _forced_system(rng)
    y0 = jnp.asarray(rng.standard_normal(5))
    assert not hasattr(model, "vector_field_jacobian")  # the jax.jacfwd route
    tangents = (
        _Forced(jnp.asarray(rng.standard_normal((5, 5))), jnp.asarray(0.2)),
        jnp.asarray(-0.4),
        jnp.asarray(0.9),
        jnp.asarray(rng.standard_normal(5)),
        {"w": jnp.asarray(0.5), "b": jnp.asarray(rng.standard_normal(5))},
        jnp.asarray(rng.standard_normal(5)),
    )
    f0 = model.vector_field(0.1, y0, args)
    primals = (model, jnp.asarray(0.1), jnp.asarray(0.11), y0, args, f0)
    _compare_tangents(primals, tangents, lambda m: m.vector_field, rtol=1e-11)
    # integrating backwards: diffrax steps in negated time with the control h = -(t1 - t0);
    # backwards the decaying modes grow, so a shorter step for the root find to converge
    primals = (model, jnp.asarray(0.1), jnp.asarray(0.102), y0, args, f0)
    _compare_tangents(primals, tangents, lambda m: m.vector_field, rtol=1e-11, direction=-1)


class _Swept(jaxfil.ActiveFilament):
    """A filament in a uniform flow: a subclass that changes the dynamics, so the structured
    Jacobian of its base class no longer applies."""

    def vector_field(self, t, y, args=None):
        return self.velocity_unchecked(y) + jnp.array([[0.0, 0.01, 0.0]]) * y[:, :1]


def test_structured_stage_jacobians_only_for_the_class_that_defines_them():
    from jaxfil._stage_tangents import _stage_jacobians

    n = 5
    y = jaxfil.straight(n, perturbation=0.2, seed=0)
    ts = jnp.zeros(2)
    zs = jnp.stack([y, y + 0.01])
    for model in (jaxfil.ActiveFilament(n_beads=n, stresslet=0.3), _Swept(n_beads=n)):
        # (the model a static argument: the bound method's owner is what the choice reads)
        @jax.jit
        def both(ts, zs, model=model):
            term = WrapTerm(diffrax.ODETerm(model.vector_field), 1)
            expected = jax.vmap(jax.jacfwd(lambda z: model.vector_field(0.0, z)))(zs)
            return _stage_jacobians(term, ts, zs, None), expected

        jac, expected = both(ts, zs)
        np.testing.assert_allclose(jac, expected.reshape(jac.shape), rtol=1e-12, atol=1e-14)


def test_a_failed_step_has_finite_derivatives():
    # a step far too long for the bond modes: the chord iterations diverge, diffrax rejects it
    # (y_error = inf); its derivatives must stay finite, since the loop discards them by
    # multiplying with zero, and inf * 0 would poison the whole gradient
    n = 8
    fil = jaxfil.ActiveFilament(n_beads=n, stresslet=0.3)
    y0 = jaxfil.straight(n, perturbation=0.1, seed=1)
    f0 = fil.velocity_unchecked(y0)

    def outputs(fil, y0):
        t0, t1 = jnp.asarray(0.0), jnp.asarray(60.0)
        out, result = _step(_RULE, fil.vector_field, t0, t1, y0, None, f0, False)
        return out, result

    def loss(fil, y0):
        (y1, y_error, k, f1), result = outputs(fil, y0)
        return jnp.sum(y1) + jnp.sum(k) + jnp.sum(f1), (y_error, result)

    # one compilation for the step and its gradient
    value_and_grad = jax.jit(jax.value_and_grad(loss, argnums=(0, 1), has_aux=True))
    (_, (y_error, result)), (g_fil, g_y0) = value_and_grad(fil, y0)
    assert result != diffrax.RESULTS.successful
    assert not np.all(np.isfinite(y_error))
    assert np.all(np.isfinite(g_y0))
    assert all(np.all(np.isfinite(leaf)) for leaf in jax.tree_util.tree_leaves(g_fil))


def _simulate_loss(theta, fil, r0, solver, adjoint=None, rtol=1e-6):
    f = jaxfil.with_parameters(fil, stresslet=jnp.exp(theta[0]), bending_rigidity=jnp.exp(theta[1]))
    traj = jaxfil.simulate(
        f, r0, 4e3, n_saves=5, solver=solver, adjoint=adjoint, rtol=rtol, atol=1e-2 * rtol
    )
    return jnp.sum(traj.positions[..., 1:] ** 2) + jnp.sum(traj.positions[-1, :, 0])


def test_gradient_of_a_solve_equals_diffrax_route():
    # over a whole adaptive solve, in forward mode (reverse mode is JAX's transpose of the
    # same linear rule; against finite differences: tests/test_fitting.py)
    assert isinstance(default_solver(), StageTangentKvaerno5)
    fil = jaxfil.ActiveFilament.from_activity_number(800.0, n_beads=8, boundary="tethered")
    r0 = jaxfil.straight(8, perturbation=0.05, seed=0)
    theta = jnp.log(jnp.array([float(fil.stresslet), float(fil.bending_rigidity)]))
    reference = diffrax.Kvaerno5(scan_kind="bounded")
    mode = diffrax.ForwardMode()
    g_ref = jax.jit(jax.jacfwd(lambda th: _simulate_loss(th, fil, r0, reference, mode)))(theta)
    g_rule = jax.jit(jax.jacfwd(lambda th: _simulate_loss(th, fil, r0, None, mode)))(theta)
    assert np.all(np.abs(np.asarray(g_ref)) > 1e-3)
    # the two forward solves differ at round-off (the stage loops are different programs)
    np.testing.assert_allclose(g_rule, g_ref, rtol=1e-8)


class _Cubic(eqx.Module):
    """dy/dt = A y - c y^3 with parameters (scale of A, c)."""

    matrix: jax.Array
    theta: jax.Array

    def vector_field(self, t, y, args):
        return self.theta[0] * (self.matrix @ y) - self.theta[1] * y**3


def test_second_derivatives_of_a_solve_match_differences_of_the_first():
    # the rule is itself differentiable: forward over forward mode (ForwardMode adjoint; the
    # checkpointed reverse-mode adjoint of diffrax admits no forward mode over it), through
    # the solve `simulate` runs, on a stiff cubic system (cheap to compile)
    from jaxfil._integrate import _solve_ode

    rng = np.random.default_rng(1)
    q, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    matrix = jnp.asarray(q @ np.diag(-np.logspace(-1, 1.5, 4)) @ q.T)
    y0 = jnp.asarray(rng.standard_normal(4))
    ts = jnp.linspace(0.0, 5.0, 4)

    def loss(theta):
        # tight tolerances: the differences of adaptive solves are smooth to about rtol only
        sol = _solve_ode(
            _Cubic(matrix, theta),
            y0,
            ts,
            1e-10,
            1e-12,
            default_solver(),
            10_000,
            False,
            True,
            diffrax.ForwardMode(),
        )
        return jnp.sum(sol.ys**2) + jnp.sum(sol.ys[-1])

    theta = jnp.array([1.0, 0.7])
    jac = jax.jit(jax.jacfwd(loss))
    hessian = jax.jit(jax.jacfwd(jax.jacfwd(loss)))(theta)
    step = 1e-4
    fd = np.stack(
        [(jac(theta + step * e) - jac(theta - step * e)) / (2 * step) for e in jnp.eye(2)],
        axis=1,
    )
    assert np.all(np.isfinite(hessian))
    assert np.max(np.abs(fd)) > 1e-2
    np.testing.assert_allclose(hessian, hessian.T, rtol=1e-9)
    np.testing.assert_allclose(hessian, fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd)))


def test_tangents_under_vmap_equal_per_member_tangents():
    # the rule's batching: diffrax evaluates the first stage for every member if any needs it
    # (`unvmap_any`), and a member may take a step of zero length (finished); on the generic
    # system (the filament's structured Jacobian under vmap: tests/test_ensemble.py)
    rng = np.random.default_rng(6)
    model, args = _forced_system(rng)
    y0s = jnp.asarray(rng.standard_normal((3, 5)))
    firsts = jnp.asarray([True, False, False])
    t1s = jnp.asarray([0.05, 0.03, 0.0])  # the last member's step has zero length

    def tangent(y0, first, t1, d_y0, d_c):
        def fn(y0, c):
            # the FSAL stage as a function of y0 too, so that both of diffrax's branches for
            # the first stage (evaluate, or take the state's) have the same derivative
            m = _Forced(model.matrix, c)
            f0 = m.vector_field(0.0, y0, args)
            return _step(_RULE, m.vector_field, jnp.asarray(0.0), t1, y0, args, f0, first)[0][0]

        return jax.jvp(fn, (y0, model.c), (d_y0, d_c))[1]

    d_y0s = jnp.asarray(rng.standard_normal((3, 5)))
    d_cs = jnp.asarray([0.3, -0.2, 0.5])
    batched = jax.jit(jax.vmap(tangent))(y0s, firsts, t1s, d_y0s, d_cs)
    single = jax.jit(tangent)
    for i in range(3):
        expected = single(y0s[i], firsts[i], t1s[i], d_y0s[i], d_cs[i])
        assert float(jnp.max(jnp.abs(expected))) > 0
        np.testing.assert_allclose(batched[i], expected, rtol=1e-10, atol=1e-12)
    # a step of zero length changes nothing: y1 = y0, so its tangent is d_y0
    np.testing.assert_allclose(batched[2], d_y0s[2], rtol=1e-12, atol=1e-14)
