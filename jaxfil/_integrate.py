r"""Time integration with diffrax: stiff deterministic solves and Brownian (Ito) SDE solves.

The straight-filament dynamics is stiff (spring modes relax at rates ~1, the activity-driven
instability grows at rates ~1e-5 at the paper's parameters), so deterministic runs use L-stable
solvers with a PID step-size controller: the linearly implicit Rosenbrock method
`jaxfil.Rodas5P` (`jaxfil._rosenbrock`) for runs on concrete values, and under a
transformation (where a derivative may be taken) the implicit `diffrax.Kvaerno5`,
differentiated through an exact tangent rule batched over each step's stages
(`jaxfil._stage_tangents`). Brownian runs
integrate the Ito SDE of paper Eq. (17),

$$d\mathbf{R} = \left[\mathbf{V}(\mathbf{R}) + k_BT\,\nabla\cdot\mathbf{D}\right]dt
  + \sqrt{2k_BT}\,\mathbf{B}(\mathbf{R})\,d\mathbf{W},\qquad \mathbf{B}\mathbf{B}^T = \mathbf{D},$$

with Euler-Maruyama steps of fixed size. The Wiener increment of step $k$ is drawn from
`jax.random.fold_in(key, k)` (`_StepBrownianPath`): reproducible from the key, the same for every
derivative mode, and a few operations a step instead of the descent of a
`diffrax.VirtualBrownianTree` (kept for `diffrax.BacksolveAdjoint`, whose backward solve
evaluates the path on other intervals). $\mathbf{D}$ is the RPY mobility (free filament,
$\nabla\cdot\mathbf{D} = 0$) or its constrained form for a pinned bead (see
`ActiveFilament.noise_factor`).
"""

import contextlib
import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import jax.random as jr
import lineax as lx
import optimistix as optx

try:  # equinox's error mode, read when a check is traced (set by `EQX_ON_ERROR` at import)
    import equinox._errors as _eqx_errors
except ImportError:  # pragma: no cover - another equinox layout
    _eqx_errors = None

try:  # the state `diffrax.VeryChord.init` builds; without it the plain VeryChord is used
    from diffrax._root_finder._verychord import _VeryChordState
except ImportError:  # pragma: no cover - another diffrax layout
    _VeryChordState = None

from ._cache import call_stored
from ._custom_types import Positions
from ._model import ActiveFilament, _check_noise
from ._rosenbrock import Rodas5P
from ._stage_tangents import StageTangentKvaerno5
from ._validation import check_positive, is_concrete

__all__ = ["Trajectory", "simulate", "brownian_dynamics", "SolveError"]


class SolveError(RuntimeError):
    """A solve that did not reach `t_final` (step limit, non-finite state, step-size collapse)."""


class Trajectory(eqx.Module):
    """A solved trajectory.

    **Fields:**

    - `t`: save times `(T,)`.
    - `positions`: bead positions `(T, N, 3)`.
    - `stats`: solver statistics (`num_steps`, `num_accepted_steps`, `num_rejected_steps`), as
      arrays (scalars when the solve ran outside any JAX transformation).
    - `result`: the diffrax result code (`diffrax.RESULTS.successful` for a completed solve).
    """

    t: jax.Array
    positions: jax.Array
    stats: dict
    result: diffrax.RESULTS


def _as_key(key):
    if key is None:
        raise ValueError(
            "`key` is required when `temperature > 0` (a jax PRNG key or an int seed)."
        )
    if isinstance(key, int):
        return jax.random.key(key)
    return key


def _progress(progress):
    return diffrax.TqdmProgressMeter() if progress else diffrax.NoProgressMeter()


