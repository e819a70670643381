r"""Periodic orbits (beats, rotations) by Newton shooting, differentiable by the implicit
function theorem.

A periodic orbit of $\dot{\mathbf{R}} = \mathbf{V}(\mathbf{R};\,\mathbf{p})$ is a zero of

$$\mathbf{G}(\mathbf{x}, T;\,\mathbf{p}) = \varphi_T(\mathbf{x};\,\mathbf{p}) - \mathbf{x},$$

with $\varphi_T$ the flow over a time $T$, taken with phase conditions: the correction
$\delta\mathbf{x}$ of each Newton step is orthogonal to the flow direction
$\mathbf{V}(\mathbf{x})$ (a Poincare section through the iterate) and to the generators of the
model's continuous symmetries, which carry orbits to orbits (translations of the whole chain,
pivot included, for which a tethered or clamped chain's correction holds bead 1 fixed
instead; rotations about a tethered bead, about the clamp axis, or of a free filament). The
linearisation

$$(\mathbf{M} - \mathbf{I})\,\delta\mathbf{x} + \mathbf{V}(\varphi_T(\mathbf{x}))\,\delta T =
  -\mathbf{G},\qquad \mathbf{M} = \partial\varphi_T/\partial\mathbf{x}
  \ \text{(the monodromy matrix)},$$

comes from the variational equation or from forward-mode derivatives through the stiff solve
(`diffrax.ForwardMode`, with the batched stage-tangent rule of `jaxfil._stage_tangents`). Two
routes:

- `method="dense"`: $\mathbf{M}$ in full, $3N$ tangents carried by one solve. By default
  the solve is `jaxfil._rosenbrock.VariationalRodas5P`: the state on Rodas5P's steps and
  $\dot{\mathbf{Y}} = \mathbf{J}(\mathbf{x}(t))\mathbf{Y}$ advanced by the same stages and
  LU factors, the Jacobian a cubic in time over each step (three Jacobians a step, and
  matrix products and triangular solves with $3N$ columns). On the tethered $N = 32$ beat
  a pass costs about 3.8 forward Rodas5P solves, and the limit cycle from a run's last frame
  8.8-9.3 (`experiments/bench_limit_cycle.py`). With another `solver`, forward mode through it:
  the tangents share the solve's stage Jacobians and factorisations, and over a quarter of
  that beat's period one tangent cost 2.8 plain Kvaerno5 solves, 12 tangents 2.8 and all 96
  3.2 (`--tangent-costs`), a Kvaerno5 solve being 3.9 Rodas5P ones. The bordered system is
  solved in the least-squares sense, minimum norm along the symmetry directions.
- `method="krylov"`: Newton-Picard (Lust, Roose, Spence & Champneys 1998). Most Floquet
  multipliers of a filament's beat are ~0, so $\mathbf{M}$ acts on few directions: a block
  Krylov space $\mathbf{Q}$ of $\mathbf{M}$, started from the residual and grown by blocks of
  tangents carried through one solve each until $\mathbf{M}$ maps it (nearly) into itself,
  carries the Newton step; on its orthogonal complement, where $\mathbf{M}$ is small, the step
  is the Picard (fixed-point) step. The space is reused over the following Newton steps while
  they converge fast (a chord method: one plain solve per step). The leading multipliers are the
  Ritz values of $\mathbf{M}$ on the space (block Arnoldi), with their vectors and residuals.

Before Newton, one solve over $1.2\,T_0$ saved on a fine grid finds the time in
$[0.8, 1.2]\,T_0$ at which the state returns closest to itself (`period_window`): a
period guess a few per cent off (what a short window of a run gives) then starts Newton from a
residual of the size of the solve's own error instead of the beat's amplitude times the phase
error. Measured on the tethered $N = 32$ beat from a guess 3 % off: residual $7\cdot10^{-4}$
after the scan instead of 10, and two Newton passes to $5\cdot10^{-8}$ by either route.

Relative periodic orbits (`relative=True`) solve $\varphi_T(\mathbf{x}) = g\,\mathbf{x}$
for a rigid motion $g = e^{\xi}$ in the model's symmetry group as well (se(3) for a free
filament, rotations about the pivot, the turn about the clamp axis), with one phase condition
per group direction; the Newton matrix gains the columns $-\partial(g\mathbf{x})/\partial\xi$
and $\mathbf{M} - \mathbf{I}$ becomes $\mathbf{M} - \partial(g\mathbf{x})/\partial\mathbf{x}$.
The first guess of $g$ is the rigid motion that best carries $\mathbf{x}$ onto
$\varphi_T(\mathbf{x})$ (Kabsch).

At the orbit, differentiating $\mathbf{G} = 0$ (with the phase condition) gives

$$\begin{pmatrix}d\mathbf{x}\\ dT\end{pmatrix} = -\mathbf{J}^{+}
  \begin{pmatrix}\partial\varphi_T/\partial\mathbf{p}\\ 0\end{pmatrix} d\mathbf{p},\qquad
  \mathbf{J} = \begin{pmatrix}\mathbf{M} - \mathbf{I} & \mathbf{V}(\varphi_T(\mathbf{x}))\\
  \mathbf{V}(\mathbf{x})^T & 0\end{pmatrix},$$

the derivative of the limit-cycle period (and of the orbit) with respect to every parameter of
the filament, used by `jax.grad`/`jax.jvp` through `limit_cycle`. The orbit's phase $k$ at
$t_k = kT/K$ moves as $d\mathbf{x}_k = \mathbf{S}_k\,d\mathbf{x} + \mathbf{P}_k\,d\mathbf{p}
+ (k/K)\mathbf{V}(\mathbf{x}_k)\,dT$, with $\mathbf{S}_k = \partial\varphi_{t_k}/\partial
\mathbf{x}$ and $\mathbf{P}_k = \partial\varphi_{t_k}/\partial\mathbf{p}$. The matrices
$\mathbf{S}_k$ (and $\mathbf{M} = \mathbf{S}_K$) are those of the dense route's last Newton
pass, made at the returned point (the Krylov route evaluates them in one more solve with $3N$
tangents). The parameter part $\mathbf{P}_k\,d\mathbf{p}$ comes by one of two routes
(`limit_cycle`'s `derivative`):

- `"variational"` (the default with the default solver when the differentiated parameters
  have at most $3N$ entries): the matrices $\mathbf{P}_k$ themselves, from one more
  `VariationalRodas5P` solve over the period of the forced variational equation
  $\dot{\mathbf{P}} = \mathbf{J}\mathbf{P} + \partial\mathbf{V}/\partial\mathbf{p}$,
  $\mathbf{P}(0) = 0$, with one tangent per parameter entry (the forcing by forward mode at
  the nodes of each step). The rule is then a matrix product, which JAX transposes for reverse
  mode. Its error is the solve's tolerance, like the monodromy matrix's.
- `"replay"`: $\mathbf{P}_k\,d\mathbf{p}$ is never formed as a matrix. One more solve over the
  period, whose steps land on the phase grid, is recorded (every accepted step's start;
  `max_recorded_steps`), and the tangent is carried along it by replaying each step with the
  solver's exact step derivative, a `lax.scan` over the record whose steps are rematerialised
  (`jax.checkpoint`). The rule is linear in $d\mathbf{p}$, so JAX transposes it: in reverse
  mode the scan runs backwards (the discrete adjoint of the recorded solve), each step
  recomputed once from its start, and a gradient costs the same whatever the number of
  parameters. The replay keeps the recorded steps fixed, so the derivative is that of the
  discretised flow with frozen steps, which differs from differentiating the adaptive solve by
  the solve's tolerance.

Measured on the tethered $N = 32$ beat (`experiments/bench_cycle_gradient.py`): the gradient of
the mean power with respect to the 32-entry stresslet profile costs 3.5 Rodas5P period solves
beyond the limit cycle's own convergence pass (one Newton pass from the converged orbit, 4.3)
by the variational route, and 23.5 by the replay route (through `Kvaerno5`) in the same
process.

The flow is integrated in the model's own time, $t \in [0, T]$ with $T$ the end time. (Scaling
time to $s = t/T \in [0, 1]$ multiplies the stage derivatives by $T$; diffrax's chord-Newton
test measures its increments against `rtol` times the stage derivatives, which then becomes a
far tighter test: on the tethered $N = 32$ beat the scaled solve rejected half of 30000 steps
and covered 1.8 % of a period, the unscaled one takes 11494 steps for the whole period.)
"""

import functools

import diffrax
import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from diffrax._root_finder import use_stepsize_tol
from diffrax._term import WrapTerm
from jax.custom_derivatives import SymbolicZero

from ._custom_types import Positions
from ._hydro import _cross_matrix
from ._integrate import _without_placeholder_jacobian, default_solver
from ._model import ActiveFilament
from ._rosenbrock import Rodas5P, VariationalRodas5P, variational_term
from ._validation import check_positive, is_concrete

__all__ = ["LimitCycle", "limit_cycle"]

METHODS = ("auto", "dense", "krylov")
DERIVATIVES = ("auto", "variational", "replay")
# status codes of `LimitCycle.status`
CONVERGED, NOT_CONVERGED, STATIONARY, MULTIPLE = 0, 1, 2, 3
# phases (fractions of the period) that the subharmonic test looks at: 1/3, 1/2 and 1
_FRACTIONS = (1.0 / 3.0, 0.5, 1.0)
# the grid of the first-return scan over `period_window`
_SCAN_POINTS = 401
# Newton stops early, not converged, after this many passes in a row whose residual is not
# below `_STALL_RATIO` times the one before (a step that cannot reduce it: no periodic orbit
# near the guess, e.g. a quasi-periodic state, whose torus directions the least-squares step
# leaves alone)
_STALL_PASSES, _STALL_RATIO = 3, 0.9


