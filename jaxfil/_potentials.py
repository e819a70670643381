r"""Filament potentials (paper Eq. 11): harmonic bonds, bending, WCA self-avoidance.

Every energy is a pure scalar function of the positions `(N, 3)`; forces are $-\nabla U$ by
automatic differentiation (`potential_forces`). The net force and the net torque of every
potential vanish, since each depends only on relative positions and is rotation invariant.
"""

import functools

import jax
import jax.numpy as jnp

from ._custom_types import Positions, Scalar, ScalarOrProfile, Vectors
from ._geometry import bonds, safe_norm, safe_normalize
from ._hydro import _eye3, _weighted_separations, resolve_block_size

__all__ = [
    "bond_energy",
    "local_energy_hessian",
    "bending_energy",
    "clamp_energy",
    "self_avoidance_energy",
    "self_avoidance_forces",
    "wca_pair_energy",
    "wca_pair_hessian",
    "potential_forces",
]


@jax.jit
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


def _joint_rigidities(bending_rigidity):
    """The rigidities of the interior joints (beads 2..N-1) from a scalar or an `(N,)` profile."""
    kb = jnp.asarray(bending_rigidity)
    return kb if kb.ndim == 0 else kb[1:-1]


def _clamp_rigidity(bending_rigidity):
    """The rigidity of the clamp's joint at bead 1 from a scalar or an `(N,)` profile."""
    kb = jnp.asarray(bending_rigidity)
    return kb if kb.ndim == 0 else kb[0]


@jax.jit
def bending_energy(positions: Positions, bending_rigidity: ScalarOrProfile) -> jax.Array:
    r"""Bending energy $U^E = \sum_{n=2}^{N-1}\bar\kappa_n(1 - \cos\phi_n)$ (energy).

    $\phi_n$ is the angle between the bonds $\mathbf{b}_{n-1}$ and $\mathbf{b}_n$ meeting at bead
    $n$. Mechanically this discretises a rod of bending rigidity $EI = \bar\kappa b_0$.

    **Arguments:** `positions` `(N, 3)`; `bending_rigidity` $\bar\kappa$ (energy): a scalar, or
    a per-bead profile `(N,)` whose entry $n$ is the rigidity of the joint at bead $n$ (the
    first entry belongs to a clamp's joint, `clamp_energy`; the last has no joint).
    """
    return jnp.sum(_joint_rigidities(bending_rigidity) * (1.0 - _cos_bond_angles(positions)))


@jax.jit
def clamp_energy(
    positions: Positions, bending_rigidity: ScalarOrProfile, clamp_direction: jax.Array
) -> jax.Array:
    r"""Bending energy of a clamp at bead 1,
    $\bar\kappa(1 - \hat{\mathbf{d}}\cdot\hat{\mathbf{b}}_1)$.

    A ghost bead at $\mathbf{R}_1 - b_0\hat{\mathbf{d}}$ before bead 1 makes a bending angle with
    the first bond; $\hat{\mathbf{d}}$ is the fixed clamp direction (Laskar et al. 2013).

    **Arguments:** `positions` `(N, 3)`; `bending_rigidity` $\bar\kappa$ (a scalar, or an
    `(N,)` profile whose first entry is the clamp's); `clamp_direction` `(3,)` unit vector.
    """
    b1 = safe_normalize(positions[1] - positions[0])
    return _clamp_rigidity(bending_rigidity) * (1.0 - jnp.dot(clamp_direction, b1))


def _unit_pair_hessians(u, v, lu, lv):
    r"""Second derivatives of $c = \hat{u}\cdot\hat{v}$ for unit vectors `u`, `v` `(3, *B)` of
    lengths `lu`, `lv` `(*B)`: `(d2c/du du, d2c/dv dv, d2c/du dv)`, each `(3, 3, *B)`."""
    c = jnp.sum(u * v, axis=0)
    eye = _eye3(u)
    uv = u[:, None] * v[None, :]
    vu = v[:, None] * u[None, :]
    uu = u[:, None] * u[None, :]
    vv = v[:, None] * v[None, :]
    c2 = c[None, None]
    huu = -(uv + vu - 3.0 * c2 * uu + c2 * eye) / (lu * lu)[None, None]
    hvv = -(uv + vu - 3.0 * c2 * vv + c2 * eye) / (lv * lv)[None, None]
    huv = (eye - uu - vv + c2 * uv) / (lu * lv)[None, None]
    return huu, hvv, huv


