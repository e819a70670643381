r"""The active filament: bead-spring chain with RPY hydrodynamics and active stresslets.

Equations of motion (Laskar & Adhikari 2015, Eq. 20, with the special cases of section VI):

$$\dot{\mathbf{R}}_n = \sum_m \mu^{TT}_{nm}\cdot\mathbf{F}_m
  - \frac{7a^3}{6}\sum_{m\ne n}\mathcal{F}^0\mathcal{F}^1\nabla\mathbf{G}:\mathbf{s}_m
  + \mathbf{V}^a_n + \sum_{m\ne n}(\text{quadrupole of }\mathbf{V}^a_m),$$

$\mathbf{F}_n = -\nabla_n U + \alpha\mathbf{t}_n$ (+ the tether's constraint force on bead 1),
$\mathbf{s}_n = s_0(\mathbf{p}_n\mathbf{p}_n - \mathbf{I}/3)$ and
$\mathbf{V}^a_n = v_s\mathbf{p}_n$, with the active axis $\mathbf{p}_n = \mathbf{t}_n$ or, in
the paper's general model, fixed in the Frenet frame (`jaxfil.active_axes`).
"""

import copy
import functools
import math
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import _hydro as hydro, wall
from ._custom_types import Points, Positions, ScalarOrProfile, Tensors, Vectors
from ._geometry import (
    _banded_jacobian,
    _tangent_jacobian,
    active_axes,
    bond_lengths,
    check_filament_positions,
    tangents,
)
from ._jacobian import pair_potential_force_jacobian, pair_sum_jacobian
from ._potentials import (
    _bands_to_dense,
    _wca_cutoff_squared,
    bending_energy,
    bond_energy,
    clamp_energy,
    local_energy_hessian_bands,
    self_avoidance_energy,
    self_avoidance_forces,
    wca_pair_energy,
    wca_pair_hessian,
)
from ._validation import check_positions, check_positive, is_concrete

__all__ = ["ActiveFilament"]


NOISE_METHODS = ("cholesky", "lanczos")
"""How the correlated Brownian noise `B xi` is formed (`ActiveFilament.noise_displacement`)."""


def _check_noise(noise, lanczos_iterations, filament):
    if noise not in NOISE_METHODS:
        raise ValueError(f"`noise` must be one of {NOISE_METHODS}; got {noise!r}.")
    if noise == "lanczos":
        n3 = 3 * filament.n_beads
        if int(lanczos_iterations) != lanczos_iterations or not 1 <= lanczos_iterations <= n3:
            raise ValueError(
                f"`lanczos_iterations` must be an integer from 1 to 3N = {n3}; got "
                f"{lanczos_iterations!r}."
            )
        if filament.hydrodynamics != "full" or not filament.faxen:
            raise ValueError(
                "`noise='lanczos'` needs the RPY mobility (`hydrodynamics='full'`, "
                "`faxen=True`): with local hydrodynamics the mobility is diagonal and the "
                "Cholesky factor is exact and cheap; the Oseen mobility has no square root."
            )


@eqx.filter_jit
def _compiled(method, *args):
    """`method(*args)` as one compiled XLA call (cached per model structure and shapes).

    The public methods of `ActiveFilament` go through this, so that calling them eagerly costs
    one compilation instead of dispatching (and compiling) hundreds of small operations; under an
    outer `jit`/`grad`/`vmap` it is an inlined nested call. Internal code calls the
    underscore-prefixed bodies directly.
    """
    return method(*args)


def _lanczos_sqrt(matrix, z, iterations):
    r"""$\mathbf{M}^{1/2}\mathbf{z}$ for a symmetric positive definite `matrix` `(n, n)` from
    `iterations` Lanczos steps started at `z` `(n,)`, with full reorthogonalisation:
    $|\mathbf{z}|\,\mathbf{V}_m\mathbf{T}_m^{1/2}\mathbf{e}_1$ (Chow & Saad, SIAM J. Sci.
    Comput. 36, A588 (2014)). An invariant subspace reached early adds no further directions
    (exact, e.g. for a multiple of the identity)."""
    n = z.shape[0]
    beta0 = jnp.linalg.norm(z)
    basis = jnp.zeros((iterations + 1, n), z.dtype).at[0].set(z / jnp.where(beta0 > 0, beta0, 1))

    def step(j, carry):
        basis, alpha, beta = carry
        w = matrix @ basis[j]
        a = basis[j] @ w
        w = w - basis.T @ (basis @ w)  # twice is enough (rows not yet set are zero)
        w = w - basis.T @ (basis @ w)
        b = jnp.linalg.norm(w)
        grows = b > 1e-12 * jnp.abs(a)  # else an invariant subspace: no new direction
        basis = basis.at[j + 1].set(jnp.where(grows, w / jnp.where(grows, b, 1.0), 0.0))
        return basis, alpha.at[j].set(a), beta.at[j].set(jnp.where(grows, b, 0.0))

    zeros = jnp.zeros(iterations, z.dtype)
    basis, alpha, beta = jax.lax.fori_loop(0, iterations, step, (basis, zeros, zeros))
    off = beta[:-1]
    t = jnp.diag(alpha) + jnp.diag(off, 1) + jnp.diag(off, -1)
    lam, q = jnp.linalg.eigh(t)
    return beta0 * basis[:iterations].T @ (q @ (jnp.sqrt(jnp.clip(lam, 0.0)) * q[0]))


@eqx.filter_custom_jvp
def _velocity(filament, positions):
    return _compiled(ActiveFilament._constrained_velocity, filament, positions)


@_velocity.def_jvp
def _velocity_jvp(primals, tangents):
    filament, positions = primals
    t_filament, t_positions = tangents
    if any(leaf is not None for leaf in jax.tree_util.tree_leaves(t_filament)):
        # parameter tangents by forward mode through the velocity (which also gives the primal)
        out, tangent = eqx.filter_jvp(
            lambda f: f._constrained(positions)[0], (filament,), (t_filament,)
        )
    else:
        out = _velocity(filament, positions)
        tangent = jnp.zeros_like(out)
    if t_positions is not None:
        jac = _compiled(ActiveFilament._velocity_jacobian_impl, filament, positions)
        tangent = tangent + jnp.einsum("nipj,pj->ni", jac, t_positions)
    return out, tangent


BOUNDARIES = ("free", "tethered", "clamped")
HYDRODYNAMICS = ("full", "local")
FLUIDS = ("unbounded", "wall")


def wall_energy(positions, strength, range_, radius):
    r"""Repulsion of the beads by the wall $z = 0$: the WCA potential (`wca_pair_energy`) of
    each sphere's gap $d = z - a$ to the wall, $U = \sum_n 4\epsilon[(\sigma/d_n)^{12} -
    (\sigma/d_n)^6] + \epsilon$ for $0 < d_n < 2^{1/6}\sigma$, zero beyond; it diverges as a
    sphere touches the wall, so beads stay in $z > a$. A scalar (energy)."""
    gap = _wall_gaps(positions, radius)
    u = jax.vmap(lambda x: wca_pair_energy(x, strength, range_), in_axes=1)(gap)
    return jnp.sum(jnp.where(gap[0] > 0, u, 0.0))


def _wall_gaps(positions, radius):
    """The gaps `z - a` as separations along one axis, components leading: `(3, N)`."""
    d = positions[:, 2] - radius
    return jnp.stack([d, jnp.zeros_like(d), jnp.zeros_like(d)])


def _wall_energy_curvature(positions, strength, range_, radius):
    """$d^2U/dz_n^2$ of `wall_energy`, shape `(N,)` (from `wca_pair_hessian`)."""
    gap = _wall_gaps(positions, radius)
    return jnp.where(gap[0] > 0, wca_pair_hessian(gap, strength, range_)[0, 0], 0.0)


def _check_axis(active_axis, n_beads):
    """`active_axis` normalised (`(3,)` or `(N, 3)`), and whether it leaves the tangent."""
    c = jnp.asarray(active_axis, dtype=jnp.float64)
    if c.shape not in ((3,), (n_beads, 3)):
        raise ValueError(
            f"`active_axis` must have shape (3,) or ({n_beads}, 3) (direction cosines "
            f"(alpha, beta, gamma), one row per bead); got shape {c.shape}."
        )
    norm = jnp.linalg.norm(c, axis=-1, keepdims=True)
    if not is_concrete(c):
        return c / norm, True
    if not bool(jnp.all(jnp.isfinite(c))) or bool(jnp.any(norm == 0)):
        raise ValueError(
            f"`active_axis` must be finite and nonzero (every row); got {active_axis!r}."
        )
    c = c / norm
    tangent = bool(np.all(np.asarray(c) == np.array([1.0, 0.0, 0.0])))
    return c, not tangent


def _off_axis(filament):
    """A copy of `filament` that computes its active axes in the Frenet frame
    (`off_axis=True`) whatever their values: for axes set by `eqx.tree_at`, e.g. traced."""
    new = copy.copy(filament)
    object.__setattr__(new, "off_axis", True)
    return new


def _as_float(name, value, *, allow_zero=False, positive=True):
    if positive:
        check_positive(name, value, allow_zero=allow_zero)
    elif np.ndim(value) != 0:
        raise ValueError(f"`{name}` must be a scalar; got shape {np.shape(value)}.")
    elif is_concrete(value) and not math.isfinite(float(value)):
        raise ValueError(f"`{name}` must be finite; got {value!r}.")
    return jnp.asarray(value, dtype=jnp.float64)


# the bonded forces (springs, bending, a clamp, tangential forces) couple beads at most two apart
_FORCE_JACOBIAN_BAND = 2


