r"""Ensembles of filament runs: one compiled, vectorised (`jax.vmap`) call for many members.

A sweep over parameters (activity, stiffness, ...) or over noise realisations is a batch of
independent `jaxfil.simulate` runs. `simulate_ensemble` stacks the members' filaments, initial
positions and keys along a leading axis and integrates them all in one `vmap`-ed solve, which
for small filaments is many times faster than a Python loop of runs (the per-step overheads are
paid once for the whole batch). With `devices=`, the members are split across devices
(`jax.shard_map` over a one-axis `Mesh`): each device integrates its share, no communication.
"""

from collections.abc import Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from ._integrate import SolveError, Trajectory, simulate
from ._model import ActiveFilament
from ._rosenbrock import Rodas5P

__all__ = ["simulate_ensemble", "stack_filaments"]

_AXIS = "members"


def stack_filaments(filaments: Sequence[ActiveFilament]) -> ActiveFilament:
    r"""Stack filaments that differ only in array-valued parameters into one batched filament.

    **Arguments:**

    - `filaments`: a non-empty sequence of `ActiveFilament`s with the same number of beads,
      boundary condition, hydrodynamics and other static settings; their float parameters
      (stresslet, stiffnesses, radius, viscosity, ...) may differ.

    **Returns:** an `ActiveFilament` whose array leaves have a leading axis of length
    `len(filaments)`, for `simulate_ensemble` (not for direct use: its methods expect one member).

    **Raises:** `ValueError` if the sequence is empty, holds something other than filaments, or
    the static settings differ.
    """
    filaments = list(filaments)
    if not filaments:
        raise ValueError("`filaments` must be a non-empty sequence of ActiveFilament.")
    if not all(isinstance(f, ActiveFilament) for f in filaments):
        raise ValueError("`filaments` must contain only ActiveFilament instances.")
    parts = [eqx.partition(f, eqx.is_array) for f in filaments]
    static = parts[0][1]
    shapes = jax.tree_util.tree_map(jnp.shape, parts[0][0])
    for dynamic, other in parts[1:]:
        if jax.tree_util.tree_structure(other) != jax.tree_util.tree_structure(static) or not (
            eqx.tree_equal(other, static)
        ):
            raise ValueError(
                "`filaments` must share their static settings (n_beads, boundary, "
                "hydrodynamics, faxen, ...); only float parameters may differ."
            )
        if jax.tree_util.tree_map(jnp.shape, dynamic) != shapes:
            raise ValueError("`filaments` parameters must have the same shapes in every member.")
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *[p[0] for p in parts])
    return eqx.combine(stacked, static)


def _batch_size(filament_batched, positions_batched, positions0, keys, filament):
    sizes = {}
    if filament_batched:
        leaves = jax.tree_util.tree_leaves(eqx.filter(filament, eqx.is_array))
        sizes["filaments"] = int(leaves[0].shape[0])
    if positions_batched:
        sizes["positions0"] = int(np.shape(positions0)[0])
    if keys is not None:
        sizes["keys"] = int(np.shape(keys)[0])
    if not sizes:
        raise ValueError(
            "nothing to batch over: give a sequence of `filaments`, positions0 of shape "
            "(B, N, 3), or `keys` of shape (B,)."
        )
    if len(set(sizes.values())) != 1:
        raise ValueError(f"ensemble members disagree in number: {sizes}.")
    return next(iter(sizes.values()))


def _as_keys(keys):
    if keys is None:
        return None
    if isinstance(keys, jax.Array) and jax.dtypes.issubdtype(keys.dtype, jax.dtypes.prng_key):
        if keys.ndim != 1:
            raise ValueError(f"`keys` must be a 1-d array of PRNG keys; got shape {keys.shape}.")
        return keys
    seeds = np.asarray(keys)
    if seeds.ndim != 1 or not np.issubdtype(seeds.dtype, np.integer):
        raise ValueError(
            "`keys` must be a 1-d array of jax PRNG keys (`jax.random.split(key, B)`) or a "
            f"sequence of int seeds; got {keys!r:.80}."
        )
    return jax.vmap(jax.random.key)(jnp.asarray(seeds))