def local_energy_hessian_bands(
    positions: Positions,
    spring_constant: Scalar,
    bond_length: Scalar,
    bending_rigidity: ScalarOrProfile,
    clamp_direction: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    r"""The Hessian of `local_energy_hessian` by its bead-block bands, components leading:
    `(h0, h1, h2)`, each `(3, 3, N)`, with `h_d[i, j, n]` $= \partial^2 U/\partial R_{n,i}
    \partial R_{n+d,j}$ (zero where $n + d \ge N$); the blocks below the diagonal are their
    transposes.

    The energy depends on the bonds only; its bond Hessian $H_b$ is block tridiagonal
    (stretch on the diagonal, each bending angle coupling two neighbouring bonds) and maps to
    the beads as $D^T H_b D$ (bead $n$ is the head of bond $n - 1$ and the tail of bond $n$).

    **Arguments:** as `local_energy_hessian`.
    """
    b = bonds(positions)
    length = safe_norm(b)  # (M,)
    bt = (b / length[:, None]).T  # (3, M)
    eye = jnp.eye(3, dtype=positions.dtype)[:, :, None]
    bb = bt[:, None] * bt[None, :]
    diag = spring_constant * (bb + (1.0 - bond_length / length)[None, None] * (eye - bb))
    # bending angle at each interior bead, between bonds u = b_{j-1} and v = b_j
    huu, hvv, huv = _unit_pair_hessians(bt[:, :-1], bt[:, 1:], length[:-1], length[1:])
    kb = _joint_rigidities(bending_rigidity)  # scalar or (M - 1,) over the last axis
    kb = kb if kb.ndim == 0 else kb[None, None, :]
    huu, hvv, huv = kb * huu, kb * hvv, kb * huv
    diag = diag - (jnp.pad(huu, ((0, 0), (0, 0), (0, 1))) + jnp.pad(hvv, ((0, 0), (0, 0), (1, 0))))
    if clamp_direction is not None:
        d = jnp.asarray(clamp_direction, positions.dtype)[:, None]
        _, h_clamp, _ = _unit_pair_hessians(
            d, bt[:, :1], jnp.ones((1,), positions.dtype), length[:1]
        )
        diag = diag.at[:, :, 0].add(-_clamp_rigidity(bending_rigidity) * h_clamp[:, :, 0])
    off = -huv  # the bond blocks H_b[j, j + 1], (3, 3, M - 1)
    zero = jnp.zeros((3, 3, 1), positions.dtype)
    o_mid = jnp.concatenate([zero, off, zero], -1)  # H_b[n - 1, n], (3, 3, N)
    h0 = (
        jnp.concatenate([zero, diag], -1)  # H_b[n - 1, n - 1]
        + jnp.concatenate([diag, zero], -1)  # H_b[n, n]
        - o_mid
        - jnp.transpose(o_mid, (1, 0, 2))
    )
    h1 = jnp.concatenate([o_mid[..., :-1] - diag + o_mid[..., 1:], zero], -1)
    h2 = jnp.concatenate([-off, zero, zero], -1)
    return h0, h1, h2


def _bands_to_dense(bands):
    r"""The dense `(3, 3, N, N)` matrix (components leading) of `local_energy_hessian_bands`'
    bands, the blocks below the diagonal the transposes of those above."""
    n = bands[0].shape[-1]
    out = 0.0
    for k, band in enumerate(bands):
        shift = jnp.eye(n, k=k, dtype=band.dtype)[None, None]  # [n, n + k]
        out = out + band[..., :, None] * shift
        if k:
            out = out + jnp.transpose(band, (1, 0, 2))[..., None, :] * jnp.swapaxes(shift, 2, 3)
    return out


def local_energy_hessian(
    positions: Positions,
    spring_constant: Scalar,
    bond_length: Scalar,
    bending_rigidity: ScalarOrProfile,
    clamp_direction: jax.Array | None = None,
) -> jax.Array:
    r"""Exact Hessian of `bond_energy + bending_energy` (+ `clamp_energy` when
    `clamp_direction` is given) in closed form, components leading: `(3, 3, N, N)` with
    `[i, j, n, p]` $= \partial^2 U/\partial R_{n,i}\partial R_{p,j}$ (from its bands,
    `local_energy_hessian_bands`).

    **Arguments:** as `bond_energy`, `bending_energy` and `clamp_energy`.
    """
    bands = local_energy_hessian_bands(
        positions, spring_constant, bond_length, bending_rigidity, clamp_direction
    )
    return _bands_to_dense(bands)


def _wca_cutoff_squared(sigma: Scalar) -> jax.Array:
    r"""The square of the WCA cut-off $2^{1/6}\sigma$, beyond which a pair does not interact."""
    return 2.0 ** (1.0 / 3.0) * sigma**2


def _interacting(index, n_beads, chain_length):
    """`(B, N)` mask of the pairs that carry self-avoidance: all but self and bonded pairs.

    `index` `(B,)` are the row beads. With `chain_length = N_c`, the beads form consecutive
    chains of `N_c` beads and only neighbours within one chain are bonded.
    """
    j = jnp.arange(n_beads)[None, :]
    i = index[:, None]
    gap = jnp.abs(i - j)
    real = i < n_beads  # padding rows of the last block interact with nothing
    if chain_length is None:
        return real & (gap >= 2)
    same_chain = (i // chain_length) == (j // chain_length)
    return real & ((gap >= 2) | ((gap == 1) & ~same_chain))


def _wca_block(index, y, positions, strength, sigma, chain_length):
    r"""Energy `(B,)` per row bead (every pair counted in both rows) and the force `(B, 3)`.

    Closed form, one `(B, N)` array per quantity: $U_{nm} = 4\epsilon(s^2 - s) + \epsilon$,
    $s = (\sigma^2/r^2)^3$, and $\mathbf{F}_n = \sum_m c_{nm}(\mathbf{R}_n - \mathbf{R}_m)$
    with $c = -u'(r)/r = 24\epsilon(2s^2 - s)/r^2$, inside the cut-off only. The force's
    reduction is one matrix product, $\mathbf{F}_n = \mathbf{y}_n\sum_m c_{nm} -
    \sum_m c_{nm}\mathbf{R}_m$, in coordinates relative to the block's centroid ($c$ vanishes
    beyond the cut-off, so only partners within the block's reach enter the difference).
    """
    centre = jax.lax.stop_gradient(jnp.mean(y, axis=0, keepdims=True))  # result independent of it
    y = y - centre
    positions = positions - centre
    dx = y[:, 0:1] - positions[None, :, 0]
    dy = y[:, 1:2] - positions[None, :, 1]
    dz = y[:, 2:3] - positions[None, :, 2]
    r2 = dx * dx + dy * dy + dz * dz
    cutoff2 = _wca_cutoff_squared(sigma)
    # double where: excluded and distant pairs never reach the singular formula
    active = _interacting(index, positions.shape[0], chain_length) & (r2 < cutoff2)
    r2s = jnp.where(active, r2, cutoff2)
    inv6 = (sigma**2 / r2s) ** 3
    u = jnp.where(active, 4.0 * strength * (inv6 * inv6 - inv6) + strength, 0.0)
    c = jnp.where(active, 24.0 * strength * (2.0 * inv6 * inv6 - inv6) / r2s, 0.0)
    return jnp.sum(u, axis=1), _weighted_separations(c, y, positions)


@functools.partial(jax.jit, static_argnums=(3, 4))
def _wca_rows(positions, strength, sigma, chain_length, block_size):
    """Per-bead energies `(N,)` and forces `(N, 3)`, directly or in blocks of rows."""
    n = positions.shape[0]
    block = resolve_block_size(block_size, n)
    if block is None or block == n:
        return _wca_block(jnp.arange(n), positions, positions, strength, sigma, chain_length)
    n_blocks = -(-n // block)
    pad = n_blocks * block - n
    # padded rows have indices beyond every bead and are masked out of every pair (no inf,
    # hence no NaN in reverse mode); they are dropped from the result
    padded = jnp.concatenate([positions, jnp.broadcast_to(positions[:1], (pad, 3))])
    index = jnp.arange(n_blocks * block).reshape(n_blocks, block)

    @jax.checkpoint
    def one_block(args):
        idx, y = args
        return _wca_block(idx, y, positions, strength, sigma, chain_length)

    u, f = jax.lax.map(one_block, (index, padded.reshape(n_blocks, block, 3)))
    return u.reshape(-1)[:n], f.reshape(-1, 3)[:n]


def _check_chain_length(chain_length, n):
    if chain_length is None:
        return None
    if isinstance(chain_length, bool) or int(chain_length) != chain_length or chain_length < 2:
        raise ValueError(f"`chain_length` must be None or an int >= 2; got {chain_length!r}.")
    if n % int(chain_length):
        raise ValueError(f"`chain_length` ({chain_length}) must divide the number of beads ({n}).")
    return int(chain_length)


def self_avoidance_energy(
    positions: Positions,
    strength: Scalar,
    sigma: Scalar,
    *,
    chain_length: int | None = None,
    block_size: int | None = None,
) -> jax.Array:
    r"""Purely repulsive Lennard-Jones (WCA) energy between non-neighbouring beads (energy).

    $U^S = \sum_{|m-n|\ge 2} 4\epsilon[(\sigma/r)^{12} - (\sigma/r)^6] + \epsilon$ for
    $r < 2^{1/6}\sigma$, zero beyond: continuous, with continuous force, at the cut-off.

    Evaluated in closed form on `(B, N)` arrays of pair distances, in blocks of `B` rows for
    large `N` (memory $O(BN)$, also under `jax.grad`); `self_avoidance_forces` gives $-\nabla U$
    in closed form.

    **Arguments:**

    - `positions` `(N, 3)`.
    - `strength` $\epsilon$ (energy, >= 0).
    - `sigma` $\sigma$ (length; the project's default is $2a$).
    - `chain_length`: `None` (one chain of `N` beads) or $N_c$: the beads are `N / N_c`
      consecutive chains (a suspension); only neighbours within a chain are excluded.
    - `block_size`: rows per block, as in `jaxfil._hydro.resolve_block_size` (`None`: direct up
      to 256 beads, blocks of 256 rows above; `0`: always direct).
    """
    chain_length = _check_chain_length(chain_length, positions.shape[0])
    u, _ = _wca_rows(positions, strength, sigma, chain_length, block_size)
    return 0.5 * jnp.sum(u)  # every pair appears in two rows


def self_avoidance_forces(
    positions: Positions,
    strength: Scalar,
    sigma: Scalar,
    *,
    chain_length: int | None = None,
    block_size: int | None = None,
) -> Vectors:
    r"""Forces $-\nabla_n U^S$ of `self_avoidance_energy`, `(N, 3)`, in closed form.

    Same arguments as `self_avoidance_energy`. Equal to `-jax.grad` of the energy to round-off
    (tested), without storing the pairs for the reverse pass; differentiable (forward and
    reverse mode) like any JAX function.
    """
    chain_length = _check_chain_length(chain_length, positions.shape[0])
    _, f = _wca_rows(positions, strength, sigma, chain_length, block_size)
    return f


def wca_pair_energy(x, strength: Scalar, sigma: Scalar) -> jax.Array:
    r"""WCA energy of one pair at separation `x` `(3,)`; zero (with zero derivatives) beyond the
    cut-off $2^{1/6}\sigma$ and at `x = 0` handled as infinitely repulsive only if reached."""
    r2 = jnp.sum(x * x)
    cutoff2 = _wca_cutoff_squared(sigma)
    active = r2 < cutoff2
    r2_safe = jnp.where(active, r2, cutoff2)
    inv6 = (sigma**2 / r2_safe) ** 3
    return jnp.where(active, 4.0 * strength * (inv6 * inv6 - inv6) + strength, 0.0)


def wca_pair_hessian(x, strength: Scalar, sigma: Scalar) -> jax.Array:
    r"""Closed-form Hessian of `wca_pair_energy` at separation `x`:
    $u''(r)\hat{x}\hat{x} + (u'(r)/r)(I - \hat{x}\hat{x})$ inside the cut-off, zero beyond.

    `x` is `(3,)` for one pair, or `(3, *B)` (components leading) for a batch of pairs; the result
    is `(3, 3, *B)`.
    """
    r2 = jnp.sum(x * x, axis=0)
    cutoff2 = _wca_cutoff_squared(sigma)
    active = r2 < cutoff2
    r2_safe = jnp.where(active, r2, cutoff2)
    inv6 = (sigma**2 / r2_safe) ** 3
    # r u'(r) = 4 eps (-12 s^12/r^12 + 6 s^6/r^6); r^2 u''(r) = 4 eps (156 s^12/r^12 - 42 s^6/r^6)
    du_over_r = 4.0 * strength * (-12.0 * inv6 * inv6 + 6.0 * inv6) / r2_safe
    d2u = 4.0 * strength * (156.0 * inv6 * inv6 - 42.0 * inv6) / r2_safe
    xx = x[:, None] * x[None, :] / r2_safe[None, None]
    eye = _eye3(x)
    h = d2u[None, None] * xx + du_over_r[None, None] * (eye - xx)
    return jnp.where(active[None, None], h, 0.0)


def potential_forces(energy, positions: Positions) -> Vectors:
    r"""Forces $\mathbf{F}_n = -\nabla_n U$ of a scalar `energy(positions)`, shape `(N, 3)`."""
    return -jax.grad(energy)(positions)