def _save_fractions(n_phases):
    """The fractions of the period that each Newton pass saves, sorted: the phase grid
    `k / n_phases` (k = 1..n_phases) and `_FRACTIONS`; with the positions of the grid and of
    `_FRACTIONS` in it."""
    grid = [k / n_phases for k in range(1, n_phases + 1)]
    fractions = sorted(set(grid) | set(_FRACTIONS))
    return (
        tuple(fractions),
        tuple(fractions.index(f) for f in grid),
        tuple(fractions.index(f) for f in _FRACTIONS),
    )


class LimitCycle(eqx.Module):
    """A periodic orbit.

    **Fields:**

    - `positions`: `(N, 3)`, a point of the orbit (length).
    - `period`: $T$ (time).
    - `orbit`: `(n_phases, N, 3)`, the orbit on a uniform phase grid: the states at
      $t_k = kT/K$, $k = 0..K-1$ ($K$ = `n_phases`), from `positions` ($k = 0$) on (length).
      Means over it are time averages over the cycle, spectrally accurate for a smooth orbit
      (the trapezoidal rule on a periodic function); `jaxfil.cycle_observables` takes them.
    - `rigid_motion`: `(6,)` the rigid motion per period of a relative orbit
      (`relative=True`), $\\varphi_T(\\mathbf{x}) = e^{\\xi}\\mathbf{x}$, as the element
      $\\xi = (\\boldsymbol\\theta, \\mathbf{v})$ of se(3) about `rigid_center`: a rotation
      vector $\\boldsymbol\\theta$ (rad; its angle in $[0, \\pi)$: turns per period are known
      modulo $2\\pi$) and the screw's velocity-like part $\\mathbf{v}$ (length); see the
      `rotation` and `translation` properties. Zeros for a periodic orbit.
    - `rigid_center`: `(3,)` the point the rotations turn about: the pivot, or the guess's
      centroid for a free filament (zeros for a periodic orbit).
    - `multipliers`: complex Floquet multipliers (eigenvalues of the monodromy matrix), sorted
      by decreasing modulus: all $3N$ of them (`method="dense"`), or the leading
      `n_multipliers` Ritz values (`method="krylov"`). One equals 1 (the flow direction), one
      more for each continuous symmetry; the orbit is linearly stable when all others lie inside
      the unit circle.
    - `floquet_vectors`: `(K, N, 3)` complex, the eigenvector of each multiplier (unit norm).
    - `multiplier_errors`: `(K,)` the residual $|\\mathbf{M}\\mathbf{w} - \\mu\\mathbf{w}|$ of
      each (multiplier, vector) pair: round-off for `"dense"`; for `"krylov"` it says which
      Ritz values have converged (those below about 1e-3 are accurate to about that;
      `inf` marks slots the Krylov space was too small to fill). The Krylov route finds the
      multipliers above about `picard_tol` but may miss some of them: it stops growing its
      space when the space is nearly invariant, not when every such multiplier is in it.
    - `residual`: $\\max|\\varphi_T(\\mathbf{x}) - \\mathbf{x}|$ at the returned point (length).
    - `iterations`: Newton passes, each a solve of the flow at an iterate (the last at the
      returned point).
    - `monodromy_evaluations`: solves that carried tangents: each Newton iteration for
      `"dense"`; each Krylov block for `"krylov"`.
    - `status`: 0 converged; 1 not converged: within `max_iterations`, or stopped early
      (`iterations` below `max_iterations`) when the residual did not fall below 0.9 of the
      one before over three passes in a row (no orbit near the guess); 2 the point is
      stationary (no motion over the period: not an orbit); 3 the state returns to itself at
      a half or a third of the period found (the period is a multiple of the orbit's).
    - `method`: the route taken, `"dense"` or `"krylov"`.

    For a relative orbit the multipliers are those of the monodromy matrix seen from the
    moving frame, $\\mathbf{S}^T\\mathbf{M}$ with $\\mathbf{S}$ the rotation of every bead: one
    equals 1 for the flow and one for each rigid motion.

    `positions`, `period`, `orbit` and `rigid_motion` are differentiable with respect to the
    filament's parameters (implicit function theorem); the other fields are not.
    """

    positions: jax.Array
    period: jax.Array
    orbit: jax.Array
    rigid_motion: jax.Array
    rigid_center: jax.Array
    multipliers: jax.Array
    floquet_vectors: jax.Array
    multiplier_errors: jax.Array
    residual: jax.Array
    iterations: jax.Array
    monodromy_evaluations: jax.Array
    status: jax.Array
    method: str = eqx.field(static=True, default="dense")

    @property
    def converged(self) -> jax.Array:
        """Whether `status` is 0: a periodic orbit within the tolerance."""
        return self.status == CONVERGED

    @property
    def rotation(self) -> jax.Array:
        """`(3, 3)` the rotation of the rigid motion per period (identity for a periodic
        orbit)."""
        return _exp_rigid(self.rigid_motion)[0]

    @property
    def translation(self) -> jax.Array:
        """`(3,)` the displacement of the rigid motion per period (length):
        $\\varphi_T(\\mathbf{x}) = \\mathbf{R}(\\mathbf{x} - \\mathbf{p}) + \\mathbf{p} +
        \\mathbf{c}$ bead by bead, with $\\mathbf{R}$ `rotation`, $\\mathbf{p}$ `rigid_center`
        and $\\mathbf{c}$ this."""
        return _exp_rigid(self.rigid_motion)[1]

    def at(self, t) -> jax.Array:
        r"""The states on the orbit at any times, by trigonometric interpolation of `orbit`.

        $\varphi_t(\mathbf{x})$ for `positions` $\mathbf{x}$ at $t = 0$, from the $K$ phases
        of `orbit` as a Fourier series in $t/T$ (exact for the harmonics below $K/2$; the
        Nyquist term is split evenly, so the series is real and interpolates the samples).
        For a relative orbit the series is that of the orbit seen from the frame moving with
        $e^{(t/T)\xi}$, which is periodic, mapped back to the lab: any $t$, negative or beyond
        one period, is on the orbit. Differentiable in `t` and, through `orbit`, `period` and
        `rigid_motion`, in the filament's parameters: frames at the times of a movie of a beat,
        for fitting by `limit_cycle` rather than by time-domain solves.

        **Arguments:** `t`: `(...)` times from `positions` (time).

        **Returns:** `(..., N, 3)` positions (length); for a general system, `(..., *y.shape)`.
        """
        t = jnp.asarray(t, self.period.dtype)
        k = self.orbit.shape[0]
        # a filament's states (N, 3) may move rigidly; a general system's never do
        rigid = self.orbit.ndim == 3 and self.orbit.shape[-1] == 3
        moving = self.orbit
        if rigid:
            moving = jax.vmap(lambda s, x: _act(self.rigid_motion, x, self.rigid_center, -s))(
                jnp.arange(k) / k, self.orbit
            )
        coef = jnp.fft.rfft(moving, axis=0) / k  # (k // 2 + 1, ...)
        weights = jnp.full(coef.shape[0], 2.0).at[0].set(1.0)
        if k % 2 == 0:
            weights = weights.at[-1].set(1.0)  # the Nyquist term's real part, cos(pi k s)
        s = t / self.period
        modes = jnp.arange(coef.shape[0])
        phase = jnp.exp(2j * jnp.pi * s[..., None] * modes[(None,) * s.ndim])
        coef = coef * weights.reshape(-1, *(1,) * (coef.ndim - 1))
        states = jnp.tensordot(phase, coef, axes=1).real  # (..., *state)
        if not rigid:
            return states
        flat = states.reshape(-1, *states.shape[-2:])
        mapped = jax.vmap(lambda s_, x: _act(self.rigid_motion, x, self.rigid_center, s_))(
            s.reshape(-1), flat
        )
        return mapped.reshape(states.shape)

    @property
    def frequency(self) -> jax.Array:
        """$2\\pi/T$ (1 / time)."""
        return 2.0 * jnp.pi / self.period

    @property
    def stable(self) -> jax.Array:
        """Whether all multipliers other than those of the flow and the symmetries are inside the
        unit circle. Those within 1e-6 of 1 are counted as neutral (for `"krylov"`, within
        1e-4, about the accuracy of its Ritz values), and for `"krylov"` only the Ritz values
        whose residual `multiplier_errors` is below 1e-3 are counted: the others have not
        converged and say nothing either way."""
        m = self.multipliers
        if self.method == "krylov":
            tol, counted = 1e-4, self.multiplier_errors < 1e-3
        else:  # an array: `~True` would be the integer -2, and every multiplier "stable"
            tol, counted = 1e-6, jnp.ones(m.shape, bool)
        return jnp.all((jnp.abs(m) < 1.0) | (jnp.abs(m - 1.0) < tol) | ~counted)


def _rate(system, y):
    """dy/dt of an autonomous system: a filament's velocity, or a callable module's value."""
    if isinstance(system, ActiveFilament):
        return system.velocity_unchecked(y)
    return system(y)


class _Field(eqx.Module):
    """A general autonomous system `system(y)` as a diffrax vector field (its stage Jacobians
    come from `StageTangentKvaerno5`'s own `jax.jacfwd` fallback)."""

    system: eqx.Module

    def vector_field(self, t, y, args):
        return self.system(y)


def _vector_field(system):
    if type(system) is ActiveFilament:  # its structured Jacobian; a subclass may change dynamics
        return system.vector_field
    if isinstance(system, ActiveFilament):
        return lambda t, y, args: system.velocity_unchecked(y)
    return _Field(system).vector_field


def _controller(rtol, atol, norm=optx.rms_norm):
    """The step-size controller of every solve over a period (`norm`: of the scaled error)."""
    return diffrax.PIDController(rtol=rtol, atol=atol, pcoeff=0.3, icoeff=0.4, norm=norm)


def _solve_period(system, x0, period, solver, controller, saveat, max_steps, **kwargs):
    """`diffeqsolve` of the system from `x0` over `[0, period]`."""
    return diffrax.diffeqsolve(
        diffrax.ODETerm(_vector_field(system)),
        _without_placeholder_jacobian(solver),
        t0=0.0,
        t1=period,
        dt0=None,
        y0=x0,
        saveat=saveat,
        stepsize_controller=controller,
        max_steps=max_steps,
        **kwargs,
    )


