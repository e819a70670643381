r"""Suspensions: many active filaments in one fluid, all beads coupled hydrodynamically.

$M$ filaments of $N$ beads each, copies of one `ActiveFilament` template. The $MN$ beads move as

$$\dot{\mathbf{R}}_n = \sum_m \mu^{TT}_{nm}\cdot\mathbf{F}_m
  - \frac{7a^3}{6}\sum_{m\ne n}\mathcal{F}^0\mathcal{F}^1\nabla\mathbf{G}:\mathbf{s}_m
  + \mathbf{V}^a_n + \sum_{m\ne n}(\text{quadrupole of }\mathbf{V}^a_m),$$

the sums running over **all** beads of all filaments (Laskar & Adhikari 2015, Eq. 20, applied to
the concatenated positions). Each filament keeps its own bonds, bending energy, tangents and
stresslets $\mathbf{s}_n = s_0(\mathbf{t}_n\mathbf{t}_n - \mathbf{I}/3)$; WCA self-avoidance acts
between every pair of beads except bonded neighbours within one filament (the same exclusion
as in a single `ActiveFilament`, where beads $|m - n| \ge 2$ interact).
"""

import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import _hydro as hydro
from ._geometry import _check_shape_args, _tangent_jacobian
from ._integrate import Trajectory, _finish, _ode_solution, brownian_dynamics
from ._jacobian import pair_potential_force_jacobian
from ._model import ActiveFilament, full_velocity_jacobian
from ._potentials import self_avoidance_energy, self_avoidance_forces, wca_pair_hessian
from ._rosenbrock import Rodas5P
from ._validation import check_positive, is_concrete

__all__ = [
    "Suspension",
    "simulate_suspension",
    "lattice_suspension",
    "lattice_carpet",
    "plot_suspension",
]


