"""Derivatives of beat observables through the limit cycle, against central differences.

On the tethered N = 32 beat at A_s = 200 (paper parameters; the seed of
`experiments/bench_limit_cycle.py`, `experiments/output/limit_cycle_seeds/tethered32.npz`):

1. the orbit, by `jaxfil.limit_cycle` from the seed (or from the cached converged orbit
   `limit_cycle_seeds/tethered32_orbit.npz` when it was converged at the same tolerances);
2. the observables of `jaxfil.cycle_observables` (period, mean dissipated power, thrust,
   tip amplitude, wave speed, first-harmonic angle amplitude at the tip) and their reverse-mode
   Jacobian (`jax.jacrev`) with respect to the per-bead `stresslet` and `bending_rigidity`
   profiles (32 entries each), by the implicit function theorem at the orbit (the discrete
   adjoint of `limit_cycle`);
3. central differences of converged orbits along a direction of parameter space that changes
   both profiles (a non-uniform stresslet change and a rigidity change stiffening the base and
   softening the tip; `--directions separate`: one direction for each), at steps h, h/2, h/4
   (`--levels`), each orbit re-converged from the base orbit moved by the first-order
   prediction (forward mode), and their Richardson table: level j removes the h^2 .. h^(2j)
   terms of the truncation error. The ratio (D(h) - IFT) / (D(h/2) - IFT) says which power of
   h the difference's error follows when the IFT value is exact (4 for h^2, 16 for h^4).
   Central differences already computed are kept in `cycle_gradients_differences.json`, so
   a rerun with one more level computes only the new step.

Writes `experiments/output/cycle_gradients.json`. The cost of a gradient is measured by
`experiments/bench_cycle_gradient.py`.

    python experiments/cycle_gradients.py [--rtol 1e-9] [--tol 1e-7] [--step 2e-3]
        [--levels 3] [--directions combined|separate]
"""

import argparse
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"
SEED = OUT / "limit_cycle_seeds" / "tethered32.npz"
CACHE = OUT / "cycle_gradients_differences.json"  # central differences already computed
N, ACTIVITY = 32, 200.0
NAMES = ("period", "power", "thrust", "amplitude", "wave_speed", "tip_angle_amplitude")


def observables(fil, cycle):
    obs = jaxfil.cycle_observables(fil, cycle)
    return jnp.stack(
        [
            obs.period,
            obs.power,
            obs.thrust,
            obs.amplitude,
            obs.wave_speed,
            jnp.abs(obs.harmonics[0, -1]),
        ]
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rtol", type=float, default=1e-9)
    parser.add_argument("--tol", type=float, default=1e-7, help="Newton tolerance (length)")
    parser.add_argument("--step", type=float, default=2e-3, help="relative central-difference step")
    parser.add_argument(
        "--levels", type=int, default=3, help="steps h, h/2, ..., h/2^(levels-1), >= 2"
    )
    parser.add_argument(
        "--directions",
        choices=("combined", "separate"),
        default="combined",
        help="one direction changing both profiles, or one per profile",
    )
    args = parser.parse_args()
    rtol, atol = args.rtol, args.rtol * 1e-2
    base = jaxfil.ActiveFilament.from_activity_number(ACTIVITY, n_beads=N, boundary="tethered")
    s_ref = float(base.stresslet)
    k_ref = float(base.bending_rigidity)
    kw = dict(tol=args.tol, rtol=rtol, atol=atol, method="dense")

    def model(s, kappa):
        return jaxfil.with_parameters(base, stresslet=s, bending_rigidity=kappa)

    cached = OUT / "limit_cycle_seeds" / "tethered32_orbit.npz"
    t0 = time.perf_counter()
    if cached.exists() and float(np.load(cached)["rtol"]) == rtol:
        # converged before at these tolerances: the passes below (from it) check it again
        seed = np.load(cached)
        x0, period0 = jnp.asarray(seed["positions"]), float(seed["period"])
    else:
        seed = np.load(SEED)
        cycle0 = jaxfil.limit_cycle(
            base, seed["positions"], float(seed["period"]), verbose=True, **kw
        )
        x0, period0 = cycle0.positions, float(cycle0.period)
        np.savez(cached, positions=np.asarray(x0), period=period0, rtol=rtol, tol=args.tol)
        print(
            f"orbit: T = {period0:.10g}, residual {float(cycle0.residual):.2e}, "
            f"{int(cycle0.iterations)} passes, {time.perf_counter() - t0:.0f} s",
            flush=True,
        )
    # from the converged orbit: one Newton pass, which finds the residual within tol
    quick = dict(kw, period_window=None)
    s_prof, k_prof = jnp.full(N, s_ref), jnp.full(N, k_ref)

    def cycle_of(s, kappa):
        return jaxfil.limit_cycle(model(s, kappa), x0, period0, **quick)

    def obs_of(s, kappa):
        return observables(model(s, kappa), cycle_of(s, kappa))

    cycle = cycle_of(s_prof, k_prof)
    value = np.asarray(observables(base, cycle))
    multipliers = np.abs(np.asarray(cycle.multipliers[:8]))
    print(
        f"orbit: T = {float(cycle.period):.10g}, residual {float(cycle.residual):.2e}, "
        f"|mu| {np.round(multipliers, 5)}; observables "
        f"{dict(zip(NAMES, value.tolist(), strict=True))}",
        flush=True,
    )
    t0 = time.perf_counter()
    d_s, d_k = jax.jacrev(obs_of, argnums=(0, 1))(s_prof, k_prof)  # (6, N) each
    print(
        f"reverse-mode Jacobian (6 observables x 64 parameters): {time.perf_counter() - t0:.0f} s",
        flush=True,
    )

    n = jnp.arange(N) / (N - 1)
    ds, dk = s_ref * (1.0 + jnp.cos(jnp.pi * n)), k_ref * (1.0 - 2.0 * n)
    if args.directions == "combined":
        directions = {"stresslet 1 + cos(pi n/(N-1)) and rigidity 1 - 2n/(N-1)": (ds, dk)}
    else:
        directions = {
            "stresslet profile 1 + cos(pi n/(N-1))": (ds, 0.0 * n),
            "rigidity profile 1 - 2n/(N-1) (stiff base, soft tip)": (0.0 * n, dk),
        }
    rows = []
    cache = json.loads(CACHE.read_text()) if CACHE.exists() else {}
    for label, (ds, dk) in directions.items():
        predicted = np.asarray(d_s @ ds + d_k @ dk)
        # the first-order move of the orbit point and the period (forward mode)
        _, (dx, dt) = jax.jvp(
            lambda e, ds=ds, dk=dk: (lambda c: (c.positions, c.period))(
                cycle_of(s_prof + e * ds, k_prof + e * dk)
            ),
            (0.0,),
            (1.0,),
        )

        def converged(h, ds=ds, dk=dk, dx=dx, dt=dt):
            # from the base orbit moved by the first-order prediction: a residual of O(h^2)
            fil = model(s_prof + h * ds, k_prof + h * dk)
            cycle = jaxfil.limit_cycle(fil, x0 + h * dx, period0 + h * dt, **quick)
            return np.asarray(observables(fil, cycle)), float(cycle.residual)

        t0 = time.perf_counter()
        steps = [args.step / 2**k for k in range(args.levels)]
        diffs, residuals = {}, []
        for h in steps:
            key = f"{label} | h = {h:.6g} | rtol {rtol:g}"
            if key not in cache:
                (plus, r_plus), (minus, r_minus) = converged(h), converged(-h)
                cache[key] = dict(d=((plus - minus) / (2 * h)).tolist(), res=[r_plus, r_minus])
                CACHE.write_text(json.dumps(cache, indent=1))
            diffs[h] = np.asarray(cache[key]["d"])
            residuals += cache[key]["res"]
        # Richardson's table: level j removes the h^2 .. h^(2j) terms
        table = [[diffs[h] for h in steps]]
        for j in range(1, len(steps)):
            prev = table[-1]
            table.append(
                [(4**j * prev[i + 1] - prev[i]) / (4**j - 1) for i in range(len(prev) - 1)]
            )
        best = table[-1][0]
        d_h, d_h2 = diffs[steps[0]], diffs[steps[1]]
        richardson = (4.0 * d_h2 - d_h) / 3.0

        def rel(a, predicted=predicted):
            return np.abs(a - predicted) / np.maximum(np.abs(a), 1e-300)

        print(
            f"{label}: central differences (h = {args.step:g} / 2^k, k < {args.levels}) in "
            f"{time.perf_counter() - t0:.0f} s"
        )
        for i, name in enumerate(NAMES):
            errs = ", ".join(f"{rel(diffs[h])[i]:.1e}" for h in steps)
            ratio = (diffs[steps[0]][i] - predicted[i]) / (diffs[steps[1]][i] - predicted[i])
            print(
                f"  d{name:20s} IFT {predicted[i]: .8e}  extrapolated {best[i]: .8e}  "
                f"relative: steps {errs}; extrapolated {rel(best)[i]:.1e}; "
                f"(D(h) - IFT) / (D(h/2) - IFT) = {ratio:.2f}",
                flush=True,
            )
        rows.append(
            dict(
                direction=label,
                steps=steps,
                ift_reverse=predicted.tolist(),
                central=[diffs[h].tolist() for h in steps],
                relative_error_central=[rel(diffs[h]).tolist() for h in steps],
                richardson=richardson.tolist(),
                relative_error_richardson=rel(richardson).tolist(),
                extrapolated=best.tolist(),
                relative_error_extrapolated=rel(best).tolist(),
                error_ratio_h_h2=(
                    (diffs[steps[0]] - predicted) / (diffs[steps[1]] - predicted)
                ).tolist(),
                residuals=residuals,
            )
        )
    result = dict(
        n_beads=N,
        activity_number=ACTIVITY,
        rtol=rtol,
        tol=args.tol,
        period=float(period0),
        observables=dict(zip(NAMES, value.tolist(), strict=True)),
        multipliers_abs=multipliers.tolist(),
        checks=rows,
    )
    OUT.mkdir(exist_ok=True)
    (OUT / "cycle_gradients.json").write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
