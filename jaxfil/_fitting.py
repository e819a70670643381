r"""Shape losses and optax fits through solves, with Laplace uncertainties.

Losses here compare filament shapes and beats while ignoring what should not matter: rigid
motions (`aligned_distance`, `pair_distance_distance`, `turning_angles`) and, for periodic beats,
the phase (`fourier_magnitudes`, `phase_shift_distance`). All are pure JAX functions,
differentiable everywhere a filament can be (bonds of non-zero length).

`fit` minimises a least-squares objective built from any residual function (typically a
`jaxfil.simulate` run against observed positions) with `optax.lbfgs` or `optax.adam`, then
reports the estimate with its Laplace (Gaussian) uncertainty: the inverse Hessian of the
negative log-likelihood at the optimum.
"""

import math
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree

from . import _model
from ._model import ActiveFilament

__all__ = [
    "with_parameters",
    "aligned_distance",
    "pair_distance_distance",
    "turning_angles",
    "fourier_magnitudes",
    "phase_shift_distance",
    "FitResult",
    "fit",
]

PARAMETERS = (
    "stresslet",
    "bending_rigidity",
    "spring_constant",
    "bond_length",
    "bead_radius",
    "viscosity",
    "self_avoidance_strength",
    "self_avoidance_range",
    "self_propulsion",
    "tangential_force",
    "active_axis",
    "axis_curvature_scale",
)


def with_parameters(filament: ActiveFilament, **values) -> ActiveFilament:
    r"""A copy of `filament` with some physical parameters replaced, traced values allowed.

    The differentiable way to build a model from parameters being fitted: unlike calling
    `ActiveFilament(...)` again it keeps every static choice (boundary, hydrodynamics, ...) of
    `filament`. `stresslet` and `bending_rigidity` may be scalars or per-bead profiles `(N,)`.

    **Arguments:**

    - `filament`: the template model.
    - `**values`: new values by name, among `PARAMETERS` (`stresslet`, `bending_rigidity`,
      `spring_constant`, `bond_length`, `bead_radius`, `viscosity`, `self_avoidance_strength`,
      `self_avoidance_range`, `self_propulsion`, `tangential_force`, `active_axis`,
      `axis_curvature_scale`); each a scalar, except `stresslet` and `bending_rigidity`
      (scalar or `(N,)`: see `ActiveFilament`) and `active_axis` (direction cosines `(3,)` or
      `(N, 3)`, normalised here, so that a derivative with respect to them is one along the
      unit sphere's tangent plane).

    **Returns:** the new `ActiveFilament` (for a new `active_axis`, one that computes its axes
    in the Frenet frame even if the template's were the tangents).
    """
    n = filament.n_beads
    for name, value in values.items():
        if name not in PARAMETERS:
            raise ValueError(f"unknown parameter `{name}`; the parameters are {PARAMETERS}.")
        shape = np.shape(value)
        if name == "active_axis":
            allowed = ((3,), (n, 3))
        elif name in ("stresslet", "bending_rigidity"):
            allowed = ((), (n,))
        else:
            allowed = ((),)
        if shape not in allowed:
            raise ValueError(f"`{name}` must have shape in {allowed}; got shape {shape}.")
    values = {k: jnp.asarray(v, jnp.float64) for k, v in values.items()}
    if "active_axis" in values:
        c = values["active_axis"]
        values["active_axis"] = c / jnp.linalg.norm(c, axis=-1, keepdims=True)
    names = tuple(values)
    new = eqx.tree_at(
        lambda f: tuple(getattr(f, n) for n in names),
        filament,
        tuple(values[n] for n in names),
    )
    if "active_axis" in values and not new.off_axis:
        new = _model._off_axis(new)
    return new


# ----------------------------------------------------------------------------------------------
# Shape losses.


