"""The planar beat of a clamped filament above its Hopf threshold, as a limit cycle.

A clamped filament (paper parameters) loses the stability of its straight state at a Hopf
bifurcation (`A_c = 52.4` at N = 32). A start perturbed within a plane stays in that plane (the
dynamics are symmetric under reflection through it) and grows into a planar beat. This script
runs it from a straight shape kicked in the plane onto the beat with `jaxfil.simulate` (at
N = 32, A_s = 80: a beat of period 1.5e6 and tip amplitude 81, two thirds of the length, set
up by t ~ 1e7), classifies the second half of the run, converges on the periodic orbit with
`jaxfil.limit_cycle` (Newton-Picard shooting on a block Krylov space, `method="krylov"`: a few
tangents per period solve instead of the 3N of the dense monodromy), and checks the orbit by an
independent solve over one period from its point. Prints a summary; writes
`experiments/output/limit_cycle_clamped.json`.

    python experiments/limit_cycle_clamped.py [--n-beads 32] [--activity 80] [--t-settle 2e7]
        [--rtol 1e-8] [--tol 1e-5] [--method krylov]
"""

import argparse
import json
import pathlib
import time

import jax.numpy as jnp
import numpy as np

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-beads", type=int, default=32)
    parser.add_argument("--activity", type=float, default=80.0)
    parser.add_argument("--t-settle", type=float, default=2e7)
    parser.add_argument("--rtol", type=float, default=1e-8)
    parser.add_argument("--tol", type=float, default=1e-5, help="Newton tolerance (length)")
    parser.add_argument("--method", default="krylov", choices=("krylov", "dense", "auto"))
    args = parser.parse_args()
    n = args.n_beads
    fil = jaxfil.ActiveFilament.from_activity_number(args.activity, n_beads=n, boundary="clamped")
    r0 = jaxfil.straight(n, float(fil.bond_length), perturbation=0.05, seed=0)
    r0 = r0.at[:, 2].set(0.0)  # kicked within the xy plane only
    t0 = time.perf_counter()
    run = jaxfil.simulate(
        fil, r0, args.t_settle, n_saves=801, rtol=1e-7, atol=1e-9, max_steps=2_000_000
    )
    half = run.t.shape[0] // 2
    state = jaxfil.classify_run(fil, run.t[half:], run.positions[half:])
    settle_s = time.perf_counter() - t0
    print(
        f"clamped N = {n}, A_s = {args.activity:g}: run to t = {args.t_settle:g} in "
        f"{settle_s:.0f} s ({run.stats['num_steps']} steps): {state.summary()}",
        flush=True,
    )
    if state.state != "oscillating":
        raise SystemExit(f"not a beat: {state.summary()}")

    # twice from the same guess: the first call includes compiling the limit-cycle programs
    cycle_times = []
    for _ in range(2):
        t0 = time.perf_counter()
        cycle = jaxfil.limit_cycle(
            fil,
            run.positions[-1],
            float(state.period),
            method=args.method,
            rtol=args.rtol,
            atol=args.rtol * 1e-2,
            tol=args.tol,
            verbose=True,
            throw=False,
        )
        cycle_times.append(time.perf_counter() - t0)
    first_s, cycle_s = cycle_times
    period = float(cycle.period)
    mu = np.asarray(cycle.multipliers)
    print(
        f"limit cycle ({args.method}) in {cycle_s:.0f} s (first call, compiling: {first_s:.0f} "
        f"s): status {int(cycle.status)}, "
        f"{int(cycle.iterations)} Newton passes, residual {float(cycle.residual):.2e}; "
        f"T = {period:.8g} (classify_run {float(state.period):.6g})",
        flush=True,
    )
    print(f"  leading |multipliers| {np.round(np.abs(mu[:8]), 5)}; stable: {bool(cycle.stable)}")
    # an independent solve over one period from the orbit's point comes back to it (timed on
    # a second call: the first compiles the solve for two saves)
    for _ in range(2):
        t0 = time.perf_counter()
        back = jaxfil.simulate(
            fil,
            cycle.positions,
            period,
            n_saves=2,
            rtol=args.rtol,
            atol=args.rtol * 1e-2,
            max_steps=2_000_000,
        )
        closure = float(jnp.max(jnp.abs(back.positions[-1] - cycle.positions)))
        period_solve_s = time.perf_counter() - t0
    obs = jaxfil.cycle_observables(fil, cycle)
    out_of_plane = float(jnp.max(jnp.abs(cycle.orbit[..., 2])))
    print(
        f"  closure after one period {closure:.2e} (one forward period solve "
        f"{period_solve_s:.1f} s: the cycle took {cycle_s / period_solve_s:.1f} of them); "
        f"out of plane {out_of_plane:.1e}"
    )
    print(
        f"  power {float(obs.power):.6g}, thrust {float(obs.thrust):.6g}, tip amplitude "
        f"{float(obs.amplitude):.4g}, wave speed {float(obs.wave_speed):.4g}"
    )
    result = dict(
        n_beads=n,
        activity_number=args.activity,
        settle=dict(t=args.t_settle, seconds=settle_s, summary=state.summary()),
        method=args.method,
        status=int(cycle.status),
        newton_passes=int(cycle.iterations),
        residual=float(cycle.residual),
        seconds=cycle_s,
        seconds_first_call=first_s,
        period=period,
        period_classify_run=float(state.period),
        multipliers_abs=np.abs(mu[:12]).tolist(),
        stable=bool(cycle.stable),
        closure=closure,
        forward_period_solve_s=period_solve_s,
        out_of_plane=out_of_plane,
        power=float(obs.power),
        thrust=float(obs.thrust),
        amplitude=float(obs.amplitude),
        wave_speed=float(obs.wave_speed),
        date=time.strftime("%Y-%m-%d"),
    )
    OUT.mkdir(exist_ok=True)
    (OUT / "limit_cycle_clamped.json").write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