def _times_tridiagonal(w, e):
    """`w @ e` over the last axis, `(..., P) @ (P, P)`, for a tridiagonal `e` (the tangents'
    `E`: a tangent moves with its bead's neighbours only, also for several filaments side by
    side), as three shifted products instead of a dense `O(P^3)` one."""
    lead = (1,) * (w.ndim - 1)
    out = w * jnp.diagonal(e).reshape(lead + (-1,))
    # e[m + 1, m] w[..., m + 1] and e[m - 1, m] w[..., m - 1] into column m
    lower = w[..., 1:] * jnp.diagonal(e, -1).reshape(lead + (-1,))
    upper = w[..., :-1] * jnp.diagonal(e, 1).reshape(lead + (-1,))
    pad = [(0, 0)] * (w.ndim - 1)
    return out + jnp.pad(lower, pad + [(0, 1)]) + jnp.pad(upper, pad + [(1, 0)])


# Column chunk of `_times_banded`, in beads: each chunk's product is one dense
# `(3P, 3(C + 2w)) @ (3(C + 2w), 3C)` matrix product. Measured (one core, 2026-12-24,
# N = 64): C = 4, 8, 12, 16 took 146, 142, 180, 181 us; gathering the band's mobility
# windows instead, 344 us; the dense product, 348 us.
_BAND_CHUNK_BEADS = 8


