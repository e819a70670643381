"""How many phases the cycle means of a beat need: aliasing of `cycle_observables` on the grid.

The tethered N = 32 beat at A_s = 200 (the orbit of `experiments/output/limit_cycle_seeds/`),
re-converged with 1024 phases; the mean thrust, power, thrust per power and tip amplitude on
every sub-grid of K = 32 .. 1024 phases, and on the same K shifted by one to three fine
phases (a different base point on the same orbit). The spread over the shifts is what the
base point's motion along the orbit with the parameters puts into a derivative.

Measured (2026-12-18, rtol 1e-9, the same code started from this orbit's point in
`experiments/output/design_rigidity/orbit_0.npz`): thrust over 32/64/128/256/512 phases
1.7 %, 0.12 %, 0.018 %, 3e-6, 7e-9 off its 1024-phase value -8.738606e-3, with spreads over
the shifts of the same size; hence `limit_cycle(n_phases=256)` by default.

    python experiments/cycle_phase_aliasing.py
"""

import pathlib
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxfil

jax.config.update("jax_enable_x64", True)
ORBIT = pathlib.Path(__file__).resolve().parent / "output" / "limit_cycle_seeds"
FINE = 1024


def main():
    fil = jaxfil.ActiveFilament.from_activity_number(200.0, n_beads=32, boundary="tethered")
    seed = np.load(ORBIT / "tethered32_orbit.npz")
    t0 = time.perf_counter()
    cycle = jaxfil.limit_cycle(
        fil,
        jnp.asarray(seed["positions"]),
        float(seed["period"]),
        tol=1e-7,
        rtol=1e-9,
        atol=1e-11,
        method="dense",
        period_window=None,
        n_phases=FINE,
    )
    print(f"orbit: residual {float(cycle.residual):.2e}, {time.perf_counter() - t0:.0f} s")
    head = ("K", "shift", "thrust", "power", "thrust/power", "amplitude")
    print("".join(f"{h:>{w}s}" for h, w in zip(head, (5, 6, 17, 15, 17, 13), strict=True)))
    for k in (32, 64, 128, 256, 512, FINE):
        for shift in range(4 if k < FINE else 1):
            sub = eqx.tree_at(lambda c: c.orbit, cycle, cycle.orbit[shift :: FINE // k])
            obs = jaxfil.cycle_observables(fil, sub)
            print(
                f"{k:5d} {shift:5d} {float(obs.thrust):16.9e} {float(obs.power):14.10f} "
                f"{float(obs.thrust / obs.power):16.9e} {float(obs.amplitude):12.7f}"
            )


if __name__ == "__main__":
    main()
