r"""Linearised Brownian fluctuations about a stationary state: the stationary covariance of the
Ornstein-Uhlenbeck process, and the Gibbs covariance it equals without activity.

About a stable stationary state $\mathbf{R}^*$, the Brownian filament (paper Eq. 17) linearised
in $\mathbf{x} = \mathbf{R} - \mathbf{R}^*$ is the Ornstein-Uhlenbeck process
$$d\mathbf{x} = \mathbf{J}\mathbf{x}\,dt + \sqrt{2k_BT}\,\mathbf{B}\,d\mathbf{W},\qquad
  \mathbf{B}\mathbf{B}^T = \mathbf{M},$$
with $\mathbf{J}$ the exact stability matrix and $\mathbf{M}$ the mobility of the constrained
filament at $\mathbf{R}^*$. Rigid motions that the model's symmetry allows (`Z`, see
`jaxfil.count_zero_modes`) satisfy $\mathbf{J}Z = 0$ at a stationary state and diffuse without
bound; their orthogonal complement, with projector $\Pi$, evolves on its own
($\mathbf{J}\mathbf{x} = \mathbf{J}\Pi\mathbf{x}$), with a stationary covariance $\mathbf{C}$
solving the Lyapunov equation
$$\Pi\mathbf{J}\mathbf{C} + \mathbf{C}\mathbf{J}^T\Pi + 2k_BT\,\Pi\mathbf{M}\Pi = 0$$
on that complement. Without activity $\mathbf{J} = -\mathbf{M}\mathbf{H}$ ($\mathbf{H}$ the
energy's Hessian, null on $Z$) and the solution is $k_BT\,\mathbf{H}^+$, the Gibbs covariance
of the shape: the fluctuation-dissipation balance. Activity breaks it (paper, section VII).
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._model import ActiveFilament
from ._stability import _pinned, _zero_mode_generators, count_zero_modes
from ._validation import is_concrete

__all__ = [
    "stationary_covariance",
    "gibbs_covariance",
    "entropy_production_rate",
    "solve_lyapunov",
]


def solve_lyapunov(a: jax.Array, q: jax.Array) -> jax.Array:
    r"""The solution $\mathbf{X}$ of $\mathbf{A}\mathbf{X} + \mathbf{X}\mathbf{A}^T +
    \mathbf{Q} = 0$ for a stable (Hurwitz) $\mathbf{A}$, by the Bartels-Stewart method on the
    complex Schur form $\mathbf{A} = \mathbf{U}\mathbf{T}\mathbf{U}^H$: the triangular
    equation $\mathbf{T}\mathbf{Y} + \mathbf{Y}\mathbf{T}^H = -\mathbf{U}^H\mathbf{Q}
    \mathbf{U}$ is solved a column at a time from the last, each a triangular solve.
    Backward stable; $O(n^3)$. `jit`-able on CPU (JAX's Schur decomposition is CPU only);
    not differentiable.

    **Arguments:** `a` `(n, n)` real; `q` `(n, n)` real symmetric.

    **Returns:** `(n, n)` real symmetric.
    """
    n = a.shape[0]
    t, u = jax.scipy.linalg.schur(a.astype(jnp.complex128), output="complex")
    w = -(u.conj().T @ q.astype(jnp.complex128) @ u)
    later = jnp.arange(n)

    def column(i, y):
        k = n - 1 - i
        rhs = w[:, k] - y @ jnp.where(later > k, t[k].conj(), 0.0)
        shifted = t + t[k, k].conj() * jnp.eye(n, dtype=t.dtype)
        return y.at[:, k].set(jax.scipy.linalg.solve_triangular(shifted, rhs, lower=False))

    y = jax.lax.fori_loop(0, n, column, jnp.zeros_like(w))
    x = (u @ y @ u.conj().T).real
    return 0.5 * (x + x.T)


def _coordinates(filament):
    """Index of the dynamical coordinates in the flattened `(3N,)` beads: all, or without the
    pinned bead 1."""
    return np.arange(3 if _pinned(filament) else 0, 3 * filament.n_beads)


def _complement(filament, positions, n_zero_modes):
    """Orthonormal bases `(Z (d, k), Q (d, d - k))` of the rigid modes and their complement,
    in the dynamical coordinates."""
    gens = _zero_mode_generators(filament, positions)
    d = gens.shape[0]
    if n_zero_modes == 0:
        return jnp.zeros((d, 0)), jnp.eye(d)
    u, _, _ = jnp.linalg.svd(gens, full_matrices=True)
    return u[:, :n_zero_modes], u[:, n_zero_modes:]


def _embed(filament, c):
    """A covariance in the dynamical coordinates as `(3N, 3N)` (zeros for a pinned bead 1)."""
    n3 = 3 * filament.n_beads
    idx = _coordinates(filament)
    return jnp.zeros((n3, n3), c.dtype).at[np.ix_(idx, idx)].set(c)


def _linear_dynamics(filament, positions, n_zero_modes):
    """`(J, M, Z, Q, J_max)`: the stability matrix and the constrained mobility `P mu P^T` in
    the dynamical coordinates, the orthonormal bases of the rigid modes and their complement
    (`_complement`), and the largest entry of the whole `(3N, 3N)` stability matrix."""
    idx = _coordinates(filament)
    n3 = 3 * filament.n_beads
    full = filament.velocity_jacobian(positions).reshape(n3, n3)
    mu = filament._mobility_impl(positions)
    p = filament._constraint_projection(mu)
    mobility = (p @ mu @ p.T)[np.ix_(idx, idx)]
    z, q = _complement(filament, positions, n_zero_modes)
    return full[np.ix_(idx, idx)], mobility, z, q, jnp.max(jnp.abs(full))


@eqx.filter_jit
def _stationary_covariance(filament, positions, temperature, n_zero_modes):
    """The covariance `(3N, 3N)`, the entropy production rate, and what `_solve` checks: the
    relative residual, the reduced rates, `max |J Z|`, `max |J|` and the largest speed."""
    jac, mobility, z, q, jac_max = _linear_dynamics(filament, positions, n_zero_modes)
    j_r, d_r = q.T @ jac @ q, temperature * (q.T @ mobility @ q)
    c_r = solve_lyapunov(j_r, 2.0 * d_r)
    c = q @ c_r @ q.T
    c = 0.5 * (c + c.T)
    proj = q @ q.T
    flux = proj @ jac @ c
    residual = flux + flux.T + 2.0 * temperature * proj @ mobility @ proj
    scale = 2.0 * temperature * jnp.max(jnp.abs(mobility))
    checks = {
        "residual": jnp.max(jnp.abs(residual)) / scale,
        "rates": jnp.linalg.eigvals(j_r),
        "drift": jnp.max(jnp.abs(jac @ z)) if n_zero_modes else jnp.zeros(()),
        "jac_max": jac_max,
        "speed": jnp.max(jnp.abs(filament.velocity_unchecked(positions))),
    }
    return _embed(filament, c), _ou_entropy_production(j_r, d_r, c_r), checks


def _ou_entropy_production(a, d, c):
    r"""$\operatorname{tr}(\mathbf{Q}^T\mathbf{D}^{-1}\mathbf{Q}\mathbf{C})$ with
    $\mathbf{Q} = \mathbf{A} + \mathbf{D}\mathbf{C}^{-1}$: the entropy production rate
    of the stationary Ornstein-Uhlenbeck process $d\mathbf{x} = \mathbf{A}\mathbf{x}\,dt
    + \sqrt{2\mathbf{D}}\,d\mathbf{W}$ of covariance $\mathbf{C}$."""
    q = a + d @ jnp.linalg.inv(c)
    return jnp.trace(q.T @ jnp.linalg.solve(d, q @ c))


def entropy_production_rate(
    filament: ActiveFilament,
    positions,
    temperature=1.0,
    *,
    n_zero_modes: int | None = None,
) -> jax.Array:
    r"""The entropy production rate $\dot S/k_B$ (1 / time) of the linearised Brownian filament
    in its stationary state (`stationary_covariance`): zero exactly when detailed balance
    holds (the Gibbs case, $\mathbf{J} = -\mathbf{M}\mathbf{H}$), positive when activity
    breaks it.

    With $\mathbf{A} = \Pi\mathbf{J}\Pi$, $\mathbf{D} = k_BT\,\Pi\mathbf{M}\Pi$ and the
    stationary covariance $\mathbf{C}$ (on the complement of the rigid modes), the
    probability current is $\mathbf{j}(\mathbf{x}) = \mathbf{Q}\mathbf{x}\,p(\mathbf{x})$,
    $\mathbf{Q} = \mathbf{A} + \mathbf{D}\mathbf{C}^{-1}$, and $\dot S/k_B =
    \langle(\mathbf{Q}\mathbf{x})^T\mathbf{D}^{-1}\mathbf{Q}\mathbf{x}\rangle =
    \operatorname{tr}(\mathbf{Q}^T\mathbf{D}^{-1}\mathbf{Q}\mathbf{C})$. In the linear
    theory it does not depend on $k_BT$.

    **Arguments:** as `stationary_covariance`.

    **Returns:** a scalar (1 / time).
    """
    return _solve(filament, positions, temperature, n_zero_modes)[1]


def _check(filament, positions, temperature, n_zero_modes):
    if not isinstance(filament, ActiveFilament):
        raise ValueError(f"`filament` must be an ActiveFilament; got {type(filament)!r}.")
    positions = jnp.asarray(positions, jnp.float64)
    filament.check_positions(positions)
    if is_concrete(temperature) and not (
        math.isfinite(float(temperature)) and float(temperature) > 0
    ):
        raise ValueError(f"`temperature` must be finite and > 0; got {temperature!r}.")
    if n_zero_modes is None:
        if not is_concrete(positions):
            raise ValueError(
                "`n_zero_modes` must be given when `positions` are traced (under jit/vmap)."
            )
        n_zero_modes = count_zero_modes(filament, positions)
    return positions, int(n_zero_modes)


def stationary_covariance(
    filament: ActiveFilament,
    positions,
    temperature,
    *,
    n_zero_modes: int | None = None,
) -> jax.Array:
    r"""The stationary covariance $\mathbf{C}$ of the linearised Brownian filament about a
    stable stationary state (module docstring): the solution of
    $\Pi\mathbf{J}\mathbf{C} + \mathbf{C}\mathbf{J}^T\Pi + 2k_BT\,\Pi\mathbf{M}\Pi = 0$
    on the complement of the rigid modes (`solve_lyapunov`).

    $\mathbf{J}$ is the exact stability matrix (`jaxfil.jacobian`); $\mathbf{M} =
    \mathbf{P}\mu\mathbf{P}^T$ the mobility of the constrained filament, the covariance of
    its Brownian displacements (`ActiveFilament.noise_factor`); $\Pi$ projects out the rigid
    translations and rotations that the model's symmetry allows, which have no stationary
    variance. The linearisation drops the Ito drift of a pinned filament: it shifts the mean at
    $O(k_BT)$ and the covariance only at $O(k_BT^2)$.

    **Arguments:**

    - `filament`: the model, any boundary, fluid and activity.
    - `positions`: a stationary state `(N, 3)` (length), e.g. from `jaxfil.stationary_state`
      or `jaxfil.straight_stationary_state`; it must be linearly stable.
    - `temperature`: $k_BT$ (energy), > 0. $\mathbf{C}$ is proportional to it.
    - `n_zero_modes`: the number of rigid modes; by default counted from the geometry
      (`jaxfil.count_zero_modes`): 5 for a straight free filament, 2 tethered, 0 clamped.

    **Returns:** $\mathbf{C}$, `(3N, 3N)`, bead-major in the flattened bead coordinates
    (row `3 n + i` is component `i` of bead `n`; length^2); zero along the rigid modes and,
    for a pinned filament, for bead 1.

    **Raises:** `ValueError` if `positions` are not stationary (their velocity exceeds
    $10^{-6}$ of the speed of a bond-length displacement, $\max|J|\,b_0$) or the state is
    linearly unstable (a growth rate >= 0: no stationary distribution exists), or the solve
    did not satisfy the equation to $10^{-8}$ of its scale.
    """
    return _solve(filament, positions, temperature, n_zero_modes)[0]


def _solve(filament, positions, temperature, n_zero_modes):
    """`(C, entropy production rate)` of `_stationary_covariance`, after the argument checks
    and, for concrete values, the checks that `stationary_covariance` documents."""
    positions, k = _check(filament, positions, temperature, n_zero_modes)
    c, entropy, checks = _stationary_covariance(
        filament, positions, jnp.asarray(temperature, jnp.float64), k
    )
    if is_concrete(c):
        n3 = 3 * filament.n_beads
        jac_scale = float(checks["jac_max"])
        speed = float(checks["speed"])
        drift, residual = float(checks["drift"]), float(checks["residual"])
        tol = 1e-6 * jac_scale * float(filament.bond_length)
        if speed > tol:
            raise ValueError(
                f"`positions` are not a stationary state: the largest bead speed is {speed:.3e}, "
                f"above {tol:.3e}; solve for one with `jaxfil.stationary_state` first."
            )
        if drift > 1e-6 * jac_scale * math.sqrt(n3):
            raise ValueError(
                f"the rigid modes are not zero modes of the Jacobian here (|J Z| = "
                f"{drift:.3e}); give `n_zero_modes` or a stationary state."
            )
        growth = float(jnp.max(checks["rates"].real))
        if growth >= 0:
            raise ValueError(
                f"the state is linearly unstable (largest growth rate {growth:.3e} >= 0): it "
                "has no stationary distribution."
            )
        if residual > 1e-8:
            raise ValueError(
                f"the Lyapunov solve failed: relative residual {residual:.3e} > 1e-8 "
                "(the state may be too close to its instability threshold)."
            )
    return c, entropy


def gibbs_covariance(
    filament: ActiveFilament,
    positions,
    temperature,
    *,
    n_zero_modes: int | None = None,
) -> jax.Array:
    r"""The Gibbs covariance $k_BT\,\mathbf{H}^+$ of the shape about a minimum of the energy,
    in the coordinates of `stationary_covariance` (its value without activity).

    $\mathbf{H}$ is the Hessian of `ActiveFilament.energy` in the dynamical coordinates (a
    pinned bead 1 held fixed), restricted to the complement of the rigid modes, where it is
    invertible at a minimum; $\mathbf{H}^+$ is its inverse there, zero along the rigid modes.
    It is the covariance of the Boltzmann distribution $\propto e^{-U/k_BT}$ in the harmonic
    approximation, whatever the mobility.

    **Arguments:** as `stationary_covariance`; `positions` `(N, 3)` a minimum of the energy
    (e.g. the straight rest shape).

    **Returns:** `(3N, 3N)` (length^2).
    """
    positions, k = _check(filament, positions, temperature, n_zero_modes)
    return _gibbs_covariance(filament, positions, jnp.asarray(temperature, jnp.float64), k)


@eqx.filter_jit
def _gibbs_covariance(filament, positions, temperature, n_zero_modes):
    idx = _coordinates(filament)
    n3 = 3 * filament.n_beads
    hess = jax.hessian(lambda x: filament._energy_impl(x.reshape(-1, 3)))(positions.reshape(n3))
    _, q = _complement(filament, positions, n_zero_modes)
    h_r = q.T @ hess[np.ix_(idx, idx)] @ q
    c = temperature * q @ jnp.linalg.inv(h_r) @ q.T
    return _embed(filament, 0.5 * (c + c.T))