class _VeryChordNoPlaceholderJacobian(diffrax.VeryChord):
    """`diffrax.VeryChord` that does not materialise the Jacobian of ESDIRK's placeholder.

    At the start of every step of an ESDIRK method (`Kvaerno3/4/5`) diffrax initialises the
    stage loop's Newton matrix through `init` with the implicit diagonal set to zero, "the
    identity": that matrix is never used for a solve (the first stage is explicit and the
    second computes its own), yet `VeryChord.init` builds it by differentiating the vector
    field, times zero: one full Jacobian of the filament per step, about a third of a step's
    cost. Here `init` makes the matrix under `lax.cond` on that diagonal (diffrax passes
    `(stage_index, diagonal, ...)` as the root find's `args` so that root finders can do
    this), the identity when it is zero, and otherwise `JacobianLinearOperator.as_matrix()`,
    the same matrix `VeryChord` factorises. Same iterates and results as `VeryChord`.
    """

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        if "init_state" in options or not _placeholder_layout(y, args):
            return super().init(fn, y, args, options, f_struct, aux_struct, tags)

        def full():
            op = lx.JacobianLinearOperator(lambda z, a: fn(z, a)[0], y, args, tags=tags)
            return op.as_matrix()

        def identity():
            return jnp.eye(y.size, dtype=y.dtype)

        matrix = jax.lax.cond(args[1] == 0, identity, full).reshape(y.shape + y.shape)
        jac = lx.PyTreeLinearOperator(matrix, jax.ShapeDtypeStruct(y.shape, y.dtype), tags=tags)
        lu_state = self.linear_solver.init(jac, options={})
        dynamic, static = eqx.partition(lu_state, eqx.is_array)
        lu_state = eqx.combine(jax.lax.stop_gradient(dynamic), static)
        return _VeryChordState(
            linear_state=(jac, lu_state),
            diff=jnp.full(y.shape, jnp.inf, y.dtype),
            diffsize=jnp.array(jnp.inf, dtype=y.dtype),
            diffsize_prev=jnp.array(1.0, dtype=y.dtype),
            result=optx.RESULTS.successful,
            step=jnp.array(0),
        )


def _placeholder_layout(y, args):
    """Whether a root find is diffrax's Runge-Kutta stage relation on one real array."""
    return (
        isinstance(y, jax.Array)
        and jnp.issubdtype(y.dtype, jnp.floating)
        and isinstance(args, tuple)
        and len(args) == 8
        and jnp.ndim(args[1]) == 0
    )


def _without_placeholder_jacobian(solver):
    """`solver` with its root finder swapped for `_VeryChordNoPlaceholderJacobian` when it is
    exactly a `diffrax.VeryChord` (the default of diffrax's implicit solvers); otherwise
    `solver` unchanged."""
    root_finder = getattr(solver, "root_finder", None)
    if type(root_finder) is not diffrax.VeryChord or _VeryChordState is None:
        return solver
    new = _VeryChordNoPlaceholderJacobian(
        rtol=jnp.inf,
        atol=jnp.inf,
        norm=optx.max_norm,
        kappa=root_finder.kappa,
        linear_solver=root_finder.linear_solver,
    )
    new = eqx.tree_at(
        lambda r: (r.rtol, r.atol, r.norm),
        new,
        (root_finder.rtol, root_finder.atol, root_finder.norm),
        is_leaf=lambda x: x is None,
    )
    return eqx.tree_at(lambda s: s.root_finder, solver, new)


@contextlib.contextmanager
def _checks_without_callbacks(active):
    """While tracing a solve with `throw=False` (`active`), equinox's runtime checks (diffrax's
    checks of the save times among them) turn a failed check's value into NaN instead of raising
    from a host callback.

    JAX's persistent compilation cache stores no program with host callbacks, so without this
    every process compiled its solves again (seconds each). Nothing is lost: the save times are
    built valid (`_save_times`), and a NaN that a failed check would leave is reported by
    `_finish` as a `SolveError`, as is every failed solve of a `throw=False` call. Calls with
    `throw=True` (under a transformation) keep equinox's own mode. Tracing only: the compiled
    program does not read the setting.
    """
    if not active or _eqx_errors is None or not hasattr(_eqx_errors, "EQX_ON_ERROR"):
        yield
        return
    before = _eqx_errors.EQX_ON_ERROR
    _eqx_errors.EQX_ON_ERROR = "nan" if before == "raise" else before
    try:
        yield
    finally:
        _eqx_errors.EQX_ON_ERROR = before


