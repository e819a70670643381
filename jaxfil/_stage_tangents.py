r"""An ESDIRK solver whose steps carry an exact tangent rule built from the stage Jacobians.

diffrax differentiates an implicit Runge-Kutta step stage by stage: each stage's nonlinear
solve goes through optimistix's implicit-function adjoint, which materialises and factorises
the Jacobian at that stage's root, one stage at a time inside the stage loop. For the
filament that is seven small, sequential rounds of a few hundred XLA operations per step
(profiled: most of a reverse-mode step's cost at N = 12).

A step of an ESDIRK method with tableau $(a_{ij}, b_j, \hat b_j, c_i)$ and stage derivatives
$\mathbf{f}_i = \mathbf{f}(t_i, \mathbf{z}_i; \theta)$ at the stage points
$\mathbf{z}_i = \mathbf{y}_0 + h\sum_{j\le i} a_{ij}\mathbf{f}_j$ has, differentiated exactly,

$$(\mathbf{I} - h a_{ii}\mathbf{J}_i)\,\delta\mathbf{f}_i = \mathbf{J}_i\Big(\delta\mathbf{y}_0
+ \delta h\sum_{j\le i} a_{ij}\mathbf{f}_j + h\sum_{j<i} a_{ij}\,\delta\mathbf{f}_j\Big)
+ \mathbf{u}_i,$$

with $\mathbf{J}_i = \partial\mathbf{f}/\partial\mathbf{y}$ at $(t_i, \mathbf{z}_i)$ and
$\mathbf{u}_i$ the derivative of $\mathbf{f}$ with respect to time, parameters and `args`
along their tangents; then $\delta\mathbf{y}_1 = \delta\mathbf{y}_0 + \sum_j b_j\,\delta
\mathbf{k}_j$ and $\delta\mathbf{e} = \sum_j (b_j - \hat b_j)\,\delta\mathbf{k}_j$ with
$\mathbf{k}_j = h\mathbf{f}_j$, $\delta\mathbf{k}_j = \delta h\,\mathbf{f}_j + h\,\delta
\mathbf{f}_j$. This is the derivative that diffrax's stage-by-stage route computes (both
linearise at the computed stages), but here the primal step runs unchanged, undifferentiated,
and all the stage Jacobians, their factorisations and the parameter derivatives are one
batched computation over the stages; only the short triangular recursion above is sequential.
JAX transposes the rule for reverse mode (`jax.grad`, `RecursiveCheckpointAdjoint`) and uses
it as it is for forward mode (`jax.jvp`, `diffrax.ForwardMode`); the rule is itself
differentiable, so forward over forward mode gives second derivatives of a solve (diffrax's
checkpointed reverse-mode adjoint admits no forward mode over it).

The stage Jacobians come from `vector_field_jacobian(t, y, args)` when the vector field is the
bound method `vector_field` of an object whose own class (not a base class) defines both
methods, as `ActiveFilament` does with its structured Jacobian; otherwise (a subclass that
overrides the dynamics, any other callable) from `jax.jacfwd` of the vector field.
"""

import diffrax
import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from diffrax._term import WrapTerm

__all__ = ["StageTangentKvaerno5"]


class StageTangentKvaerno5(diffrax.Kvaerno5):
    r"""`diffrax.Kvaerno5` (same steps, same results) whose steps are differentiated by the
    exact stage-Jacobian tangent rule of `jaxfil._stage_tangents`.

    The rule applies to ODEs (`diffrax.ODETerm`) on a single array state; anything else falls
    back to `diffrax.Kvaerno5`'s own differentiation. Use it like `diffrax.Kvaerno5`; it is the
    default solver of `jaxfil.simulate` for deterministic runs.
    """

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        if not _supported(terms, y0, solver_state):
            return super().step(terms, t0, t1, y0, args, solver_state, made_jump)
        return _step(terms, t0, t1, y0, args, solver_state, made_jump, solver=self)