def _flow(system, x0, period, rtol, atol, max_steps, solver, fractions=_FRACTIONS):
    """phi_t(x0) at t = f T for the (sorted, static) `fractions` f, stacked:
    `(len(fractions), *x0.shape)`; by default at T/3, T/2 and T."""
    saveat = diffrax.SaveAt(ts=period * jnp.asarray(fractions))
    controller = _controller(rtol, atol)
    sol = _solve_period(
        system, x0, period, solver, controller, saveat, max_steps, adjoint=diffrax.ForwardMode()
    )
    return sol.ys


def _state_norm(error):
    """The step-size controller's norm of a `(state, tangents)` error: the state's alone."""
    return optx.rms_norm(error[0])


def _variational_flow(term, x0, tangents0, period, rtol, atol, max_steps, fractions, forcing=None):
    """The state and the tangents from `(x0, tangents0)` at t = f T for the (sorted, static)
    `fractions` f, by one `VariationalRodas5P` solve (with `forcing`, if given) on the steps of
    a `Rodas5P` solve of the state alone: `(len(fractions), *x0.shape)` and
    `(len(fractions), *tangents0.shape)`."""
    sol = diffrax.diffeqsolve(
        variational_term(term, forcing),
        VariationalRodas5P(term, forcing),
        t0=0.0,
        t1=period,
        dt0=None,
        y0=(x0, tangents0),
        saveat=diffrax.SaveAt(ts=period * jnp.asarray(fractions)),
        stepsize_controller=_controller(rtol, atol, norm=_state_norm),
        max_steps=max_steps,
    )
    return sol.ys


def _flow_tangents(system, x0, period, rtol, atol, max_steps, fractions):
    """phi_t(x0) and its derivative in x0 at t = f T for the (sorted, static) `fractions` f:
    `(len(fractions), *x0.shape)` and `(len(fractions), n, n)` (`n = x0.size`), by one
    `VariationalRodas5P` solve of the flow with its variational equation (the tangents of
    all n directions), its steps those of a `Rodas5P` solve of the state alone."""
    term = diffrax.ODETerm(_vector_field(system))
    eye = jnp.eye(x0.size, dtype=x0.dtype)
    return _variational_flow(term, x0, eye, period, rtol, atol, max_steps, fractions)


def _flow_parameter_tangents(system_of, values, x0, period, rtol, atol, max_steps, fractions):
    """The flow's derivative in the parameters `values` (a list of arrays; the system is
    `system_of(values)`), the start point `x0` held fixed, at t = f T for the (sorted, static)
    `fractions` f: `(len(fractions), n, P)`, `n = x0.size`, `P` the parameters' total size (in
    the order of `jax.flatten_util.ravel_pytree(values)`). One `VariationalRodas5P` solve of
    the flow with the forced variational equation `Y' = J Y + df/dp` from `Y(0) = 0`, on the
    steps of a plain Rodas5P solve of the state."""
    flat, unravel = jax.flatten_util.ravel_pytree(values)
    n = x0.size

    def forcing(z):
        def rate(f):
            return _vector_field(system_of(unravel(f)))(0.0, z, None).reshape(-1)

        return jax.jacfwd(rate)(flat)

    term = diffrax.ODETerm(_vector_field(system_of(values)))
    zeros = jnp.zeros((n, flat.size), x0.dtype)
    return _variational_flow(term, x0, zeros, period, rtol, atol, max_steps, fractions, forcing)[1]


def _record(system, x0, period, rtol, atol, n_record, solver, grid):
    """One solve over `[0, T]` from `x0` whose steps land on the phase grid `grid` (fractions
    of `period`, sorted, the last 1) and are all kept, for `_replay_tangents`.

    Returns `(t0s, t1s, y0s, valid, ends)`: the `n_record` step slots (start time, end time,
    start state; unused slots marked `valid = False`) and, for each grid phase, the slot of the
    step that ends on it. A solve that needs more than `n_record` steps is an error naming
    `max_recorded_steps`."""
    times = period * jnp.asarray(grid)
    controller = diffrax.ClipStepSizeController(_controller(rtol, atol), step_ts=times)
    saveat = diffrax.SaveAt(t0=True, steps=True)
    sol = _solve_period(system, x0, period, solver, controller, saveat, n_record, throw=False)
    ts = eqx.error_if(
        sol.ts,
        sol.result != diffrax.RESULTS.successful,
        "the derivative of limit_cycle records every step of one solve over the period, and "
        "that solve failed or needed more steps than `max_recorded_steps`: raise it (memory: "
        "8 * 3N bytes a step).",
    )
    t1s = ts[1:]
    valid = jnp.isfinite(t1s)
    t0s = jnp.where(valid, ts[:-1], 0.0)
    y0s = jnp.where(valid.reshape((-1,) + (1,) * x0.ndim), sol.ys[:-1], x0[None])
    ends = jnp.argmin(jnp.abs(jnp.where(valid, t1s, jnp.inf)[None, :] - times[:, None]), axis=1)
    return t0s, jnp.where(valid, t1s, 0.0), y0s, valid, ends


def _with_step_tolerances(solver, controller):
    """`solver` with the root-finder tolerances that `diffeqsolve` would take from the step
    size `controller` (diffrax's `use_stepsize_tol` placeholders), for steps taken outside
    `diffeqsolve`."""
    root_finder = getattr(solver, "root_finder", None)
    if root_finder is None:
        return solver
    names = [n for n in ("rtol", "atol", "norm") if getattr(root_finder, n) is use_stepsize_tol]
    return eqx.tree_at(
        lambda s: tuple(getattr(s.root_finder, n) for n in names),
        solver,
        tuple(getattr(controller, n) for n in names),
    )


def _replay_tangents(system_of, values, d_values, record, solver, rtol, atol):
    """The tangents of the flow at the grid phases along a parameter tangent `d_values`
    (the start point held fixed), by replaying the recorded steps `record` (`_record`) with
    the solver's step derivative: `(len(grid), *x.shape)`, linear in `d_values`.

    A `lax.scan` over the steps, each rematerialised (`jax.checkpoint`), so JAX transposes it
    into the discrete adjoint: reverse mode recomputes every step once from its recorded start
    and pulls the cotangent back through it, whatever the number of parameters, storing only
    the record."""
    t0s, t1s, y0s, valid, ends = record
    solver = _with_step_tolerances(_without_placeholder_jacobian(solver), _controller(rtol, atol))

    @jax.checkpoint
    def body(d_y, step_data):
        t0, t1, y0, ok = step_data

        def advance(d_y):
            def step(y, v):
                terms = WrapTerm(diffrax.ODETerm(_vector_field(system_of(v))), 1)
                state = solver.init(terms, t0, t1, y, None)
                return solver.step(terms, t0, t1, y, None, state, False)[0]

            return jax.jvp(step, (y0, values), (d_y, d_values))[1]

        d_next = jax.lax.cond(ok, advance, lambda d: d, d_y)
        return d_next, d_next

    _, d_ys = jax.lax.scan(body, jnp.zeros_like(y0s[0]), (t0s, t1s, y0s, valid))
    return d_ys[ends]


def _generators(system, x, center=None):
    r"""`(m, *x.shape)`: the infinitesimal symmetries at `x` (orbits through `x + eps g` are the
    orbit moved rigidly): the translations of the whole chain, and the rotations about a
    tethered bead 1, the rotation about a clamp's axis, or the rotations of a free filament
    (about `center`, `(3,)`, default the centroid of `x`); none for a general system.

    The translations are symmetries of a tethered or clamped filament too: the pivot is bead
    1, part of the state, whose velocity is held at zero wherever it is (and the clamp's ghost
    bead sits behind bead 1), so a translated state is a state of the same model, and the
    monodromy matrix has three more multipliers 1 (measured on the tethered N = 32 beat: seven
    within 5e-8 of 1). They are not motions the filament makes (its pivot never moves: see
    `_rigid_basis`).

    At a wall (`fluid="wall"`) only the motions that keep it in place are symmetries: the
    translations along it and the rotations about its normal $\hat{z}$ (free), that rotation
    about the pivot (tethered), and the turn about the clamp's axis only when the clamp stands
    along the normal. The others are returned as zero rows (the shapes do not depend on the
    fluid), which the least-squares solves pass over."""
    if not isinstance(system, ActiveFilament):
        return jnp.zeros((0,) + x.shape, x.dtype)
    eye = jnp.eye(3, dtype=x.dtype)
    shifts = jnp.broadcast_to(eye[:, None, :], (3,) + x.shape)
    if system.boundary == "free":
        center = jnp.mean(x, axis=0) if center is None else center
        turns = jnp.cross(eye[:, None, :], (x - center[None, :])[None])
    elif system.boundary == "tethered":
        turns = jnp.cross(eye[:, None, :], (x - x[:1])[None])
    else:
        turns = jnp.cross(system.clamp_direction[None, :], x - x[:1])[None]
    if system.fluid == "wall":
        along = jnp.asarray([1.0, 1.0, 0.0], x.dtype)
        shifts = shifts * along[:, None, None]
        if system.boundary == "clamped":
            turns = turns * _clamp_normal(system).astype(x.dtype)
        else:
            turns = turns * (1.0 - along)[:, None, None]
    return jnp.concatenate([shifts, turns])


def _clamp_normal(system):
    """Whether a clamped filament's clamp stands along the wall's normal (a traced bool)."""
    d = system.clamp_direction
    return jnp.abs(d[0]) + jnp.abs(d[1]) <= 1e-12 * jnp.abs(d[2])


# ----------------------------------------------------------------------------------------------
# Rigid motions: the symmetry group of a filament (relative periodic orbits).