@eqx.filter_jit
def _solve_ode(system, y0, ts, rtol, atol, solver, max_steps, progress, throw, adjoint):
    """The deterministic solve of any model with a diffrax `vector_field(t, y, args)` (a
    filament, a suspension), saving at `ts`."""
    term = diffrax.ODETerm(system.vector_field)
    controller = diffrax.PIDController(rtol=rtol, atol=atol, pcoeff=0.3, icoeff=0.4)
    with _checks_without_callbacks(not throw):
        return diffrax.diffeqsolve(
            term,
            _without_placeholder_jacobian(solver),
            t0=ts[0],
            t1=ts[-1],
            dt0=None,
            y0=y0,
            saveat=diffrax.SaveAt(ts=ts),
            stepsize_controller=controller,
            max_steps=max_steps,
            progress_meter=_progress(progress),
            throw=throw,
            adjoint=adjoint,
        )


class _ForwardSolution(eqx.Module):
    """What `_finish` reads of a diffrax solution."""

    ts: jax.Array
    ys: jax.Array
    result: diffrax.RESULTS
    stats: dict


def _forward_arrays(system, y0, ts, rtol, atol, solver, max_steps, adjoint):
    sol = _solve_ode(system, y0, ts, rtol, atol, solver, max_steps, False, False, adjoint)
    stats = {k: v for k, v in sol.stats.items() if k.startswith("num_")}
    return sol.ts, sol.ys, sol.result._value, stats


def _ode_solution(system, y0, ts, rtol, atol, solver, max_steps, progress, traced, adjoint):
    """`_solve_ode` (`throw=traced`). A call on concrete values without a progress meter keeps
    its traced program on disk (`jaxfil._cache.call_stored`): a later process loads it, and
    its compiled form from JAX's persistent cache, instead of tracing and compiling it again."""
    if traced or progress:
        return _solve_ode(system, y0, ts, rtol, atol, solver, max_steps, progress, traced, adjoint)
    args = (system, y0, ts, rtol, atol, solver, max_steps, adjoint)
    ts_out, ys, code, stats = call_stored("solve_ode", _forward_arrays, *args)
    result = eqx.tree_at(lambda r: r._value, diffrax.RESULTS.successful, code)
    return _ForwardSolution(ts_out, ys, result, stats)


class _FilamentDrift(eqx.Module):
    """The Brownian drift of a filament: its velocity plus the Ito drift of a pinned bead."""

    filament: ActiveFilament
    temperature: jax.Array

    def __call__(self, r):
        return self.filament.velocity_unchecked(r) + self.filament.ito_drift(r, self.temperature)


class _LanczosNoise(eqx.Module):
    """The noise factor of a filament as a linear operator, `xi -> B xi` by Lanczos steps on the
    mobility (`ActiveFilament.noise_displacement(..., noise="lanczos")`): no 3N x 3N factor."""

    filament: ActiveFilament
    iterations: int = eqx.field(static=True)

    def __call__(self, r):
        def apply(xi):
            return self.filament._noise_displacement_impl(r, xi, "lanczos", self.iterations)

        return lx.FunctionLinearOperator(apply, jax.ShapeDtypeStruct((r.size,), r.dtype))


