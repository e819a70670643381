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

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx

from ._model import ActiveFilament
from ._validation import is_concrete

__all__ = [
    "stationary_state",
    "straight_stationary_state",
    "jacobian",
    "spectrum",
    "count_zero_modes",
    "Spectrum",
    "StationaryState",
    "transverse_spectrum",
    "growth_rate",
    "scan",
    "ScanResult",
    "stability_threshold",
    "Threshold",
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


def _axes(filament):
    """`(longitudinal, transverse)` coordinate indices of the straight state the threshold
    machinery works on: along x with the in-plane y block in the unbounded fluid; standing on
    the wall along z with the x block (x and y are equivalent there) for `fluid="wall"`."""
    return (2, 0) if filament.fluid == "wall" else (0, 1)


#: Height of the first bead of the rest shape above a wall, in bead radii (its gap to the wall,
#: 2a, is clear of the default wall potential's range 2^(1/6) a).
WALL_REST_HEIGHT = 3.0


def _rest_shape(filament, height=None):
    """The straight rest shape from the origin along +x (along `clamp_direction` if clamped).

    With `fluid="wall"` it starts at `(0, 0, height)` (default `WALL_REST_HEIGHT` radii), a
    tethered or clamped filament standing along `clamp_direction` (default +z), a free one
    lying along +x.
    """
    walled = filament.fluid == "wall"
    if filament.boundary == "clamped" or (walled and filament.boundary == "tethered"):
        direction = filament.clamp_direction
    else:
        direction = jnp.array([1.0, 0.0, 0.0])
    r = jnp.arange(filament.n_beads)[:, None] * filament.bond_length * direction[None, :]
    if walled:
        h = WALL_REST_HEIGHT * filament.bead_radius if height is None else height
        r = r + (jnp.array([0.0, 0.0, 1.0]) * h)[None, :]
    return r


def stationary_state(
    filament: ActiveFilament,
    positions=None,
    *,
    rtol: float = 1e-12,
    atol: float = 1e-10,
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
    filament.check_positions(r0)
    return _stationary_state(filament, r0, rtol, atol, max_steps)


@eqx.filter_jit
def _stationary_state(filament, r0, rtol, atol, max_steps):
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


@eqx.filter_jit
def straight_stationary_state(
    filament: ActiveFilament,
    *,
    rtol: float = 1e-12,
    atol: float = 1e-10,
    max_steps: int = 100,
    method: str = "newton",
) -> StationaryState:
    r"""The straight stationary state along $x$, solved in the $x$ coordinates alone.

    A straight filament along $x$ stays straight by symmetry (every force, tangent and
    stresslet lies along $x$, so the transverse velocities vanish identically), so the
    stationary state solves the $N$ longitudinal equations $\dot x_n = 0$ only. Newton's method
    (`optimistix.Newton`) from the rest shape; for a free filament the translation gauge is
    fixed by the equation $\sum_n (x_n - x_n^{\rm rest}) = 0$ in place of $\dot x_1 = 0$
    (which then holds at the root: the returned `residual` is over all beads); bead 1 stays at
    the origin when pinned. LU steps. Same result as
    `stationary_state` (tested), at the cost of $N \times N$ instead of $3N \times 3N$ solves.

    **Arguments:** `filament` (clamped filaments must have `clamp_direction = (1, 0, 0)`);
    `rtol`, `atol` (length) the Newton tolerances; `max_steps`; `method`: `"newton"` (a
    Jacobian per step, quadratic convergence) or `"chord"` (`optimistix.Chord`: the Jacobian of
    the rest shape throughout, one velocity per step, linear convergence; cheaper unless the
    filament stretches strongly, as at very large activity).

    **Returns:** a `StationaryState` (`positions` `(N, 3)`).
    """
    long, _ = _axes(filament)
    base = _rest_shape(filament)[0, long]  # 0, or the pinned bead's height at a wall
    x_rest = base + jnp.arange(filament.n_beads, dtype=jnp.float64) * filament.bond_length
    pinned = _pinned(filament)

    def unpack(x):
        if pinned:
            x = jnp.concatenate([base[None], x])
        zero = jnp.zeros_like(x)
        return jnp.stack([x if k == long else zero for k in range(3)], axis=1)

    def residual(x, args):
        v = filament.velocity_unchecked(unpack(x))[:, long]
        if pinned:
            return v[1:]
        # v_1 = 0 is replaced by the gauge; it holds at the root found (`residual` checks it)
        return jnp.concatenate([jnp.sum(x - x_rest)[None], v[1:]])

    x0 = x_rest[1:] if pinned else x_rest
    if method not in ("newton", "chord"):
        raise ValueError(f'`method` must be "newton" or "chord"; got {method!r}.')
    solver = (optx.Newton if method == "newton" else optx.Chord)(
        rtol=rtol, atol=atol, linear_solver=lx.LU()
    )
    sol = optx.root_find(residual, solver, x0, max_steps=max_steps, throw=False)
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
    filament.check_positions(positions)
    n = filament.n_beads
    return filament.velocity_jacobian(jnp.asarray(positions, jnp.float64)).reshape(3 * n, 3 * n)


def _zero_mode_generators(filament, positions):
    """Rigid motions `(d, g)` in the dynamical coordinates: the translations and rotations
    that the model's symmetry allows. Unbounded fluid: all three of each (free), rotations
    about the pivot (tethered). At a wall: the translations along it and the rotation about
    its normal (free), that rotation about the pivot (tethered). Clamped: none."""
    if filament.boundary == "clamped":
        return jnp.zeros((3 * (filament.n_beads - 1), 0))
    walled = filament.fluid == "wall"
    rots = []
    if _pinned(filament):
        rel = positions[1:] - positions[0:1]
    else:
        rel = positions - jnp.mean(positions, axis=0, keepdims=True)
    for k in (2,) if walled else range(3):
        omega = jnp.zeros(3).at[k].set(1.0)
        rots.append(jnp.cross(jnp.broadcast_to(omega, rel.shape), rel).reshape(-1))
    gens = rots
    if not _pinned(filament):
        n = filament.n_beads
        trans = [jnp.tile(jnp.eye(3)[k], n) for k in ((0, 1) if walled else range(3))]
        gens = trans + rots
    return jnp.stack(gens, axis=1)


def count_zero_modes(filament: ActiveFilament, positions, rtol: float = 1e-8) -> int:
    """The number of independent rigid zero modes at `positions` (a geometric rank, not an
    eigenvalue cut-off): 6 or 5 (collinear) free, 3 or 2 tethered, 0 clamped in the unbounded
    fluid; 3 free and 1 or 0 (standing straight) tethered at a wall."""
    g = np.asarray(_zero_mode_generators(filament, jnp.asarray(positions)))
    if g.shape[1] == 0:
        return 0
    s = np.linalg.svd(g, compute_uv=False)
    return int(np.sum(s > rtol * s[0]))


def _quotient(jac, gens, k):
    """The map induced by `jac` on the quotient by its invariant subspace `span(gens)`.

    With $Q$ a fixed basis of a complement of $Z$ (the orthonormal complement at these
    positions, held constant under differentiation) and coordinates in the basis $[Z, Q]$, the
    map is the $Q$-block of $[Z, Q]^{-1} J Q$: its eigenvalues are exactly those of $J$ without
    the zero modes, and they are differentiable also when $Z$ moves with the state.
    """
    d = jac.shape[0]
    if k == 0:
        return jac, jnp.eye(d)
    u, _, _ = jnp.linalg.svd(jax.lax.stop_gradient(gens), full_matrices=True)
    q = u[:, k:]
    z = gens[:, :k] if gens.shape[1] == k else _independent(gens, k)
    coords = jnp.linalg.solve(jnp.concatenate([z, q], axis=1), jac @ q)
    return coords[k:], q


def _independent(gens, k):
    """`k` independent columns spanning `span(gens)` (drops the degenerate rigid rotation)."""
    _, _, vt = jnp.linalg.svd(jax.lax.stop_gradient(gens), full_matrices=False)
    return gens @ vt[:k].T


class Spectrum(eqx.Module):
    """Eigenvalues of the stability matrix with the rigid zero modes projected out.

    **Fields:**

    - `eigenvalues`: `(M,)` complex, sorted by decreasing real part.
    - `modes`: `(M, N, 3)` complex eigenvectors as bead displacements: the unit eigenvectors of
      the reduced matrix, expressed in the complement of the rigid modes (zero for bead 1 when
      pinned); their shape, not their rigid-motion component, is what they describe.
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
    filament.check_positions(positions)
    if n_zero_modes is None:
        if not is_concrete(positions):
            raise ValueError(
                "`n_zero_modes` must be given when `positions` are traced (under jit/vmap)."
            )
        n_zero_modes = count_zero_modes(filament, positions)
    return _spectrum(filament, positions, n_zero_modes)


@eqx.filter_jit
def _spectrum(filament, positions, n_zero_modes):
    n = filament.n_beads
    jac = filament.velocity_jacobian(positions).reshape(3 * n, 3 * n)
    if _pinned(filament):
        jac = jac[3:, 3:]
    gens = _zero_mode_generators(filament, positions)
    reduced, basis = _quotient(jac, gens, n_zero_modes)
    w, v = jnp.linalg.eig(reduced)
    order = jnp.argsort(-w.real)
    w, v = w[order], v[:, order]
    # lift the reduced eigenvectors to bead displacements; the Z-components of a true
    # eigenvector of J are not needed to describe the mode's shape in Z-perp
    disp = (basis @ v).T.reshape(-1, n - 1 if _pinned(filament) else n, 3)
    if _pinned(filament):
        disp = jnp.concatenate([jnp.zeros_like(disp[:, :1]), disp], axis=1)
    return Spectrum(eigenvalues=w, modes=disp, n_zero_modes=n_zero_modes)


# ----------------------------------------------------------------------------------------------
# Thresholds: the transverse (bending) block of a straight filament along x.


def _transverse_zero_modes(filament, positions):
    """Rigid zero modes of the in-plane (y) transverse block: `(d, k)`; of the joint (y, z)
    block, bead-major, for an active axis off the tangent (`_transverse_block`)."""
    x = positions[:, _axes(filament)[0]]
    width = 2 if filament.off_axis else 1
    if filament.boundary == "clamped" or filament.fluid == "wall":
        # at a wall a tilt about the pivot changes the distances to the wall: no zero mode
        return jnp.zeros((width * (filament.n_beads - 1), 0))
    if _pinned(filament):
        gens = (x[1:] - x[0])[:, None]  # rotation about the pivot
    else:
        gens = jnp.stack([jnp.ones_like(x), x - jnp.mean(x)], axis=1)  # translation, rotation
    if not filament.off_axis:
        return gens
    zero = jnp.zeros_like(gens)
    # the same motions in each transverse direction, interleaved bead-major
    return jnp.concatenate(
        [jnp.stack([gens, zero], axis=1), jnp.stack([zero, gens], axis=1)], axis=2
    ).reshape(2 * gens.shape[0], 2 * gens.shape[1])


def _transverse_components(filament):
    """The two coordinates normal to the straight state's axis (`_axes`): `(y, z)` in the
    unbounded fluid, `(x, y)` standing on a wall."""
    return tuple(k for k in range(3) if k != _axes(filament)[0])


def _transverse_block(filament, full):
    r"""The transverse block of the Jacobian `full` `(N, 3, N, 3)` of a straight state: the
    in-plane one `(N, N)` (y-y; x-x at a wall), or for an active axis off the tangent, whose
    bending tilts the axes out of the plane of bending ($\gamma$) and so couples the two
    transverse directions, the joint one `(2N, 2N)`, bead-major."""
    if not filament.off_axis:
        t = _axes(filament)[1]
        return full[:, t, :, t]
    c = np.array(_transverse_components(filament))
    n = filament.n_beads
    return full[:, c][:, :, :, c].reshape(2 * n, 2 * n)


def _transverse_reduced(filament, positions, jac=None):
    if jac is None:
        jac = _transverse_block(filament, filament.velocity_jacobian(positions))
    if _pinned(filament):
        k = 2 if filament.off_axis else 1
        jac = jac[k:, k:]
    gens = _transverse_zero_modes(filament, positions)
    return _quotient(jac, gens, gens.shape[1])


def transverse_spectrum(filament: ActiveFilament, positions):
    r"""Eigenvalues and modes of the in-plane bending block of a straight filament along $x$.

    About a straight state the linearised dynamics decouples into longitudinal ($x$) and two
    identical transverse ($y$, $z$) blocks; the bending instability lives in the transverse
    block, whose eigenvalues are those of the full `spectrum` without the planar degeneracy
    (so that they are differentiable). Rigid zero modes are projected out. With an active
    axis off the tangent the two transverse directions couple, and the joint block is used.

    **Returns:** `(eigenvalues (M,), modes (M, N))`, sorted by decreasing real part; `modes`
    are transverse displacements per bead (zero at a pinned bead 1); `(M, N, 2)` (the two
    transverse directions, y and z, or x and y at a wall) for an axis off the tangent.
    """
    return _eigenmodes(filament, *_transverse_reduced(filament, positions))


def _eigenmodes(filament, reduced, basis):
    """Eigenvalues `(M,)` and per-bead modes `(M, N)` of a reduced transverse block, sorted by
    decreasing real part."""
    w, v = jnp.linalg.eig(reduced)
    order = jnp.argsort(-w.real)
    w, v = w[order], v[:, order]
    modes = (basis @ v).T
    if filament.off_axis:
        modes = modes.reshape(modes.shape[0], -1, 2)
    if _pinned(filament):
        modes = jnp.concatenate([jnp.zeros_like(modes[:, :1]), modes], axis=1)
    return w, modes


def _with_stresslet(filament, s0):
    return eqx.tree_at(lambda f: f.stresslet, filament, jnp.asarray(s0, jnp.float64))


def growth_rate(filament: ActiveFilament) -> jax.Array:
    """Largest real part of the transverse spectrum at the straight stationary state (1/time).

    Differentiable with respect to every parameter of `filament` (through the Newton solve
    by implicit differentiation, and through the eigenvalue).
    """
    st = straight_stationary_state(filament)
    reduced, _ = _transverse_reduced(filament, st.positions)
    return jnp.max(jnp.linalg.eigvals(reduced).real)


class ScanResult(eqx.Module):
    """Spectra over activity numbers.

    **Fields:** `activity_numbers` `(K,)`; `stresslets` `(K,)` ($s_0$); `eigenvalues` `(K, M)`
    complex (transverse block, sorted by decreasing real part); `longitudinal_max` `(K,)` the
    largest real part of the longitudinal block; `residuals` `(K,)` of the stationary states.
    """

    activity_numbers: jax.Array
    stresslets: jax.Array
    eigenvalues: jax.Array
    longitudinal_max: jax.Array
    residuals: jax.Array


def _check_straight_axis(filament):
    if filament.fluid == "wall":
        if filament.boundary == "free":
            raise ValueError(
                "threshold analysis at a wall is for tethered and clamped filaments standing "
                "on it (cilia); got `boundary='free'`."
            )
        if is_concrete(filament.clamp_direction) and not np.allclose(
            np.asarray(filament.clamp_direction), [0.0, 0.0, 1.0]
        ):
            raise ValueError("threshold analysis at a wall needs `clamp_direction` = (0, 0, 1).")
        return
    if filament.boundary == "clamped" and is_concrete(filament.clamp_direction):
        d = np.asarray(filament.clamp_direction)
        if not np.allclose(d, [1.0, 0.0, 0.0]):
            raise ValueError("threshold analysis needs `clamp_direction` = (1, 0, 0).")


@eqx.filter_jit
def _scan(filament, stresslets):
    def one(s0):
        fil = _with_stresslet(filament, s0)
        st = straight_stationary_state(fil, method="chord")
        full = fil.velocity_jacobian(st.positions)
        long = _axes(fil)[0]
        reduced, _ = _transverse_reduced(fil, st.positions, _transverse_block(fil, full))
        w = jnp.linalg.eigvals(reduced)
        w = w[jnp.argsort(-w.real)]
        jac = full[:, long, :, long]
        if _pinned(fil):
            jac = jac[1:, 1:]
        lon = jnp.linalg.eigvals(jac)
        # the longitudinal block of a free filament has the x-translation zero mode
        lon_max = jnp.sort(lon.real)[-2] if not _pinned(fil) else jnp.max(lon.real)
        return w, lon_max, st.residual, st.result == optx.RESULTS.successful

    return jax.vmap(one)(stresslets)


def scan(filament: ActiveFilament, activity_numbers) -> ScanResult:
    r"""Spectra of the straight stationary state over an array of activity numbers
    $\mathcal{A}_s = L s_0/\kappa$, in one compiled, vmapped call.

    **Arguments:** `filament` (its `stresslet` is replaced); `activity_numbers` `(K,)`.

    **Returns:** a `ScanResult`.
    """
    _check_straight_axis(filament)
    a_s = jnp.atleast_1d(jnp.asarray(activity_numbers, jnp.float64))
    if a_s.ndim != 1:
        raise ValueError("`activity_numbers` must be a 1-d array.")
    stresslets = a_s * filament.kappa / filament.contour_length
    w, lon_max, res, ok = _scan(filament, stresslets)
    if not bool(jnp.all(ok)):
        bad = np.asarray(a_s)[~np.asarray(ok)]
        raise RuntimeError(
            f"the straight stationary state did not converge at A_s = {bad.tolist()}; "
            "narrow `activity_numbers`."
        )
    return ScanResult(a_s, stresslets, w, lon_max, res)


class Threshold(eqx.Module):
    r"""The instability threshold of the straight filament.

    **Fields:**

    - `stresslet`, `activity_number`: $s_{0,c}$ and $\mathcal{A}_c$ (`nan` if none was found).
    - `eigenvalue`: the crossing eigenvalue at threshold (complex).
    - `kind`: `"simple"` (a real eigenvalue crosses zero) or `"hopf"` (a complex pair).
    - `mode`: `(N,)` transverse shape of the unstable mode, normalised, first extremum positive
      (`(N, 2)`, both transverse directions, for an active axis off the tangent).
    - `symmetry`: `"symmetric"` or `"antisymmetric"` about the filament's centre (free), or
      `"none"` (pinned filaments have no such symmetry).
    - `growth_rate`: the largest real part at the returned threshold (should be ~0).
    - `derivatives`: $d\mathcal{A}_c/d\bar\kappa$ and $d\mathcal{A}_c/db_0$ by implicit
      differentiation of `growth_rate(s_{0,c}(\theta), \theta) = 0`.
    - `scanned`: the activity range searched.
    """

    stresslet: float
    activity_number: float
    eigenvalue: complex
    kind: str
    mode: np.ndarray
    symmetry: str
    growth_rate: float
    derivatives: dict
    scanned: tuple


def stability_threshold(
    filament: ActiveFilament,
    activity_range=(0.0, 1000.0),
    *,
    n_scan: int = 41,
    rtol: float = 1e-6,
    max_iterations: int = 60,
) -> Threshold:
    r"""Find the activity where the straight filament loses stability.

    Evaluates the largest transverse growth rate at `n_scan` activity numbers evenly spaced
    over `activity_range`, brackets its first crossing through zero, and refines it by
    bisection with secant steps (Illinois) to relative accuracy `rtol` in $s_0$. The crossing
    eigenvalue says whether the bifurcation is simple or Hopf; its eigenvector gives the mode
    shape; the implicit derivatives come from the gradient of the growth rate there.

    One compiled program (the growth rate at the straight stationary state, its gradient with
    respect to $(s_0, \bar\kappa, b_0)$ and the transverse spectrum) serves the scan, the
    refinement and the derivatives: each evaluation costs milliseconds at the paper's sizes,
    far less than compiling a second, vmapped program for the scan (use `scan` for spectra
    over many activities at once).

    **Arguments:** `filament` (clamped filaments need `clamp_direction` = (1, 0, 0); its
    `stresslet` is replaced); `activity_range` `(low, high)` with $0 \le$ low < high;
    `n_scan` >= 2 scan points; `rtol` > 0; `max_iterations` >= 1 refinement steps.

    **Returns:** a `Threshold` (`nan` thresholds and `kind="none"` if the growth rate does not
    cross zero in the range).

    **Raises:** `ValueError` for a bad argument; `RuntimeError` if the straight stationary
    state does not converge at a scanned or refined activity.
    """
    _check_straight_axis(filament)
    lo_a, hi_a = (float(v) for v in activity_range)
    if not (np.isfinite(lo_a) and np.isfinite(hi_a) and 0 <= lo_a < hi_a):
        raise ValueError(f"`activity_range` must satisfy 0 <= low < high; got {activity_range!r}.")
    if int(n_scan) != n_scan or n_scan < 2:
        raise ValueError(f"`n_scan` must be an integer >= 2; got {n_scan!r}.")
    if not (math.isfinite(rtol) and rtol > 0):
        raise ValueError(f"`rtol` must be finite and > 0; got {rtol!r}.")
    if int(max_iterations) != max_iterations or max_iterations < 1:
        raise ValueError(f"`max_iterations` must be an integer >= 1; got {max_iterations!r}.")
    if jnp.ndim(filament.bending_rigidity) != 0:
        raise ValueError(
            "`stability_threshold` takes a uniform `bending_rigidity` (its derivatives are with "
            "respect to the scalar); for a rigidity profile use `scan` over the activity numbers."
        )
    to_a = float(filament.contour_length / filament.kappa)
    kbar, b0 = float(filament.bending_rigidity), float(filament.bond_length)

    def evaluate(s0):
        """(growth rate, its gradient in (s0, kbar, b0), eigenvalues, modes) at s0."""
        (g, (w, modes, ok)), grad = _rate_grad_and_modes(
            jnp.array([s0, kbar, b0], jnp.float64), filament
        )
        if not bool(ok):
            raise RuntimeError(
                f"the straight stationary state did not converge at A_s = {s0 * to_a:.6g}; "
                "narrow `activity_range`."
            )
        return float(g), np.asarray(grad), w, modes

    s = np.linspace(lo_a, hi_a, int(n_scan)) / to_a
    g = []
    for s0 in s:
        g.append(evaluate(float(s0))[0])
        if len(g) >= 2 and g[-2] < 0 <= g[-1]:
            break  # the first crossing is bracketed
    g = np.asarray(g)
    crossing = np.nonzero((g[:-1] < 0) & (g[1:] >= 0))[0]
    if not crossing.size:
        return Threshold(
            stresslet=float("nan"),
            activity_number=float("nan"),
            eigenvalue=complex("nan"),
            kind="none",
            mode=np.full(filament.n_beads, np.nan),
            symmetry="none",
            growth_rate=float(g.max()),
            derivatives={},
            scanned=(lo_a, hi_a),
        )
    i = int(crossing[0])
    a, b, ga, gb = float(s[i]), float(s[i + 1]), float(g[i]), float(g[i + 1])
    side = 0
    for _ in range(int(max_iterations)):
        c = (a * gb - b * ga) / (gb - ga)  # regula falsi, Illinois-modified
        gc = evaluate(c)[0]
        if gc == 0:
            a = b = c
            break
        if (gc < 0) == (ga < 0):
            a, ga = c, gc
            if side == -1:
                gb /= 2
            side = -1
        else:
            b, gb = c, gc
            if side == 1:
                ga /= 2
            side = 1
        if abs(b - a) <= rtol * abs(c):
            break
    s_c = 0.5 * (a + b)
    g_c, grad, w, modes = evaluate(s_c)
    lam = complex(w[0])
    mode = np.real(np.asarray(modes[0]))
    mode = mode / np.linalg.norm(mode)
    if mode.flat[np.argmax(np.abs(mode))] < 0:
        mode = -mode
    if _pinned(filament):
        symmetry = "none"
    else:
        mirrored = float(np.sum(mode * mode[::-1]))
        symmetry = "symmetric" if mirrored > 0 else "antisymmetric"
    # the crossing eigenvalue is ~0 at the threshold: its imaginary part is judged against the
    # spectrum's scale, not its own modulus (round-off gives a simple root ~1e-18 i)
    scale = float(np.max(np.abs(np.asarray(w))))
    kind = "hopf" if abs(lam.imag) > 1e-10 * max(scale, 1e-300) else "simple"
    return Threshold(
        stresslet=s_c,
        activity_number=s_c * to_a,
        eigenvalue=lam,
        kind=kind,
        mode=mode,
        symmetry=symmetry,
        growth_rate=g_c,
        derivatives=_threshold_derivatives(grad, s_c, kbar, b0, filament.n_beads),
        scanned=(lo_a, hi_a),
    )


def _rate_and_modes(params, filament):
    """Growth rate at (s0, kbar, b0) = `params`, with (eigenvalues, modes, converged) as aux."""
    s0, kbar, b0 = params
    fil = eqx.tree_at(
        lambda f: (f.stresslet, f.bending_rigidity, f.bond_length), filament, (s0, kbar, b0)
    )
    st = straight_stationary_state(fil)
    reduced, basis = _transverse_reduced(fil, st.positions)
    rate = jnp.max(jnp.linalg.eigvals(reduced).real)
    # the modes need eigenvectors, which JAX does not differentiate: taken off the tape
    w, modes = _eigenmodes(fil, *jax.lax.stop_gradient((reduced, basis)))
    return rate, (w, modes, st.result == optx.RESULTS.successful)


@eqx.filter_jit
def _rate_grad_and_modes(params, filament):
    """`((rate, aux), d rate / d params)` of `_rate_and_modes`, in forward mode: three
    parameters, and no reverse pass through the velocity Jacobian (whose transpose through the
    wall's generated kernels compiles for many minutes)."""

    def with_value(p):
        rate, aux = _rate_and_modes(p, filament)
        return rate, (rate, aux)

    grad, (rate, aux) = jax.jacfwd(with_value, has_aux=True)(params)
    return (rate, aux), grad


def _threshold_derivatives(grad, s_c, kbar, b0, n_beads):
    r"""$dA_c/d\bar\kappa$ and $dA_c/db_0$ by the implicit function theorem on
    $g(s_0, \theta) = 0$: $ds_{0,c}/d\theta = -g_\theta/g_{s_0}$, and $A_c = (N-1)b_0^2 s_{0,c}/
    \bar\kappa$; `grad` is $(g_{s_0}, g_{\bar\kappa}, g_{b_0})$ at the threshold."""
    ds_dkbar = -grad[1] / grad[0]
    ds_db0 = -grad[2] / grad[0]
    n1 = n_beads - 1
    a_c = n1 * b0**2 * s_c / kbar
    return {
        "dA_c/dkbar": n1 * b0**2 * ds_dkbar / kbar - a_c / kbar,
        "dA_c/db0": n1 * b0**2 * ds_db0 / kbar + 2.0 * a_c / b0,
        "ds0_c/dkbar": ds_dkbar,
        "ds0_c/db0": ds_db0,
    }
