r"""Filament potentials (paper Eq. 11): harmonic bonds, bending, WCA self-avoidance.

Every energy is a pure scalar function of the positions `(N, 3)`; forces are $-\nabla U$ by
automatic differentiation (`potential_forces`). The net force and the net torque of every
potential vanish, since each depends only on relative positions and is rotation invariant.
"""

import jax
import jax.numpy as jnp

from ._custom_types import Positions, Scalar, Vectors
from ._geometry import bonds, safe_norm, safe_normalize

__all__ = [
    "bond_energy",
    "bending_energy",
    "clamp_energy",
    "self_avoidance_energy",
    "wca_pair_energy",
    "wca_pair_hessian",
    "potential_forces",
]


def bond_energy(positions: Positions, spring_constant: Scalar, bond_length: Scalar) -> jax.Array:
    r"""Connectivity energy $U^C = \sum_n \frac{k}{2}(|\mathbf{b}_n| - b_0)^2$ (energy).

    **Arguments:** `positions` `(N, 3)`; `spring_constant` $k$ (energy / length^2);
    `bond_length` $b_0$ (length).
    """
    stretch = safe_norm(bonds(positions)) - bond_length
    return 0.5 * spring_constant * jnp.sum(stretch**2)


def _cos_bond_angles(positions):
    bh = safe_normalize(bonds(positions))
    return jnp.sum(bh[1:] * bh[:-1], axis=-1)


def bending_energy(positions: Positions, bending_rigidity: Scalar) -> jax.Array:
    r"""Bending energy $U^E = \bar\kappa\sum_{n=2}^{N-1}(1 - \cos\phi_n)$ (energy).

    $\phi_n$ is the angle between the bonds $\mathbf{b}_{n-1}$ and $\mathbf{b}_n$ meeting at bead
    $n$. Mechanically this discretises a rod of bending rigidity $EI = \bar\kappa b_0$.

    **Arguments:** `positions` `(N, 3)`; `bending_rigidity` $\bar\kappa$ (energy).
    """
    return bending_rigidity * jnp.sum(1.0 - _cos_bond_angles(positions))


def clamp_energy(
    positions: Positions, bending_rigidity: Scalar, clamp_direction: jax.Array
) -> jax.Array:
    r"""Bending energy of a clamp at bead 1,
    $\bar\kappa(1 - \hat{\mathbf{d}}\cdot\hat{\mathbf{b}}_1)$.

    A ghost bead at $\mathbf{R}_1 - b_0\hat{\mathbf{d}}$ before bead 1 makes a bending angle with
    the first bond; $\hat{\mathbf{d}}$ is the fixed clamp direction (Laskar et al. 2013).

    **Arguments:** `positions` `(N, 3)`; `bending_rigidity` $\bar\kappa$; `clamp_direction` `(3,)`
    unit vector.
    """
    b1 = safe_normalize(positions[1] - positions[0])
    return bending_rigidity * (1.0 - jnp.dot(clamp_direction, b1))


def self_avoidance_energy(positions: Positions, strength: Scalar, sigma: Scalar) -> jax.Array:
    r"""Purely repulsive Lennard-Jones (WCA) energy between non-neighbouring beads (energy).

    $U^S = \sum_{|m-n|\ge 2} 4\epsilon[(\sigma/r)^{12} - (\sigma/r)^6] + \epsilon$ for
    $r < 2^{1/6}\sigma$, zero beyond: continuous, with continuous force, at the cut-off.

    **Arguments:** `positions` `(N, 3)`; `strength` $\epsilon$ (energy, >= 0); `sigma`
    $\sigma$ (length; the project's default is $2a$).
    """
    n = positions.shape[0]
    i = jnp.arange(n)
    pairs = (i[None, :] - i[:, None]) >= 2  # each non-neighbouring pair once
    d = positions[:, None, :] - positions[None, :, :]
    u = jax.vmap(jax.vmap(lambda x: wca_pair_energy(x, strength, sigma)))(
        jnp.where(pairs[..., None], d, 2.0 * sigma)
    )
    return jnp.sum(jnp.where(pairs, u, 0.0))


def wca_pair_energy(x, strength: Scalar, sigma: Scalar) -> jax.Array:
    r"""WCA energy of one pair at separation `x` `(3,)`; zero (with zero derivatives) beyond the
    cut-off $2^{1/6}\sigma$ and at `x = 0` handled as infinitely repulsive only if reached."""
    r2 = jnp.sum(x * x)
    cutoff2 = 2.0 ** (1.0 / 3.0) * sigma**2
    active = r2 < cutoff2
    r2_safe = jnp.where(active, r2, cutoff2)
    inv6 = (sigma**2 / r2_safe) ** 3
    return jnp.where(active, 4.0 * strength * (inv6 * inv6 - inv6) + strength, 0.0)


def wca_pair_hessian(x, strength: Scalar, sigma: Scalar) -> jax.Array:
    r"""Closed-form Hessian `(3, 3)` of `wca_pair_energy` at separation `x`:
    $u''(r)\hat{x}\hat{x} + (u'(r)/r)(I - \hat{x}\hat{x})$ inside the cut-off, zero beyond."""
    r2 = jnp.sum(x * x)
    cutoff2 = 2.0 ** (1.0 / 3.0) * sigma**2
    active = r2 < cutoff2
    r2_safe = jnp.where(active, r2, cutoff2)
    inv6 = (sigma**2 / r2_safe) ** 3
    # r u'(r) = 4 eps (-12 s^12/r^12 + 6 s^6/r^6); r^2 u''(r) = 4 eps (156 s^12/r^12 - 42 s^6/r^6)
    du_over_r = 4.0 * strength * (-12.0 * inv6 * inv6 + 6.0 * inv6) / r2_safe
    d2u = 4.0 * strength * (156.0 * inv6 * inv6 - 42.0 * inv6) / r2_safe
    xx = jnp.outer(x, x) / r2_safe
    h = d2u * xx + du_over_r * (jnp.eye(3, dtype=x.dtype) - xx)
    return jnp.where(active, h, 0.0)


def potential_forces(energy, positions: Positions) -> Vectors:
    r"""Forces $\mathbf{F}_n = -\nabla_n U$ of a scalar `energy(positions)`, shape `(N, 3)`."""
    return -jax.grad(energy)(positions)