class _StepBrownianPath(diffrax.AbstractBrownianPath):
    r"""Brownian motion for a solve of `n_steps` equal steps on `[t_start, t_end]`: the increment
    over step $k$ is $\sqrt{\Delta t}\,\boldsymbol{\xi}_k$ with $\boldsymbol{\xi}_k$ standard
    normal from `jax.random.fold_in(key, k)`.

    The step index is $k = \mathrm{round}((t_0 - t_\mathrm{start})/\Delta t)$, so the increments
    do not depend on round-off in the step times (unlike `diffrax.UnsafeBrownianPath`, which keys
    on their bits), and a solve, its derivatives (forward or reverse mode, checkpointed steps
    recomputed) and every member of a vmapped batch see the same path for the same key. Only
    whole steps of the grid may be evaluated: the path serves the fixed-step solves of
    `brownian_dynamics`, and solvers that need no Levy area.
    """

    shape: jax.ShapeDtypeStruct = eqx.field(static=True)
    levy_area: type = eqx.field(static=True)
    t_start: jax.Array
    step: jax.Array
    key: jax.Array

    def __init__(self, t_start, t_end, n_steps, shape, key):
        self.t_start = jnp.asarray(t_start)
        self.step = (jnp.asarray(t_end) - self.t_start) / n_steps
        self.shape = shape
        self.key = key
        self.levy_area = diffrax.BrownianIncrement

    @property
    def t0(self):
        return self.t_start

    @property
    def t1(self):
        return jnp.inf

    def evaluate(self, t0, t1=None, left=True, use_levy=False):
        if t1 is None or use_levy:
            raise NotImplementedError("the per-step path only gives increments over one step")
        t0, t1 = jax.lax.stop_gradient((t0, t1))
        k = jnp.round((t0 - self.t_start) / self.step).astype(jnp.int32)
        xi = jr.normal(jr.fold_in(self.key, k), self.shape.shape, self.shape.dtype)
        return xi * jnp.sqrt(t1 - t0).astype(self.shape.dtype)


def _brownian_path(ts, n_steps, shape, key, adjoint):
    if isinstance(adjoint, diffrax.BacksolveAdjoint):
        dt = (ts[-1] - ts[0]) / n_steps
        return diffrax.VirtualBrownianTree(ts[0], ts[-1], tol=dt / 2.0, shape=shape, key=key)
    return _StepBrownianPath(ts[0], ts[-1], n_steps, shape, key)


@eqx.filter_jit
def _solve_sde(drift, factor, y0, ts, n_steps, temperature, key, solver, progress, throw, adjoint):
    shape = y0.shape
    n3 = y0.size
    amplitude = jnp.sqrt(2.0 * temperature)
    dt = (ts[-1] - ts[0]) / n_steps

    def drift_vf(t, y, args):
        drift_fn, _ = args
        return drift_fn(y)

    def diffusion_vf(t, y, args):
        _, factor_fn = args
        factor = factor_fn(y)
        if isinstance(factor, lx.AbstractLinearOperator):  # xi -> B xi, (3N,) -> (N, 3)
            return amplitude * factor
        return (amplitude * factor).reshape(*shape, n3)

    brownian = _brownian_path(ts, n_steps, jax.ShapeDtypeStruct((n3,), y0.dtype), key, adjoint)
    terms = diffrax.MultiTerm(
        diffrax.ODETerm(drift_vf), diffrax.ControlTerm(diffusion_vf, brownian)
    )
    with _checks_without_callbacks(not throw):
        return diffrax.diffeqsolve(
            terms,
            solver,
            t0=ts[0],
            t1=ts[-1],
            dt0=dt,
            y0=y0,
            args=(drift, factor),
            saveat=diffrax.SaveAt(ts=ts),
            stepsize_controller=diffrax.ConstantStepSize(),
            max_steps=n_steps + 1,
            progress_meter=_progress(progress),
            throw=throw,
            adjoint=adjoint,
        )


def _finish(sol, ts, t_final, traced):
    if traced:
        return Trajectory(t=sol.ts, positions=sol.ys, stats=dict(sol.stats), result=sol.result)
    finite = jnp.all(jnp.isfinite(sol.ys), axis=tuple(range(1, sol.ys.ndim)))
    if not bool(sol.result == diffrax.RESULTS.successful) or not bool(jnp.all(finite)):
        good = ts[finite]
        last = float(good[-1]) if good.size else float(ts[0])
        raise SolveError(
            f"the solve failed ({diffrax.RESULTS[sol.result]!s}): last finite saved state at "
            f"t = {last:.6g} of t_final = {float(t_final):.6g}; nothing after it is returned."
        )
    stats = {k: int(v) for k, v in sol.stats.items() if k.startswith("num_")}
    return Trajectory(t=sol.ts, positions=sol.ys, stats=stats, result=sol.result)


#: memory the default reverse-mode adjoint may spend on checkpoints (bytes, estimated as four
#: float64 state-sized arrays per checkpoint: XLA measured ~800 B a checkpoint for the 48 values
#: of N = 16, two such arrays, the state and the FSAL stage)
CHECKPOINT_BUDGET_BYTES = 2**25