def _supported(terms, y0, solver_state):
    return (
        isinstance(terms, WrapTerm)
        and type(terms.term) is diffrax.ODETerm  # k = h f: subclasses may redefine contr/prod
        and isinstance(y0, jax.Array)
        and jnp.issubdtype(y0.dtype, jnp.floating)
        and isinstance(solver_state, tuple)
        and len(solver_state) == 2
    )


@eqx.filter_custom_jvp
def _step(terms, t0, t1, y0, args, solver_state, made_jump, *, solver):
    y1, y_error, dense_info, (_, f1), result = diffrax.Kvaerno5.step(
        solver, terms, t0, t1, y0, args, solver_state, made_jump
    )
    # custom_jvp outputs must be arrays: diffrax's `first_step=False` as one
    return y1, y_error, dense_info, (jnp.asarray(False), f1), result


def _tableau_arrays(tableau):
    s = tableau.num_stages
    a = np.zeros((s, s))
    for i, row in enumerate(tableau.a_lower, start=1):
        a[i, : len(row)] = row
    a[np.arange(s), np.arange(s)] = tableau.a_diagonal
    c = np.concatenate([[0.0], np.asarray(tableau.c, dtype=float)])
    return a, np.asarray(tableau.b_sol, float), np.asarray(tableau.b_error, float), c


def _field_jacobian(terms, args):
    """`jac(t, y) -> (n, n)`, the Jacobian of an ODE term's vector field (the term itself or
    wrapped by diffrax in a `WrapTerm`): the field's own `vector_field_jacobian` when the field
    is the bound `vector_field` of an object whose class defines both (see the module
    docstring), otherwise `jax.jacfwd`. Shared with `jaxfil._rosenbrock`."""
    inner = terms.term if isinstance(terms, WrapTerm) else terms
    direction = terms.direction if isinstance(terms, WrapTerm) else 1
    vf = inner.vector_field
    owner = getattr(vf, "__self__", None)
    own = type(owner).__dict__
    if "vector_field_jacobian" in own and getattr(vf, "__func__", None) is own.get("vector_field"):

        def jac(t, z):
            return owner.vector_field_jacobian(t * direction, z, args).reshape(z.size, z.size)
    else:

        def jac(t, z):
            return jax.jacfwd(lambda y: terms.vf(t, y, args))(z).reshape(z.size, z.size)

    return jac


def _stage_jacobians(terms, ts, zs, args):
    """`(s, n, n)` Jacobians of the vector field at the stage points `zs` `(s, *y.shape)`."""
    return jax.vmap(_field_jacobian(terms, args))(ts, zs)


def _zeros_if_none(tangent, like):
    return jnp.zeros_like(like) if tangent is None else tangent