def _check_pair(positions, target):
    positions = jnp.asarray(positions)
    target = jnp.asarray(target)
    if positions.ndim < 2 or positions.shape[-1] != 3:
        raise ValueError(f"`positions` must have shape (..., N, 3); got {positions.shape}.")
    if target.shape[-2:] != positions.shape[-2:]:
        raise ValueError(
            f"`target` must have the beads of `positions`, (..., {positions.shape[-2]}, 3); "
            f"got {target.shape}."
        )
    return positions, target


def _kabsch_rotation(x, y):
    """The proper rotation R minimising |x - y R^T|^2 for centred (N, 3) clouds."""
    u, _, vt = jnp.linalg.svd(y.T @ x)
    d = jnp.sign(jnp.linalg.det(u @ vt))
    d = jnp.where(d == 0, 1.0, d)
    return (u @ jnp.diag(jnp.array([1.0, 1.0, 1.0]).at[2].set(d)) @ vt).T


def _aligned_one(x, y):
    x = x - jnp.mean(x, axis=0, keepdims=True)
    y = y - jnp.mean(y, axis=0, keepdims=True)
    # The optimal rotation is held fixed in the derivative: by the envelope theorem the gradient
    # of a minimum over rotations is the partial gradient at the minimiser, and this keeps the
    # derivative finite where the SVD is degenerate (straight or planar shapes).
    rot = jax.lax.stop_gradient(_kabsch_rotation(x, y))
    return jnp.mean(jnp.sum((x - y @ rot.T) ** 2, axis=-1))


def aligned_distance(positions, target) -> jax.Array:
    r"""Mean squared bead distance after optimal rigid superposition (Kabsch), (length^2).

    $\min_{\mathbf{Q}\in SO(3),\,\mathbf{c}} \frac1N\sum_n|\mathbf{R}_n - \mathbf{Q}\mathbf{R}'_n
    - \mathbf{c}|^2$: zero for shapes that differ by a translation and a rotation (not a
    reflection). Its gradient is exact (envelope theorem: the optimal rotation is held fixed).

    **Arguments:** `positions`, `target`: `(..., N, 3)`, broadcast over leading axes (frames).

    **Returns:** `(...)`.
    """
    positions, target = _check_pair(positions, target)
    batch = jnp.broadcast_shapes(positions.shape[:-2], target.shape[:-2])
    x = jnp.broadcast_to(positions, (*batch, *positions.shape[-2:])).reshape(
        -1, *positions.shape[-2:]
    )
    y = jnp.broadcast_to(target, (*batch, *target.shape[-2:])).reshape(-1, *target.shape[-2:])
    return jax.vmap(_aligned_one)(x, y).reshape(batch)


def _pair_distances(r):
    n = r.shape[-2]
    i, j = np.triu_indices(n, k=1)
    d = r[..., i, :] - r[..., j, :]
    return jnp.sqrt(jnp.sum(d * d, axis=-1))


def pair_distance_distance(positions, target) -> jax.Array:
    r"""Mean squared difference of all bead-pair distances, (length^2).

    $\binom{N}{2}^{-1}\sum_{m<n}(|\mathbf{R}_m-\mathbf{R}_n| - |\mathbf{R}'_m-\mathbf{R}'_n|)^2$:
    invariant to rigid motions and reflections, smooth wherever beads are distinct.

    **Arguments:** `positions`, `target`: `(..., N, 3)`, broadcast over leading axes.

    **Returns:** `(...)`.
    """
    positions, target = _check_pair(positions, target)
    return jnp.mean((_pair_distances(positions) - _pair_distances(target)) ** 2, axis=-1)