def simulate_ensemble(
    filaments: ActiveFilament | Sequence[ActiveFilament],
    positions0,
    t_final: float,
    *,
    keys=None,
    devices: Sequence[jax.Device] | None = None,
    **simulate_kwargs,
) -> Trajectory:
    r"""Integrate a batch of independent filament runs in one vectorised solve.

    Equivalent to `[jaxfil.simulate(f_b, R0_b, t_final, key=k_b, **simulate_kwargs) for b]`,
    stacked, but traced once and run as one `jax.vmap`-ed diffrax solve (each member keeps its
    own adaptive step sizes in deterministic runs; Brownian runs share `dt`).

    **Arguments:**

    - `filaments`: one `ActiveFilament` shared by every member, or a sequence of `B` of them
      (stacked with `stack_filaments`: float parameters may differ, static settings may not).
    - `positions0`: initial positions, `(N, 3)` shared by every member or `(B, N, 3)` (length).
    - `t_final`: duration (time), > 0, the same for every member.
    - `keys`: for Brownian runs (`temperature > 0` in `simulate_kwargs`): `B` PRNG keys (e.g.
      `jax.random.split(key, B)`) or `B` int seeds, one noise realisation per member. `None`
      for deterministic runs.
    - `devices`: optional sequence of devices (e.g. `jax.devices()`) to split the members over
      (`jax.shard_map` on a one-axis mesh); the batch is padded to a multiple of their number by
      repeating the last member, and the padding is dropped from the result. `None`: the
      default device.
    - `simulate_kwargs`: passed to `jaxfil.simulate` (`n_saves`, `rtol`, `atol`, `solver`,
      `temperature`, `dt`, `max_steps`, `t0`, ...). `progress` is not supported. The
      deterministic default solver is `simulate`'s for a call on concrete values,
      `jaxfil.Rodas5P()` (pass `solver=jaxfil.default_solver()` to differentiate through the
      batch cheaply).

    **Returns:** a `Trajectory` whose fields have a leading batch axis: `t` `(B, T)`,
    `positions` `(B, T, N, 3)`, `stats` values `(B,)`, `result` `(B,)`.

    **Raises:** `ValueError` for inconsistent batch sizes or bad arguments; `SolveError` naming
    the members whose solve failed.
    """
    if simulate_kwargs.get("progress"):
        raise ValueError("`progress` is not supported by simulate_ensemble.")
    if simulate_kwargs.get("solver") is None and not simulate_kwargs.get("temperature", 0.0):
        # the solver of `simulate` called on concrete values (inside the vmap it is traced)
        simulate_kwargs = dict(simulate_kwargs, solver=Rodas5P())
    if isinstance(filaments, ActiveFilament):
        filament, filament_batched = filaments, False
    else:
        filament, filament_batched = stack_filaments(filaments), True
    n = filament.n_beads
    shape = np.shape(positions0)
    if shape == (n, 3):
        positions_batched = False
    elif len(shape) == 3 and shape[1:] == (n, 3):
        positions_batched = True
    else:
        raise ValueError(
            f"`positions0` must have shape ({n}, 3) or (B, {n}, 3); got shape {shape}."
        )
    keys = _as_keys(keys)
    brownian = float(simulate_kwargs.get("temperature", 0.0)) > 0.0
    if brownian and keys is None:
        raise ValueError("`keys` (one per member) are required when `temperature > 0`.")
    if not brownian and keys is not None:
        raise ValueError("`keys` are only used by Brownian runs (`temperature > 0`).")
    size = _batch_size(filament_batched, positions_batched, positions0, keys, filament)

    if brownian and simulate_kwargs.get("dt") is None:
        # simulate's default step, computed here (outside vmap) and shared: the smallest
        # fiftieth of a bond relaxation time over the members
        drag = 6.0 * np.pi * np.asarray(filament.viscosity) * np.asarray(filament.bead_radius)
        simulate_kwargs["dt"] = float(np.min(0.02 * drag / np.asarray(filament.spring_constant)))

    # Broadcast everything to the batch, so that one code path (and sharding) serves all cases.
    dynamic, static = eqx.partition(filament, eqx.is_array)
    if not filament_batched:
        dynamic = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (size, *x.shape)), dynamic)
    y0 = jnp.asarray(positions0, jnp.float64)
    if not positions_batched:
        y0 = jnp.broadcast_to(y0, (size, n, 3))
    if devices is not None:
        devices = tuple(devices)
        if not devices:
            raise ValueError("`devices` must be a non-empty sequence of jax devices or None.")
        padded = -(-size // len(devices)) * len(devices)
        if padded != size:
            dynamic, y0, keys = jax.tree_util.tree_map(
                lambda x: jnp.concatenate(
                    [x, jnp.broadcast_to(x[-1:], (padded - size, *x.shape[1:]))]
                ),
                (dynamic, y0, keys),
            )
    options = tuple(sorted(simulate_kwargs.items()))
    t, positions, stats, result = _run_batch(
        static, float(t_final), options, devices, dynamic, y0, keys
    )
    t, positions = t[:size], positions[:size]
    stats = {k: v[:size] for k, v in stats.items()}
    result = jax.tree_util.tree_map(lambda x: x[:size], result)
    ok = np.asarray(result == diffrax.RESULTS.successful).reshape(-1)
    if not ok.all():
        raise SolveError(
            f"the solves of ensemble members {np.flatnonzero(~ok).tolist()} of {size} failed."
        )
    return Trajectory(t=t, positions=positions, stats=stats, result=result)


@eqx.filter_jit
def _run_batch(static, t_final, options, devices, dynamic, y0, keys):
    """The vmapped (and, with `devices`, shard-mapped) batch of `simulate` calls; compiled once
    per static configuration."""
    simulate_kwargs = dict(options)

    def run_one(dynamic_b, y0_b, key_b):
        fil = eqx.combine(dynamic_b, static)
        traj = simulate(fil, y0_b, t_final, key=key_b, **simulate_kwargs)
        return traj.t, traj.positions, traj.stats, traj.result

    run = jax.vmap(run_one)
    if devices is not None:
        mesh = Mesh(np.asarray(devices), (_AXIS,))
        spec = PartitionSpec(_AXIS)
        run = jax.shard_map(run, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)
    return run(dynamic, y0, keys)
