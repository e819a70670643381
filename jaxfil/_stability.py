r"""Linear stability of stationary filaments: exact Jacobians, spectra without zero modes,
automatic activity thresholds (paper Sec. V, Fig. 5).

The linearised dynamics about a stationary state $\mathbf{R}^0$ is
$\delta\dot{\mathbf{R}} = \mathbf{J}\,\delta\mathbf{R}$ with $\mathbf{J} = \partial\dot{\mathbf{R}}/
\partial\mathbf{R}|_{\mathbf{R}^0}$ (the exact structured Jacobian of `ActiveFilament.velocity`).
Rigid motions that map stationary states to stationary states span an invariant subspace
$Z$ with $\mathbf{J}Z = 0$: translations and rotations for a free filament, rotations about the
pivot for a tethered one, none for a clamped one. They are removed by projection: with $Q$ an
orthonormal basis of $Z^\perp$, $\mathbf{J}$ is block triangular in the basis $[Z, Q]$, so the
eigenvalues of $Q^T\mathbf{J}Q$ are exactly those of $\mathbf{J}$ without the zero modes.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx

from ._geometry import check_filament_positions
from ._model import ActiveFilament
from ._validation import is_concrete

__all__ = [
    "stationary_state",
    "jacobian",
    "spectrum",
    "count_zero_modes",
    "Spectrum",
    "StationaryState",
]


class StationaryState(eqx.Module):
    """A stationary conformation and how well it solves $\\dot{\\mathbf{R}} = 0$.

    **Fields:** `positions` `(N, 3)`; `residual` (max |velocity| there, length / time);
    `result` (the optimistix result code); `num_steps` (Newton iterations).
    """

    positions: jax.Array
    residual: jax.Array
    result: optx.RESULTS
    num_steps: jax.Array


def _pinned(filament):
    return filament.boundary in ("tethered", "clamped")


def _rest_shape(filament):
    """The straight rest shape from the origin along +x (along `clamp_direction` if clamped)."""
    if filament.boundary == "clamped":
        direction = filament.clamp_direction
    else:
        direction = jnp.array([1.0, 0.0, 0.0])
    return jnp.arange(filament.n_beads)[:, None] * filament.bond_length * direction[None, :]


def stationary_state(
    filament: ActiveFilament,
    positions=None,
    *,
    rtol: float = 1e-12,
    atol: float = 1e-14,
    max_steps: int = 50,
) -> StationaryState:
    r"""The stationary conformation nearest `positions` (default: the straight rest shape).

    Solves $\dot{\mathbf{R}}(\mathbf{R}) = 0$ by Newton's method (`optimistix.Newton`) with
    minimum-norm least-squares steps (`lineax.SVD`), which handle the zero modes of rigid
    motion; bead 1 stays where it is for tethered and clamped filaments. An extensile filament
    stretches non-uniformly: the result is not the rest shape.

    **Arguments:**

    - `filament`: the model.
    - `positions`: `(N, 3)` starting guess; default the straight rest shape along $+x$ (along
      `clamp_direction` when clamped), bead 1 at the origin.
    - `rtol`, `atol`: Newton tolerances on the positions (relative, absolute, length).
    - `max_steps`: Newton iterations allowed.

    **Returns:** a `StationaryState`; check `residual`.
    """
    r0 = _rest_shape(filament) if positions is None else jnp.asarray(positions, jnp.float64)
    check_filament_positions(r0, filament.n_beads)
    pinned = _pinned(filament)
    anchor = r0[0]

    def unpack(y):
        return jnp.concatenate([anchor[None], y], axis=0) if pinned else y

    def residual(y, args):
        v = filament.velocity_unchecked(unpack(y))
        return v[1:] if pinned else v

    y0 = r0[1:] if pinned else r0
    solver = optx.Newton(rtol=rtol, atol=atol, linear_solver=lx.SVD())
    sol = optx.root_find(residual, solver, y0, max_steps=max_steps, throw=False)
    r = unpack(sol.value)
    res = jnp.max(jnp.abs(filament.velocity_unchecked(r)))
    return StationaryState(
        positions=r, residual=res, result=sol.result, num_steps=sol.stats["num_steps"]
    )


def jacobian(filament: ActiveFilament, positions) -> jax.Array:
    r"""The exact stability matrix $\partial\dot{\mathbf{R}}/\partial\mathbf{R}$, `(3N, 3N)`,
    bead-major (row `3 n + i` is component `i` of bead `n`).

    Equal to `jax.jacfwd(filament.velocity)` (tested), computed from the model's structure.
    For a pinned filament the rows of bead 1 vanish.
    """
    check_filament_positions(positions, filament.n_beads)
    n = filament.n_beads
    return filament.velocity_jacobian(jnp.asarray(positions, jnp.float64)).reshape(3 * n, 3 * n)


def _zero_mode_generators(filament, positions):
    """Rigid motions `(d, g)` in the dynamical coordinates: translations and rotations."""
    if filament.boundary == "clamped":
        return jnp.zeros((3 * (filament.n_beads - 1), 0))
    rots = []
    if _pinned(filament):
        rel = positions[1:] - positions[0:1]
    else:
        rel = positions - jnp.mean(positions, axis=0, keepdims=True)
    for k in range(3):
        omega = jnp.zeros(3).at[k].set(1.0)
        rots.append(jnp.cross(jnp.broadcast_to(omega, rel.shape), rel).reshape(-1))
    gens = rots
    if not _pinned(filament):
        n = filament.n_beads
        trans = [jnp.tile(jnp.eye(3)[k], n) for k in range(3)]
        gens = trans + rots
    return jnp.stack(gens, axis=1)


def count_zero_modes(filament: ActiveFilament, positions, rtol: float = 1e-8) -> int:
    """The number of independent rigid zero modes at `positions` (a geometric rank, not an
    eigenvalue cut-off): 6 or 5 (collinear) free, 3 or 2 tethered, 0 clamped."""
    g = np.asarray(_zero_mode_generators(filament, jnp.asarray(positions)))
    if g.shape[1] == 0:
        return 0
    s = np.linalg.svd(g, compute_uv=False)
    return int(np.sum(s > rtol * s[0]))


class Spectrum(eqx.Module):
    """Eigenvalues of the stability matrix with the rigid zero modes projected out.

    **Fields:**

    - `eigenvalues`: `(M,)` complex, sorted by decreasing real part.
    - `modes`: `(M, N, 3)` complex eigenvectors as bead displacements (zero for bead 1 when
      pinned), normalised.
    - `n_zero_modes`: how many rigid modes were removed (static).
    """

    eigenvalues: jax.Array
    modes: jax.Array
    n_zero_modes: int = eqx.field(static=True)


def spectrum(filament: ActiveFilament, positions, *, n_zero_modes: int | None = None) -> Spectrum:
    r"""The spectrum of the stability matrix at a stationary state, zero modes removed.

    **Arguments:**

    - `filament`: the model.
    - `positions`: a stationary state `(N, 3)` (see `stationary_state`).
    - `n_zero_modes`: the number of rigid zero modes; by default counted from the geometry
      (`count_zero_modes`), which needs concrete positions. Give it (e.g. 5 for a straight
      free filament, 2 tethered, 0 clamped) to call `spectrum` under `jit`/`vmap`.

    **Returns:** a `Spectrum`.
    """
    positions = jnp.asarray(positions, jnp.float64)
    check_filament_positions(positions, filament.n_beads)
    if n_zero_modes is None:
        if not is_concrete(positions):
            raise ValueError(
                "`n_zero_modes` must be given when `positions` are traced (under jit/vmap)."
            )
        n_zero_modes = count_zero_modes(filament, positions)
    n = filament.n_beads
    jac = jacobian(filament, positions)
    if _pinned(filament):
        jac = jac[3:, 3:]
    d = jac.shape[0]
    gens = _zero_mode_generators(filament, positions)
    if gens.shape[1] == 0:
        basis = jnp.eye(d)
    else:
        u, _, _ = jnp.linalg.svd(gens, full_matrices=True)
        basis = u[:, n_zero_modes:]  # orthonormal complement of the rigid modes
    reduced = basis.T @ jac @ basis
    w, v = jnp.linalg.eig(reduced)
    order = jnp.argsort(-w.real)
    w, v = w[order], v[:, order]
    # lift the reduced eigenvectors to bead displacements; the Z-components of a true
    # eigenvector of J are not needed to describe the mode's shape in Z-perp
    disp = (basis @ v).T.reshape(-1, n - 1 if _pinned(filament) else n, 3)
    if _pinned(filament):
        disp = jnp.concatenate([jnp.zeros_like(disp[:, :1]), disp], axis=1)
    return Spectrum(eigenvalues=w, modes=disp, n_zero_modes=n_zero_modes)