def turning_angles(positions, normal) -> jax.Array:
    r"""Signed turning angles between consecutive bonds about a fixed normal, `(..., N - 2)` (rad).

    $\psi_n = \operatorname{atan2}((\mathbf{b}_n\times\mathbf{b}_{n+1})\cdot\hat{\mathbf{z}},\;
    \mathbf{b}_n\cdot\mathbf{b}_{n+1})$, the discrete curvature of a planar filament
    ($\psi_n \approx b_0\varkappa_n$), invariant to translations and to rotations about
    $\hat{\mathbf{z}}$; the representation of a planar beat used by the beat losses.

    **Arguments:** `positions` `(..., N, 3)`; `normal` `(3,)`, the plane normal (e.g. that of
    `jaxfil.best_fit_plane` of the data; normalised here).
    """
    positions = jnp.asarray(positions)
    normal = jnp.asarray(normal, jnp.float64)
    if normal.shape != (3,):
        raise ValueError(f"`normal` must have shape (3,); got {normal.shape}.")
    normal = normal / jnp.linalg.norm(normal)
    b = positions[..., 1:, :] - positions[..., :-1, :]
    cross = jnp.cross(b[..., :-1, :], b[..., 1:, :]) @ normal
    dot = jnp.sum(b[..., :-1, :] * b[..., 1:, :], axis=-1)
    return jnp.arctan2(cross, dot)


def fourier_magnitudes(signal, n_harmonics: int | None = None) -> jax.Array:
    r"""Amplitudes of the temporal Fourier harmonics of a signal: a phase-invariant beat summary.

    $|\hat x_k| = \frac{2}{T}\left|\sum_t (x_t - \bar x)\,e^{-2\pi i k t/T}\right|$ for
    $k = 1..K$ along axis 0 (time), so a pure $A\cos(\omega t + \varphi)$ sampled over a whole
    number of periods gives $A$ at its harmonic, whatever $\varphi$. Unchanged by a time shift
    of a periodic signal sampled over whole periods.

    **Arguments:** `signal` `(T, ...)`, equally spaced in time; `n_harmonics` $K$ (default all,
    $\lfloor T/2\rfloor$).

    **Returns:** `(K, ...)`. Smooth wherever the amplitudes are non-zero.
    """
    signal = jnp.asarray(signal)
    n_t = signal.shape[0]
    k_max = n_t // 2
    if n_harmonics is None:
        n_harmonics = k_max
    if int(n_harmonics) != n_harmonics or not 1 <= n_harmonics <= k_max:
        raise ValueError(f"`n_harmonics` must be an integer in [1, {k_max}]; got {n_harmonics!r}.")
    spectrum = jnp.fft.rfft(signal - jnp.mean(signal, axis=0, keepdims=True), axis=0)[
        1 : n_harmonics + 1
    ]
    # sqrt(|z|^2 + tiny) keeps the derivative finite at a vanishing harmonic
    return 2.0 / n_t * jnp.sqrt(spectrum.real**2 + spectrum.imag**2 + 1e-300)


def phase_shift_distance(signal, target) -> jax.Array:
    r"""Mean squared difference minimised over circular time shifts of `target`.

    $\min_k \langle (x_t - y_{t+k \bmod T})^2\rangle$ over the frames and all other axes: the
    distance between two periodic beats sampled over one period each, whatever their phases.
    Differentiable almost everywhere (the derivative is that at the best shift).

    **Arguments:** `signal`, `target`: `(T, ...)`, same shape, equally spaced over one period.

    **Returns:** a scalar.
    """
    signal = jnp.asarray(signal)
    target = jnp.asarray(target)
    if signal.shape != target.shape:
        raise ValueError(
            f"`signal` and `target` must have the same shape; got {signal.shape}, {target.shape}."
        )
    shifts = jnp.arange(signal.shape[0])
    dist = jax.vmap(lambda k: jnp.mean((signal - jnp.roll(target, -k, axis=0)) ** 2))(shifts)
    return jnp.min(dist)


# ----------------------------------------------------------------------------------------------
# Fitting.