def _exp_coefficients(theta):
    """sin(a)/a, (1 - cos a)/a^2, (a - sin a)/a^3 for a = |theta|, smooth through a = 0."""
    a2 = jnp.sum(theta**2)
    small = a2 < 1e-6
    a2s = jnp.where(small, 1.0, a2)
    a = jnp.sqrt(a2s)
    exact = (jnp.sin(a) / a, (1.0 - jnp.cos(a)) / a2s, (a - jnp.sin(a)) / (a * a2s))
    series = (
        1.0 - a2 / 6.0 + a2**2 / 120.0,
        0.5 - a2 / 24.0 + a2**2 / 720.0,
        1.0 / 6.0 - a2 / 120.0 + a2**2 / 5040.0,
    )
    return tuple(jnp.where(small, s_, e_) for s_, e_ in zip(series, exact, strict=True))


def _exp_rigid(xi):
    """The rigid motion `exp(xi)` of `xi = (theta (3,), v (3,))` in se(3): rotation `R (3, 3)`
    and translation `c (3,)`, so that `x -> R (x - p) + p + c` about a centre `p`."""
    theta, v = xi[:3], xi[3:]
    k = _cross_matrix(theta)
    a, b, c = _exp_coefficients(theta)
    eye = jnp.eye(3, dtype=xi.dtype)
    rotation = eye + a * k + b * (k @ k)
    return rotation, (eye + b * k + c * (k @ k)) @ v


def _act(xi, x, center, s=1.0):
    """`exp(s xi)` applied to every bead of `x` `(N, 3)` about `center` `(3,)`."""
    rotation, shift = _exp_rigid(s * xi)
    rel = x - center[None, :]
    return rel @ rotation.T + (center + shift)[None, :]


def _log_rigid(rotation, shift):
    """`xi = (theta, v)` with `exp(xi) = (rotation, shift)`, angle in [0, pi)."""
    cos = jnp.clip((jnp.trace(rotation) - 1.0) / 2.0, -1.0, 1.0)
    angle = jnp.arccos(cos)
    w = 0.5 * jnp.array(
        [
            rotation[2, 1] - rotation[1, 2],
            rotation[0, 2] - rotation[2, 0],
            rotation[1, 0] - rotation[0, 1],
        ]
    )  # sin(angle) * axis
    sin = jnp.sin(angle)
    tiny = sin < 1e-8
    theta = w * jnp.where(tiny, 1.0, angle / jnp.where(tiny, 1.0, sin))
    k = _cross_matrix(theta)
    _, b, c = _exp_coefficients(theta)
    v_mat = jnp.eye(3) + b * k + c * (k @ k)
    return jnp.concatenate([theta, jnp.linalg.solve(v_mat, shift)])


def _rigid_basis(system):
    """`(6, m)`: the rigid motions that the model allows, as `xi = basis @ eta` (rotation
    first, then translation): all six for a free filament, the rotations about the pivot when
    tethered, the turn about the clamp axis when clamped; at a wall, the rotation about its
    normal and the translations along it (free), that rotation (tethered), the turn about a
    clamp axis along the normal (clamped; `limit_cycle` refuses a tilted clamp)."""
    eye = jnp.eye(6)
    wall = system.fluid == "wall"
    if system.boundary == "free":
        return eye[:, 2:5] if wall else eye
    if system.boundary == "tethered":
        return eye[:, 2:3] if wall else eye[:, :3]
    return jnp.concatenate([system.clamp_direction, jnp.zeros(3)])[:, None]


def _rigid_center(system, x):
    """The fixed point of the rotations: the pivot, or a free filament's centroid."""
    return jnp.mean(x, axis=0) if system.boundary == "free" else x[0]


def _fit_rigid(system, x, end, center):
    """`eta` of the rigid motion that best carries `x` onto `end` (least squares, Kabsch),
    the starting guess of a relative orbit's drift."""
    from ._fitting import _kabsch_rotation

    basis = _rigid_basis(system)
    if system.boundary == "free":
        cx, ce = jnp.mean(x, axis=0), jnp.mean(end, axis=0)
        rotation = _kabsch_rotation(end - ce[None, :], x - cx[None, :])
        shift = ce - center - rotation @ (cx - center)
        return basis.T @ _log_rigid(rotation, shift)  # (at a wall, its allowed part)
    rel_x, rel_e = x - center[None, :], end - center[None, :]
    if system.boundary == "tethered":
        rotation = _kabsch_rotation(rel_e, rel_x)
        return basis.T @ _log_rigid(rotation, jnp.zeros(3))
    d = system.clamp_direction
    u = rel_x - (rel_x @ d)[:, None] * d[None, :]
    w = rel_e - (rel_e @ d)[:, None] * d[None, :]
    angle = jnp.arctan2(jnp.sum(jnp.cross(u, w) @ d), jnp.sum(u * w))
    return (angle / (basis[:3, 0] @ d)) * jnp.ones(1)


def _rigid_linearisation(system, x, eta, center):
    """`g x` for `g = exp(basis eta)`, with its Jacobians `S = d(g x)/dx` `(3N, 3N)` and
    `A = d(g x)/d eta` `(3N, m)`."""
    basis = _rigid_basis(system)

    def act(v, e):
        return _act(basis @ e, v.reshape(x.shape), center).reshape(-1)

    moved = act(x.reshape(-1), eta)
    s_mat, a_mat = jax.jacfwd(act, argnums=(0, 1))(x.reshape(-1), eta)
    return moved.reshape(x.shape), s_mat, a_mat


def _lstsq(a, b, rcond):
    return jnp.linalg.lstsq(a, b, rcond=rcond)[0]


def _damped(t, d_t):
    """Never change the period by more than a quarter per iteration (a full step from a poor
    guess can reach T <= 0, where the flow runs backwards and blows up)."""
    return jnp.minimum(1.0, 0.25 * jnp.abs(t) / (jnp.abs(d_t) + 1e-300))


def _relative_system(system, x, eta, center, end, monodromy):
    """A relative orbit's Newton data at `x`: the residual `phi_T(x) - g x` (with
    `end = phi_T(x)`), the bordered matrix, and the monodromy matrix seen from the moving
    frame `S^T M`."""
    moved, s_mat, a_mat = _rigid_linearisation(system, x, eta, center)
    gens = _generators(system, x, center).reshape(-1, x.size)
    jac = _bordered(system, x, end, monodromy, (s_mat, a_mat, gens))
    return end - moved, jac, s_mat.T @ monodromy


def _report(opts, it, err, t, evals):
    """With `verbose`, one line per Newton pass, printed as the solve runs."""
    if opts.verbose:
        jax.debug.print(
            "limit_cycle ({method}): pass {it}: residual {err:.3e} at period {t:.10g}; "
            "{evals} tangent solves so far",
            method=opts.method,
            it=it + 1,
            err=err,
            t=t,
            evals=evals,
        )


def _bordered(system, x, end, monodromy, rigid=None):
    """The Newton matrix of shooting: rows `M - I | V(end)`, the phase row `V(x)^T | 0` and one
    row `g^T | 0` per symmetry generator g at x (unit norm); with `rigid = (S, A, gens)` (a
    relative orbit, residual phi_T(x) - g x), the rows `M - S | V(end) | -A`, the phase row
    and one row per symmetry generator `gens` `(m, 3N)`.

    The generator rows keep each Newton step off the symmetry directions. Away from the orbit
    these are not null directions of `M - I`: a turn about the pivot maps the residual r to a
    turned residual, so `(M - I) g = g(phi_T(x)) - g(x)` is of the size of r, and a
    least-squares step without the rows takes components of size O(1) along them (a turn by
    about a radian, applied linearly: every bond stretched), measured to blow the tethered
    N = 32 beat up from a residual of 0.13 after one step. At the orbit the same directions
    are singular only to the orbit's tolerance, and the implicit-function rule's
    pseudo-inverse, without the rows, amplified that tolerance into the derivatives of the
    orbit's shape (1.4 % off for the mean thrust of that beat, against central differences of
    converged orbits). The translations of a tethered or clamped chain are null for `M - I`
    everywhere, but only to the solve's tolerance: without rows for them the step along them
    is that error amplified by the least-squares cut-off. Their rows pin bead 1 (the pivot
    stays where the guess has it, and a relative orbit's turns stay about it)."""
    n3 = x.size
    v_end = _rate(system, end).reshape(-1)
    v_ref = _rate(system, x).reshape(-1)
    gens = _generators(system, x).reshape(-1, n3) if rigid is None else rigid[2]
    if isinstance(system, ActiveFilament) and system.boundary != "free":
        # the translations' rows hold the pivot where it is (delta x_1 = 0) rather than the
        # centroid: either removes their null directions, this one keeps the tether point
        pin = jnp.zeros((3,) + x.shape, x.dtype).at[:, 0, :].set(jnp.eye(3, dtype=x.dtype))
        gens = jnp.concatenate([pin.reshape(3, n3), gens[3:]])
    gens = gens / jnp.maximum(jnp.linalg.norm(gens, axis=1, keepdims=True), 1e-300)
    rows = jnp.concatenate([v_ref[None, :], gens])
    if rigid is None:
        top = jnp.concatenate([monodromy - jnp.eye(n3), v_end[:, None]], axis=1)
        bottom = jnp.concatenate([rows, jnp.zeros((rows.shape[0], 1), x.dtype)], axis=1)
        return jnp.concatenate([top, bottom], axis=0)
    s_mat, a_mat, _ = rigid
    m = a_mat.shape[1]
    top = jnp.concatenate([monodromy - s_mat, v_end[:, None], -a_mat], axis=1)
    bottom = jnp.concatenate([rows, jnp.zeros((rows.shape[0], 1 + m), x.dtype)], axis=1)
    return jnp.concatenate([top, bottom], axis=0)


