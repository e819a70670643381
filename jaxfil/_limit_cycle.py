r"""Periodic orbits (beats, rotations) by Newton shooting, differentiable by the implicit
function theorem.

A periodic orbit of $\dot{\mathbf{R}} = \mathbf{V}(\mathbf{R};\,\mathbf{p})$ is a zero of

$$\mathbf{G}(\mathbf{x}, T;\,\mathbf{p}) = \begin{pmatrix}\varphi_T(\mathbf{x};\,\mathbf{p})
  - \mathbf{x}\\ \mathbf{V}(\mathbf{x}_\mathrm{ref})\cdot(\mathbf{x} - \mathbf{x}_\mathrm{ref})
  \end{pmatrix},$$

with $\varphi_T$ the flow over a time $T$ and a phase condition (a Poincare section through
the previous iterate). Its Jacobian, bordered by the flow direction,

$$\mathbf{J} = \begin{pmatrix}\mathbf{M} - \mathbf{I} & \mathbf{V}(\varphi_T(\mathbf{x}))\\
  \mathbf{V}(\mathbf{x}_\mathrm{ref})^T & 0\end{pmatrix},\qquad \mathbf{M} =
  \partial\varphi_T/\partial\mathbf{x}\ \text{(the monodromy matrix)},$$

comes exactly from forward-mode derivatives through the stiff solve (`diffrax.ForwardMode`).
The rotations about a tethered bead (and translations of a free filament) carry orbits to
orbits, so $\mathbf{J}$ is singular along them; Newton steps and sensitivities are taken as
minimum-norm least-squares solutions, which leaves the period and every rigid-motion-invariant
quantity uniquely defined. At the orbit, differentiating $\mathbf{G} = 0$ gives

$$\begin{pmatrix}d\mathbf{x}\\ dT\end{pmatrix} = -\mathbf{J}^{+}
  \begin{pmatrix}\partial\varphi_T/\partial\mathbf{p}\\ 0\end{pmatrix} d\mathbf{p},$$

the derivative of the limit-cycle period (and of the orbit) with respect to every parameter of
the filament, used by `jax.grad`/`jax.jvp` through `limit_cycle`.
"""

import functools

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero
from jax.flatten_util import ravel_pytree

from ._custom_types import Positions
from ._geometry import check_filament_positions
from ._integrate import _without_placeholder_jacobian, default_solver
from ._model import ActiveFilament
from ._validation import check_positive, is_concrete

__all__ = ["LimitCycle", "limit_cycle"]


class LimitCycle(eqx.Module):
    """A periodic orbit.

    **Fields:**

    - `positions`: `(N, 3)`, a point of the orbit (length).
    - `period`: $T$ (time).
    - `multipliers`: `(3N,)` complex Floquet multipliers (eigenvalues of the monodromy matrix,
      sorted by decreasing modulus). One equals 1 (the flow direction), one more for each
      continuous symmetry; the orbit is linearly stable when all others lie inside the unit
      circle.
    - `residual`: $\\max|\\varphi_T(\\mathbf{x}) - \\mathbf{x}|$ at the returned point (length).
    - `iterations`: Newton iterations taken (solves with their monodromy matrix).

    `positions` and `period` are differentiable with respect to the filament's parameters
    (implicit function theorem); the other fields are not.
    """

    positions: jax.Array
    period: jax.Array
    multipliers: jax.Array
    residual: jax.Array
    iterations: jax.Array

    @property
    def frequency(self) -> jax.Array:
        """$2\\pi/T$ (1 / time)."""
        return 2.0 * jnp.pi / self.period

    @property
    def stable(self) -> jax.Array:
        """Whether all multipliers other than those of the flow and the symmetries are inside the
        unit circle (those within 1e-6 of 1 are counted as neutral)."""
        m = self.multipliers
        return jnp.all((jnp.abs(m) < 1.0) | (jnp.abs(m - 1.0) < 1e-6))


def _rate(system, y):
    """dy/dt of an autonomous system: a filament's velocity, or a callable module's value."""
    if isinstance(system, ActiveFilament):
        return system.velocity_unchecked(y)
    return system(y)


class _ScaledField(eqx.Module):
    """The vector field in scaled time s = t / T, `T * dy/dt`, with its Jacobian (the stage
    Jacobians of `StageTangentKvaerno5`): structured for an `ActiveFilament`, `jax.jacfwd`
    otherwise."""

    system: eqx.Module
    period: jax.Array

    def vector_field(self, s, y, args):
        return self.period * _rate(self.system, y)

    def vector_field_jacobian(self, s, y, args):
        if type(self.system) is ActiveFilament:  # a subclass may change the dynamics
            return self.period * self.system._velocity_jacobian_impl(y)
        return jax.jacfwd(lambda z: self.vector_field(s, z, args))(y)