class FitResult(eqx.Module):
    """The outcome of `fit`.

    **Fields:**

    - `params`: the estimate, a pytree like `params0`.
    - `std`: Laplace standard deviations, same pytree (square roots of the covariance diagonal).
    - `covariance`: `(P, P)` over the flattened parameters (order of `jax.flatten_util.
      ravel_pytree(params0)`).
    - `hessian`: `(P, P)` Hessian of the objective $\\frac12\\sum r^2$ at the estimate.
    - `noise_std`: the residual noise level used (given, or estimated from the fit).
    - `loss`: $\\frac12\\sum r^2$ at the estimate; `history`: its value at every iterate.
    - `gradient_norm`: infinity norm of its gradient at the estimate.
    - `n_steps`: optimiser steps taken; `converged`: whether a stopping test was met.
    """

    params: Any
    std: Any
    covariance: np.ndarray
    hessian: np.ndarray
    noise_std: float
    loss: float
    history: np.ndarray
    gradient_norm: float
    n_steps: int
    converged: bool

    def summary(self, truth=None) -> str:
        """A table of estimate +/- std (and the truth and its distance in std, when given)."""
        leaves, _ = jax.tree_util.tree_flatten_with_path(self.params)
        stds = jax.tree_util.tree_leaves(self.std)
        true = jax.tree_util.tree_leaves(truth) if truth is not None else [None] * len(leaves)
        lines = []
        for (path, value), s, t in zip(leaves, stds, true, strict=True):
            name = jax.tree_util.keystr(path)
            for v, sd, tv in zip(
                np.ravel(value),
                np.ravel(s),
                np.ravel(t) if t is not None else [None] * np.size(value),
                strict=True,
            ):
                row = f"{name}: {v:.6g} +/- {sd:.2g}"
                if tv is not None:
                    row += f"  (true {tv:.6g}, {abs(v - tv) / sd:.2f} std)"
                lines.append(row)
        return "\n".join(lines)


def _hessian_fd(grad_fn, x, step):
    """Central differences of an exact gradient, symmetrised: (P, P)."""
    p = x.size
    cols = []
    for i in range(p):
        h = step * max(1.0, abs(float(x[i])))
        e = jnp.zeros_like(x).at[i].set(h)
        cols.append((np.asarray(grad_fn(x + e)) - np.asarray(grad_fn(x - e))) / (2 * h))
    hess = np.stack(cols, axis=1)
    return 0.5 * (hess + hess.T)


def _objective(residuals, params, args):
    r = residuals(params, *args)
    return 0.5 * jnp.sum(r**2)


# Compiled once per residual function (and argument shapes): refits of new data passed through
# `args` reuse the executable instead of recompiling the differentiated solve.
_objective_value_and_grad = eqx.filter_jit(jax.value_and_grad(_objective, argnums=1))


@eqx.filter_jit
def _objective_value_and_grad_forward(residuals, params, args):
    """The same by forward mode: one tangent per parameter (`jax.jacfwd`), for models whose
    solves use `diffrax.ForwardMode()`; the value comes with the tangents' primal pass."""
    flat, unravel = ravel_pytree(params)

    def value_twice(x):
        value = _objective(residuals, unravel(x), args)
        return value, value

    grad, value = jax.jacfwd(value_twice, has_aux=True)(flat)
    return value, unravel(grad)


#: relative size below which a predicted decrease of the loss counts as noise (`fit`)
NOISE_FLOOR = 1e-8