def _first_return(system, x, period, opts):
    """The time in `opts.window` (fractions of `period`) at which the state comes back
    closest to `x` (for a relative orbit: closest to a rigid motion of `x`), from one solve
    saved on a grid of `_SCAN_POINTS` times and refined by a parabola through the smallest
    distance; `period` itself when the smallest distance lies at an end of the window (no
    return inside it)."""
    rtol, atol, max_steps, *_ = opts.numerics
    solver = opts.scan_solver
    lo, hi = opts.window
    fractions = tuple(lo + (hi - lo) * k / (_SCAN_POINTS - 1) for k in range(_SCAN_POINTS))
    states = _flow(
        system, x, hi * period, rtol, atol, max_steps, solver, tuple(f / hi for f in fractions)
    )
    if opts.relative:
        center = _rigid_center(system, x)
        basis = _rigid_basis(system)

        def distance(y):
            return jnp.sum((y - _act(basis @ _fit_rigid(system, x, y, center), x, center)) ** 2)

    else:

        def distance(y):
            return jnp.sum((y - x) ** 2)

    d = jax.vmap(distance)(states)
    k = jnp.clip(jnp.argmin(d), 1, _SCAN_POINTS - 2)
    a, b, c = d[k - 1], d[k], d[k + 1]
    curvature = a - 2.0 * b + c
    shift = jnp.where(curvature > 0, 0.5 * (a - c) / jnp.where(curvature > 0, curvature, 1.0), 0.0)
    best = jnp.asarray(fractions)[k] + jnp.clip(shift, -1.0, 1.0) * (hi - lo) / (_SCAN_POINTS - 1)
    inside = (jnp.argmin(d) > 0) & (jnp.argmin(d) < _SCAN_POINTS - 1)
    return jnp.where(inside, best * period, period)


# ----------------------------------------------------------------------------------------------
# The dense route.


def _newton_dense(system, x0, period0, opts):
    """Newton shooting in a while loop, the monodromy matrix in full at every iterate.

    Every iteration evaluates the flow and the monodromy matrix at the current iterate and stops
    there when the residual is within `tol`; the returned point is the last one evaluated, so
    its monodromy matrix, residual and saved states are exact and no extra solve is spent after
    convergence. With `opts.relative`, the residual is phi_T(x) - g x for a rigid motion
    `g = exp(basis eta)` about `center` that is solved for too (its first guess: the rigid
    motion that best carries x onto phi_T(x)), and the multipliers are those of `S^T M`, the
    monodromy matrix seen from the moving frame.
    Returns `(x, T, eta, saves, multipliers, vectors, errors, residual, iterations,
    evaluations)`, `saves` the states at `opts.fractions` of the period from `x`.
    """
    rtol, atol, max_steps, solver, tol, max_iterations, rcond = opts.numerics
    shape = x0.shape
    n3 = x0.size
    n_saves = len(opts.fractions)
    relative = opts.relative
    center = _rigid_center(system, x0) if relative else None
    n_rigid = _rigid_basis(system).shape[1] if relative else 0

    def linearise(x, t):
        if opts.variational:
            return _flow_tangents(system, x, t, rtol, atol, max_steps, opts.fractions)

        def all_saves(v):
            y = v.reshape(shape)
            saves = _flow(system, y, t, rtol, atol, max_steps, solver, opts.fractions)
            return saves.reshape(n_saves, n3), saves

        # the derivatives of every saved state (the last, at T, is the monodromy matrix)
        sens, saves = jax.jacfwd(all_saves, has_aux=True)(x.reshape(-1))
        return saves, sens

    def residual_and_matrix(x, t, eta, end, m):
        if not relative:
            return end - x, _bordered(system, x, end, m), m
        return _relative_system(system, x, eta, center, end, m)

    def body(carry):
        x, t, eta, *_, err_prev, it, stalls = carry
        saves, sens = linearise(x, t)
        end, m = saves[-1], sens[-1]
        if relative:
            eta = jnp.where(it == 0, _fit_rigid(system, x, end, center), eta)
        r, jac, _ = residual_and_matrix(x, t, eta, end, m)
        err = jnp.max(jnp.abs(r))
        rhs = -jnp.concatenate([r.reshape(-1), jnp.zeros(jac.shape[0] - n3)])
        step = _lstsq(jac, rhs, rcond)
        alpha = _damped(t, step[n3])
        x_next = x + alpha * step[:n3].reshape(shape)
        eta_next = eta + alpha * step[n3 + 1 :]
        _report(opts, it, err, t, it + 1)
        stalls = jnp.where(err >= _STALL_RATIO * err_prev, stalls + 1, 0)
        return (x_next, t + alpha * step[n3], eta_next, x, t, eta, saves, sens, err, it + 1, stalls)

    def cond(carry):
        *_, err, it, stalls = carry
        return (err > tol) & (it < max_iterations) & (stalls < _STALL_PASSES)

    saves0 = jnp.zeros((n_saves,) + shape, x0.dtype)
    eta0 = jnp.zeros(n_rigid, x0.dtype)
    init = (
        x0,
        period0,
        eta0,
        x0,
        period0,
        eta0,
        saves0,
        jnp.zeros((n_saves, n3, n3)),
        jnp.asarray(jnp.inf),
        0,
        0,
    )
    *_, x, t, eta, saves, sens, err, it, _ = jax.lax.while_loop(cond, body, init)
    sens = jax.lax.stop_gradient(sens)
    m = sens[-1]
    if relative:
        m = residual_and_matrix(x, t, jax.lax.stop_gradient(eta), saves[-1], m)[2]
    mu, w = jnp.linalg.eig(m)
    order = jnp.argsort(-jnp.abs(mu))
    mu, w = mu[order], w[:, order]
    errors = jnp.linalg.norm(m.astype(w.dtype) @ w - w * mu[None, :], axis=0)
    vectors = w.T.reshape((n3,) + shape)
    return x, t, eta, saves, mu, vectors, errors, err, it, it, sens


# ----------------------------------------------------------------------------------------------
# The Newton-Picard (block Krylov) route.


def _orthonormal_columns(a, cutoff):
    """An orthonormal basis of the columns of `a` `(n, k)`, as `(n, k)` with zero columns for
    the directions that `a` lacks (singular values below `cutoff` times the largest)."""
    u, s, _ = jnp.linalg.svd(a, full_matrices=False)
    keep = s > cutoff * jnp.maximum(s[0], 1e-300)
    return u * keep[None, :]


def _project_out(basis, z):
    """`z` `(n, b)` without its components along the orthonormal (or zero) columns of `basis`,
    twice (classical Gram-Schmidt with reorthogonalisation)."""
    for _ in range(2):
        z = z - basis @ (basis.T @ z)
    return z


class _Model(eqx.Module):
    """A Krylov space `q` `(n, K)` of the monodromy matrix (orthonormal columns, zero where
    unused) with its image `mq`, and the phase directions `b` `(n, m + 1)` (flow and symmetries,
    orthonormal or zero) with their exact images `mb`."""

    b: jax.Array
    mb: jax.Array
    q: jax.Array
    mq: jax.Array
    blocks: jax.Array


def _krylov_model(system, x, t, end, r, opts):
    """Grow a block Krylov space of M at `x` from the residual `r`, one solve per block.

    The flow direction and the symmetry generators are invariant directions with exact images
    (M V(x) = V(phi_T(x)), M g(x) = g(phi_T(x)): the flow commutes with itself and with the
    symmetries), so they cost nothing; the residual and random directions orthogonal to them
    start the space. Stops when M maps the last block back into the space up to `picard_tol`
    (a nearly invariant space: the Picard step then carries the rest) or at `krylov_dim`
    vectors. This is a heuristic, not a bound: a multiplier above `picard_tol` whose
    eigenvector the start block barely touches can be left out.
    """
    rtol, atol, max_steps, solver, *_ = opts.numerics
    block, n_blocks, picard_tol = opts.block, opts.n_blocks, opts.picard_tol
    shape = x.shape
    n = x.size
    # flow and symmetry directions: orthonormalised, with the images of the same combinations
    # (the rotations of a free filament about one fixed point, so that the images are exact)
    center = jnp.mean(x, axis=0)
    dirs = jnp.concatenate([_rate(system, x)[None], _generators(system, x, center)])
    dirs_end = jnp.concatenate([_rate(system, end)[None], _generators(system, end, center)])
    a = dirs.reshape(len(dirs), n).T
    u, s, vt = jnp.linalg.svd(a, full_matrices=False)
    keep = s > 1e-8 * jnp.maximum(s[0], 1e-300)
    coef = vt.T * (keep / jnp.where(keep, s, 1.0))[None, :]  # a @ coef = u * keep
    b = u * keep[None, :]
    mb = dirs_end.reshape(len(dirs), n).T @ coef

    def images(q_block):
        def flow_end(v):
            end = _flow(system, v.reshape(shape), t, rtol, atol, max_steps, solver, (1.0,))
            return end[-1].reshape(-1)

        return jax.vmap(lambda dq: jax.jvp(flow_end, (x.reshape(-1),), (dq,))[1], 1, 1)(q_block)

    key = jax.random.key(0)
    start = jnp.concatenate(
        [r.reshape(-1, 1), jax.random.normal(key, (n, block - 1), x.dtype)], axis=1
    )
    q0 = _orthonormal_columns(_project_out(b, start), 1e-10)
    k_max = block * n_blocks
    q = jnp.zeros((n, k_max), x.dtype)
    mq = jnp.zeros((n, k_max), x.dtype)

    def body(carry):
        q, mq, q_next, j, _ = carry
        mq_next = images(q_next)
        q = jax.lax.dynamic_update_slice(q, q_next, (0, j * block))
        mq = jax.lax.dynamic_update_slice(mq, mq_next, (0, j * block))
        new = _project_out(jnp.concatenate([b, q], axis=1), mq_next)
        leak = jnp.linalg.norm(new, ord=2)
        return q, mq, _orthonormal_columns(new, 1e-10), j + 1, leak

    def cond(carry):
        *_, j, leak = carry
        return (j < n_blocks) & (leak > picard_tol)

    q, mq, _, blocks, _ = jax.lax.while_loop(cond, body, (q, mq, q0, 0, jnp.asarray(jnp.inf)))
    return _Model(b=b, mb=mb, q=q, mq=mq, blocks=blocks)