class Suspension(eqx.Module):
    r"""$M$ active filaments of $N$ beads in one fluid (paper Eq. 20 for all beads).

    Every filament is a copy of `filament` (same parameters, including a per-bead stresslet
    profile). Hydrodynamic interactions (mobility, stresslets, motile quadrupoles) couple all
    $MN$ beads through the kernels of the template's fluid (`jaxfil._hydro` unbounded,
    `jaxfil.wall` above a no-slip wall), evaluated on the concatenated positions, in blocks of
    `block_size` rows for large $MN$ (memory $O(\text{block}\times MN)$). WCA self-avoidance
    acts between all bead pairs except bonded neighbours within a filament; at a wall every
    bead also feels the wall potential.

    Tethered and clamped templates pin bead 1 of every filament (a carpet of cilia when
    clamped at a wall): the $M$ pin forces are solved jointly, since each pin's force moves
    the fluid at every other pin, from $\mathbf{V}^u_{p_k} + \sum_l\mu_{p_kp_l}
    \mathbf{F}^c_l = 0$ (a $3M\times 3M$ system in the mobility among the pinned beads), and
    act on every bead through the mobility, as in a single `ActiveFilament` (Appendix B). A
    clamped member's first bond is held along the template's `clamp_direction` by its own
    ghost bead. Brownian runs are for free filaments in the unbounded fluid.

    **Arguments:**

    - `filament`: the `ActiveFilament` template, any `boundary`, `fluid="unbounded"` or
      `"wall"`.
    - `n_filaments`: $M \ge 1$.
    - `block_size`: rows per block of the pair sums (WCA and hydrodynamics): `None` (direct up
      to 256 beads in all, blocks of 256 rows above), `0` (always direct) or a positive int.
    - `jacobian`: the Jacobian that implicit solvers use for their Newton iterations or
      Rosenbrock stages (`vector_field_jacobian`): `"exact"` (default; `velocity_jacobian`,
      structured as a single filament's: pair tables over all $MN$ beads, the wall's images,
      the joint pins' response, a few dense $3MN\times 3MN$ products; 0.54 s for a 4 x 4
      carpet of N = 16 cilia on one core) or `"members"`,
      each filament's own exact Jacobian (`ActiveFilament.velocity_jacobian`, as if it were
      alone) on the block diagonal, the couplings between filaments left out. The second
      costs $M$ single-filament Jacobians and serves Newton iterations
      (`jaxfil.default_solver()`, `diffrax.Kvaerno5`) only while the couplings left out are
      weak over a step ($h\gamma\|\mathbf{J}_{kl}\| \ll 1$ for the blocks between
      filaments): filaments many lengths apart take long steps, close ones do not (four
      clamped N = 16 cilia at the wall 20a apart took 44 steps to t = 1e3 and over 8 minutes
      short of t = 1e4, where one alone takes 90 steps). A Rosenbrock method
      (`jaxfil.Rodas5P`) needs the exact Jacobian and refuses it.
    """

    filament: ActiveFilament
    n_filaments: int = eqx.field(static=True)
    block_size: int | None = eqx.field(static=True)
    jacobian: str = eqx.field(static=True, default="exact")

    def __init__(
        self, filament: ActiveFilament, n_filaments: int, *, block_size=None, jacobian="exact"
    ):
        if not isinstance(filament, ActiveFilament):
            raise ValueError(f"`filament` must be an ActiveFilament; got {type(filament)!r}.")
        if isinstance(n_filaments, bool) or int(n_filaments) != n_filaments or n_filaments < 1:
            raise ValueError(f"`n_filaments` must be an integer >= 1; got {n_filaments!r}.")
        hydro.resolve_block_size(block_size, 1)  # validates it
        self.filament = filament
        self.n_filaments = int(n_filaments)
        self.block_size = None if block_size is None else int(block_size)
        if jacobian not in ("exact", "members"):
            raise ValueError(f"`jacobian` must be 'exact' or 'members'; got {jacobian!r}.")
        self.jacobian = jacobian

    @property
    def n_beads(self) -> int:
        """Beads per filament, $N$."""
        return self.filament.n_beads

    @property
    def shape(self) -> tuple[int, int, int]:
        """Shape `(M, N, 3)` of the positions."""
        return (self.n_filaments, self.n_beads, 3)

    def _check(self, positions):
        if tuple(np.shape(positions)) != self.shape:
            raise ValueError(
                f"`positions` must have shape {self.shape} (filaments, beads, 3); got shape "
                f"{tuple(np.shape(positions))}."
            )

    def check_positions(self, positions, name: str = "positions") -> None:
        """Shape, finiteness and, at a wall, every bead above $z = a$ (`ValueError` naming the
        filament and bead); concrete arrays only."""
        self._check(positions)
        if self.filament.fluid == "wall" and is_concrete(positions):
            z = np.asarray(positions)[..., 2]
            low = np.argwhere(~(z > float(self.filament.bead_radius)))
            if low.size:
                k, n = low[0]
                raise ValueError(
                    f"`{name}`: bead {n + 1} of filament {k + 1} is at z = {z[k, n]:.6g}, not "
                    f"above the wall's reach z = a = {float(self.filament.bead_radius):.6g}."
                )

    @property
    def _pinned(self) -> bool:
        return self.filament.boundary != "free"

    # ------------------------------------------------------------------------------------------
    # Potentials and active terms, per filament and between filaments.

    def energy(self, positions) -> jax.Array:
        r"""Total potential energy: bonds and bending of every filament plus WCA between all
        non-bonded pairs, a scalar."""
        self._check(positions)
        fil = self.filament
        local = jnp.sum(jax.vmap(fil._local_energy)(positions))
        wca = self_avoidance_energy(
            positions.reshape(-1, 3),
            fil.self_avoidance_strength,
            fil.self_avoidance_range,
            chain_length=self.n_beads,
            block_size=self.block_size,
        )
        return local + wca

    def forces(self, positions) -> jax.Array:
        r"""Forces $-\nabla_n U + \alpha\mathbf{t}_n$ on every bead, `(M, N, 3)`."""
        self._check(positions)
        fil = self.filament
        local = jax.vmap(fil._local_forces)(positions)
        wca = self_avoidance_forces(
            positions.reshape(-1, 3),
            fil.self_avoidance_strength,
            fil.self_avoidance_range,
            chain_length=self.n_beads,
            block_size=self.block_size,
        )
        return local + wca.reshape(self.shape)

    def stresslets(self, positions) -> jax.Array:
        r"""Active stresslets along each filament's own active axes (its tangents by default),
        `(M, N, 3, 3)`."""
        self._check(positions)
        return jax.vmap(self.filament.stresslets)(positions)

    # ------------------------------------------------------------------------------------------
    # Velocities.

    def velocity_unchecked(self, positions) -> jax.Array:
        """`velocity` without the run-time checks (the vector field of the integrators)."""
        return self._constrained(positions)[0]

    def _constrained(self, positions):
        """Velocities `(M, N, 3)` and the pin forces `(M, 3)` (zero for free filaments)."""
        self._check(positions)
        fil = self.filament
        a, eta = fil.bead_radius, fil.viscosity
        k = fil._kernels
        r = positions.reshape(-1, 3)
        f = self.forces(positions).reshape(-1, 3)
        if fil.hydrodynamics == "local":
            v = f / (6.0 * jnp.pi * eta * a)
        else:
            v = k._velocity_from_forces(r, f, a, eta, fil.faxen, self.block_size)
            s = self.stresslets(positions).reshape(-1, 3, 3)
            v = v + k._velocity_from_stresslets(r, s, a, fil.faxen, self.block_size)
        if fil.motile:
            q = jax.vmap(fil.swimming_velocities)(positions).reshape(-1, 3)
            v = v + q
            if fil.hydrodynamics == "full":
                v = v + k._velocity_from_quadrupoles(r, q, a)
        v = v.reshape(self.shape)
        if not self._pinned:
            return v, jnp.zeros((self.n_filaments, 3), v.dtype)
        # every pin at rest: V^u_p + mu_pp F^c = 0, all pins at once
        base = positions[:, 0]
        if fil.hydrodynamics == "local":
            f_c = -6.0 * jnp.pi * eta * a * v[:, 0]
            return v.at[:, 0].set(0.0), f_c
        m3 = 3 * self.n_filaments
        unit = jnp.eye(m3, dtype=v.dtype).reshape(m3, -1, 3)
        mu_pp = jax.vmap(
            lambda e: k._velocity_from_forces(base, e, a, eta, fil.faxen, None).reshape(-1)
        )(unit).T  # (3M, 3M), the same kernel as the velocities
        f_c = -jnp.linalg.solve(mu_pp, v[:, 0].reshape(-1)).reshape(-1, 3)
        f_pins = jnp.zeros(self.shape, v.dtype).at[:, 0].set(f_c).reshape(-1, 3)
        v = v + k._velocity_from_forces(r, f_pins, a, eta, fil.faxen, self.block_size).reshape(
            self.shape
        )
        return v.at[:, 0].set(0.0), f_c

    def constraint_forces(self, positions) -> jax.Array:
        """The pin forces `(M, 3)` on bead 1 of every filament (force; zeros when free)."""
        return self._constrained(positions)[1]

    def velocity(self, positions) -> jax.Array:
        r"""Deterministic bead velocities `(M, N, 3)` (length / time) of all filaments.

        **Raises:** `ValueError` for a wrong shape; under `jit`, an `EquinoxRuntimeError` if the
        positions are not finite, two bonded beads coincide, or the velocity is not finite.
        """
        self._check(positions)
        positions = eqx.error_if(
            positions, ~jnp.all(jnp.isfinite(positions)), "`positions` contain non-finite values."
        )
        bonds = jnp.linalg.norm(jnp.diff(positions, axis=1), axis=-1)
        positions = eqx.error_if(
            positions,
            jnp.any(bonds <= 1e-12 * self.filament.bead_radius),
            "two bonded beads coincide: tangents and bond angles are undefined.",
        )
        v = self.velocity_unchecked(positions)
        return eqx.error_if(
            v, ~jnp.all(jnp.isfinite(v)), "the suspension velocity is not finite (beads overlap)."
        )

    def vector_field(self, t, y, args=None) -> jax.Array:
        """`velocity_unchecked` with the `(t, y, args)` signature of a diffrax `ODETerm`."""
        del t, args
        return self.velocity_unchecked(y)

    def vector_field_jacobian(self, t, y, args=None) -> jax.Array:
        """The Jacobian `(M, N, 3, M, N, 3)` of `vector_field` used by implicit solvers:
        exact (`jacobian="exact"`, `velocity_jacobian`) or the members' own on the block
        diagonal (`jacobian="members"`)."""
        del t, args
        if self.jacobian == "exact":
            return self._velocity_jacobian(y)
        blocks = jax.vmap(self.filament._velocity_jacobian_impl)(y)  # (M, N, 3, N, 3)
        eye = jnp.eye(self.n_filaments, dtype=y.dtype)
        return jnp.einsum("kl,knipj->knilpj", eye, blocks)

    def velocity_jacobian(self, positions) -> jax.Array:
        r"""The exact Jacobian $\partial\dot{\mathbf{R}}_{kn}/\partial\mathbf{R}_{lp}$ of
        `velocity`, shape `(M, N, 3, M, N, 3)`, couplings between filaments and the joint pin
        forces included.

        Built as `ActiveFilament.velocity_jacobian` is, on all $MN$ beads at once: the closed-form
        pair derivatives on the whole pair table (`jaxfil._model.pair_jacobian_full`, and the
        wall's images by `jaxfil._model.wall_image_jacobian`), the force Jacobian (each
        filament's bonded Hessian on the block diagonal, WCA between all pairs), the tangents'
        block-diagonal factored Jacobian, and for pinned filaments the derivative of the joint
        pin forces, $\partial\mathbf{F}^c = -\mu_{pp}^{-1}\,\partial\mathbf{V}_p$ with
        $\partial\mathbf{V}_p$ the pins' rows of the Jacobian at fixed pin forces. A few
        dense $3MN\times 3MN$ products instead of the $3MN$ forward passes of `jax.jacfwd`;
        equal to it to round-off (tested).

        **Arguments:** `positions` `(M, N, 3)` (length).

        **Returns:** `(M, N, 3, M, N, 3)` (1 / time).
        """
        self._check(positions)
        return self._velocity_jacobian(positions)

    def _force_jacobian(self, positions):
        """Exact `(MN, 3, MN, 3)` Jacobian of `forces`: every filament's own on the block
        diagonal (bonds, bending, clamp, alpha t, its WCA pairs, the wall), WCA between
        filaments off it."""
        fil = self.filament
        m, n = self.n_filaments, self.n_beads
        blocks = jax.vmap(fil._force_jacobian_soa)(positions)  # (M, 3, 3, N, N)
        eye = jnp.eye(m, dtype=positions.dtype)
        soa = jnp.einsum("kl,kijnq->ijknlq", eye, blocks).reshape(3, 3, m * n, m * n)
        member = np.repeat(np.arange(m), n)
        between = jnp.asarray(member[:, None] != member[None, :])
        soa = soa + pair_potential_force_jacobian(
            lambda x: wca_pair_hessian(x, fil.self_avoidance_strength, fil.self_avoidance_range),
            positions.reshape(-1, 3),
            between,
        )
        soa = jax.lax.optimization_barrier(soa)
        return jnp.transpose(soa, (2, 0, 3, 1))

    def _velocity_jacobian(self, positions):
        fil = self.filament
        m, n = self.n_filaments, self.n_beads
        p = m * n
        a, eta = fil.bead_radius, fil.viscosity
        drag = 6.0 * jnp.pi * eta * a
        r = positions.reshape(p, 3)
        d_f = self._force_jacobian(positions)
        pins = np.arange(m) * n
        if fil.hydrodynamics == "local":
            jac = d_f / drag
            if fil.motile:
                dq = jax.jacfwd(lambda y: jax.vmap(fil.swimming_velocities)(y))(positions)
                jac = jac + dq.reshape(p, 3, p, 3)
            if self._pinned:
                jac = jac.at[pins].set(0.0)
            return jac.reshape(m, n, 3, m, n, 3)
        t, q, e = jax.vmap(_tangent_jacobian)(positions)  # (M, N, 3), (M, 3, 3, N), (M, N, N)
        eye = jnp.eye(m, dtype=positions.dtype)
        tangent_jacobian = (
            t.reshape(p, 3),
            jnp.moveaxis(q, 0, 2).reshape(3, 3, p),
            jnp.einsum("kl,kab->kalb", eye, e).reshape(p, p),
        )

        axis_jacobian = None
        if fil.off_axis:  # each member's banded axis Jacobian on the block diagonal
            axes, d_axes = jax.vmap(fil._axis_jacobian)(positions)
            d_axes = jnp.einsum("kl,kmapj->kmalpj", eye, d_axes).reshape(p, 3, p, 3)
            axis_jacobian = (axes.reshape(p, 3), d_axes)

        def stresslets(x):
            return self.stresslets(x.reshape(self.shape)).reshape(p, 3, 3)

        def swimming(x):
            return jax.vmap(fil.swimming_velocities)(x.reshape(self.shape)).reshape(p, 3)

        jac = full_velocity_jacobian(
            fil,
            r,
            self.forces(positions).reshape(p, 3),
            d_f,
            tangent_jacobian,
            jnp.tile(jnp.broadcast_to(fil.stresslet, (n,)), m),
            stresslets,
            swimming,
            pins if self._pinned else None,
            self._constrained(positions)[1] if self._pinned else None,
            axis_jacobian,
        )
        return jac.reshape(m, n, 3, m, n, 3)

    # ------------------------------------------------------------------------------------------
    # Brownian motion (flattened to (MN, 3) for `brownian_dynamics`).

    def _flat_velocity(self, r):
        return self.velocity_unchecked(r.reshape(self.shape)).reshape(-1, 3)

    def _noise_factor(self, r):
        fil = self.filament
        a, eta = fil.bead_radius, fil.viscosity
        if fil.hydrodynamics == "local":
            return jnp.eye(r.size, dtype=r.dtype) / jnp.sqrt(6.0 * jnp.pi * eta * a)
        return jnp.linalg.cholesky(hydro.mobility_matrix(r, a, eta))