def default_checkpoints(max_steps: int, n_values: int) -> int:
    """Checkpoints of the default `RecursiveCheckpointAdjoint`: one per step (no recomputation),
    fewer when the state of `n_values` numbers would make them cost more than
    `CHECKPOINT_BUDGET_BYTES` (32 MiB; never fewer than 16).

    Recomputation is what makes reverse mode dear: on a 7282-step solve (N = 16) the gradient
    took 3.7x the forward solve with a checkpoint per step (9.9 MiB of XLA temporaries) and
    7.0x with 1024 checkpoints (2.3 MiB); diffrax's own default, O(log max_steps) checkpoints,
    is dearer still (`experiments/bench_gradient.py`). More checkpoints than steps only add
    memory.
    """
    by_memory = CHECKPOINT_BUDGET_BYTES // (32 * max(int(n_values), 1))
    return int(max(1, min(int(max_steps), max(16, by_memory))))


def default_solver() -> diffrax.AbstractSolver:
    """The default deterministic solver of differentiable solves (`simulate` under a
    transformation, `limit_cycle`): `jaxfil._stage_tangents.StageTangentKvaerno5`,
    diffrax's `Kvaerno5` (same steps and results) differentiated by an exact tangent rule built
    from the stage Jacobians, batched over the stages.

    diffrax differentiates each implicit stage's root find on its own (optimistix's
    implicit-function adjoint, one stage after another inside the stage loop); the rule
    linearises the step at its computed stages in one batched pass. Same derivative (agreement
    to round-off, tested); the gradient of the 7282-step benchmark solve took 4.9x the forward
    solve with it and 7.3x with diffrax's route, forward mode 4.5x and 7.0x
    (`experiments/bench_gradient.py`, same process). The forward solve is diffrax's, unchanged.
    """
    return StageTangentKvaerno5()


def _check_adjoint(adjoint, max_steps, n_values):
    if adjoint is None:
        return diffrax.RecursiveCheckpointAdjoint(
            checkpoints=default_checkpoints(max_steps, n_values)
        )
    if not isinstance(adjoint, diffrax.AbstractAdjoint):
        raise ValueError(
            "`adjoint` must be a diffrax adjoint (e.g. `diffrax.RecursiveCheckpointAdjoint("
            f"checkpoints=...)` or `diffrax.ForwardMode()`); got {adjoint!r}."
        )
    return adjoint


def _save_times(t_final, n_saves, t0):
    if int(n_saves) != n_saves or n_saves < 2:
        raise ValueError(f"`n_saves` must be an integer >= 2; got {n_saves!r}.")
    return jnp.linspace(t0, t0 + t_final, int(n_saves))