def _picard_step(model, v_end, r, rcond):
    """The Newton-Picard correction (dx, dT): Newton on the Krylov space, with the phase
    conditions (dx orthogonal to the flow and symmetry directions), and the fixed-point step on
    the rest, where M is taken as 0."""
    qa = jnp.concatenate([model.b, model.q], axis=1)
    v = v_end.reshape(-1)
    rr = r.reshape(-1)
    lhs = jnp.concatenate([qa.T @ (model.mq - model.q), (qa.T @ v)[:, None]], axis=1)
    sol = _lstsq(lhs, -(qa.T @ rr), rcond)
    y, d_t = sol[:-1], sol[-1]
    w = _project_out(qa, (rr + model.mq @ y + v * d_t)[:, None])[:, 0]
    return (model.q @ y + w).reshape(r.shape), d_t


def _ritz(model, shape, k):
    """The leading `k` Ritz values of M on the space, their vectors and residuals."""
    qa = jnp.concatenate([model.b, model.q], axis=1)
    mqa = jnp.concatenate([model.mb, model.mq], axis=1)
    h = qa.T @ mqa
    mu, z = jnp.linalg.eig(h)
    w = qa.astype(z.dtype) @ z
    norm = jnp.linalg.norm(w, axis=0)
    used = norm > 0.5  # eigenvectors of h on the unused (zero) columns are not Ritz vectors
    mu = jnp.where(used, mu, 0.0)
    order = jnp.argsort(-jnp.abs(mu))[:k]
    mu, z, w, norm, used = mu[order], z[:, order], w[:, order], norm[order], used[order]
    scale = jnp.where(used, norm, 1.0)[None, :]
    errors = jnp.linalg.norm(mqa.astype(z.dtype) @ z - w * mu[None, :], axis=0) / scale[0]
    errors = jnp.where(used, errors, jnp.inf)
    return mu, (w / scale).T.reshape((k,) + shape), errors


def _newton_krylov(system, x0, period0, opts):
    """Newton-Picard shooting in a while loop; the Krylov space is rebuilt when a step reduces
    the residual by less than `reuse_rate` (and at the first iterate). Once the residual is
    within `tol`, one last pass builds the space at that point for the multipliers (unless
    `n_multipliers` is 0) and takes no step: the returned point is the one evaluated."""
    rtol, atol, max_steps, solver, tol, max_iterations, rcond = opts.numerics
    shape = x0.shape
    want_multipliers = opts.n_multipliers > 0

    def body(carry):
        x, t, _, _, model, err_prev, _, it, evals, _, stalls = carry
        saves = _flow(system, x, t, rtol, atol, max_steps, solver, opts.fractions)
        end = saves[-1]
        r = end - x
        err = jnp.max(jnp.abs(r))
        done = err <= tol
        rebuild = (it == 0) | (err > opts.reuse_rate * err_prev)
        rebuild = jnp.where(done, want_multipliers, rebuild)
        model = jax.lax.cond(
            rebuild, lambda: _krylov_model(system, x, t, end, r, opts), lambda: model
        )
        evals = evals + jnp.where(rebuild, model.blocks, 0)
        dx, d_t = _picard_step(model, _rate(system, end), r, rcond)
        alpha = jnp.where(done, 0.0, _damped(t, d_t))
        _report(opts, it, err, t, evals)
        stalls = jnp.where(err >= _STALL_RATIO * err_prev, stalls + 1, 0)
        return (
            x + alpha * dx, t + alpha * d_t, x, t, model, err, saves, it + 1, evals, done, stalls
        )  # fmt: skip

    def cond(carry):
        *_, it, _, done, stalls = carry
        return ~done & (it < max_iterations) & (stalls < _STALL_PASSES)

    n = x0.size
    m = _generators(system, x0).shape[0] + 1
    k = opts.block * opts.n_blocks
    model0 = _Model(
        b=jnp.zeros((n, m)),
        mb=jnp.zeros((n, m)),
        q=jnp.zeros((n, k)),
        mq=jnp.zeros((n, k)),
        blocks=jnp.asarray(0),
    )
    saves0 = jnp.zeros((len(opts.fractions),) + shape, x0.dtype)
    init = (
        x0,
        period0,
        x0,
        period0,
        model0,
        jnp.asarray(jnp.inf),
        saves0,
        0,
        jnp.asarray(0),
        jnp.asarray(False),
        0,
    )
    _, _, x, t, model, err, saves, it, evals, done, _ = jax.lax.while_loop(cond, body, init)
    if not want_multipliers:
        empty = jnp.zeros((0,), jnp.complex128)
        vectors = jnp.zeros((0,) + shape, jnp.complex128)
        return x, t, jnp.zeros(0, x.dtype), saves, empty, vectors, empty.real, err, it, evals, None
    mu, vectors, errors = _ritz(jax.lax.stop_gradient(model), shape, opts.n_multipliers)
    # (not converged: the multipliers are those of the last space built)
    return x, t, jnp.zeros(0, x.dtype), saves, mu, vectors, errors, err, it, evals, None


# ----------------------------------------------------------------------------------------------
# The public function.


class _Options(eqx.Module):
    numerics: tuple = eqx.field(static=True)
    method: str = eqx.field(static=True)
    block: int = eqx.field(static=True)
    n_blocks: int = eqx.field(static=True)
    picard_tol: float = eqx.field(static=True)
    reuse_rate: float = eqx.field(static=True)
    n_multipliers: int = eqx.field(static=True)
    verbose: bool = eqx.field(static=True)
    relative: bool = eqx.field(static=True)
    window: tuple | None = eqx.field(static=True)
    # the saved phases (`_save_fractions`): all of them, and the positions of the phase grid
    # k / n_phases and of `_FRACTIONS` among them
    fractions: tuple = eqx.field(static=True)
    grid_index: tuple = eqx.field(static=True)
    check_index: tuple = eqx.field(static=True)
    recorded_steps: int = eqx.field(static=True)
    scan_solver: diffrax.AbstractSolver = eqx.field(static=True)
    # the dense route's Newton passes: the flow with its variational equation by
    # `VariationalRodas5P` (True), or forward mode through `solver` (False)
    variational: bool = eqx.field(static=True, default=False)
    # the parameter derivative: "variational" (the forced variational equation), "replay"
    # (the recorded solve), or "auto" (variational when `variational` and the differentiated
    # parameters have at most 3N entries)
    derivative: str = eqx.field(static=True, default="auto")