@_step.def_jvp
def _step_jvp(primals, tangents, *, solver):
    terms, t0, t1, y0, args, solver_state, made_jump = primals
    d_terms, d_t0, d_t1, d_y0, d_args, d_state, _ = tangents
    out = _step(terms, t0, t1, y0, args, solver_state, made_jump, solver=solver)
    _, _, dense_info, _, result = out
    a, b, e, c = _tableau_arrays(solver.tableau)
    s = len(c)
    implicit = np.flatnonzero(np.diag(a))
    if not np.array_equal(implicit, np.arange(1, s)):
        raise NotImplementedError("the tangent rule is written for ESDIRK tableaus")
    dtype = y0.dtype
    n = y0.size
    t0, t1 = jnp.asarray(t0), jnp.asarray(t1)
    tdtype = jnp.result_type(t0, t1, float)
    t0, t1 = t0.astype(tdtype), t1.astype(tdtype)
    d_t0 = _zeros_if_none(d_t0, t0).astype(tdtype)
    d_t1 = _zeros_if_none(d_t1, t1).astype(tdtype)
    # the control h (negative when integrating backwards) and, as diffrax, the stage times
    # from dt = t1 - t0
    h, d_h = jax.jvp(terms.contr, (t0, t1), (d_t0, d_t1))
    h, d_h = jnp.asarray(h, dtype), jnp.asarray(d_h, dtype)
    c_arr = jnp.asarray(c, tdtype)
    ts = jnp.where(c_arr == 1, t1, t0 + c_arr * (t1 - t0))
    d_ts = jnp.where(c_arr == 1, d_t1, d_t0 + c_arr * (d_t1 - d_t0))
    # Stage points z_i = y0 + sum_j a_ij k_j. A failed step (rejected by the controller, its
    # tangents discarded) is linearised at y0 instead, so that a diverged root find cannot put
    # non-finite numbers into the transposed pass.
    ok = diffrax.is_okay(result) & jnp.all(jnp.isfinite(dense_info["k"]))
    ks = jnp.where(ok, dense_info["k"], 0.0)  # (s, *y.shape)
    zs = y0[None] + jnp.tensordot(jnp.asarray(a, dtype), ks, axes=1)

    # Everything that depends on the primal only, batched over the stages: the Jacobians of
    # the implicit stages and the LU factors of their Newton matrices I - h a_ii J_i, and the
    # derivative of the vector field along the tangents of time, parameters and args.
    jac = _stage_jacobians(terms, ts[1:], zs[1:], args)  # (s - 1, n, n)
    gamma = jnp.asarray(np.diag(a)[1:], dtype)[:, None, None]
    lu, piv = jax.vmap(jsl.lu_factor)(jnp.eye(n, dtype=dtype)[None] - h * gamma * jac)

    def f_and_tangent(t, z, d_t):
        return eqx.filter_jvp(
            lambda tt, te, ar: te.vf(tt, z, ar), (t, terms, args), (d_t, d_terms, d_args)
        )

    f_at_z, us = jax.vmap(f_and_tangent)(ts, zs, d_ts)
    us = jnp.zeros((s, n), dtype) if us is None else us.reshape(s, n)
    # stage derivatives f_i = k_i / h; a step of zero length (members of a vmapped solve that
    # have finished) has z_i = y0 and f_i = f(t0, y0)
    fs = jnp.where(h == 0, f_at_z, ks / jnp.where(h == 0, 1.0, h)).reshape(s, n)

    # The explicit first stage: f(t0, y0) on the first step or after a jump (diffrax's
    # `eval_first_stage`), otherwise the previous step's last stage (FSAL), whose tangent
    # comes with the solver state.
    first_step, _ = solver_state
    eval_first = eqxi.unvmap_any(first_step | made_jump)
    d_y0 = _zeros_if_none(d_y0, y0).reshape(n)
    d_f0 = None if d_state is None else d_state[1]
    d_f0 = jnp.zeros(n, dtype) if d_f0 is None else d_f0.reshape(n)
    jac0 = jax.lax.cond(
        eval_first,
        lambda: _stage_jacobians(terms, ts[:1], zs[:1], args)[0],
        lambda: jnp.zeros((n, n), dtype),
    )
    dfs = [jnp.where(eval_first, jac0 @ d_y0 + us[0], d_f0)]
    for i in range(1, s):
        d_z = d_y0 + d_h * (jnp.asarray(a[i, : i + 1], dtype) @ fs[: i + 1])
        d_z = d_z + h * (jnp.asarray(a[i, :i], dtype) @ jnp.stack(dfs))
        dfs.append(jsl.lu_solve((lu[i - 1], piv[i - 1]), jac[i - 1] @ d_z + us[i]))
    dfs = jnp.stack(dfs)
    d_ks = (d_h * fs + h * dfs).astype(dtype)
    d_y1 = d_y0 + jnp.asarray(b, dtype) @ d_ks
    d_err = jnp.where(ok, jnp.asarray(e, dtype) @ d_ks, 0.0)
    shape = y0.shape
    t_out = (
        d_y1.reshape(shape),
        d_err.reshape(shape),
        dict(y0=d_y0.reshape(shape), y1=d_y1.reshape(shape), k=d_ks.reshape((s, *shape))),
        (None, dfs[-1].reshape(shape)),
        jax.tree_util.tree_map(lambda _: None, result),
    )
    return out, t_out