def _flow(filament, x0, period, rtol, atol, max_steps, solver):
    """phi_T(x0): the solve in scaled time s = t / T, so that T enters as a parameter."""
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_ScaledField(filament, period).vector_field),
        _without_placeholder_jacobian(solver),
        t0=0.0,
        t1=1.0,
        dt0=None,
        y0=x0,
        saveat=diffrax.SaveAt(t1=True),
        stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol, pcoeff=0.3, icoeff=0.4),
        max_steps=max_steps,
        adjoint=diffrax.ForwardMode(),
    )
    return sol.ys[-1]


def _bordered(filament, x, period, end, monodromy, reference):
    n3 = x.size
    v_end = _rate(filament, end).reshape(-1)
    v_ref = _rate(filament, reference).reshape(-1)
    top = jnp.concatenate([monodromy - jnp.eye(n3), v_end[:, None]], axis=1)
    bottom = jnp.concatenate([v_ref, jnp.zeros(1)])[None, :]
    return jnp.concatenate([top, bottom], axis=0)


def _lstsq(a, b, rcond):
    return jnp.linalg.lstsq(a, b, rcond=rcond)[0]


def _newton(filament, x0, period0, opts):
    """Newton shooting in a while loop: returns (x, T, M, residual, evaluations).

    Every iteration evaluates the flow and the monodromy matrix at the current iterate and stops
    there when the residual is within `tol`; the returned point is the last one evaluated, so
    its monodromy matrix and residual are exact and no extra solve is spent after convergence.
    """
    rtol, atol, max_steps, solver, tol, max_iterations, rcond = opts
    shape = x0.shape

    def flow_flat(v, t):
        return _flow(filament, v.reshape(shape), t, rtol, atol, max_steps, solver).reshape(-1)

    def linearise(x, t):
        flat = x.reshape(-1)
        m, end = jax.jacfwd(lambda v: (flow_flat(v, t),) * 2, has_aux=True)(flat)
        return end.reshape(shape), m

    def body(carry):
        x, t, *_, it = carry
        end, m = linearise(x, t)
        err = jnp.max(jnp.abs(end - x))
        jac = _bordered(filament, x, t, end, m, x)
        rhs = -jnp.concatenate([(end - x).reshape(-1), jnp.zeros(1)])
        step = _lstsq(jac, rhs, rcond)
        # damped: never change the period by more than a quarter per iteration (a full step
        # from a poor guess can reach T <= 0, where the flow runs backwards and blows up)
        alpha = jnp.minimum(1.0, 0.25 * jnp.abs(t) / (jnp.abs(step[-1]) + 1e-300))
        x_next = x + alpha * step[:-1].reshape(shape)
        return (x_next, t + alpha * step[-1], x, t, m, err, it + 1)

    def cond(carry):
        *_, err, it = carry
        return (err > tol) & (it < max_iterations)

    n3 = x0.size
    init = (x0, period0, x0, period0, jnp.zeros((n3, n3)), jnp.asarray(jnp.inf), jnp.asarray(0))
    _, _, x, t, m, err, it = jax.lax.while_loop(cond, body, init)
    return x, t, m, err, it


def limit_cycle(
    filament: ActiveFilament | eqx.Module,
    positions_guess: Positions,
    period_guess: float,
    *,
    tol: float = 1e-6,
    max_iterations: int = 12,
    rtol: float = 1e-9,
    atol: float = 1e-11,
    max_steps: int = 100_000,
    solver: diffrax.AbstractSolver | None = None,
    rcond: float = 1e-9,
) -> LimitCycle:
    r"""Find a periodic orbit (a beat, a rotation) near a guess, by Newton shooting.

    Start from a state on or near the attractor (e.g. the last frame of a `jaxfil.simulate`
    run that has settled into a beat) and a period estimate (e.g. from
    `jaxfil.classify_run(...).period` or `jaxfil.dominant_frequency`). Each iteration costs one
    stiff solve over a period carrying $3N$ forward-mode tangents (the monodromy matrix).

    Differentiable: `jax.grad`/`jax.jvp` of any function of `cycle.positions` and
    `cycle.period` with respect to the filament's parameters (scalar or profile `stresslet`,
    rigidities, ...) use the implicit function theorem at the orbit (see the module
    docstring), e.g. the derivative of the beat period with respect to an activity profile.
    The guess carries no derivative.

    **Arguments:**

    - `filament`: the model; or any autonomous system given as an `eqx.Module` whose call
      `system(y)` returns $\dot y$ with the shape of `y` (its float array fields are the
      parameters that derivatives are taken with respect to).
    - `positions_guess`: `(N, 3)` a state near the orbit (length); for a general system, any
      `y` of the shape it takes.
    - `period_guess`: the period estimate (time), > 0.
    - `tol`: convergence when $\max|\varphi_T(\mathbf{x}) - \mathbf{x}| \le$ `tol` (length), > 0.
    - `max_iterations`: Newton iterations, >= 1.
    - `rtol`, `atol`: tolerances of each solve over a period (tighter than `tol`).
    - `max_steps`: step limit of each solve.
    - `solver`: default `jaxfil._integrate.default_solver()` (diffrax's `Kvaerno5`
      with an exact, batched tangent rule for its steps: the monodromy matrix's 3N tangents).
    - `rcond`: relative cut-off of the least-squares solves (singular values below
      `rcond` times the largest are the symmetry directions).

    **Returns:** a `LimitCycle`.

    **Raises:** `RuntimeError` (outside `jit`) when Newton does not reach `tol` within
    `max_iterations`, naming the residual reached; a failed solve raises from diffrax.
    """
    if isinstance(filament, ActiveFilament):
        check_filament_positions(positions_guess, filament.n_beads)
    elif not callable(filament):
        raise ValueError(
            "`filament` must be an ActiveFilament or a callable eqx.Module `system(y) -> dy/dt`."
        )
    check_positive("period_guess", period_guess)
    check_positive("tol", tol)
    check_positive("rtol", rtol)
    check_positive("atol", atol)
    check_positive("rcond", rcond)
    if int(max_iterations) != max_iterations or max_iterations < 1:
        raise ValueError(f"`max_iterations` must be an integer >= 1; got {max_iterations!r}.")
    solver = default_solver() if solver is None else solver
    opts = (rtol, atol, int(max_steps), solver, tol, int(max_iterations), rcond)
    x_guess = jnp.asarray(positions_guess, jnp.float64)
    t_guess = jnp.asarray(period_guess, jnp.float64)
    cycle = _limit_cycle(filament, x_guess, t_guess, opts)
    if is_concrete((cycle.residual, cycle.positions)) and not float(cycle.residual) <= tol:
        raise RuntimeError(
            f"limit_cycle did not converge: residual {float(cycle.residual):.3g} > tol = {tol:g} "
            f"after {int(cycle.iterations)} Newton iterations (period estimate "
            f"{float(cycle.period):.6g}); start from a state closer to the orbit, or give a "
            "better period guess."
        )
    return cycle