def limit_cycle(
    filament: ActiveFilament | eqx.Module,
    positions_guess: Positions,
    period_guess: float,
    *,
    method: str = "auto",
    tol: float = 1e-6,
    max_iterations: int = 12,
    rtol: float = 1e-9,
    atol: float = 1e-11,
    max_steps: int = 1_000_000,
    max_recorded_steps: int = 65_536,
    solver: diffrax.AbstractSolver | None = None,
    derivative: str = "auto",
    rcond: float = 1e-9,
    krylov_dim: int = 48,
    krylov_block: int = 8,
    picard_tol: float = 0.05,
    reuse_rate: float = 0.1,
    n_multipliers: int = 12,
    n_phases: int = 256,
    relative: bool = False,
    period_window: tuple[float, float] | None = (0.8, 1.2),
    throw: bool = True,
    verbose: bool = False,
) -> LimitCycle:
    r"""Find a periodic orbit (a beat, a rotation) near a guess, by Newton shooting.

    Start from a state on or near the attractor (e.g. the last frame of a `jaxfil.simulate`
    run that has settled into a beat) and a period estimate (e.g. from
    `jaxfil.classify_run(...).period` or `jaxfil.dominant_frequency`). See the module docstring
    of `jaxfil._limit_cycle` for the two routes and their costs.

    Differentiable: `jax.grad`/`jax.jvp` of any function of `cycle.positions`,
    `cycle.period` and `cycle.orbit` (so of `jaxfil.cycle_observables`) with respect to the
    filament's parameters (scalar or profile `stresslet`, rigidities, ...) use the implicit
    function theorem at the orbit (see the module docstring), e.g. the derivative of the beat
    period or of the mean thrust with respect to an activity profile. The derivative costs one
    more solve over the period (`derivative`), plus, for `"krylov"`, one solve with $3N$
    tangents; the guess carries no derivative.

    **Arguments:**

    - `filament`: the model; or any autonomous system given as an `eqx.Module` whose call
      `system(y)` returns $\dot y$ with the shape of `y` (its float array fields are the
      parameters that derivatives are taken with respect to).
    - `positions_guess`: `(N, 3)` a state near the orbit (length); for a general system, any
      `y` of the shape it takes.
    - `period_guess`: the period estimate (time), > 0.
    - `method`: `"dense"` (the full monodromy matrix, $3N$ tangents per Newton iteration, all
      multipliers), `"krylov"` (Newton-Picard on a block Krylov space, the leading
      multipliers), or `"auto"`: `"dense"` up to $3N = 192$ ($N = 64$), where the batched
      tangents cost little more than one, `"krylov"` above.
    - `tol`: convergence when $\max|\varphi_T(\mathbf{x}) - \mathbf{x}| \le$ `tol` (length), > 0.
    - `max_iterations`: Newton iterations, >= 1.
    - `rtol`, `atol`: tolerances of each solve over a period (tighter than `tol`).
    - `max_steps`: step limit of each solve.
    - `max_recorded_steps`: derivatives only: the step limit of the one solve over the period
      whose steps the derivative records and replays (memory `8 * 3N` bytes a step).
    - `solver`: by default (`None`, or a `jaxfil.Rodas5P()`), the dense route's Newton passes
      solve the flow together with its variational equation by
      `jaxfil._rosenbrock.VariationalRodas5P` (the state on Rodas5P's steps, the monodromy
      matrix from the variational equation, accurate to the solve's tolerance), the
      first-return scan is a `Rodas5P` solve, and the solves that carry tangents by forward
      mode (the Krylov route's, and the one solve that the derivative records and replays)
      use `jaxfil.default_solver()` (diffrax's `Kvaerno5` with an exact, batched tangent rule
      for its steps; a given `Rodas5P` there). Any other solver is used for every solve, the
      dense route's monodromy matrix then by forward mode through it (the exact derivative of
      its discrete flow, at about five times the cost on the tethered N = 32 beat: 130 s
      against 26 s).
    - `derivative`: how the parameter derivatives carry the flow's response to the parameters
      (see the module docstring): `"variational"` (one `VariationalRodas5P` solve with a
      tangent per differentiated parameter entry; `solver` None or a `Rodas5P`), `"replay"`
      (one recorded solve and one pass along it, backwards in reverse mode, whatever the
      number of parameters), or `"auto"`: `"variational"` where the solver allows it and the
      differentiated parameters have at most $3N$ entries, else `"replay"`.
    - `rcond`: relative cut-off of the least-squares solves (singular values below
      `rcond` times the largest are the symmetry directions).
    - `krylov_dim`, `krylov_block`: `"krylov"` only: the largest Krylov space, grown by blocks
      of `krylov_block` tangents per solve (`krylov_dim` is rounded up to a whole number of
      blocks), each >= 1.
    - `picard_tol`: `"krylov"` only, in (0, 1): the space stops growing when the monodromy
      matrix maps it into itself up to this (the directions left to the Picard step contract
      at least this fast per period).
    - `reuse_rate`: `"krylov"` only, in (0, 1): the Krylov space of an earlier iterate is kept
      while each Newton step reduces the residual at least by this factor.
    - `n_multipliers`: `"krylov"` only: how many leading Ritz values to return, >= 0. They
      come from a Krylov space built at the returned point (one more round of tangent solves);
      0 skips it and returns none.
    - `n_phases`: the size $K$ of the phase grid of `LimitCycle.orbit`, >= 2 (saved by
      interpolation from the solves Newton makes anyway). The time averages of
      `jaxfil.cycle_observables` are means over it, exact for the harmonics below $K$ only:
      the beat's higher harmonics alias into them, by an amount that depends on where on the
      orbit `positions` lies, and so into their derivatives (the base point moves along the
      orbit with the parameters). Measured on the tethered N = 32 beat at A_s = 200, the mean
      thrust over K = 32, 64, 128, 256, 512 phases: 1.7 %, 0.12 %, 0.018 %, 3e-6, 7e-9 off
      its converged value, and varying by as much with the grid's offset. With K = 64 its
      derivative in a rigidity mode came out with the wrong sign against central
      differences.
    - `relative`: look for a relative periodic orbit, periodic only up to a rigid motion that
      the model allows, $\varphi_T(\mathbf{x}) = g\,\mathbf{x}$ (a free filament swimming or
      circling while it beats; a tethered beat whose plane turns about the pivot; a clamped
      one turning about the clamp axis): the rigid motion per period $g$ is solved for with
      the orbit (`LimitCycle.rigid_motion`). `"dense"` only (the default up to $N = 64$).
    - `period_window`: `(lo, hi)` with 0 < lo < 1 < hi: before Newton, one solve over
      `hi * period_guess` (no tangents) finds the time in `[lo, hi] * period_guess` at which the
      state comes back closest to itself (to a rigid motion of itself when `relative`), and
      Newton starts from it, so that a guess a few per cent off costs about one solve rather
      than Newton iterations from a large residual. Kept at `period_guess` when the closest
      return lies at an end of the window. `None` skips it.
    - `throw`: raise `RuntimeError` (outside `jit`) when `status` is not 0; otherwise return
      the result with its `status`.
    - `verbose`: print one line per Newton pass as it runs (residual, period, tangent solves):
      at the paper's size a pass takes minutes.

    **Returns:** a `LimitCycle`.

    **Raises:** `RuntimeError` (outside `jit`, with `throw=True`) when Newton does not reach
    `tol` within `max_iterations` (naming the residual reached) or stops early because the
    residual stopped falling (three passes in a row above 0.9 of the one before: no periodic
    orbit near the guess, e.g. a quasi-periodic state), when the point found is
    stationary (with `relative`: a relative equilibrium, a shape that only moves rigidly), or
    when the period found is a multiple of the orbit's; a failed solve raises from diffrax.
    """
    if isinstance(filament, ActiveFilament):
        filament.check_positions(positions_guess, "positions_guess")
    elif not callable(filament):
        raise ValueError(
            "`filament` must be an ActiveFilament or a callable eqx.Module `system(y) -> dy/dt`."
        )
    if method not in METHODS:
        raise ValueError(f"`method` must be one of {METHODS}; got {method!r}.")
    if derivative not in DERIVATIVES:
        raise ValueError(f"`derivative` must be one of {DERIVATIVES}; got {derivative!r}.")
    if derivative == "variational" and not (solver is None or isinstance(solver, Rodas5P)):
        raise ValueError(
            '`derivative="variational"` solves the variational equation by Rosenbrock steps: '
            f"it needs `solver` None or a jaxfil.Rodas5P(); got {type(solver).__name__}. Use "
            '`derivative="replay"` (or "auto") with this solver.'
        )
    check_positive("period_guess", period_guess)
    check_positive("tol", tol)
    check_positive("rtol", rtol)
    check_positive("atol", atol)
    check_positive("rcond", rcond)
    for name, value in (
        ("max_iterations", max_iterations),
        ("krylov_dim", krylov_dim),
        ("krylov_block", krylov_block),
        ("max_steps", max_steps),
        ("max_recorded_steps", max_recorded_steps),
    ):
        if isinstance(value, bool) or int(value) != value or value < 1:
            raise ValueError(f"`{name}` must be an integer >= 1; got {value!r}.")
    if isinstance(n_phases, bool) or int(n_phases) != n_phases or n_phases < 2:
        raise ValueError(f"`n_phases` must be an integer >= 2; got {n_phases!r}.")
    if isinstance(n_multipliers, bool) or int(n_multipliers) != n_multipliers or n_multipliers < 0:
        raise ValueError(f"`n_multipliers` must be an integer >= 0; got {n_multipliers!r}.")
    if period_window is not None:
        lo, hi = (float(w) for w in period_window)
        if not 0.0 < lo < 1.0 < hi:
            raise ValueError(
                f"`period_window` must be (lo, hi) with 0 < lo < 1 < hi, or None; got "
                f"{period_window!r}."
            )
    for name, value in (("picard_tol", picard_tol), ("reuse_rate", reuse_rate)):
        if not 0.0 < float(value) < 1.0:
            raise ValueError(f"`{name}` must be in (0, 1); got {value!r}.")
    x_guess = jnp.asarray(positions_guess, jnp.float64)
    if method == "auto":
        method = "dense" if x_guess.size <= 192 or relative else "krylov"
    if relative and not isinstance(filament, ActiveFilament):
        raise ValueError("`relative=True` needs an ActiveFilament (its rigid motions).")
    if relative and method != "dense":
        raise ValueError(
            '`relative=True` is solved by `method="dense"` only (the Newton-Picard route '
            "takes no rigid-motion unknowns)."
        )
    if (
        relative
        and filament.boundary == "clamped"
        and filament.fluid == "wall"
        and is_concrete(filament.clamp_direction)
        and not bool(_clamp_normal(filament))
    ):
        raise ValueError(
            "`relative=True`: a clamped filament at the wall has a rigid motion (the turn "
            "about its clamp axis) only when `clamp_direction` is the wall's normal (0, 0, 1); "
            f"got {tuple(np.asarray(filament.clamp_direction).tolist())}: look for a periodic "
            "orbit (`relative=False`)."
        )
    # the space never outgrows the state: blocks of at most `x.size` vectors, at most `x.size`
    block = min(int(krylov_block), x_guess.size)
    n_blocks = max(1, min(-(-int(krylov_dim) // block), x_guess.size // block))
    n_mult = min(int(n_multipliers), block * n_blocks)
    # the first-return scan carries no tangents: by default the linearly implicit solver
    scan_solver = Rodas5P() if solver is None else solver
    variational = solver is None or isinstance(solver, Rodas5P)
    solver = default_solver() if solver is None else solver
    saved = _save_fractions(int(n_phases))
    opts = _Options(
        numerics=(rtol, atol, int(max_steps), solver, tol, int(max_iterations), rcond),
        method=method,
        block=block,
        n_blocks=n_blocks,
        picard_tol=float(picard_tol),
        reuse_rate=float(reuse_rate),
        n_multipliers=n_mult,
        verbose=bool(verbose),
        relative=bool(relative),
        window=None if period_window is None else tuple(float(w) for w in period_window),
        **dict(zip(("fractions", "grid_index", "check_index"), saved, strict=True)),
        recorded_steps=int(max_recorded_steps),
        scan_solver=scan_solver,
        variational=variational,
        derivative=derivative,
    )
    t_guess = jnp.asarray(period_guess, jnp.float64)
    cycle = _limit_cycle(filament, x_guess, t_guess, opts)
    if throw and is_concrete((cycle.status, cycle.positions)):
        status = int(cycle.status)
        period = float(cycle.period)
        if status == NOT_CONVERGED and int(cycle.iterations) < max_iterations:
            raise RuntimeError(
                f"limit_cycle stopped: the residual ({float(cycle.residual):.3g} > tol = "
                f"{tol:g}) did not fall below {_STALL_RATIO:g} of the one before over "
                f"{_STALL_PASSES} Newton passes in a row ({int(cycle.iterations)} passes, "
                f"period estimate {period:.6g}). There is probably no periodic orbit near the "
                "guess: check that the run returns to itself after a period (a quasi-periodic "
                "or chaotic state comes back only approximately, at long lags), or start from a "
                "state closer to the orbit with a better period guess."
            )
        if status == NOT_CONVERGED:
            raise RuntimeError(
                f"limit_cycle did not converge: residual {float(cycle.residual):.3g} > tol = "
                f"{tol:g} after {int(cycle.iterations)} Newton iterations (period estimate "
                f"{period:.6g}); start from a state closer to the orbit, or give a better "
                "period guess."
            )
        if status == STATIONARY and relative:
            raise RuntimeError(
                "limit_cycle found no relative periodic orbit: the state does not change shape "
                f"in the frame that moves with the rigid motion found (by less than 100 tol = "
                f"{100 * tol:g} over the period {period:.6g}): a relative equilibrium, a "
                "rigidly translating or turning state (check the run's classification)."
            )
        if status == STATIONARY:
            raise RuntimeError(
                "limit_cycle found no periodic orbit: the state is stationary (it moves less "
                f"than 100 tol = {100 * tol:g} over the period {period:.6g}); a periodic orbit "
                "needs a moving state (check the run's classification)."
            )
        if status == MULTIPLE:
            raise RuntimeError(
                f"limit_cycle converged on a period {period:.6g} that is a multiple of the "
                "orbit's: the state returns to itself at a half or a third of it; start again "
                "from the shorter period guess."
            )
    return cycle


def _status(system, x, t, ends, err, tol, relative=None):
    """0 converged, 1 not converged, 2 stationary, 3 a multiple of the period. For a relative
    orbit, `relative = (xi, center, orbit)`, the states are seen from the frame that moves with
    the rigid motion `exp(s xi)`, s = t / T: a relative equilibrium (a rigidly translating or
    turning shape) is stationary there."""
    if relative is None:
        excursion = jnp.maximum(
            jnp.max(jnp.abs(ends - x[None])), t * jnp.max(jnp.abs(_rate(system, x)))
        )
        returns = jnp.max(jnp.abs(ends[:-1] - x[None]), axis=tuple(range(1, x.ndim + 1)))
    else:
        xi, center, orbit = relative
        n_phases = orbit.shape[0]

        def back(y, s):
            return _act(xi, y, center, -s)

        phases = jnp.arange(n_phases, dtype=x.dtype) / n_phases
        comoving = jax.vmap(back)(orbit, phases)
        excursion = jnp.max(jnp.abs(comoving - x[None]))
        checks = jnp.asarray(_FRACTIONS[:-1], dtype=x.dtype)
        seen = jax.vmap(back)(ends[:-1], checks)
        returns = jnp.max(jnp.abs(seen - x[None]), axis=(1, 2))
    multiple = jnp.any(returns <= jnp.maximum(100.0 * tol, 1e-3 * excursion))
    return jnp.where(
        err > tol,
        NOT_CONVERGED,
        jnp.where(excursion <= 100.0 * tol, STATIONARY, jnp.where(multiple, MULTIPLE, CONVERGED)),
    )


@eqx.filter_jit
def _limit_cycle(filament, x_guess, t_guess, opts):
    leaves, treedef = jax.tree_util.tree_flatten(filament)
    is_param = [eqx.is_inexact_array(leaf) for leaf in leaves]
    params = tuple(leaf for leaf, keep in zip(leaves, is_param, strict=True) if keep)
    newton = _newton_dense if opts.method == "dense" else _newton_krylov

    def rebuild(params):
        it = iter(params)
        return jax.tree_util.tree_unflatten(
            treedef,
            [next(it) if keep else leaf for leaf, keep in zip(leaves, is_param, strict=True)],
        )

    def split(x, saves):
        """The orbit on the phase grid, starting at `x`, and the states at `_FRACTIONS`."""
        grid = saves[jnp.asarray(opts.grid_index[:-1], dtype=int)]
        orbit = jnp.concatenate([x[None], grid])
        return orbit, saves[jnp.asarray(opts.check_index, dtype=int)]

    def run(params, x_guess, t_guess):
        system = rebuild(params)
        if opts.window is not None:
            t_guess = _first_return(system, x_guess, t_guess, opts)
        x, t, eta, saves, *rest, sens = newton(system, x_guess, t_guess, opts)
        # the dense route's derivatives of the saved states at the returned point, which the
        # implicit-function rule reuses (an empty placeholder for the Krylov route)
        sens = jnp.zeros((0,), x.dtype) if sens is None else sens
        return (x, t, eta, *split(x, saves), *rest, sens)

    # one argument per parameter leaf, with symbolic zeros: the implicit-function derivative
    # carries forward-mode tangents only for the parameters that are being differentiated
    @jax.custom_jvp
    def solve(params, x_guess, t_guess):
        return run(params, x_guess, t_guess)

    @functools.partial(solve.defjvp, symbolic_zeros=True)
    def solve_jvp(primals, tangents):
        params, x_guess, t_guess = primals
        d_params = tangents[0]  # the guess does not move the orbit
        out = run(params, x_guess, t_guess)
        x, t, eta, orbit = out[:4]
        sens = out[-1]
        rtol, atol, max_steps, solver, *_, rcond = opts.numerics
        shape = x.shape
        n3 = x.size
        n_phases = orbit.shape[0]

        def zero_tangent(o):
            if jnp.issubdtype(o.dtype, jnp.inexact):
                return jnp.zeros_like(o)
            return np.zeros(o.shape, dtype=jax.dtypes.float0)

        zeros = tuple(zero_tangent(o) for o in out)
        active = [i for i, d in enumerate(d_params) if not isinstance(d, SymbolicZero)]
        if not active:
            return out, zeros
        values = [params[i] for i in active]
        d_values = [d_params[i] for i in active]
        grid = tuple(k / n_phases for k in range(1, n_phases + 1))
        system = rebuild(params)

        def system_of(v):
            full = list(params)
            for i, leaf in zip(active, v, strict=True):
                full[i] = leaf
            return rebuild(full)

        # the flow's derivatives with respect to the start point at every phase of the grid
        # (the last phase, T, gives the monodromy matrix)
        if opts.method == "dense":  # Newton's last pass evaluated them at x
            jac_x = sens[jnp.asarray(opts.grid_index, dtype=int)]
        else:  # by forward mode through one solve (3N tangents, no parameter tangents)

            def flow_of(z):
                saves = _flow(system, z.reshape(shape), t, rtol, atol, max_steps, solver, grid)
                return saves.reshape(n_phases, n3)

            jac_x = jax.lax.stop_gradient(jax.jacfwd(flow_of)(x.reshape(-1)))  # (K, 3N, 3N)
        m = jac_x[-1]
        if opts.relative:  # at the orbit phi_T(x) = g x (to tol), so V(g x) stands for V(end)
            center = _rigid_center(system, x_guess)
            moved = _act(_rigid_basis(system) @ eta, x, center)
            jac = _relative_system(system, x, eta, center, moved, m)[1]
        else:  # at the orbit phi_T(x) = x (to tol)
            jac = _bordered(system, x, x, m)
        # -J^+ restricted to the rows of the flow residual, where the parameters enter
        unit = jnp.eye(jac.shape[0], n3, dtype=x.dtype)
        inverse = jax.lax.stop_gradient(-_lstsq(jac, unit, rcond))
        # the flow's derivative along the parameter tangent at every grid phase: linear in
        # the tangent, and transposed by JAX for reverse mode
        n_params = sum(np.size(v) for v in values)
        if opts.derivative == "variational" or (
            opts.derivative == "auto" and opts.variational and n_params <= n3
        ):
            # as a matrix, by the forced variational equation (one solve, P tangents)
            sens_p = jax.lax.stop_gradient(
                _flow_parameter_tangents(system_of, values, x, t, rtol, atol, max_steps, grid)
            )
            d_flow = sens_p @ jax.flatten_util.ravel_pytree(d_values)[0]
        else:
            # by replaying the recorded steps of one more solve (one backward pass through
            # them in reverse mode, whatever the number of parameters)
            record = jax.lax.stop_gradient(
                _record(system, x, t, rtol, atol, opts.recorded_steps, solver, grid)
            )
            d_flow = _replay_tangents(system_of, values, d_values, record, solver, rtol, atol)
            d_flow = d_flow.reshape(n_phases, n3)
        # d(x, T, eta) = -J^+ (d phi_T / dp dp; 0)
        d = inverse @ d_flow[-1]
        d_x, d_t = d[:n3], d[n3]
        # the orbit's phase k at t_k = (k / K) T moves with x, with p and, through t_k, with T
        rates = jax.vmap(lambda y: _rate(system, y))(orbit[1:]).reshape(n_phases - 1, n3)
        rates = jax.lax.stop_gradient(rates)
        phases = jnp.arange(1, n_phases, dtype=x.dtype) / n_phases
        d_orbit = jac_x[:-1] @ d_x + d_flow[:-1] + phases[:, None] * rates * d_t
        d_orbit = jnp.concatenate([d_x[None], d_orbit]).reshape(orbit.shape)
        return out, (d_x.reshape(shape), d_t, d[n3 + 1 :], d_orbit, *zeros[4:])

    x, t, eta, orbit, ends, mu, vectors, errors, err, it, evals, _ = solve(params, x_guess, t_guess)
    tol = opts.numerics[4]
    if opts.relative:
        center = _rigid_center(filament, x_guess)
        xi = _rigid_basis(filament) @ eta
    else:
        center, xi = jnp.zeros(3, x.dtype), jnp.zeros(6, x.dtype)
    status = _status(
        filament,
        jax.lax.stop_gradient(x),
        jax.lax.stop_gradient(t),
        jax.lax.stop_gradient(ends),
        err,
        tol,
        jax.lax.stop_gradient((xi, center, orbit)) if opts.relative else None,
    )
    return LimitCycle(
        positions=x,
        period=t,
        orbit=orbit,
        rigid_motion=xi,
        rigid_center=center,
        multipliers=mu,
        floquet_vectors=vectors,
        multiplier_errors=errors,
        residual=err,
        iterations=it,
        monodromy_evaluations=evals,
        status=status,
        method=opts.method,
    )