def brownian_dynamics(
    drift,
    noise_factor,
    positions0: Positions,
    t_final: float,
    *,
    temperature: float,
    key,
    dt: float,
    n_saves: int = 101,
    t0: float = 0.0,
    solver: diffrax.AbstractSolver | None = None,
    progress: bool = False,
    adjoint: diffrax.AbstractAdjoint | None = None,
) -> Trajectory:
    r"""Brownian dynamics of any set of spheres: $d\mathbf{R} = \mathbf{u}(\mathbf{R})\,dt
    + \sqrt{2k_BT}\,\mathbf{B}(\mathbf{R})\,d\mathbf{W}$ (Ito, Euler-Maruyama).

    **Arguments:**

    - `drift`: `drift(R) -> (N, 3)`, the deterministic velocity including any Ito drift
      (for an unbounded fluid with RPY mobility, $\nabla\cdot\mu = 0$).
    - `noise_factor`: `noise_factor(R) -> (3N, 3N)`, $\mathbf{B}$ with $\mathbf{B}\mathbf{B}^T$ the
      mobility (e.g. `jnp.linalg.cholesky(jaxfil.mobility_matrix(R, a, eta))`), or a
      `lineax.AbstractLinearOperator` applying $\mathbf{B}$ to a `(3N,)` vector with an
      `(N, 3)` result (no matrix formed).
    - `positions0`: `(N, 3)`.
    - `t_final`: duration (time), > 0; `t0` the start time.
    - `temperature`: $k_BT$ (energy), > 0.
    - `key`: a `jax.random` key, or an int seed. The Wiener increment of step `k` is
      `sqrt(dt) * jax.random.normal(jax.random.fold_in(key, k), (3N,))` (a
      `diffrax.VirtualBrownianTree` from `key` with `diffrax.BacksolveAdjoint`).
    - `dt`: step size (time), > 0; rounded down so that a whole number of steps fits in each
      save interval `t_final / (n_saves - 1)` (each saved frame is a step of the chain).
    - `n_saves`: equally spaced save times including both ends, >= 2.
    - `solver`: default `diffrax.Euler()` (Euler-Maruyama, converges to the Ito solution).
    - `progress`: show a tqdm progress bar.
    - `adjoint`: how gradients are taken through the solve (see `simulate`).

    **Returns:** a `Trajectory`.
    """
    check_positive("t_final", t_final)
    check_positive("temperature", temperature)
    check_positive("dt", dt)
    if not is_concrete((t_final, dt)):
        raise ValueError("`t_final` and `dt` of a Brownian run must be concrete (not traced).")
    ts = _save_times(t_final, n_saves, t0)
    # a whole number of steps per save interval: every saved frame is a state of the chain
    # (not an interpolation between two steps)
    per_save = max(1, int(math.ceil(float(t_final) / (int(n_saves) - 1) / float(dt) - 1e-9)))
    n_steps = per_save * (int(n_saves) - 1)
    solver = diffrax.Euler() if solver is None else solver
    y0 = jnp.asarray(positions0, jnp.float64)
    adjoint = _check_adjoint(adjoint, n_steps + 1, y0.size)
    key = _as_key(key)
    traced = not is_concrete((drift, noise_factor, y0, temperature, key))
    temperature = jnp.asarray(temperature, jnp.float64)  # an array: not a new compiled solve
    sol = _solve_sde(
        drift, noise_factor, y0, ts, n_steps, temperature, key, solver, progress, traced, adjoint
    )
    return _finish(sol, ts, t_final, traced)