def _times_banded_columns(w, e, width, c=_BAND_CHUNK_BEADS):
    """`w @ e` for `w` `(R, P)` and `e` `(P, P)` zero beyond `width` of its diagonal, by
    column chunks of `c`: each one dense product over the rows of `e` it needs (static slices
    of the zero-padded matrices)."""
    p = e.shape[0]
    n_chunks = -(-p // c)
    extra = n_chunks * c - p
    e_pad = jnp.pad(e, ((width, width + extra), (0, extra)))
    w_pad = jnp.pad(w, ((0, 0), (width, width + extra)))
    window = c + 2 * width
    chunks = [
        w_pad[:, j * c : j * c + window] @ e_pad[j * c : j * c + window, j * c : (j + 1) * c]
        for j in range(n_chunks)
    ]
    return jnp.concatenate(chunks, axis=1)[:, :p]


def _times_banded(mobility, k, width):
    r"""`mobility @ k` as `(P, 3, P, 3)`, for `mobility` `(3P, 3P)` and a force Jacobian
    `k` `(P, 3, P, 3)` whose bead blocks within `width` beads of the diagonal are the bonded
    forces' and the rest the pair forces' (WCA, zero unless beads touch).

    The band by column chunks of `_BAND_CHUNK_BEADS` beads: the columns of chunk $J$ take
    the rows of its beads and `width` on either side only, so each chunk is one dense matrix
    product over those rows (static slices of the zero-padded matrices), $O(P^2 (C + 2w))$
    in all rather than $O(P^3)$. The blocks beyond the band by one dense product only when
    one of them is nonzero (a `lax.cond`: under `vmap` both branches run). Exact either way."""
    p = k.shape[0]
    cols = jnp.arange(p)
    far = (jnp.abs(cols[:, None] - cols[None, :]) > width)[:, None, :, None]
    k_near = jnp.where(far, 0.0, k).reshape(3 * p, 3 * p)
    # in components: a band of 3 width, chunks of 3 `_BAND_CHUNK_BEADS` columns
    band = _times_banded_columns(mobility, k_near, 3 * width, 3 * _BAND_CHUNK_BEADS)
    band = band.reshape(p, 3, p, 3)
    k_far = jnp.where(far, k, 0.0)
    return band + jax.lax.cond(
        jnp.any(k_far != 0.0),
        lambda: (mobility @ k_far.reshape(3 * p, 3 * p)).reshape(p, 3, p, 3),
        lambda: jnp.zeros_like(k),
    )


# Beads up to which the force sources' product with the mobility is one dense matrix product
# (which XLA:CPU runs near the core's peak) rather than `_times_banded` (its chunks' products
# smaller, so slower per operation). Whole `velocity_jacobian`, free filament, one core
# (2026-12-24), dense against banded: N = 16 45 / 49 us, 24 91 / 117, 32 163 / 176,
# 48 419 / 392, 64 927 / 744, 96 2658 / 1747, 128 6316 / 3273.
DENSE_SOURCE_PRODUCT_MAX_BEADS = 40

# Row blocks of the per-pair scalar tables (`_pair_scalars`): a loop over them is the only
# boundary XLA:CPU keeps between the tables and the component tables built from them (it
# drops `optimization_barrier`s, and would otherwise evaluate the square roots, divisions and
# radial functions again for each of the nine components, in loops that transpose).
_SCALAR_ROW_BLOCKS = 4


def _pair_scalars(positions, rows, a, eta, faxen, sources):
    r"""The per-pair scalars of the force and stresslet kernels for the target beads `rows`
    `(B,)` against all `P` beads: `(12, B, P)`, zero on the self pairs, namely
    $\hat{x}_{1,2,3}$, the mobility's $A, B$ and their $r$-derivatives, the stresslet
    coupling's $\rho, \tau$ and theirs, and $1/r$ (`x = R_row - R_m`); and `sources`
    `(K, P)`, the per-bead values the tables are built from, passed through unchanged, so
    that they too are materialised before the component tables use them."""
    p = positions.shape[0]
    x = positions[rows].T[:, :, None] - positions.T[:, None, :]  # (3, B, P)
    r, xh, nonzero = hydro._split(x)
    (a_, b_), (da, db) = hydro._radial(lambda q: hydro._tt_coefficients(q, a, eta, faxen), r)
    (rho, tau), (drho, dtau) = hydro._radial(
        lambda q: hydro._stresslet_coefficients(q, a, faxen), r
    )
    inv_r = 1.0 / jnp.where(nonzero, r, 1.0)
    table = jnp.stack([xh[0], xh[1], xh[2], a_, b_, da, db, rho, tau, drho, dtau, inv_r])
    off = rows[:, None] != jnp.arange(p)[None, :]
    return jnp.where(off[None], table, 0.0), sources


def _tangent_pair_tables(positions, forces, t, q, s0, a, eta, faxen):
    r"""The closed-form pair tables of `pair_jacobian_full` for stresslets along the tangents,
    components leading, zero on the self pairs: `(g, k, mu)`, each `(3_i, 3_j, P_n, P_m)`:
    $\partial_{\mathbf{x}}$ of the force and stresslet kernels of source $m$ at target $n$
    ($g$), the stresslet sources' $\sum_a \partial K_i/\partial t_a\,q_{aj}$ ($k$; see
    `jaxfil._hydro._stresslet_tangent_pair_jacobians`, the same expressions regrouped), and
    the mobility's pair blocks ($\mu$).

    The scalars come from `_pair_scalars` in a loop over row blocks, so that they are
    materialised once; the component tables are products of them."""
    p = positions.shape[0]
    nb = _SCALAR_ROW_BLOCKS if p >= 2 * _SCALAR_ROW_BLOCKS else 2
    size = -(-p // nb)
    rows = jnp.minimum(jnp.arange(nb * size), p - 1).reshape(nb, size)
    # the per-bead values (forces, tangents, the tangents' q, s0), (16, P)
    sources = jnp.concatenate([forces.T, t.T, q.reshape(9, p), s0[None, :]])
    sc, sources = jax.lax.map(lambda rw: _pair_scalars(positions, rw, a, eta, faxen, sources), rows)
    sc = jnp.moveaxis(sc, 1, 0).reshape(12, nb * size, p)[:, :p]
    xh = sc[0:3]
    a_, b_, da, db, rho, tau, drho, dtau, inv_r = sc[3:]
    sources = sources[0]
    f, tm = sources[0:3, None, :], sources[3:6, None, :]
    q, sm = sources[6:15].reshape(3, 3, p), sources[15:16]
    xw = xh[0] * f[0] + xh[1] * f[1] + xh[2] * f[2]  # xh . f_m
    c = xh[0] * tm[0] + xh[1] * tm[1] + xh[2] * tm[2]  # xh . t_m
    sigma = sm * (c * c - 1.0 / 3.0)
    # forces: d/dx [A f + B xh (xh . f)]
    b_r = b_ * inv_r
    # stresslets s0 (t t - I/3): d/dx [rho (xh.s.xh) xh + tau s.xh], with u = s.xh
    # = s0 (c t - xh/3), regrouped as xx, x t, t x, t t and identity parts
    s_b, s_c = 2.0 * rho * inv_r, dtau - tau * inv_r
    coef_xx = (db - 2.0 * b_r) * xw + sigma * (drho - 3.0 * rho * inv_r) - sm * (s_b + s_c) / 3.0
    coef_eye = b_r * xw + rho * sigma * inv_r - sm * tau * inv_r / 3.0
    xx = xh[:, None] * xh[None, :]
    eye = jnp.eye(3, dtype=positions.dtype)[:, :, None, None]
    lead = functools.partial(hydro._lead, k=2)  # (P, P) scalars against (3, 3, P, P)
    g = (
        lead(coef_xx) * xx
        + lead(da) * (f[:, None] * xh[None, :])
        + lead(b_r) * (xh[:, None] * f[None, :])
        + lead(s_b * sm * c) * (xh[:, None] * tm[None, :])
        + lead(s_c * sm * c) * (tm[:, None] * xh[None, :])
        + lead(sm * tau * inv_r) * (tm[:, None] * tm[None, :])
        + lead(coef_eye) * eye
    )
    # s0 [(2 rho c xh_i + tau t_i)(xh . q)_j + tau c q_ij]
    qm = q[:, :, None, :]
    lhs = sm[None] * ((2.0 * rho * c)[None] * xh + tau[None] * tm)
    xq = xh[0][None] * qm[0] + xh[1][None] * qm[1] + xh[2][None] * qm[2]
    k = lhs[:, None] * xq[None, :] + lead(sm * tau * c) * qm
    mu = lead(a_) * eye + lead(b_) * xx
    return g, k, mu


def pair_jacobian_full(
    model, positions, forces, force_jacobian, tangent_jacobian, s0, axis_jacobian=None
):
    r"""The Jacobian `(P, 3, P, 3)` of the unconstrained velocity of $P$ beads with full
    hydrodynamics in the unbounded fluid (the pair part at a wall), and their mobility matrix.

    With $\mathbf{x}_{nm} = \mathbf{R}_n - \mathbf{R}_m$ and the closed-form pair
    derivatives of `jaxfil._hydro` evaluated on the whole pair table at once (components
    leading, so that XLA vectorises over pairs; for stresslets along the tangents from
    per-pair scalars computed once, `_tangent_pair_tables`):

    - geometric part: each pair kernel moves with both of its beads,
      $\sum_{m\ne n} \partial_{\mathbf{x}}\mathbf{K}_{nm}(\delta_{np} - \delta_{mp})$;
    - forces: the mobility matrix times the force Jacobian (`_force_sources`: up to
      `DENSE_SOURCE_PRODUCT_MAX_BEADS` one dense product; beyond, `_times_banded`: the bonded
      forces' band of five beads in $O(P^2)$, the pair forces beyond it by a dense product
      only while beads touch);
    - stresslets $s_0(\mathbf{t}\mathbf{t} - \mathbf{I}/3)$: through the tangents,
      $\sum_m \partial\mathbf{K}_{nm}/\partial\mathbf{t}_m\,Q_m E_{mp}$
      (`_tangent_jacobian`), a product with the constant tridiagonal $E$.

    The layout of the work is set by XLA:CPU's fusion (profiled: `jax.profiler` with
    `XLA_FLAGS=--xla_cpu_enable_xprof_traceme=true`): it drops `optimization_barrier`s and
    fuses cheap-looking producers into each consumer, so tables are materialised by a loop
    boundary or by feeding a matrix product, never by a barrier.

    **Arguments:** `model`, an `ActiveFilament` giving $a$, $\eta$, `faxen`, `motile` and
    $v_s$; `positions` `(P, 3)`; `forces` `(P, 3)`, the values in the geometric part (a
    suspension adds its pin forces here); `force_jacobian` `(P, 3, P, 3)`, the Jacobian of
    the forces (without the pins'); `tangent_jacobian`, `(t, q, e)` as `_tangent_jacobian`
    returns them for all $P$ beads (`e` block diagonal for several filaments); `s0` `(P,)`;
    `axis_jacobian`, for active axes off the tangent, `(p (P, 3), dp (P, 3, P, 3))`, the unit
    axes and their Jacobian: the stresslets and swimming velocities then lie along `p`
    (`None`: along the tangents). A unit axis moves normal to itself, so the stresslet
    kernel's derivative in the axis (written for unit axes) needs no trace term.

    **Returns:** `(jacobian (P, 3, P, 3), mobility (3P, 3P))`, the mobility bead-major with
    the self terms $\mathbf{I}/6\pi\eta a$.
    """
    p = positions.shape[0]
    a, eta = model.bead_radius, model.viscosity
    drag = 6.0 * jnp.pi * eta * a
    dtype = positions.dtype
    t, q, e = tangent_jacobian
    if axis_jacobian is None:
        g, d_t, mu = _tangent_pair_tables(positions, forces, t, q, s0, a, eta, model.faxen)
        # geometric part: the row sums as a matrix product (XLA:CPU's reductions over the
        # last axis of these tables run several times slower)
        rowsum = (g.reshape(9 * p, p) @ jnp.ones((p, 1), dtype)).reshape(3, 3, p, 1)
        geo = jnp.eye(p, dtype=dtype)[None, None] * rowsum - g
        # stresslet sources, sum_m d_t[i, j, n, m] e[m, p]: a matrix product here, so that
        # d_t is evaluated once (fused into the shifted products it is evaluated thrice)
        d_e = d_t.reshape(9 * p, p)
        d_e = d_e @ e if p <= DENSE_SOURCE_PRODUCT_MAX_BEADS else _times_banded_columns(d_e, e, 1)
        geo_src = geo + d_e.reshape(3, 3, p, p)
        mobility, src_f = _force_sources(mu, force_jacobian, drag)
        jac = jnp.transpose(geo_src, (2, 0, 3, 1)) + src_f
        return _add_swimming(model, jac, positions, t, q, e, None), mobility
    x = positions.T[:, :, None] - positions.T[:, None, :]  # (3, P_n, P_m)
    off = ~jnp.eye(p, dtype=bool)[None, None]
    g_f, mu = hydro._force_pair_jacobians(x, forces.T[:, None, :], a, eta, faxen=model.faxen)
    axis = t if axis_jacobian is None else axis_jacobian[0]
    # the tangents' case: with q, the stresslet sources' sum_a k_t[i, a, n, m] q[a, j, m] in
    # closed form, (3_i, 3_j, P_n, P_m); off the tangents the kernel's derivative
    # k_t[i, a, n, m] in the axis (both `d_t`)
    g_s, d_t = hydro._stresslet_tangent_pair_jacobians(
        x,
        axis.T[:, None, :],
        s0[None, :],
        a,
        faxen=model.faxen,
        q=q[:, :, None, :] if axis_jacobian is None else None,
    )
    g = jnp.where(off, g_f + g_s, 0.0)  # (3_i, 3_j, P_n, P_m)
    mu = jnp.where(off, mu, 0.0)
    d_t = jnp.where(off, d_t, 0.0)
    geo = jnp.eye(p, dtype=dtype)[None, None] * jnp.sum(g, axis=-1, keepdims=True) - g
    if axis_jacobian is None:
        # stresslet sources: sum_m d_t[i, j, n, m] e[m, p]
        src_s = _times_tridiagonal(d_t, e)
    else:
        # sum_{m, a} k_t[i, a, n, m] dp[m, a, p, j]: one (3P x 3P) product
        k2 = jnp.transpose(d_t, (0, 2, 3, 1)).reshape(3 * p, 3 * p)
        src_s = (k2 @ axis_jacobian[1].reshape(3 * p, 3 * p)).reshape(3, p, p, 3)
        src_s = jnp.transpose(src_s, (0, 3, 1, 2))
    # force sources: (mobility matrix) @ (force Jacobian). The barrier asks for the tables
    # materialised before the transposes (a transposing loop fused with its producers
    # recomputes them element by element); XLA:CPU drops it (see the docstring)
    mu, geo_src = jax.lax.optimization_barrier((mu, geo + src_s))
    mobility, src_f = _force_sources(mu, force_jacobian, drag)
    jac = jnp.transpose(geo_src, (2, 0, 3, 1)) + src_f
    return _add_swimming(model, jac, positions, t, q, e, axis_jacobian), mobility


def _force_sources(mu, force_jacobian, drag):
    """The mobility `(3P, 3P)` (bead-major, self terms `I / drag`) from its pair blocks `mu`
    `(3, 3, P, P)`, and its product with the force Jacobian `(P, 3, P, 3)`: one dense product
    up to `DENSE_SOURCE_PRODUCT_MAX_BEADS`, `_times_banded` beyond."""
    p = mu.shape[-1]
    mobility = jnp.transpose(mu, (2, 0, 3, 1)).reshape(3 * p, 3 * p)
    mobility = mobility + jnp.eye(3 * p, dtype=mu.dtype) / drag
    if p <= DENSE_SOURCE_PRODUCT_MAX_BEADS:
        src_f = (mobility @ force_jacobian.reshape(3 * p, 3 * p)).reshape(p, 3, p, 3)
    else:
        src_f = _times_banded(mobility, force_jacobian, _FORCE_JACOBIAN_BAND)
    return mobility, src_f


def _add_swimming(model, jac, positions, t, q, e, axis_jacobian):
    """`jac` plus the Jacobian of the motile beads' quadrupole flows (when `model.motile`)."""
    if not model.motile:
        return jac
    a = model.bead_radius
    q_kernel = functools.partial(hydro._pair_velocity_from_quadrupole, a=a)
    q_jac = functools.partial(hydro._quadrupole_pair_jacobians, a=a)
    if axis_jacobian is None:
        axis, d_swim = t, model._swimming_jacobian(q, e)
    else:
        axis, d_swim = axis_jacobian[0], model.self_propulsion * axis_jacobian[1]
    return jac + pair_sum_jacobian(
        q_kernel, positions, model.self_propulsion * axis, d_swim, lambda w: w, q_jac
    )


def wall_image_jacobian(model, positions, forces, force_jacobian, stresslets_fn, swimming_fn):
    """Jacobian `(P, 3, P, 3)` of the image part of the unconstrained velocity of $P$ beads
    above the wall (forces, stresslets, quadrupoles), exact (`jaxfil.wall.image_sum_jacobian`).

    `forces` `(P, 3)` enter the geometric part and `force_jacobian` `(P, 3, P, 3)` the source
    part (as in `pair_jacobian_full`); `stresslets_fn` `(P, 3) -> (P, 3, 3)` and
    `swimming_fn` `(P, 3) -> (P, 3)` are bead-local, their Jacobians taken by `jax.jacfwd`
    ($3P$ tangents through $O(P)$ work).
    """
    a, eta = model.bead_radius, model.viscosity
    kf, sf = wall.force_image_kernel(a, model.faxen)
    jac = wall.image_sum_jacobian(kf, positions, forces, force_jacobian, sf)
    jac = jac / (8.0 * jnp.pi * eta)

    def s6(p):
        return wall._sym6(stresslets_fn(p))

    ks, ss = wall.stresslet_image_kernel(a, model.faxen)
    ds = jax.jacfwd(s6)(positions)
    jac = jac + hydro.STRESSLET_PREFACTOR * a**3 * wall.image_sum_jacobian(
        ks, positions, s6(positions), ds, ss
    )
    if model.motile:
        dq = jax.jacfwd(swimming_fn)(positions)
        jac = jac - 0.25 * a**3 * wall.image_sum_jacobian(
            wall.images.quadrupole_velocity, positions, swimming_fn(positions), dq, a
        )
    return jac


def full_velocity_jacobian(
    model,
    positions,
    forces,
    force_jacobian,
    tangent_jacobian,
    s0,
    stresslets_fn,
    swimming_fn,
    pins=None,
    pin_forces=None,
    axis_jacobian=None,
):
    """The exact Jacobian `(P, 3, P, 3)` of the velocities of $P$ beads with full
    hydrodynamics in the model's fluid: `pair_jacobian_full`, plus `wall_image_jacobian` at a
    wall, plus for pinned beads (`pins`, indices; `pin_forces` `(len(pins), 3)`, their values)
    the pin forces as sources in the geometric parts and their response (`pin_response`).
    Shared by `ActiveFilament` at the wall and `Suspension`; arguments as in
    `pair_jacobian_full` and `wall_image_jacobian`."""
    if pins is not None:
        forces = forces.at[pins].add(pin_forces)  # the pins' forces enter the geometric part
    jac, mobility = pair_jacobian_full(
        model, positions, forces, force_jacobian, tangent_jacobian, s0, axis_jacobian
    )
    if model.fluid == "wall":
        jac = jac + wall_image_jacobian(
            model, positions, forces, force_jacobian, stresslets_fn, swimming_fn
        )
    if pins is None:
        return jac
    if model.fluid == "wall":
        a, eta = model.bead_radius, model.viscosity
        kf, sf = wall.force_image_kernel(a, model.faxen)
        mobility = mobility + wall._image_blocks(kf, positions, sf) / (8.0 * jnp.pi * eta)
    return pin_response(jac, mobility, pins)


def pin_response(jacobian, mobility, pins):
    r"""The Jacobian of pinned beads' velocities with the pin forces' response added.

    The pins hold $\mathbf{V}_p + \mu_{pp}\mathbf{F}^c = 0$ at every configuration, so
    $\partial\mathbf{F}^c = -\mu_{pp}^{-1}\,\partial\mathbf{V}_p$, the pins' rows of
    `jacobian` (taken with $\mathbf{F}^c$ held as a source in its geometric parts); it moves
    every bead through the mobility columns $\mu_{np}$. Shared by a pinned `ActiveFilament`
    at the wall and a `Suspension` of pinned filaments (the joint pins).

    **Arguments:** `jacobian` `(P, 3, P, 3)`; `mobility` `(3P, 3P)` bead-major; `pins`, the
    pinned beads' indices (a NumPy integer array).

    **Returns:** `(P, 3, P, 3)`, the pins' rows zero.
    """
    p, m = jacobian.shape[0], len(pins)
    columns = mobility.reshape(p, 3, p, 3)[:, :, pins].reshape(3 * p, 3 * m)
    mu_pp = columns.reshape(p, 3, 3 * m)[pins].reshape(3 * m, 3 * m)
    d_fc = -jnp.linalg.solve(mu_pp, jacobian[pins].reshape(3 * m, 3 * p))
    jacobian = jacobian + (columns @ d_fc).reshape(p, 3, p, 3)
    return jacobian.at[pins].set(0.0)


class ActiveFilament(eqx.Module):
    r"""A minimally active filament (Laskar & Adhikari 2015), with its special cases.

    Built from named physical parameters; every float parameter is a JAX array leaf, so the
    model can be differentiated with respect to any of them (`eqx.filter_grad`) and changing a
    value never triggers recompilation. Defaults are the paper's, in units of the bead radius
    with $\eta = 1/6$ (so $6\pi\eta a = \pi$).

    **Arguments:**

    - `n_beads`: number of beads $N$, >= 3.
    - `bead_radius`: $a$ (length), > 0.
    - `bond_length`: rest bond length $b_0$ (length), > 0; the straight rest shape must be clear
      of self-avoidance, $2b_0 \ge 2^{1/6}\sigma$.
    - `spring_constant`: $k$ (energy / length^2), > 0.
    - `bending_rigidity`: $\bar\kappa$ of $U^E = \bar\kappa(1-\cos\phi)$ (energy), > 0: a
      scalar, or a per-bead profile of shape `(N,)` whose entry $n$ is the rigidity of the
      joint at bead $n$ (the angle between the bonds meeting there, $n = 2..N-1$; entry 1 is the
      clamp's joint and enters only for `"clamped"`; entry $N$ has no joint and never enters).
      The paper's bending rigidity, used in the activity number, is $\kappa = \bar\kappa/b_0$
      (the mean over the joints for a profile); the mechanical rigidity of the discretised rod
      is $EI = \bar\kappa b_0$.
    - `viscosity`: $\eta$, > 0.
    - `stresslet`: $s_0$ (1 / time), a scalar or a per-bead profile of shape `(N,)`. $s_0 > 0$ is
      extensile, $s_0 < 0$ contractile.
    - `boundary`: `"free"`, `"tethered"` (bead 1 pinned, free to turn; the constraint force is
      solved with hydrodynamic interactions, Appendix B) or `"clamped"` (bead 1 pinned and the
      first bond held along `clamp_direction` by a ghost bead carrying bending energy).
    - `hydrodynamics`: `"full"` (all pairs) or `"local"` (every $m\ne n$ term deleted; the
      stresslets then produce no motion at all).
    - `faxen`: keep the finite-size Faxen corrections (`False`: Jayaraman et al. 2012).
    - `self_avoidance_strength`: WCA $\epsilon$ (energy), >= 0 (0 switches it off).
    - `self_avoidance_range`: WCA $\sigma$ (length), > 0; default $2a$.
    - `self_propulsion`: $v_s$ (length / time): motile beads swimming along the active axis
      (the tangent by default), $\mathbf{V}^a_n = v_s\mathbf{p}_n$, with their
      degenerate-quadrupole flows when `hydrodynamics="full"` (Chelakkot et al. 2014 use
      `hydrodynamics="local"`).
    - `tangential_force`: $\alpha$ (force): tangential active forces $\alpha\mathbf{t}_n$ on
      passive beads (Jiang & Hou 2014, with `stresslet=0`).
    - `clamp_direction`: `(3,)` direction of the clamped first bond (normalised); default $+x$
      in the unbounded fluid, $+z$ (standing on the wall) with `fluid="wall"`.
    - `fluid`: `"unbounded"`, or `"wall"`: a plane no-slip wall at $z = 0$ with the fluid in
      $z > 0$ (`jaxfil.wall`: Blake's image system with Rotne-Prager-Blake corrections, the
      self images included), and the wall potential below; needs `hydrodynamics="full"`.
      Every bead must start above $z = a$; a clamped filament is a cilium.
    - `wall_strength`: $\epsilon_w$ (energy), >= 0, of the WCA repulsion of each sphere's gap
      $z - a$ to the wall (`jaxfil._model.wall_energy`); used with `fluid="wall"` only.
    - `wall_range`: $\sigma_w$ (length), > 0, its range (repulsion for gaps below
      $2^{1/6}\sigma_w$); default $a$.
    - `active_axis`: the direction cosines $(\alpha, \beta, \gamma)$ of each bead's active
      axis $\mathbf{p}_n = \alpha\mathbf{t}_n + \beta\mathbf{n}_n + \gamma\mathbf{b}_n$ in
      the Frenet frame (the paper's general model, section III): `(3,)`, or per bead `(N, 3)`;
      each row finite and nonzero, normalised here. The stresslets are
      $s_0(\mathbf{p}\mathbf{p} - \mathbf{I}/3)$ and motile beads swim along $\mathbf{p}$
      (the tangential forces stay along $\mathbf{t}$). The default $(1, 0, 0)$ is the
      tangent-only model, computed exactly as without this argument. Where the filament is
      nearly straight the Frenet frame is regularised (`jaxfil.active_axes`): the axes turn
      continuously onto $\pm\mathbf{t}$ as the curvature falls below `axis_curvature_scale`.
    - `axis_curvature_scale`: that curvature $\varepsilon$ (1 / length), > 0; default
      $10^{-3}/a$. Used only for an axis off the tangent.
    """

    n_beads: int = eqx.field(static=True)
    bead_radius: jax.Array
    bond_length: jax.Array
    spring_constant: jax.Array
    bending_rigidity: jax.Array
    viscosity: jax.Array
    stresslet: jax.Array
    self_avoidance_strength: jax.Array
    self_avoidance_range: jax.Array
    self_propulsion: jax.Array
    tangential_force: jax.Array
    clamp_direction: jax.Array
    wall_strength: jax.Array
    wall_range: jax.Array
    active_axis: jax.Array
    axis_curvature_scale: jax.Array
    boundary: str = eqx.field(static=True)
    hydrodynamics: str = eqx.field(static=True)
    faxen: bool = eqx.field(static=True)
    motile: bool = eqx.field(static=True)
    fluid: str = eqx.field(static=True, default="unbounded")
    off_axis: bool = eqx.field(static=True, default=False)

    def __init__(
        self,
        n_beads: int = 32,
        bead_radius: float = 1.0,
        bond_length: float = 4.0,
        spring_constant: float = 1.0,
        bending_rigidity: float = 0.4,
        viscosity: float = 1.0 / 6.0,
        stresslet: ScalarOrProfile = 0.3,
        boundary: Literal["free", "tethered", "clamped"] = "free",
        hydrodynamics: Literal["full", "local"] = "full",
        *,
        faxen: bool = True,
        self_avoidance_strength: float = 1.0,
        self_avoidance_range: float | None = None,
        self_propulsion: float = 0.0,
        tangential_force: float = 0.0,
        clamp_direction=None,
        fluid: Literal["unbounded", "wall"] = "unbounded",
        wall_strength: float = 1.0,
        wall_range: float | None = None,
        active_axis=(1.0, 0.0, 0.0),
        axis_curvature_scale: float | None = None,
    ):
        if isinstance(n_beads, bool) or int(n_beads) != n_beads or n_beads < 3:
            raise ValueError(f"`n_beads` must be an integer >= 3; got {n_beads!r}.")
        if boundary not in BOUNDARIES:
            raise ValueError(f"`boundary` must be one of {BOUNDARIES}; got {boundary!r}.")
        if hydrodynamics not in HYDRODYNAMICS:
            raise ValueError(
                f"`hydrodynamics` must be one of {HYDRODYNAMICS}; got {hydrodynamics!r}."
            )
        if fluid not in FLUIDS:
            raise ValueError(f"`fluid` must be one of {FLUIDS}; got {fluid!r}.")
        if fluid == "wall" and hydrodynamics != "full":
            raise ValueError(
                "`fluid='wall'` needs `hydrodynamics='full'` (the wall acts on the beads through "
                "the hydrodynamic images); got `hydrodynamics='local'`."
            )
        self.fluid = fluid
        self.n_beads = int(n_beads)
        self.boundary = boundary
        self.hydrodynamics = hydrodynamics
        self.faxen = bool(faxen)
        self.bead_radius = _as_float("bead_radius", bead_radius)
        self.bond_length = _as_float("bond_length", bond_length)
        self.spring_constant = _as_float("spring_constant", spring_constant)
        kb = jnp.asarray(bending_rigidity, dtype=jnp.float64)
        if kb.shape not in ((), (self.n_beads,)):
            raise ValueError(
                f"`bending_rigidity` must be a scalar or have shape ({self.n_beads},) (one value "
                f"per bead, the joint at that bead); got shape {kb.shape}."
            )
        if is_concrete(kb) and not bool(jnp.all(jnp.isfinite(kb) & (kb > 0))):
            raise ValueError(
                "`bending_rigidity` must be finite and > 0 (every entry of a profile); got "
                f"{bending_rigidity!r}."
            )
        self.bending_rigidity = kb
        self.viscosity = _as_float("viscosity", viscosity)
        self.self_avoidance_strength = _as_float(
            "self_avoidance_strength", self_avoidance_strength, allow_zero=True
        )
        if self_avoidance_range is None:
            self_avoidance_range = 2.0 * self.bead_radius
        self.self_avoidance_range = _as_float("self_avoidance_range", self_avoidance_range)
        self.self_propulsion = _as_float("self_propulsion", self_propulsion, positive=False)
        self.tangential_force = _as_float("tangential_force", tangential_force, positive=False)
        self.motile = not (is_concrete(self_propulsion) and float(self_propulsion) == 0.0)

        s0 = jnp.asarray(stresslet, dtype=jnp.float64)
        if s0.shape not in ((), (self.n_beads,)):
            raise ValueError(
                f"`stresslet` must be a scalar or have shape ({self.n_beads},) (one value per "
                f"bead); got shape {s0.shape}."
            )
        if is_concrete(s0) and not bool(jnp.all(jnp.isfinite(s0))):
            raise ValueError("`stresslet` must be finite.")
        self.stresslet = s0

        if clamp_direction is None:
            clamp_direction = (0.0, 0.0, 1.0) if fluid == "wall" else (1.0, 0.0, 0.0)
        d = jnp.asarray(clamp_direction, dtype=jnp.float64)
        if d.shape != (3,):
            raise ValueError(f"`clamp_direction` must have shape (3,); got shape {d.shape}.")
        if is_concrete(d):
            norm = float(jnp.linalg.norm(d))
            if not (math.isfinite(norm) and norm > 0):
                raise ValueError("`clamp_direction` must be a finite, non-zero vector.")
        self.clamp_direction = d / jnp.linalg.norm(d)
        self.wall_strength = _as_float("wall_strength", wall_strength, allow_zero=True)
        if wall_range is None:
            wall_range = self.bead_radius
        self.wall_range = _as_float("wall_range", wall_range)
        self.active_axis, self.off_axis = _check_axis(active_axis, self.n_beads)
        if axis_curvature_scale is None:
            axis_curvature_scale = 1e-3 / self.bead_radius
        self.axis_curvature_scale = _as_float("axis_curvature_scale", axis_curvature_scale)

        if is_concrete((self.bond_length, self.self_avoidance_range, self.self_avoidance_strength)):
            reach = 2.0 ** (1.0 / 6.0) * float(self.self_avoidance_range)
            if float(self.self_avoidance_strength) > 0 and 2.0 * float(self.bond_length) < reach:
                raise ValueError(
                    f"`bond_length` must be >= 2^(1/6) * self_avoidance_range / 2 = "
                    f"{reach / 2:.6g}, so that the straight rest shape is free of self-avoidance "
                    f"forces; got {float(self.bond_length)!r}."
                )

    # ------------------------------------------------------------------------------------------
    # Derived parameters.

    @property
    def contour_length(self) -> jax.Array:
        r"""$L = (N - 1) b_0$, the contour length of the straight filament at rest (length)."""
        return (self.n_beads - 1) * self.bond_length

    @property
    def kappa(self) -> jax.Array:
        r"""The paper's bending rigidity $\kappa = \bar\kappa / b_0$ (used in $\mathcal{A}_s$); for
        a rigidity profile, $\bar\kappa$ is its mean over the joints that act (beads 2..N-1, and
        bead 1 when clamped)."""
        kb = self.bending_rigidity
        if kb.ndim == 1:
            kb = jnp.mean(kb[: self.n_beads - 1] if self.boundary == "clamped" else kb[1:-1])
        return kb / self.bond_length

    @property
    def activity_number(self) -> jax.Array:
        r"""$\mathcal{A}_s = L s_0 / \kappa$ (dimensionless); the mean $s_0$ for a profile."""
        return self.contour_length * jnp.mean(self.stresslet) / self.kappa

    @classmethod
    def from_activity_number(cls, activity_number: float, **kwargs) -> "ActiveFilament":
        r"""Build a filament whose uniform stresslet gives the activity number $\mathcal{A}_s$.

        $s_0 = \mathcal{A}_s\kappa/L = \mathcal{A}_s\bar\kappa/((N-1)b_0^2)$. The other keyword
        arguments are those of `ActiveFilament`; `stresslet` may not be given.
        """
        if "stresslet" in kwargs:
            raise ValueError("Give either `activity_number` or `stresslet`, not both.")
        if is_concrete(activity_number) and not math.isfinite(float(activity_number)):
            raise ValueError(f"`activity_number` must be finite; got {activity_number!r}.")
        template = cls(**kwargs, stresslet=0.0)
        s0 = activity_number * template.kappa / template.contour_length
        return eqx.tree_at(lambda f: f.stresslet, template, jnp.asarray(s0, jnp.float64))

    # ------------------------------------------------------------------------------------------
    # Potentials and active terms.

    def _local_energy(self, positions):
        """Bonds, bending and the clamp: the chain-local part of the energy."""
        u = bond_energy(positions, self.spring_constant, self.bond_length)
        u = u + bending_energy(positions, self.bending_rigidity)
        if self.boundary == "clamped":
            u = u + clamp_energy(positions, self.bending_rigidity, self.clamp_direction)
        if self.fluid == "wall":
            u = u + wall_energy(positions, self.wall_strength, self.wall_range, self.bead_radius)
        return u

    def _self_avoidance_energy(self, positions):
        return self_avoidance_energy(
            positions, self.self_avoidance_strength, self.self_avoidance_range
        )

    def energy(self, positions: Positions) -> jax.Array:
        r"""Total potential energy $U = U^C + U^E + U^S$ (+ the clamp's bending term), a scalar."""
        return _compiled(ActiveFilament._energy_impl, self, positions)

    def _energy_impl(self, positions: Positions) -> jax.Array:
        return self._local_energy(positions) + self._self_avoidance_energy(positions)

    def _local_forces(self, positions):
        """Forces that depend on beads at most two bonds away (bonds, bending, clamp, alpha t)."""
        f = -jax.grad(self._local_energy)(positions)
        return f + self.tangential_force * tangents(positions)

    def forces(self, positions: Positions) -> Vectors:
        r"""Forces on the beads, $-\nabla_n U + \alpha\mathbf{t}_n$, shape `(N, 3)`.

        The tether's constraint force is not included (see `constraint_force`).
        """
        return _compiled(ActiveFilament._forces_impl, self, positions)

    def _forces_impl(self, positions: Positions) -> Vectors:
        # closed form, blocked over rows for large N: no dense (N, N, 3) pair arrays, no tape
        wca = self_avoidance_forces(
            positions, self.self_avoidance_strength, self.self_avoidance_range
        )
        return self._local_forces(positions) + wca

    def _force_jacobian_parts(self, positions):
        """The parts of the force Jacobian: the bands of the chain energy's Hessian
        (`local_energy_hessian_bands`), the WCA pairs' `(3, 3, N, N)` (zero, and not
        evaluated, while no pair is inside the cut-off), and the tangents' `(q, e)`."""
        clamp = self.clamp_direction if self.boundary == "clamped" else None
        bands = local_energy_hessian_bands(
            positions, self.spring_constant, self.bond_length, self.bending_rigidity, clamp
        )
        _, q, e = _tangent_jacobian(positions)
        n = self.n_beads
        i = jnp.arange(n)
        pairs = jnp.abs(i[:, None] - i[None, :]) >= 2
        sigma = self.self_avoidance_range
        x = positions.T[:, :, None] - positions.T[:, None, :]
        r2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2]
        touching = jnp.any(pairs & (r2 < _wca_cutoff_squared(sigma)))
        # the pair part only when some pair is inside the cut-off (under `vmap` both run)
        wca = jax.lax.cond(
            touching,
            lambda: pair_potential_force_jacobian(
                lambda x: wca_pair_hessian(x, self.self_avoidance_strength, sigma),
                positions,
                pairs,
            ),
            lambda: jnp.zeros((3, 3, n, n), positions.dtype),
        )
        return bands, wca, q, e

    def _wall_curvature(self, positions):
        return _wall_energy_curvature(
            positions, self.wall_strength, self.wall_range, self.bead_radius
        )

    def _force_jacobian_soa(self, positions):
        """Exact Jacobian of `forces` in closed form, components leading: `(3, 3, N, N)` with
        `[i, j, m, p]` = dF_{m,i}/dR_{p,j} (bonds, bending, clamp, alpha t, WCA pairs)."""
        bands, wca, q, e = self._force_jacobian_parts(positions)
        hessian = _bands_to_dense(bands)
        jac = wca - hessian + self.tangential_force * (q[..., None] * e[None, None])
        if self.fluid == "wall":
            jac = jac.at[2, 2].add(-jnp.diag(self._wall_curvature(positions)))
        return jac

    def _force_jacobian(self, positions):
        """Exact `(N, 3, N, 3)` Jacobian of `forces`: the bonded band's blocks scattered into
        the WCA pairs' part. (Built by broadcasting in this layout, XLA:CPU would evaluate the
        bands' expressions again for each element of the output.)"""
        bands, wca, q, e = self._force_jacobian_parts(positions)
        n = self.n_beads
        jac = jnp.transpose(wca, (2, 0, 3, 1))  # the cond's result is materialised: a copy
        qb = self.tangential_force * jnp.transpose(q, (2, 0, 1))  # (N, 3, 3): alpha q_n
        rows = np.arange(n)
        for k in range(-2, 3):
            m = rows[: n - abs(k)]
            a, b = (m, m + k) if k >= 0 else (m - k, m)  # the blocks (a, b) = (n, n + k)
            band = bands[abs(k)][..., : n - abs(k)]
            hess = jnp.transpose(band, (2, 0, 1) if k >= 0 else (2, 1, 0))  # H_(a, b)
            block = -hess
            if abs(k) <= 1:  # alpha dt_a/dR_b = alpha q_a e_(a, b): e is tridiagonal
                block = block + qb[a] * e[a, b][:, None, None]
            jac = jac.at[a, :, b, :].add(block)
        if self.fluid == "wall":
            c = self._wall_curvature(positions)
            jac = jac.at[rows, 2, rows, 2].add(-c)
        return jac

    def active_axes(self, positions: Positions) -> Vectors:
        r"""The unit active axes $\mathbf{p}_n$, shape `(N, 3)`: the tangents, or for an
        `active_axis` off the tangent the regularised Frenet axes of `jaxfil.active_axes`."""
        return _compiled(ActiveFilament._axes_impl, self, positions)

    def _axes_impl(self, positions):
        if not self.off_axis:
            return tangents(positions)
        return active_axes(positions, self.active_axis, self.axis_curvature_scale)

    def _axis_jacobian(self, positions):
        """`None` for tangent axes; else `(p (N, 3), dp (N, 3, N, 3))`, exact (a colouring
        of the chain's five-bead band, `jaxfil._geometry._banded_jacobian`)."""
        if not self.off_axis:
            return None
        return _banded_jacobian(self._axes_impl, positions, 2)

    def stresslets(self, positions: Positions) -> Tensors:
        r"""Active stresslets $\mathbf{s}_n = s_0(\mathbf{p}_n\mathbf{p}_n - \mathbf{I}/3)$
        along the active axes (the tangents by default), shape `(N, 3, 3)` (1 / time)."""
        return _compiled(ActiveFilament._stresslets_impl, self, positions)

    def _stresslets_impl(self, positions: Positions) -> Tensors:
        t = self._axes_impl(positions)
        s0 = jnp.broadcast_to(self.stresslet, (self.n_beads,))
        tt = t[:, :, None] * t[:, None, :]
        return s0[:, None, None] * (tt - jnp.eye(3)[None] / 3.0)

    def swimming_velocities(self, positions: Positions) -> Vectors:
        r"""Self-propulsion $\mathbf{V}^a_n = v_s\mathbf{p}_n$ along the active axes (the
        tangents by default), shape `(N, 3)` (length / time)."""
        return self.self_propulsion * self._axes_impl(positions)

    # ------------------------------------------------------------------------------------------
    # Velocities.

    @property
    def _kernels(self):
        """The hydrodynamic kernels of the model's fluid: `jaxfil._hydro` (unbounded) or
        `jaxfil.wall`, whose compiled bodies (`_velocity_from_forces`, `_flow_from_forces`, ...)
        take the same arguments."""
        return wall if self.fluid == "wall" else hydro

    def _mobility_times(self, positions, forces):
        a, eta = self.bead_radius, self.viscosity
        if self.hydrodynamics == "local":
            return forces / (6.0 * jnp.pi * eta * a)
        return self._kernels._velocity_from_forces(positions, forces, a, eta, self.faxen, None)

    def _active_velocity(self, positions):
        a = self.bead_radius
        v = jnp.zeros_like(positions)
        if self.hydrodynamics == "full":
            s = self._stresslets_impl(positions)
            v = v + self._kernels._velocity_from_stresslets(positions, s, a, self.faxen, None)
        if self.motile:
            q = self.swimming_velocities(positions)
            v = v + q
            if self.hydrodynamics == "full":
                v = v + self._kernels._velocity_from_quadrupoles(positions, q, a)
        return v

    def _unconstrained_velocity(self, positions):
        return self._mobility_times(
            positions, self._forces_impl(positions)
        ) + self._active_velocity(positions)

    def _constrained(self, positions):
        """Velocities and the constraint force on bead 1, `(V (N, 3), F_c (3,))`."""
        v = self._unconstrained_velocity(positions)
        if self.boundary == "free":
            return v, jnp.zeros(3, positions.dtype)
        # V_1 = V_1^u + mu_11 F_c = 0 with mu_11 = I / (6 pi eta a); F_c is a real force on the
        # fluid and moves every other bead through mu^TT_{n1}.
        a, eta = self.bead_radius, self.viscosity
        # (at a wall mu_11 is bead 1's self mobility at its height, diagonal)
        if self.fluid == "wall":
            f_c = -v[0] / self._pin_self_mobility(positions)
        else:
            f_c = -6.0 * jnp.pi * eta * a * v[0]
        if self.hydrodynamics == "full":
            v = v + self._pin_column(positions, f_c).at[0].set(0.0)
        # Bead 1 is pinned exactly (no round-off drift of the pivot).
        return v.at[0].set(0.0), f_c

    def _constrained_velocity(self, positions):
        return self._constrained(positions)[0]

    def _pin_self_mobility(self, positions):
        """Diagonal `(3,)` of bead 1's self mobility above the wall (parallel, parallel, normal)."""
        par, nor = wall.self_mobility(positions[0, 2], self.bead_radius, self.viscosity)
        return jnp.stack([par, par, nor])

    def _pin_column(self, positions, f_c):
        r"""Velocities `(N, 3)` of the other beads from a force `f_c` on bead 1,
        $\mu^{TT}_{n1}\mathbf{F}_c$, its image included at a wall (row 0 is not used)."""
        a, eta = self.bead_radius, self.viscosity
        column = jax.vmap(
            lambda x: hydro._pair_velocity_from_force(x, f_c, a, eta, faxen=self.faxen)
        )(positions - positions[0:1])
        if self.fluid == "wall":
            kernel, size = wall.force_image_kernel(a, self.faxen)
            image = wall.image_sum(kernel, positions, positions[0:1], f_c[None], size)
            column = column + image / (8.0 * jnp.pi * eta)
        return column

    def _wall_velocity_jacobian(self, positions):
        r"""Exact Jacobian `(N, 3, N, 3)` of the velocity above the wall, constraint included.

        For a pinned filament the pin force $\mathbf{F}^c$ enters the geometric parts of the
        pair and image Jacobians as a source on bead 1, and its response, from
        $\mathbf{V}_1 + \mu_{11}\mathbf{F}^c = 0$ at every configuration,
        $\partial\mathbf{F}^c = -\mu_{11}^{-1}\,\partial\mathbf{V}_1|_{\mathbf{F}^c}$,
        moves every bead through the mobility column $\mu_{n1}$ (as for the joint pins of a
        `Suspension`; no forward passes through the image kernels)."""
        pinned = self.boundary != "free"
        return full_velocity_jacobian(
            self,
            positions,
            self._forces_impl(positions),
            self._force_jacobian(positions),
            _tangent_jacobian(positions),
            jnp.broadcast_to(self.stresslet, (self.n_beads,)),
            self._stresslets_impl,
            self.swimming_velocities,
            np.array([0]) if pinned else None,
            self._constrained(positions)[1][None] if pinned else None,
            self._axis_jacobian(positions),
        )

    def velocity_unchecked(self, positions: Positions) -> Vectors:
        """`velocity` without the run-time checks: the vector field used by the integrators.

        Its derivative with respect to the positions is the exact structured Jacobian
        (`velocity_jacobian`), so `jax.jacfwd` and the implicit solvers' Newton matrices cost a
        few pair passes instead of $3N$ forward passes.
        """
        return _velocity(self, positions)

    def _pair_jacobian_full(self, positions):
        """The Jacobian `(N, 3, N, 3)` of the unconstrained velocity with full hydrodynamics
        (`pair_jacobian_full` on the filament's own forces, tangents and stresslets)."""
        s0 = jnp.broadcast_to(self.stresslet, (self.n_beads,))
        jac, _ = pair_jacobian_full(
            self,
            positions,
            self._forces_impl(positions),
            self._force_jacobian(positions),
            _tangent_jacobian(positions),
            s0,
            self._axis_jacobian(positions),
        )
        return jac

    def _swimming_jacobian(self, q, e):
        r"""Jacobian `(N, 3, N, 3)` of `swimming_velocities` $v_s\mathbf{t}_n$ from the factored
        tangent Jacobian `(q, e)` of `_tangent_jacobian`."""
        return self.self_propulsion * jnp.einsum("ijm,mp->mipj", q, e)

    def velocity_jacobian(self, positions: Positions) -> jax.Array:
        r"""The exact Jacobian $\partial\dot{\mathbf{R}}_n/\partial\mathbf{R}_p$ of
        `velocity`, shape `(N, 3, N, 3)`, boundary constraint included.

        Built from the structure of the model (see `pair_jacobian_full` and
        `jaxfil._jacobian`): closed-form pair derivatives on the pair table, the closed-form
        Hessian of the chain energy, the factored tangent Jacobian and two dense products.
        Equal to `jax.jacfwd` of the plain velocity to round-off (tested), and much cheaper.
        """
        return _compiled(ActiveFilament._velocity_jacobian_impl, self, positions)

    def _velocity_jacobian_impl(self, positions: Positions) -> jax.Array:
        n = self.n_beads
        if self.fluid == "wall":
            return self._wall_velocity_jacobian(positions)
        if self.hydrodynamics == "local":
            drag = 6.0 * jnp.pi * self.viscosity * self.bead_radius
            jac = self._force_jacobian(positions) / drag
            if self.motile and self.off_axis:
                jac = jac + self.self_propulsion * self._axis_jacobian(positions)[1]
            elif self.motile:
                _, q, e = _tangent_jacobian(positions)
                jac = jac + self._swimming_jacobian(q, e)
        else:
            jac = self._pair_jacobian_full(positions)
        if self.boundary == "free":
            return jac
        a, eta = self.bead_radius, self.viscosity
        drag = 6.0 * jnp.pi * eta * a
        v_u = self._unconstrained_velocity(positions)
        f_c = -drag * v_u[0]
        d_fc = -drag * jac[0]  # (3, N, 3)
        if self.hydrodynamics == "full":
            x = positions - positions[0:1]
            pair_jac = functools.partial(
                hydro._force_pair_jacobians, a=a, eta=eta, faxen=self.faxen
            )
            g, mu = (jnp.moveaxis(t, -1, 0) for t in pair_jac(x.T, f_c[:, None]))  # (N, 3, 3)
            column = jnp.einsum("nik,kpj->nipj", mu, d_fc)
            e0 = jnp.zeros((n,), positions.dtype).at[0].set(1.0)
            eye_n = jnp.eye(n, dtype=positions.dtype)
            # d mu(R_n - R_1)/dR_p = g_n (delta_np - delta_1p)
            geo = g[:, :, None, :] * (eye_n - e0[None, :])[:, None, :, None]
            jac = jac + column + geo
        return jac.at[0].set(0.0)

    def check_positions(self, positions: Positions, name: str = "positions") -> None:
        """Raise `ValueError` unless `positions` fit the model: shape `(N, 3)`, finite, and with
        `fluid="wall"` every bead above $z = a$ (the error names the first bead that is not).
        Checks concrete values only; under `jit` the checks of `velocity` apply."""
        check_filament_positions(positions, self.n_beads)
        if self.fluid == "wall":
            wall.check_above_wall(name, positions, self.bead_radius)

    def constraint_force(self, positions: Positions) -> jax.Array:
        r"""Force `(3,)` that the tether or clamp exerts on bead 1 (zeros when `"free"`)."""
        self.check_positions(positions)
        return _compiled(ActiveFilament._constraint_force_impl, self, positions)

    def _constraint_force_impl(self, positions):
        return self._constrained(positions)[1]

    def velocity(self, positions: Positions) -> Vectors:
        r"""The deterministic bead velocities $\dot{\mathbf{R}}_n$ of paper Eq. (20), `(N, 3)`.

        Includes the boundary constraint: for `"tethered"` and `"clamped"` the force on bead 1
        that makes its velocity vanish, including hydrodynamic interactions, is solved for and
        drives the other beads through $\mu^{TT}$; bead 1's velocity is exactly zero.

        **Arguments:** `positions` `(N, 3)` (length).

        **Returns:** velocities `(N, 3)` (length / time).

        **Raises:** `ValueError` for a wrong shape or (outside `jit`) non-finite positions; under
        `jit`, an `EquinoxRuntimeError` if positions are non-finite, two bonded beads coincide,
        or the result is not finite (e.g. non-neighbouring beads coincide).
        """
        self.check_positions(positions)
        return _compiled(ActiveFilament._checked_velocity, self, positions)

    def _checked_velocity(self, positions):
        positions = eqx.error_if(
            positions,
            ~jnp.all(jnp.isfinite(positions)),
            "`positions` contain non-finite values.",
        )
        positions = eqx.error_if(
            positions,
            jnp.any(bond_lengths(positions) <= 1e-12 * self.bead_radius),
            "two bonded beads coincide: tangents and bond angles are undefined.",
        )
        if self.fluid == "wall":
            positions = eqx.error_if(
                positions,
                jnp.any(positions[:, 2] <= self.bead_radius),
                "a bead is at or below the wall (z <= a).",
            )
        v = self.velocity_unchecked(positions)
        return eqx.error_if(
            v,
            ~jnp.all(jnp.isfinite(v)),
            "the filament velocity is not finite (beads coincide or overlap deeply).",
        )

    def vector_field(self, t, y, args=None) -> Vectors:
        """`velocity_unchecked` with the `(t, y, args)` signature of a diffrax `ODETerm`."""
        del t, args
        return self.velocity_unchecked(y)

    def vector_field_jacobian(self, t, y, args=None) -> jax.Array:
        """`velocity_jacobian` `(N, 3, N, 3)` without the run-time checks, with the signature
        of `vector_field`: the stage Jacobians of `simulate`'s default solver
        (`jaxfil._stage_tangents`)."""
        del t, args
        return _compiled(ActiveFilament._velocity_jacobian_impl, self, y)

    # ------------------------------------------------------------------------------------------
    # Brownian motion.

    def mobility(self, positions: Positions) -> jax.Array:
        r"""The translational mobility of the model, `(3N, 3N)`, bead-major.

        `hydrodynamics="full"`: the overlap-corrected RPY `mobility_matrix` (Oseen off-diagonal
        when `faxen=False`, which is not positive definite); `"local"`: $\mathbf{I}/(6\pi\eta a)$.
        """
        return _compiled(ActiveFilament._mobility_impl, self, positions)

    def _mobility_impl(self, positions: Positions) -> jax.Array:
        a, eta = self.bead_radius, self.viscosity
        n3 = 3 * self.n_beads
        if self.hydrodynamics == "local":
            return jnp.eye(n3) / (6.0 * jnp.pi * eta * a)
        if self.fluid == "wall" and not self.faxen:
            raise ValueError(
                "The point-particle Blake mobility (`faxen=False`) is not positive "
                "definite: Brownian motion at the wall needs `faxen=True`."
            )
        if self.faxen:
            return self._kernels._mobility_matrix(positions, a, eta)
        return hydro._dense(
            lambda x: hydro._pair_velocity_tensor(x, a, eta, False),
            jnp.eye(3) / (6.0 * jnp.pi * eta * a),
            positions,
        )

    def _pin_reaction(self, mobility, v):
        """`P @ v` for `v` `(3N, ...)`: `v` after the pin reacts, `v - mu[:, :3] (6 pi eta a)
        v_1` (`v` itself for a free filament)."""
        if self.boundary == "free":
            return v
        if self.fluid == "wall":  # mu_11 is bead 1's (diagonal) self mobility at its height
            mu_11 = jnp.diag(mobility[:3, :3]).reshape((3,) + (1,) * (v.ndim - 1))
            return v - mobility[:, :3] @ (v[:3] / mu_11)
        drag = 6.0 * jnp.pi * self.viscosity * self.bead_radius
        return v - drag * mobility[:, :3] @ v[:3]

    def _constraint_projection(self, mobility):
        """`P`, the matrix of `_pin_reaction`."""
        return self._pin_reaction(mobility, jnp.eye(3 * self.n_beads))

    def noise_factor(self, positions: Positions) -> jax.Array:
        r"""A matrix $\mathbf{B}$, `(3N, 3N)`, with $\mathbf{B}\mathbf{B}^T$ the mobility of the
        constrained filament: the Brownian displacement is $\sqrt{2k_BT}\,\mathbf{B}\,d\mathbf{W}$.

        Free: the Cholesky factor $\mathbf{L}$ of `mobility` (paper Eq. 17). Tethered or clamped:
        $\mathbf{P}\mathbf{L}$, where $\mathbf{P}$ applies the pin's reaction force exactly as
        for the deterministic velocity, so the noise covariance is the Schur complement
        $\mu - \mu_{:,1}\mu_{11}^{-1}\mu_{1,:}$ and bead 1 never moves.
        """
        return _compiled(ActiveFilament._noise_factor_impl, self, positions)

    def _noise_factor_impl(self, positions: Positions) -> jax.Array:
        mu = self._mobility_impl(positions)
        chol = jnp.linalg.cholesky(mu)
        if self.boundary == "free":  # P = I: no (3N)^3 product with the identity
            return chol
        return self._constraint_projection(mu) @ chol

    def noise_displacement(
        self,
        positions: Positions,
        xi: jax.Array,
        noise: Literal["cholesky", "lanczos"] = "cholesky",
        lanczos_iterations: int = 16,
    ) -> Vectors:
        r"""$\mathbf{B}\boldsymbol{\xi}$, shape `(N, 3)`: the correlated Brownian displacement
        of one step is $\sqrt{2k_BT\,\Delta t}\,\mathbf{B}\boldsymbol{\xi}$ for a standard
        normal $\boldsymbol{\xi}$, with $\mathbf{B}\mathbf{B}^T$ the mobility of the
        constrained filament (as for `noise_factor`).

        **Arguments:**

        - `positions`: `(N, 3)` (length).
        - `xi`: `(3N,)`, bead-major (dimensionless).
        - `noise`: `"cholesky"`, $\mathbf{B} = \mathbf{P}\mathbf{L}$ with $\mathbf{L}$ the
          Cholesky factor of the mobility ($O(N^3)$, exact; `noise_factor @ xi`); or
          `"lanczos"`, $\mathbf{B} = \mathbf{P}\mu^{1/2}$ with the symmetric square root
          applied to `xi` by `lanczos_iterations` Lanczos steps on the mobility ($O(m N^2)$;
          Chow & Saad 2014, as for Brownian dynamics in Ando et al., J. Chem. Phys. 137,
          064106 (2012)). Both give the same noise statistics; their realisations differ.
        - `lanczos_iterations`: Lanczos steps $m$, 1 to 3N. At the paper's parameters
          (condition number of the mobility 6-9 for N = 32-256) 16 steps give a relative
          error against the exact square root of 4.5e-10 (N = 32) to 3.5e-8 (N = 256), 24
          steps 1e-14 to 1.5e-11 (`python experiments/bench_brownian.py --lanczos`); the
          Lanczos route is faster than the Cholesky factor from N ~ 64.

        **Returns:** `(N, 3)`, in units of mobility^(1/2) (`xi` is dimensionless).
        """
        self.check_positions(positions)
        _check_noise(noise, lanczos_iterations, self)
        if jnp.shape(xi) != (3 * self.n_beads,):
            raise ValueError(
                f"`xi` must have shape (3N,) = ({3 * self.n_beads},); got {jnp.shape(xi)}."
            )
        return _compiled(
            ActiveFilament._noise_displacement_impl, self, positions, xi, noise, lanczos_iterations
        )

    def _noise_displacement_impl(self, positions, xi, noise, lanczos_iterations):
        mu = self._mobility_impl(positions)
        if noise == "lanczos":
            v = _lanczos_sqrt(mu, xi, lanczos_iterations)
        else:
            v = jnp.linalg.cholesky(mu) @ xi
        return self._pin_reaction(mu, v).reshape(-1, 3)  # bead 1 stays put

    def ito_drift(self, positions: Positions, temperature) -> Vectors:
        r"""The Ito drift $k_BT\,\nabla\cdot\mathbf{D}$ of the constrained mobility
        $\mathbf{D} = \mathbf{P}\mu\mathbf{P}^T$, shape `(N, 3)`.

        Zero for a free filament in an unbounded fluid (RPY is divergence-free) and for local
        hydrodynamics; for a tethered or clamped filament with hydrodynamic interactions the
        pin makes the mobility of the other beads configuration dependent in a way that is not
        divergence-free, and this drift keeps the Gibbs distribution stationary. In the
        unbounded fluid $\mathbf{D} = \mu - \zeta\,\mu_{:1}\mu_{1:}$ ($\zeta = 6\pi\eta a$,
        bead 1 fixed) and RPY is divergence-free in each pair, so only the pin's term survives:
        $(\nabla\cdot\mathbf{D})_{n,i} = -\zeta\sum_{jk}\partial_j\mu_{ik}(\mathbf{x})\,
        \mu_{kj}(\mathbf{x})$ with $\mathbf{x} = \mathbf{R}_n - \mathbf{R}_1$, $O(N)$ work
        (equal to forward-mode differentiation of $\mathbf{D}$, tested). At a wall, where the
        mobility is not divergence-free, $\mathbf{D}$ is differentiated in forward mode.
        """
        return _compiled(ActiveFilament._ito_drift_impl, self, positions, temperature)

    def _ito_drift_impl(self, positions: Positions, temperature) -> Vectors:
        n3 = 3 * self.n_beads
        if self.fluid != "wall" and (self.boundary == "free" or self.hydrodynamics == "local"):
            return jnp.zeros_like(positions)

        def constrained(flat):
            mu = self._mobility_impl(flat.reshape(-1, 3))
            p = self._constraint_projection(mu)
            return p @ mu @ p.T

        if self.fluid != "wall" and self.faxen:
            return temperature * self._pin_divergence(positions)
        jac = jax.jacfwd(constrained)(positions.reshape(n3))  # (3N, 3N, 3N)
        div = jnp.einsum("ijj->i", jac)
        return temperature * div.reshape(-1, 3)

    def _pin_divergence(self, positions):
        r"""$\nabla\cdot\mathbf{D}$ `(N, 3)` of a pinned filament's RPY mobility in the
        unbounded fluid, in closed form (`ito_drift`); row 0 (the pin) is zero."""
        a, eta = self.bead_radius, self.viscosity

        def tensor(x):
            return hydro._pair_velocity_tensor(x, a, eta, True)

        x = positions[1:] - positions[0:1]
        d_mu = jax.vmap(jax.jacfwd(tensor))(x)  # (N - 1, 3_i, 3_k, 3_j): d mu_ik / d x_j
        mu = jax.vmap(tensor)(x)  # (N - 1, 3_k, 3_j)
        div = -6.0 * jnp.pi * eta * a * jnp.einsum("nikj,nkj->ni", d_mu, mu)
        return jnp.concatenate([jnp.zeros((1, 3), positions.dtype), div])

    def flow(self, positions: Positions, points: Points) -> Points:
        r"""Fluid velocity at field points (paper Eq. 22), shape `(P, 3)`.

        $\mathbf{v}(\mathbf{r}) = \frac{1}{8\pi\eta}\sum_n\mathcal{F}^0\mathbf{G}\cdot\mathbf{F}_n
        - \frac{7a^3}{6}\sum_n\mathcal{F}^1\nabla\mathbf{G}:\mathbf{s}_n$, with the forces of the
        potentials and of the constraint (tethered or clamped), plus the quadrupoles of motile
        beads. The $\mathcal{F}^0$ average of this flow at a bead, from the other beads, plus the
        bead's own terms, is its velocity (tested). The flow is the physical one also when
        `hydrodynamics="local"` is used for the bead motion.

        **Arguments:** `positions` `(N, 3)`; `points` `(P, 3)` field points (length).

        **Returns:** fluid velocities `(P, 3)` (length / time).
        """
        self.check_positions(positions)
        check_positions("points", points)
        return _compiled(ActiveFilament._flow_impl, self, positions, points)

    def volume_flux(self, positions: Positions, direction=(1.0, 0.0, 0.0)) -> jax.Array:
        r"""The volume flux pumped along the wall at this instant, $Q$ (length^3 / time): the
        rate at which fluid crosses any half-plane standing on the wall normal to the
        horizontal `direction` (`jaxfil.wall.volume_flux` of the filament's forces, the pin's
        force included, and its stresslets; motile beads' quadrupoles pump none). Its time
        average over a beat is what a cilium pumps. Needs `fluid="wall"` (in the unbounded
        fluid a force's flux through a plane is infinite). Differentiable in the positions
        and every parameter.

        **Arguments:** `positions` `(N, 3)` (length); `direction` `(3,)`, horizontal.

        **Returns:** a scalar.
        """
        if self.fluid != "wall":
            raise ValueError(
                "`volume_flux` needs `fluid='wall'`: in the unbounded fluid the flow of a force "
                "decays as 1/r and its flux through a plane is not finite."
            )
        self.check_positions(positions)
        forces, stresslets = _compiled(ActiveFilament._flux_sources, self, positions)
        return wall.volume_flux(
            positions, forces, stresslets, self.bead_radius, self.viscosity, direction
        )

    def _flux_sources(self, positions):
        _, f_c = self._constrained(positions)
        return self._forces_impl(positions).at[0].add(f_c), self._stresslets_impl(positions)

    def _flow_impl(self, positions, points):
        a, eta = self.bead_radius, self.viscosity
        _, f_c = self._constrained(positions)
        forces = self._forces_impl(positions).at[0].add(f_c)
        k = self._kernels
        v = k._flow_from_forces(points, positions, forces, a, eta, None)
        v = v + k._flow_from_stresslets(
            points, positions, self._stresslets_impl(positions), a, None
        )
        if self.motile:
            q = self.swimming_velocities(positions)
            v = v + k._flow_from_quadrupoles(points, positions, q, a, None)
        return v