def _wolfe_step(value_and_grad, x, value, grad, direction, c1=1e-4, c2=0.9, max_trials=40):
    r"""A step length meeting the weak Wolfe conditions, by bracketing and bisection.

    Bisection stops early where a shorter step cannot show anything: when the step is at the
    square root of machine precision relative to `x` and the decrease it predicts,
    $\alpha|g\cdot d|$, is below `NOISE_FLOOR` times the loss. A loss through adaptive solves
    is smooth only to about the solver tolerance; at its minimum every trial fails, and
    bisecting on would spend `max_trials` gradients for nothing.
    """
    slope = float(jnp.vdot(grad, direction))
    if not slope < 0:  # not a descent direction: fall back to steepest descent
        direction = -grad
        slope = float(jnp.vdot(grad, direction))
    lo, hi, alpha = 0.0, math.inf, 1.0
    best = (value, x, grad)
    noise = NOISE_FLOOR * max(abs(value), 1e-300)
    tiny = math.sqrt(np.finfo(np.float64).eps) * (1.0 + float(jnp.max(jnp.abs(x))))
    d_max = float(jnp.max(jnp.abs(direction)))
    for _ in range(max_trials):
        x_try = x + alpha * direction
        try:
            v, g = value_and_grad(x_try)
        except FloatingPointError:  # stepped out of the physical region: shorten the step
            v, g = math.inf, None
        if v < best[0]:
            best = (v, x_try, g)
        if v > value + c1 * alpha * slope:
            hi = alpha
            shorter = 0.5 * (lo + hi)
            if lo == 0.0 and -shorter * slope <= noise and shorter * d_max <= tiny:
                break  # a shorter step is below both the loss's noise and the resolution of x
        elif float(jnp.vdot(g, direction)) < c2 * slope:
            lo = alpha
        else:
            return x_try, v, g
        alpha = 0.5 * (lo + hi) if math.isfinite(hi) else 2.0 * alpha
    return best[1], best[0], best[2]