def simulate(
    filament: ActiveFilament,
    positions0: Positions,
    t_final: float,
    *,
    n_saves: int = 101,
    rtol: float = 1e-6,
    atol: float = 1e-8,
    solver: diffrax.AbstractSolver | None = None,
    temperature: float = 0.0,
    key=None,
    dt: float | None = None,
    progress: bool = False,
    max_steps: int = 100_000,
    t0: float = 0.0,
    adjoint: diffrax.AbstractAdjoint | None = None,
    noise: str = "cholesky",
    lanczos_iterations: int = 16,
) -> Trajectory:
    r"""Integrate the filament from `positions0` for a time `t_final`.

    Deterministic when `temperature == 0` ($\dot{\mathbf{R}}$ = `filament.velocity`, adaptive
    implicit solve); Brownian when `temperature > 0` (the Ito SDE of paper Eq. 17 with the
    Cholesky factor of the mobility, fixed steps `dt`). The whole solve is one compiled diffrax
    call and is differentiable with respect to the filament's parameters and `positions0`
    (`jax.grad`, `eqx.filter_grad`): under a transformation the solve raises through
    `eqx.error_if` instead of `SolveError`.

    **Arguments:**

    - `filament`: the model.
    - `positions0`: initial positions `(N, 3)` (length).
    - `t_final`: duration (time), > 0.
    - `n_saves`: number of equally spaced save times, including both ends, >= 2.
    - `rtol`, `atol`: tolerances of the PID step-size controller (deterministic runs), > 0.
    - `solver`: a diffrax solver. Deterministic default: `jaxfil.Rodas5P()`, the
      linearly implicit Rosenbrock method (one Jacobian and LU a step, no Newton iterations),
      when the call runs on concrete values (no `jit`, `grad`, `vmap` around it, so no
      derivative can be taken through it); under a transformation `default_solver()`,
      diffrax's `Kvaerno5` with an exact, batched tangent rule for its steps, whose derivative
      needs no second derivatives of the velocity. Brownian default: `Euler()`.
    - `temperature`: $k_BT$ (energy), >= 0.
    - `key`: `jax.random` key or int seed; required when `temperature > 0`.
    - `dt`: Brownian step (time); default $0.02\cdot 6\pi\eta a/k$, a fiftieth of the bond
      relaxation time.
    - `progress`: show a tqdm progress bar.
    - `max_steps`: step limit of deterministic solves.
    - `t0`: start time (save times run from `t0` to `t0 + t_final`).
    - `adjoint`: how derivatives are taken through the solve. Default
      `diffrax.RecursiveCheckpointAdjoint(checkpoints=C)` with `C` from
      `jaxfil._integrate.default_checkpoints` (one a step within 32 MiB, fewer for large N):
      reverse mode (`jax.grad`), exact gradients of the discretised solve, memory bounded by
      `C` saved states, no recomputation on solves of at most `C` steps; pass another `C` to
      trade memory for recomputation.
      `diffrax.ForwardMode()` for forward mode (`jax.jvp`, `jax.jacfwd`:
      cheaper when there are fewer parameters than outputs, as in Gauss-Newton fits and
      monodromy matrices). `diffrax.BacksolveAdjoint()` (continuous adjoint) is accepted for
      deterministic runs, but its gradients are those of the continuous problem, accurate only
      to the solver tolerance.
    - `noise`, `lanczos_iterations`: how a Brownian step's correlated noise is formed
      (`ActiveFilament.noise_displacement`): `"cholesky"` (default; the Cholesky factor of the
      mobility, exact) or `"lanczos"` (the symmetric square root of the mobility applied by
      `lanczos_iterations` Lanczos steps: the same statistics, faster from N ~ 64; needs
      `hydrodynamics="full"` with `faxen=True`).

    **Raises:** `ValueError` for bad arguments; `SolveError`, naming the last time with a finite
    state, if the solve stops early or the state becomes non-finite. No NaN is returned.
    """
    filament.check_positions(positions0, "positions0")
    _check_noise(noise, lanczos_iterations, filament)
    check_positive("t_final", t_final)
    check_positive("rtol", rtol)
    check_positive("atol", atol)
    check_positive("temperature", temperature, allow_zero=True)
    if int(max_steps) != max_steps or max_steps < 1:
        raise ValueError(f"`max_steps` must be an integer >= 1; got {max_steps!r}.")
    adjoint = _check_adjoint(adjoint, max_steps, 3 * filament.n_beads)
    ts = _save_times(t_final, n_saves, t0)
    y0 = jnp.asarray(positions0, jnp.float64)
    brownian = not (is_concrete(temperature) and float(temperature) == 0.0)
    if not brownian:
        traced = not is_concrete((filament, y0, t_final))
        if solver is None:  # no derivative can be taken through a call on concrete values
            solver = default_solver() if traced else Rodas5P()
        # tolerances as arrays: a new rtol or atol is not a new compiled solve
        tol = jnp.asarray(rtol, jnp.float64), jnp.asarray(atol, jnp.float64)
        sol = _ode_solution(filament, y0, ts, *tol, solver, max_steps, progress, traced, adjoint)
        return _finish(sol, ts, t_final, traced)

    if filament.hydrodynamics == "full" and not filament.faxen:
        raise ValueError(
            "`temperature` must be 0 when `faxen=False`: the Oseen mobility is not positive "
            "definite, so it has no Cholesky factor."
        )
    if dt is None:
        drag = 6.0 * jnp.pi * filament.viscosity * filament.bead_radius
        dt = float(0.02 * drag / filament.spring_constant)

    if noise == "lanczos":
        factor = _LanczosNoise(filament, int(lanczos_iterations))
    else:
        factor = filament.noise_factor
    return brownian_dynamics(
        _FilamentDrift(filament, jnp.asarray(temperature, jnp.float64)),
        factor,
        y0,
        t_final,
        temperature=temperature,
        key=key,
        dt=dt,
        n_saves=n_saves,
        t0=t0,
        solver=solver,
        progress=progress,
        adjoint=adjoint,
    )
