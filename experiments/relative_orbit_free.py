"""A relative periodic orbit: the free N = 48 filament at A_s = 480 (Fig. 3 sweep) swims and
turns while its shape beats.

The saved run `experiments/output/fig3_runs/free_N48_A480.cont1.h5` (paper parameters) settled
into a planar state that the run classification calls oscillating, with a centroid speed of
about 2e-3 and a turning rate of about 1.6e-4. Its shape is periodic; its position and
orientation are not. `jaxfil.limit_cycle(..., relative=True)` solves for the shape's period
and the rigid motion per period together, from the run's last frame and the period of the
sweep's classification (`experiments/output/fig3_runs/sweep.json`). The result is checked against
the run itself: the swimming speed and turning rate measured from its saved frames over the
last period.

Writes `experiments/output/relative_orbit_free.json`.

    python experiments/relative_orbit_free.py [--rtol 1e-8] [--tol 1e-5]

(A relative orbit is solved by the dense route only: 144 tangents through every period solve
at N = 48.)
"""

import argparse
import json
import pathlib
import time

import h5py
import jax.numpy as jnp
import numpy as np

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"
RUN = OUT / "fig3_runs" / "free_N48_A480.cont1.h5"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rtol", type=float, default=1e-8)
    parser.add_argument("--tol", type=float, default=1e-5, help="Newton tolerance (length)")
    args = parser.parse_args()
    with h5py.File(RUN, "r") as f:
        t, positions = np.asarray(f["t"]), np.asarray(f["positions"])
    fil = jaxfil.ActiveFilament.from_activity_number(480.0, n_beads=48, boundary="free")
    # the Fig. 3 sweep classified both segments of the run together (the last 40 % of
    # t = 3.4e6): oscillating, with its period; this segment alone holds too few periods
    sweep = jaxfil.read_sweep(OUT / "fig3_runs")  # `jaxfil sweep experiments/fig3_sweep.toml`
    (record,) = [m for m in sweep["members"] if m["name"] == "free_N48_A480"]
    print(
        f"run: {record['state']}, period {record['period']:.6g}, speed {record['speed']:.3g}, "
        f"angular speed {record['angular_speed']:.3g}",
        flush=True,
    )

    t0 = time.perf_counter()
    cycle = jaxfil.limit_cycle(
        fil,
        positions[-1],
        record["period"],
        relative=True,
        tol=args.tol,
        rtol=args.rtol,
        atol=args.rtol * 1e-2,
        verbose=True,
        throw=False,
    )
    wall = time.perf_counter() - t0
    obs = jaxfil.cycle_observables(fil, cycle)
    period = float(cycle.period)
    xi = np.asarray(cycle.rigid_motion)
    mu = np.asarray(cycle.multipliers)
    print(
        f"relative orbit in {wall:.0f} s: status {int(cycle.status)}, residual "
        f"{float(cycle.residual):.2e}, {int(cycle.iterations)} Newton passes; T = {period:.8g}"
    )
    print(
        f"  rigid motion per period: turn {np.linalg.norm(xi[:3]):.6g} rad (mod 2 pi) about "
        f"{np.round(xi[:3] / max(np.linalg.norm(xi[:3]), 1e-300), 6)}, translation "
        f"{np.round(np.asarray(cycle.translation), 6)}"
    )
    turns = float(jnp.linalg.norm(obs.angular_velocity)) * period / (2 * np.pi)
    print(
        f"  swimming: velocity {np.asarray(obs.velocity)} (|V| = "
        f"{float(jnp.linalg.norm(obs.velocity)):.6g}), mean angular velocity "
        f"{np.asarray(obs.angular_velocity)} ({turns:.4g} turns per period)"
    )
    print(f"  |mu| (moving frame) {np.round(np.abs(mu[:10]), 5)}; stable: {bool(cycle.stable)}")
    print(
        f"  waveform: amplitude {float(obs.amplitude):.4g}, power {float(obs.power):.6g}, "
        f"wave speed {float(obs.wave_speed):.4g}"
    )

    # the run itself over its last whole periods: centroid displacement and turn per period
    window = t >= t[-1] - 3 * period
    tw, pw = t[window], positions[window]
    com = pw.mean(axis=1)
    k = int(np.argmin(np.abs(tw - (tw[-1] - period))))
    run_velocity = (com[-1] - com[k]) / (tw[-1] - tw[k])
    run_turning = np.mean(np.asarray(jaxfil.angular_velocity(fil, pw)), axis=0)
    print(
        f"  the run: centroid displacement over the last period / T = {run_velocity} "
        f"(|V| = {np.linalg.norm(run_velocity):.6g}); mean angular velocity {run_turning}"
    )
    result = dict(
        run=RUN.name,
        classification=record["state"],
        status=int(cycle.status),
        residual=float(cycle.residual),
        newton_passes=int(cycle.iterations),
        wall_s=wall,
        period=period,
        period_estimate=float(record["period"]),
        rigid_motion=xi.tolist(),
        translation_per_period=np.asarray(cycle.translation).tolist(),
        velocity=np.asarray(obs.velocity).tolist(),
        angular_velocity=np.asarray(obs.angular_velocity).tolist(),
        run_velocity=run_velocity.tolist(),
        run_angular_velocity=run_turning.tolist(),
        multipliers_abs=np.abs(mu[:12]).tolist(),
        stable=bool(cycle.stable),
        amplitude=float(obs.amplitude),
        power=float(obs.power),
        wave_speed=float(obs.wave_speed),
    )
    OUT.mkdir(exist_ok=True)
    (OUT / "relative_orbit_free.json").write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