def simulate_suspension(
    suspension: Suspension,
    positions0,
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
) -> Trajectory:
    r"""Integrate a suspension from `positions0` `(M, N, 3)` for a time `t_final`.

    Like `jaxfil.simulate`, but the default deterministic solver is the explicit
    `diffrax.Tsit5()`: an implicit solver factorises the dense $3MN\times 3MN$ Jacobian
    (`Suspension.velocity_jacobian`) every step, $O((3MN)^3)$, which pays for stiff problems of
    up to a few hundred beads: carpets of cilia and pinned filaments, where explicit steps are
    limited by the fastest (bond) modes, rates $\sim k/(6\pi\eta a)$ (pass
    `solver=jaxfil.Rodas5P()`; `experiments/cilia_carpet.py`).

    Brownian when `temperature > 0`: Euler-Maruyama with the Cholesky factor of the
    $3MN\times 3MN$ RPY mobility (divergence-free for free filaments), `dt` defaulting to
    $0.02\cdot 6\pi\eta a/k$; `key` required.

    **Returns:** a `Trajectory` with `positions` `(T, M, N, 3)`.

    **Raises:** `ValueError` for bad arguments; `SolveError` naming the last finite saved time if
    the solve stops early or the state becomes non-finite (outside JAX transformations).
    """
    if not isinstance(suspension, Suspension):
        raise ValueError(f"`suspension` must be a Suspension; got {type(suspension)!r}.")
    suspension.check_positions(positions0, "positions0")
    check_positive("t_final", t_final)
    check_positive("rtol", rtol)
    check_positive("atol", atol)
    check_positive("temperature", temperature, allow_zero=True)
    if int(max_steps) != max_steps or max_steps < 1:
        raise ValueError(f"`max_steps` must be an integer >= 1; got {max_steps!r}.")
    if int(n_saves) != n_saves or n_saves < 2:
        raise ValueError(f"`n_saves` must be an integer >= 2; got {n_saves!r}.")
    if adjoint is None:
        adjoint = diffrax.RecursiveCheckpointAdjoint()
    elif not isinstance(adjoint, diffrax.AbstractAdjoint):
        raise ValueError(f"`adjoint` must be a diffrax adjoint; got {adjoint!r}.")
    y0 = jnp.asarray(positions0, jnp.float64)
    fil = suspension.filament
    brownian = not (is_concrete(temperature) and float(temperature) == 0.0)
    if brownian:
        if suspension._pinned or fil.fluid != "unbounded":
            raise ValueError(
                "`temperature` must be 0 for a suspension of pinned filaments or at a wall: "
                "Brownian suspensions are free filaments in the unbounded fluid (got "
                f"boundary={fil.boundary!r}, fluid={fil.fluid!r})."
            )
        if fil.hydrodynamics == "full" and not fil.faxen:
            raise ValueError(
                "`temperature` must be 0 when `faxen=False`: the Oseen mobility is not positive "
                "definite, so it has no Cholesky factor."
            )
        if dt is None:
            dt = float(0.02 * 6.0 * math.pi * fil.viscosity * fil.bead_radius / fil.spring_constant)
        traj = brownian_dynamics(
            suspension._flat_velocity,
            suspension._noise_factor,
            y0.reshape(-1, 3),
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
        positions = traj.positions.reshape(-1, *suspension.shape)
        return Trajectory(t=traj.t, positions=positions, stats=traj.stats, result=traj.result)
    ts = jnp.linspace(t0, t0 + t_final, int(n_saves))
    traced = not is_concrete((suspension, y0, t_final))
    solver = diffrax.Tsit5() if solver is None else solver
    if suspension.jacobian == "members" and isinstance(solver, Rodas5P):
        raise ValueError(
            "`solver`: a Rosenbrock method (Rodas5P) needs the exact Jacobian; with "
            "`Suspension(..., jacobian='members')` use a Newton-based implicit solver "
            "(`jaxfil.default_solver()`, `diffrax.Kvaerno5()`)."
        )
    tol = jnp.asarray(rtol, jnp.float64), jnp.asarray(atol, jnp.float64)  # not recompiled
    sol = _ode_solution(suspension, y0, ts, *tol, solver, max_steps, progress, traced, adjoint)
    return _finish(sol, ts, t_final, traced)


def lattice_suspension(
    n_filaments: int,
    n_beads: int,
    bond_length: float = 4.0,
    *,
    spacing: float | None = None,
    seed: int = 0,
    clearance: float = 2.0 ** (1.0 / 6.0) * 2.0,
    perturbation: float = 0.0,
    max_tries: int = 200,
) -> jax.Array:
    r"""Straight filaments centred on a simple cubic lattice, randomly oriented, not overlapping.

    Filament $k$ is centred on the $k$-th site of a $K^3$ lattice ($K = \lceil M^{1/3}\rceil$)
    of the given `spacing`, centred on the origin, along a direction drawn uniformly on the
    sphere; independent Gaussian displacements of standard deviation `perturbation` are added to
    every bead. Directions (and the displacements) are redrawn until every bead is further than
    `clearance` from every bead of the filaments already placed (the default is the WCA cut-off
    $2^{1/6}\sigma$ at $\sigma = 2a$, $a = 1$: no self-avoidance force between filaments).

    **Arguments:**

    - `n_filaments` $M \ge 1$; `n_beads` $N \ge 3$; `bond_length` $b_0 > 0$.
    - `spacing`: lattice constant (length); default $L + $ `clearance` with $L = (N-1)b_0$,
      at which any orientations are non-overlapping.
    - `seed`: NumPy seed (reproducible); `clearance` (length) > 0; `perturbation` >= 0.
    - `max_tries`: draws per filament before giving up.

    **Returns:** positions `(M, N, 3)`, float64.

    **Raises:** `ValueError` if a filament cannot be placed in `max_tries` draws (the lattice is
    too dense: increase `spacing`).
    """
    if isinstance(n_filaments, bool) or int(n_filaments) != n_filaments or n_filaments < 1:
        raise ValueError(f"`n_filaments` must be an integer >= 1; got {n_filaments!r}.")
    _check_shape_args(n_beads, bond_length)
    check_positive("clearance", clearance)
    check_positive("perturbation", perturbation, allow_zero=True)
    m, n = int(n_filaments), int(n_beads)
    length = (n - 1) * float(bond_length)
    if spacing is None:
        spacing = length + float(clearance) + 1e-9 * length
    check_positive("spacing", spacing)
    side = max(1, math.ceil(round(m ** (1.0 / 3.0), 9)))
    grid = np.stack(np.meshgrid(*(np.arange(side),) * 3, indexing="ij"), -1).reshape(-1, 3)
    centres = (grid[:m] - 0.5 * (side - 1)) * float(spacing)
    rng = np.random.default_rng(seed)
    s = (np.arange(n) - 0.5 * (n - 1)) * float(bond_length)
    placed = []
    for k in range(m):
        for _ in range(max_tries):
            d = rng.standard_normal(3)
            d /= np.linalg.norm(d)
            r = centres[k] + s[:, None] * d[None, :]
            if perturbation > 0:
                r = r + perturbation * rng.standard_normal((n, 3))
            if not placed:
                break
            others = np.concatenate(placed)
            near = np.abs(others - centres[k]).max(axis=1) <= length + clearance
            if not near.any():
                break
            d2 = np.sum((r[:, None, :] - others[near][None]) ** 2, axis=-1)
            if d2.min() > clearance**2:
                break
        else:
            raise ValueError(
                f"could not place filament {k} without overlap in {max_tries} draws at spacing "
                f"{float(spacing):.6g} (filament length {length:.6g}); increase `spacing`."
            )
        placed.append(r)
    return jnp.asarray(np.stack(placed))


def lattice_carpet(
    shape: tuple[int, int],
    n_beads: int,
    spacing: float,
    *,
    lattice: str = "square",
    bond_length: float = 4.0,
    height: float = 3.0,
    direction=(0.0, 0.0, 1.0),
    perturbation: float = 0.0,
    seed: int = 0,
) -> jax.Array:
    r"""Straight cilia standing on the wall from the sites of a square or hexagonal lattice:
    the start of a carpet (`Suspension` of a clamped `fluid="wall"` template).

    Filament $k$ has its first bead at lattice site $k$ at `height`, and its beads at
    `bond_length` intervals along `direction` (the template's `clamp_direction`); sites run
    along $x$ first, the lattice centred on the origin. `perturbation` adds independent
    Gaussian displacements along $x$ (the beat direction of an upright cilium) to beads 3 to
    $N$ of every filament, so that each leaves its straight, unstable state.

    **Arguments:**

    - `shape`: `(n_x, n_y)` sites, $M = n_xn_y$ filaments.
    - `n_beads`: $N \ge 3$; `spacing`: distance between neighbouring bases (length), > 0.
    - `lattice`: `"square"`, or `"hexagonal"` (rows along $x$, every other row shifted by
      half a spacing, rows $\sqrt{3}/2$ spacings apart).
    - `bond_length` (length) > 0; `height`: of the bases above the wall (length), > 1 (in
      bead radii); `direction`: `(3,)`, pointing away from the wall; `perturbation` >= 0
      (length); `seed`: NumPy seed.

    **Returns:** positions `(M, N, 3)`, float64.
    """
    if lattice not in ("square", "hexagonal"):
        raise ValueError(f"`lattice` must be 'square' or 'hexagonal'; got {lattice!r}.")
    nx, ny = (int(v) for v in shape)
    if nx < 1 or ny < 1 or tuple(shape) != (nx, ny):
        raise ValueError(f"`shape` must be two integers >= 1; got {shape!r}.")
    _check_shape_args(n_beads, bond_length)
    check_positive("spacing", spacing)
    check_positive("perturbation", perturbation, allow_zero=True)
    d = np.asarray(direction, dtype=float)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
        raise ValueError(f"`direction` must be a finite non-zero (3,) vector; got {direction!r}.")
    d = d / np.linalg.norm(d)
    if d[2] <= 0:
        raise ValueError(f"`direction` must point away from the wall (z > 0); got {direction!r}.")
    if not float(height) > 1.0:
        raise ValueError(f"`height` must be > 1 (the bead radius); got {height!r}.")
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    x, y = ix.astype(float), iy.astype(float)
    if lattice == "hexagonal":
        x = x + 0.5 * (iy % 2)
        y = y * math.sqrt(3.0) / 2.0
    sites = np.c_[x.ravel() - x.mean(), y.ravel() - y.mean()] * float(spacing)
    s = float(bond_length) * np.arange(int(n_beads))
    r = np.zeros((nx * ny, int(n_beads), 3))
    r[:, :, :2] = sites[:, None, :]
    r[:, :, 2] = float(height)
    r = r + s[None, :, None] * d[None, None, :]
    if perturbation > 0:
        rng = np.random.default_rng(seed)
        r[:, 2:, 0] += float(perturbation) * rng.standard_normal((nx * ny, int(n_beads) - 2))
    return jnp.asarray(r)


def plot_suspension(positions, *, ax=None, title=None):
    """Draw every filament of one frame `(M, N, 3)`, projected on the plane of largest spread.

    **Returns:** the matplotlib figure.
    """
    import matplotlib.pyplot as plt

    from ._flowfield import PLANES, best_plane

    positions = np.asarray(positions)
    i, j = PLANES[best_plane(positions.reshape(-1, 3))]
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 6), dpi=120)
    else:
        fig = ax.figure
    colours = plt.cm.viridis(np.linspace(0.0, 1.0, positions.shape[0]))
    for r, c in zip(positions, colours, strict=True):
        ax.plot(r[:, i], r[:, j], "-", lw=1.0, color=c)
        ax.plot(r[0, i], r[0, j], "o", ms=2.0, color=c)
    names = "xyz"
    ax.set_xlabel(f"{names[i]} / a")
    ax.set_ylabel(f"{names[j]} / a")
    ax.set_aspect("equal", adjustable="datalim")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig
