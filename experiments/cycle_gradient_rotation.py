"""Derivatives through `jaxfil.limit_cycle` on a rotating filament, against central differences.

The tethered N = 16 filament at A_s = 200 (paper parameters) settles into rigid rotation about
its pivot (Fig. 3; the state of `tests/data/tethered_N16_A200_rotating.npy`). In the lab frame
that is a periodic orbit of period 2 pi / Omega. Here:

1. the orbit, by `jaxfil.limit_cycle` (dense route) from the saved state and 2 pi / |Omega|;
2. the reverse-mode Jacobian (`jax.jacrev`) of its period and mean dissipated power
   (`jaxfil.cycle_observables`) with respect to the per-bead `stresslet` and
   `bending_rigidity` profiles (16 entries each);
3. central differences of converged orbits along one random direction changing both profiles,
   at steps h and h/2, and their Richardson extrapolation (4 D(h/2) - D(h)) / 3 (truncation
   error O(h^4)), against the Jacobian along that direction.

Writes `experiments/output/cycle_gradient_rotation.json`.

    python experiments/cycle_gradient_rotation.py [--step 1e-3]
"""

import argparse
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxfil

ROOT = pathlib.Path(__file__).resolve().parent.parent
OUT = ROOT / "experiments" / "output"
N = 16


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=1e-3)
    args = parser.parse_args()
    x0 = jnp.asarray(np.load(ROOT / "tests" / "data" / "tethered_N16_A200_rotating.npy"))
    fil = jaxfil.ActiveFilament.from_activity_number(200.0, n_beads=N, boundary="tethered")
    guess = 2 * np.pi / float(jnp.linalg.norm(jaxfil.angular_velocity(fil, x0)))
    kw = dict(tol=1e-9, rtol=1e-10, atol=1e-12, n_phases=16, method="dense")

    def observables(s, k):
        f = jaxfil.with_parameters(fil, stresslet=s, bending_rigidity=k)
        cycle = jaxfil.limit_cycle(f, x0, guess, **kw)
        obs = jaxfil.cycle_observables(f, cycle)
        return jnp.stack([obs.period, obs.power])

    s = jnp.full(N, fil.stresslet)
    k = jnp.full(N, fil.bending_rigidity)
    t0 = time.perf_counter()
    value = np.asarray(observables(s, k))
    print(f"orbit: period {value[0]:.10g}, power {value[1]:.10g}, {time.perf_counter() - t0:.0f} s")
    t0 = time.perf_counter()
    j_s, j_k = jax.jacrev(observables, argnums=(0, 1))(s, k)
    print(f"reverse-mode Jacobian (2 x 32): {time.perf_counter() - t0:.0f} s", flush=True)
    rng = np.random.default_rng(0)
    ds = rng.normal(size=N) * float(fil.stresslet)
    dk = rng.normal(size=N) * float(fil.bending_rigidity)
    predicted = np.asarray(j_s @ ds + j_k @ dk)
    diffs = {}
    for h in (args.step, args.step / 2):
        plus = np.asarray(observables(s + h * ds, k + h * dk))
        minus = np.asarray(observables(s - h * ds, k - h * dk))
        diffs[h] = (plus - minus) / (2 * h)
    richardson = (4 * diffs[args.step / 2] - diffs[args.step]) / 3

    def rel(a):
        return (np.abs(a - predicted) / np.abs(a)).tolist()

    for i, name in enumerate(("period", "power")):
        print(
            f"d{name}: IFT {predicted[i]:.10e}, central h {diffs[args.step][i]:.10e}, "
            f"h/2 {diffs[args.step / 2][i]:.10e}, Richardson {richardson[i]:.10e}; relative "
            f"{rel(diffs[args.step])[i]:.1e}, {rel(diffs[args.step / 2])[i]:.1e}, "
            f"{rel(richardson)[i]:.1e}"
        )
    OUT.mkdir(exist_ok=True)
    (OUT / "cycle_gradient_rotation.json").write_text(
        json.dumps(
            dict(
                n_beads=N,
                activity_number=200.0,
                observables=["period", "power"],
                value=value.tolist(),
                step=args.step,
                ift_reverse=predicted.tolist(),
                central_h=diffs[args.step].tolist(),
                central_h2=diffs[args.step / 2].tolist(),
                richardson=richardson.tolist(),
                relative_error_h=rel(diffs[args.step]),
                relative_error_h2=rel(diffs[args.step / 2]),
                relative_error_richardson=rel(richardson),
            ),
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