def fit(
    residuals: Callable[..., jax.Array],
    params0,
    *,
    args: tuple | None = None,
    optimizer: str | optax.GradientTransformation = "lbfgs",
    learning_rate: float = 1e-2,
    max_steps: int = 100,
    gtol: float = 1e-8,
    ftol: float = 1e-12,
    noise_std: float | None = None,
    hessian: str | None = "finite-difference",
    hessian_step: float = 1e-4,
    gradient: str = "reverse",
    progress: bool = False,
) -> FitResult:
    r"""Least-squares fit of parameters through any differentiable model, with uncertainties.

    Minimises $\mathcal{L}(\theta) = \frac12\sum_i r_i(\theta)^2$ with optax (L-BFGS with a
    weak-Wolfe line search by default), where `residuals(params)` returns model minus data, e.g.
    the positions of a `jaxfil.simulate` run minus observed positions, or a shape loss's terms.
    Gradients are exact, by reverse mode through the solves (or forward mode, `gradient=`).
    For data with independent Gaussian noise of standard deviation $\sigma$ the Laplace
    approximation of the posterior (flat prior) is Gaussian with covariance
    $\sigma^2\mathbf{H}^{-1}$, $\mathbf{H} = \nabla^2\mathcal{L}$ at the estimate; $\sigma$
    is `noise_std` when given, otherwise estimated as $\hat\sigma^2 = 2\mathcal{L}/(n - P)$
    from the $n$ residuals and $P$ parameters.

    **Arguments:**

    - `residuals`: `residuals(params, *args) -> array` (any shape), differentiable in `params`.
    - `args`: a tuple of extra arguments of `residuals` (e.g. the observed data). The
      value-and-gradient is compiled once per `residuals` function and argument shapes, so
      refitting new data passed here (rather than captured in a new closure) does not
      recompile the differentiated solve.
    - `params0`: the starting point, any pytree of float arrays (fit log-parameters for
      positive quantities: the optimiser then cannot step to a negative rigidity).
    - `optimizer`: `"lbfgs"` (`optax.lbfgs()`), `"adam"` (`optax.adam(learning_rate)`), or any
      optax `GradientTransformation` (then called as `update(grad, state, params)`).
    - `learning_rate`: for `"adam"`.
    - `max_steps`: optimiser steps, >= 1.
    - `gtol`: stop when the infinity norm of the gradient is below `gtol` (>= 0).
    - `ftol`: stop when the loss changes by less than `ftol` times its value over a step (>= 0).
    - `noise_std`: the data's noise standard deviation (in the units of the residuals), > 0;
      default estimated from the residuals.
    - `hessian`: `"finite-difference"` (central differences of the exact gradient, $2P$ gradient
      evaluations, the default since reverse-mode solves cannot be forward-differentiated) or
      `"autodiff"` (`jax.hessian`; for residuals whose solves support forward-over-reverse,
      e.g. `diffrax.DirectAdjoint`, or closed-form models), or `None` to skip the uncertainty
      (design problems, where the optimum is a valley of equally good solutions: `std`,
      `covariance` and `hessian` are then NaN).
    - `hessian_step`: relative step of the finite-difference Hessian.
    - `gradient`: `"reverse"` (`jax.value_and_grad`: any number of parameters; solves inside
      `residuals` use a reverse-mode adjoint such as `simulate`'s default
      `diffrax.RecursiveCheckpointAdjoint`) or `"forward"` (`jax.jacfwd`: one tangent per
      parameter, cheaper for a few parameters and with memory independent of the number of
      steps; solves inside `residuals` must then use `adjoint=diffrax.ForwardMode()`, and
      `hessian="autodiff"` is forward-over-forward).
    - `progress`: print the loss at each step.

    **Returns:** a `FitResult`. `converged` is True when the gradient or loss test was met, or
    when L-BFGS's line search found no decrease although the step predicted one of at most
    `NOISE_FLOOR` (1e-8) times the loss (the minimum to the loss's working precision); it is
    False when `max_steps` ran out first or the search failed otherwise; the
    estimate is still returned (nothing computed is thrown away).

    **Raises:** `ValueError` for bad arguments, or if the Hessian at the estimate is not
    positive definite (not a minimum: no Laplace approximation exists there).
    """
    if int(max_steps) != max_steps or max_steps < 1:
        raise ValueError(f"`max_steps` must be an integer >= 1; got {max_steps!r}.")
    for name, value in (("gtol", gtol), ("ftol", ftol)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"`{name}` must be finite and >= 0; got {value!r}.")
    if noise_std is not None and not (math.isfinite(noise_std) and noise_std > 0):
        raise ValueError(f"`noise_std` must be finite and > 0; got {noise_std!r}.")
    if hessian not in ("finite-difference", "autodiff", None):
        raise ValueError(
            f"`hessian` must be 'finite-difference', 'autodiff' or None; got {hessian!r}."
        )
    if gradient not in ("reverse", "forward"):
        raise ValueError(f"`gradient` must be 'reverse' or 'forward'; got {gradient!r}.")
    lbfgs = isinstance(optimizer, str) and optimizer == "lbfgs"
    if lbfgs:
        # optax's L-BFGS supplies the quasi-Newton direction; the step length comes from a
        # weak-Wolfe line search run here with the one compiled value-and-gradient, so that the
        # (expensive) gradient of a solve is compiled once, not once more inside optax's
        # zoom line search.
        opt = optax.lbfgs(linesearch=None)
    elif isinstance(optimizer, str) and optimizer == "adam":
        opt = optax.adam(learning_rate)
    elif isinstance(optimizer, optax.GradientTransformation):
        opt = optimizer
    else:
        raise ValueError(
            f"`optimizer` must be 'lbfgs', 'adam' or an optax GradientTransformation; "
            f"got {optimizer!r}."
        )

    x0, unravel = ravel_pytree(params0)
    x0 = jnp.asarray(x0, jnp.float64)
    args = () if args is None else args
    if not isinstance(args, tuple):
        raise ValueError(f"`args` must be a tuple of extra arguments; got {type(args).__name__}.")
    n_res = int(np.size(jax.eval_shape(residuals, params0, *args)))

    def objective(x):
        return _objective(residuals, unravel(x), args)

    value_and_grad_fn = (
        _objective_value_and_grad if gradient == "reverse" else _objective_value_and_grad_forward
    )

    def compiled(x):
        value, grad = value_and_grad_fn(residuals, unravel(x), args)
        return value, ravel_pytree(grad)[0]

    def value_and_grad(x):
        value, grad = compiled(x)
        value = float(value)
        if not (math.isfinite(value) and bool(jnp.all(jnp.isfinite(grad)))):
            raise FloatingPointError(
                f"the objective or its gradient is not finite at params {unravel(x)}; "
                "start closer, or fit log-parameters."
            )
        return value, grad

    direction = jax.jit(lambda g, state, x: opt.update(g, state, x))
    x, state = x0, opt.init(x0)
    value, grad = value_and_grad(x)
    history = [value]
    converged = False
    n_steps = 0
    for _ in range(int(max_steps)):
        gnorm = float(jnp.max(jnp.abs(grad)))
        if progress:
            print(f"step {n_steps:4d}  loss {value:.6e}  |grad| {gnorm:.3e}", flush=True)
        if gnorm <= gtol:
            converged = True
            break
        updates, state = direction(grad, state, x)
        if lbfgs:
            x_new, value_new, grad_new = _wolfe_step(value_and_grad, x, value, grad, updates)
        else:
            x_new = optax.apply_updates(x, updates)
            value_new, grad_new = value_and_grad(x_new)
        n_steps += 1
        if lbfgs and not value_new < value:
            # The line search found no decrease. Converged if the step's predicted decrease is
            # below the loss's own noise (a loss through adaptive solves is smooth only to about
            # the solver tolerance); otherwise the search failed.
            slope = float(jnp.vdot(grad, updates))
            predicted = -slope if slope < 0 else float(jnp.vdot(grad, grad))
            converged = predicted <= NOISE_FLOOR * max(abs(value), 1e-300)
            break
        change = abs(value - value_new)
        x, value, grad = x_new, value_new, grad_new
        history.append(value)
        if change <= ftol * max(abs(value), 1e-300):
            converged = True
            break

    n_par = x.size
    if hessian is None:
        return FitResult(
            params=unravel(x),
            std=unravel(jnp.full(n_par, jnp.nan)),
            covariance=np.full((n_par, n_par), np.nan),
            hessian=np.full((n_par, n_par), np.nan),
            noise_std=float("nan") if noise_std is None else float(noise_std),
            loss=value,
            history=np.asarray(history),
            gradient_norm=float(jnp.max(jnp.abs(grad))),
            n_steps=n_steps,
            converged=converged,
        )
    if hessian == "autodiff":
        outer = jax.jacfwd(jax.grad(objective) if gradient == "reverse" else jax.jacfwd(objective))
        hess = np.asarray(outer(x))
    else:
        hess = _hessian_fd(lambda y: compiled(y)[1], x, hessian_step)
    eig = np.linalg.eigvalsh(hess)
    if not eig[0] > 0:
        raise ValueError(
            f"the Hessian at the estimate is not positive definite (eigenvalues {eig}): the "
            "estimate is not a strict minimum, or a parameter is not identifiable from the data "
            "(for design problems with a valley of solutions, pass `hessian=None`)."
        )
    if noise_std is None:
        if n_res <= n_par:
            raise ValueError(
                f"cannot estimate `noise_std` from {n_res} residuals for {n_par} parameters; "
                "give `noise_std`."
            )
        noise_std = math.sqrt(2.0 * value / (n_res - n_par))
    cov = noise_std**2 * np.linalg.inv(hess)
    std = unravel(jnp.sqrt(jnp.asarray(np.diag(cov))))
    return FitResult(
        params=unravel(x),
        std=std,
        covariance=cov,
        hessian=hess,
        noise_std=float(noise_std),
        loss=value,
        history=np.asarray(history),
        gradient_norm=float(jnp.max(jnp.abs(grad))),
        n_steps=n_steps,
        converged=converged,
    )