@eqx.filter_jit
def _limit_cycle(filament, x_guess, t_guess, opts):
    leaves, treedef = jax.tree_util.tree_flatten(filament)
    is_param = [eqx.is_inexact_array(leaf) for leaf in leaves]
    params = tuple(leaf for leaf, keep in zip(leaves, is_param, strict=True) if keep)

    def rebuild(params):
        it = iter(params)
        return jax.tree_util.tree_unflatten(
            treedef,
            [next(it) if keep else leaf for leaf, keep in zip(leaves, is_param, strict=True)],
        )

    # one argument per parameter leaf, with symbolic zeros: the implicit-function derivative
    # carries forward-mode tangents only for the parameters that are being differentiated
    @jax.custom_jvp
    def solve(params, x_guess, t_guess):
        return _newton(rebuild(params), x_guess, t_guess, opts)

    @functools.partial(solve.defjvp, symbolic_zeros=True)
    def solve_jvp(primals, tangents):
        params, x_guess, t_guess = primals
        d_params = tangents[0]  # the guess does not move the orbit
        out = _newton(rebuild(params), x_guess, t_guess, opts)
        x, t, m, residual, it = out
        rtol, atol, max_steps, solver, *_, rcond = opts
        shape = x.shape
        zeros = tuple(jnp.zeros_like(o) for o in (x, t, m, residual))
        it_tangent = np.zeros(it.shape, dtype=jax.dtypes.float0)
        active = [i for i, d in enumerate(d_params) if not isinstance(d, SymbolicZero)]
        if not active:
            return out, (*zeros, it_tangent)
        p0, unravel = ravel_pytree([params[i] for i in active])
        dp, _ = ravel_pytree([d_params[i] for i in active])

        # exact partial derivatives of the flow at the orbit, by forward mode
        def flow_of_p(q):
            full = list(params)
            for i, leaf in zip(active, unravel(q), strict=True):
                full[i] = leaf
            return _flow(rebuild(full), x, t, rtol, atol, max_steps, solver).reshape(-1)

        dphi_dp = jax.jacfwd(flow_of_p)(p0)  # (3N, P_active)
        end = x + 0.0  # at the orbit phi_T(x) = x (to the Newton tolerance)
        jac = _bordered(rebuild(params), x, t, end, m, x)
        rhs = jnp.concatenate([dphi_dp, jnp.zeros((1, p0.size))], axis=0)
        sensitivity = -_lstsq(jac, rhs, rcond)  # (3N + 1, P_active): d(x, T)/dp
        sensitivity = jax.lax.stop_gradient(sensitivity)
        d = sensitivity @ dp
        return out, (d[:-1].reshape(shape), d[-1], *zeros[2:], it_tangent)

    x, t, m, residual, it = solve(params, x_guess, t_guess)
    multipliers = jnp.linalg.eigvals(jax.lax.stop_gradient(m))
    multipliers = multipliers[jnp.argsort(-jnp.abs(multipliers))]
    return LimitCycle(
        positions=x, period=t, multipliers=multipliers, residual=residual, iterations=it
    )
