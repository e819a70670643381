r"""Structured, exact Jacobians of pair sums and of chain-local functions.

`jax.jacfwd` of a velocity built from pair sums pushes $3N$ tangents through every pair, an
$O(N^3)$ cost with a large constant. The velocity has structure that makes its exact Jacobian
much cheaper:

- a pair sum $\mathbf{V}_n = \sum_{m\ne n}\mathbf{K}(\mathbf{R}_n-\mathbf{R}_m, w_m)$ with
  $\mathbf{K}$ linear in the source value $w_m$ has the Jacobian
  $\partial\mathbf{V}_n/\partial\mathbf{R}_p = \sum_{m\ne n}\partial_{\mathbf{x}}\mathbf{K}_{nm}
  (\delta_{np}-\delta_{mp}) + \sum_m \mathbf{K}_{w,nm}\,\partial w_m/\partial\mathbf{R}_p$:
  one pass over the pairs plus one dense matrix product;
- the source values (forces of bonded potentials, tangents, stresslets) depend only on a few
  neighbouring beads; their Jacobians come in closed form
  (`jaxfil._potentials.local_energy_hessian`, `jaxfil._geometry._tangent_jacobian`).
"""

import jax
import jax.numpy as jnp

__all__ = ["pair_sum_jacobian", "pair_potential_force_jacobian"]


def pair_sum_jacobian(kernel, positions, values, d_values, self_map=None, pair_jacobians=None):
    r"""Exact Jacobian `(N, 3, N, 3)` of $\mathbf{V}_n = S(w_n) + \sum_{m\ne n}
    \mathbf{K}(\mathbf{R}_n-\mathbf{R}_m, w_m)$ with $w = w(\mathbf{R})$.

    **Arguments:**

    - `kernel`: `kernel(x, w) -> (3,)`, linear in `w`, finite with finite derivatives at every
      separation (the project's one-pair kernels).
    - `positions`: `(N, 3)`.
    - `values`: $w$, leading axis `N` (e.g. `(N, 3)` forces or `(N, 3, 3)` stresslets).
    - `d_values`: $\partial w/\partial\mathbf{R}$, shape `values.shape + (N, 3)`.
    - `self_map`: the linear self term $S$ applied along the leading axes of `d_values`
      (e.g. `lambda w: w / (6 pi eta a)`), or `None`.
    - `pair_jacobians`: optional closed form `(x, w) -> (dK/dx, dK/dw)` evaluated on the whole
      pair table at once, components leading and pairs trailing: `x` `(3, N, N)` (the separations
      $\mathbf{R}_n - \mathbf{R}_m$ at `[:, n, m]`), `w` `w.shape[1:] + (1, N)`, returning
      `(3, 3, N, N)` and `(3, *w.shape[1:], N, N)` (see `jaxfil._hydro`). By default both come
      from `jax.jacfwd` of `kernel`, one pair at a time.
    """
    n = positions.shape[0]
    off = ~jnp.eye(n, dtype=bool)
    if pair_jacobians is None:
        idx = jnp.arange(n)

        def pair_terms(i, m):
            x = positions[i] - positions[m]
            g = jax.jacfwd(kernel, argnums=0)(x, values[m])  # (3, 3): d K / d x
            k_w = jax.jacfwd(kernel, argnums=1)(x, values[m])  # (3, *w.shape): K linear in w
            return g, k_w

        g, k_w = jax.vmap(lambda i: jax.vmap(lambda m: pair_terms(i, m))(idx))(idx)
        g = jnp.moveaxis(g, (0, 1), (-2, -1))
        k_w = jnp.moveaxis(k_w, (0, 1), (-2, -1))
    else:
        x = positions.T[:, :, None] - positions.T[:, None, :]  # (3, N_n, N_m)
        g, k_w = pair_jacobians(x, jnp.moveaxis(values, 0, -1)[..., None, :])
    g = jnp.where(off[None, None], g, 0.0)  # (3_i, 3_j, N_n, N_m)
    k_w = jnp.where(off.reshape((1,) * (k_w.ndim - 2) + (n, n)), k_w, 0.0)  # (3_i, *W, N_n, N_m)
    # geometric part, the kernel moving with both beads of the pair:
    # geo[i, j, n, p] = delta_np sum_m g[i, j, n, m] - g[i, j, n, p]
    eye_n = jnp.eye(n, dtype=positions.dtype)
    geo = eye_n[None, None] * jnp.sum(g, axis=-1, keepdims=True) - g
    # source part: sum over sources m and their value components
    k_flat = k_w.reshape(3, -1, n, n)  # (3_i, W, N_n, N_m)
    d_flat = d_values.reshape(n, -1, n, 3)  # (N_m, W, N_p, 3_j)
    src = jnp.einsum("iwnm,mwpj->nipj", k_flat, d_flat)
    if self_map is not None:
        src = src + self_map(d_values).reshape(n, 3, n, 3)
    return jnp.transpose(geo, (2, 0, 3, 1)) + src


def pair_potential_force_jacobian(pair_hessian, positions, mask):
    r"""Exact Jacobian of the forces $-\nabla U$ of a pair potential
    $U = \sum_{n<m,\ \mathrm{mask}} u(\mathbf{R}_n - \mathbf{R}_m)$, components leading:
    `(3, 3, N, N)` with `[i, j, n, p]` $= \partial F_{n,i}/\partial R_{p,j}$.

    **Arguments:** `pair_hessian(x)`, the Hessian of $u$ on the whole pair table, components
    leading: `x` `(3, N, N)` -> `(3, 3, N, N)` (e.g. `jaxfil._potentials.wca_pair_hessian`);
    `positions` `(N, 3)`; `mask` `(N, N)` boolean, symmetric, false on the diagonal: the pairs
    that interact.
    """
    n = positions.shape[0]
    x = positions.T[:, :, None] - positions.T[:, None, :]  # (3, N, N)
    h = pair_hessian(jnp.where(mask[None], x, 1.0))
    h = jnp.where(mask[None, None], h, 0.0)  # (3, 3, N, N)
    eye_n = jnp.eye(n, dtype=positions.dtype)
    # F_n = -sum_m u'(x_nm): dF_n/dR_n = -sum_m H_nm, dF_n/dR_m = +H_nm
    return h - eye_n[None, None] * jnp.sum(h, axis=-1, keepdims=True)
