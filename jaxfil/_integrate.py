r"""Deterministic time integration of the filament equations with diffrax.

The straight-filament dynamics is stiff (spring modes relax at rates ~1, the activity-driven
instability grows at rates ~1e-5 at the paper's parameters), so the default solver is the
implicit, L-stable `diffrax.Kvaerno5` with a PID step-size controller.
"""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from ._custom_types import Positions
from ._geometry import check_filament_positions
from ._model import ActiveFilament
from ._validation import check_positive

__all__ = ["Trajectory", "simulate", "SolveError"]


class SolveError(RuntimeError):
    """A solve that did not reach `t_final` (step limit, non-finite state, step-size collapse)."""


class Trajectory(eqx.Module):
    """A solved trajectory.

    **Fields:**

    - `t`: save times `(T,)`.
    - `positions`: bead positions `(T, N, 3)`.
    - `stats`: solver statistics (`num_steps`, `num_accepted_steps`, `num_rejected_steps`).
    """

    t: jax.Array
    positions: jax.Array
    stats: dict


@eqx.filter_jit
def _solve(filament, positions0, ts, rtol, atol, solver, max_steps):
    term = diffrax.ODETerm(filament.vector_field)
    controller = diffrax.PIDController(rtol=rtol, atol=atol, pcoeff=0.3, icoeff=0.4)
    return diffrax.diffeqsolve(
        term,
        solver,
        t0=ts[0],
        t1=ts[-1],
        dt0=None,
        y0=positions0,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=controller,
        max_steps=max_steps,
        throw=False,
    )


def simulate(
    filament: ActiveFilament,
    positions0: Positions,
    t_final: float,
    *,
    n_saves: int = 101,
    rtol: float = 1e-6,
    atol: float = 1e-8,
    solver: diffrax.AbstractSolver | None = None,
    max_steps: int = 100_000,
) -> Trajectory:
    r"""Integrate $\dot{\mathbf{R}} = $ `filament.velocity(R)` from `positions0` to `t_final`.

    **Arguments:**

    - `filament`: the model.
    - `positions0`: initial positions `(N, 3)` (length).
    - `t_final`: final time (time), > 0.
    - `n_saves`: number of equally spaced save times including 0 and `t_final`, >= 2.
    - `rtol`, `atol`: tolerances of the PID step-size controller, > 0.
    - `solver`: a diffrax solver; default `diffrax.Kvaerno5()` (implicit, for stiff problems).
    - `max_steps`: step limit, >= 1.

    **Returns:** a `Trajectory`.

    **Raises:** `SolveError`, naming the time reached, if the solve stops early or the state
    becomes non-finite; no NaN is ever returned.
    """
    check_filament_positions(positions0, filament.n_beads)
    check_positive("t_final", t_final)
    check_positive("rtol", rtol)
    check_positive("atol", atol)
    if int(n_saves) != n_saves or n_saves < 2:
        raise ValueError(f"`n_saves` must be an integer >= 2; got {n_saves!r}.")
    if int(max_steps) != max_steps or max_steps < 1:
        raise ValueError(f"`max_steps` must be an integer >= 1; got {max_steps!r}.")
    solver = diffrax.Kvaerno5() if solver is None else solver
    ts = jnp.linspace(0.0, t_final, int(n_saves))
    sol = _solve(filament, jnp.asarray(positions0, jnp.float64), ts, rtol, atol, solver, max_steps)
    finite = jnp.all(jnp.isfinite(sol.ys), axis=(1, 2))
    if not bool(sol.result == diffrax.RESULTS.successful) or not bool(jnp.all(finite)):
        reached = float(ts[jnp.argmin(finite)] if not bool(jnp.all(finite)) else ts[-1])
        good = ts[finite]
        last = float(good[-1]) if good.size else 0.0
        raise SolveError(
            f"the solve failed ({diffrax.RESULTS[sol.result]!s}); last finite save at "
            f"t = {last:.6g} of t_final = {float(t_final):.6g} (first bad save {reached:.6g})."
        )
    stats = {k: int(v) for k, v in sol.stats.items() if k.startswith("num_")}
    return Trajectory(t=sol.ts, positions=sol.ys, stats=stats)
