"""The tethered N = 64 beat of the Fig. 3 sweep as a limit cycle: settle the sweep's run longer,
then Newton shooting.

    python experiments/limit_cycle_tethered64.py [--activity 144] [--settle-periods 12]
        [--tol 1e-4] [--rtol 1e-8]

Starts from the last frame of the sweep's run of the tethered N = 64 filament
(`experiments/output/fig3_runs/tethered_N64_A<A_s>[.contK].h5`, the latest continuation; run
`jaxfil sweep experiments/fig3_sweep.toml` first), whose classification gave the period guess
(A_s = 144: an oscillating state of period 4.3e6, closest return 2.1 radii within the sweep's
window). The steps, each a check:

1. settle: `jaxfil.simulate` (Rodas5P) for `--settle-periods` more periods from that frame,
   saved as `experiments/output/limit_cycle_seeds/tethered64_A<A_s>_settle.npz` (a rerun
   reuses it); `classify_run` over its second half, and the closest return of the last frame
   within [0.8, 1.2] of the period, relative to the beat's size;
2. `jaxfil.limit_cycle` (dense, the variational route: 192 tangents a pass) from the settled
   run's last frame with the classified period, its Newton passes printed; the orbit kept as
   `..._orbit.npz`;
3. an independent solve (rtol 1e-10) over the period found closes the orbit to 10 `tol`;
4. the Floquet multipliers: seven at 1 (the phase, the three turns about the pivot and the
   pivot's three coordinates) and the leading others, which say whether the beat is stable.

Writes `experiments/output/limit_cycle_tethered64_A<A_s>.json`; exits with status 1 if a check
fails.
"""

import argparse
import json
import pathlib
import time

import h5py
import jax
import jax.numpy as jnp
import numpy as np
from _checks import CheckReport

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"
RUNS = OUT / "fig3_runs"


def latest_run(activity):
    """The last frame and the classified period of the sweep's latest segment of the run."""
    stem = f"tethered_N64_A{activity:g}"
    files = sorted(RUNS.glob(f"{stem}.cont*.h5")) or [RUNS / f"{stem}.h5"]
    if not files[-1].exists():
        raise FileNotFoundError(
            f"{files[-1]}: run `jaxfil sweep experiments/fig3_sweep.toml` first (the tethered "
            f"N = 64 member at A_s = {activity:g})."
        )
    sweep = json.loads((RUNS / "sweep.json").read_text())
    members = sweep["members"] if isinstance(sweep, dict) else sweep
    period = next(m["period"] for m in members if m["name"] == stem)
    with h5py.File(files[-1], "r") as f:
        return files[-1], float(f["t"][-1]), np.asarray(f["positions"][-1]), float(period)


def closest_return(t, positions, period):
    """min over t in [0.8, 1.2] T before the end of |x(t_end - t) - x(t_end)|_max, and its lag."""
    lags = t[-1] - t
    sel = (lags >= 0.8 * period) & (lags <= 1.2 * period)
    gaps = np.max(np.abs(positions[sel] - positions[-1]), axis=(1, 2))
    k = int(np.argmin(gaps))
    return float(gaps[k]), float(lags[sel][k])


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--activity", type=float, default=144.0)
    p.add_argument("--settle-periods", type=float, default=12.0)
    p.add_argument("--tol", type=float, default=1e-4, help="Newton tolerance (length)")
    p.add_argument("--rtol", type=float, default=1e-8)
    p.add_argument("--max-iterations", type=int, default=10)
    args = p.parse_args()
    tag = f"tethered64_A{args.activity:g}"
    checks = CheckReport(OUT / f"limit_cycle_{tag}.json", args=vars(args))
    report, check = checks.report, checks.check
    fil = jaxfil.ActiveFilament.from_activity_number(args.activity, n_beads=64, boundary="tethered")

    source, t_source, x_source, period0 = latest_run(args.activity)
    report["source"] = dict(file=str(source), t=t_source, period=period0)
    seeds = OUT / "limit_cycle_seeds"
    seeds.mkdir(parents=True, exist_ok=True)
    settle_file = seeds / f"{tag}_settle.npz"
    t_settle = args.settle_periods * period0
    t0 = time.perf_counter()
    if settle_file.exists() and float(np.load(settle_file)["t"][-1]) == t_settle:
        saved = np.load(settle_file)
        t, positions = saved["t"], saved["positions"]
    else:
        n_saves = int(40 * args.settle_periods) + 1
        run = jaxfil.simulate(
            fil, jnp.asarray(x_source), t_settle, n_saves=n_saves, rtol=1e-7, atol=1e-9,
            solver=jaxfil.Rodas5P(), max_steps=2_000_000,
        )  # fmt: skip
        t, positions = np.asarray(run.t), np.asarray(run.positions)
        np.savez(settle_file, t=t, positions=positions)
    half = len(t) // 2
    state = jaxfil.classify_run(fil, jnp.asarray(t[half:]), jnp.asarray(positions[half:]))
    period = float(state.period) if state.period is not None else period0
    size = float(np.max(np.ptp(positions[half:], axis=(0, 1))))
    gap, lag = closest_return(t, positions, period)
    report["settle"] = dict(
        t=float(t[-1]), summary=state.summary(), period=period, closest_return=gap,
        lag=lag, size=size, seconds=time.perf_counter() - t0,
    )  # fmt: skip
    check(
        "the settled run beats",
        state.state == "oscillating",
        f"{args.settle_periods:g} more periods from {source.name} (t = {t_source:.4g}): "
        f"{state.summary()}; closest return {gap:.3g} (of a beat {size:.3g} across) after "
        f"{lag:.6g} ({time.perf_counter() - t0:.0f} s)",
    )
    if state.state != "oscillating":
        return checks.finish()

    kw = dict(tol=args.tol, rtol=args.rtol, atol=args.rtol * 1e-2, method="dense")
    t0 = time.perf_counter()
    cyc = jaxfil.limit_cycle(
        fil, jnp.asarray(positions[-1]), period, verbose=True, throw=False,
        max_iterations=args.max_iterations, **kw,
    )  # fmt: skip
    seconds = time.perf_counter() - t0
    status = int(cyc.status)
    report["limit_cycle"] = dict(
        status=status, iterations=int(cyc.iterations), residual=float(cyc.residual),
        period=float(cyc.period), seconds=seconds,
    )  # fmt: skip
    if status != 0:
        check(
            "limit cycle of the tethered N = 64 beat",
            False,
            f"status {status} after {int(cyc.iterations)} Newton passes, residual "
            f"{float(cyc.residual):.2e} ({seconds:.0f} s)",
        )
        return checks.finish()
    np.savez(seeds / f"{tag}_orbit.npz", positions=np.asarray(cyc.positions), period=cyc.period)
    back = jaxfil.simulate(
        fil, cyc.positions, float(cyc.period), n_saves=2, rtol=1e-10, atol=1e-12,
        solver=jaxfil.Rodas5P(), max_steps=2_000_000,
    )  # fmt: skip
    closure = float(jnp.max(jnp.abs(back.positions[-1] - cyc.positions)))
    mu = np.abs(np.asarray(cyc.multipliers))
    report["limit_cycle"].update(closure=closure, multipliers=mu[:10].tolist())
    check(
        "limit cycle of the tethered N = 64 beat",
        closure < 10 * args.tol,
        f"T = {float(cyc.period):.9g} (classified {period:.6g}) after {int(cyc.iterations)} "
        f"Newton passes, residual {float(cyc.residual):.2e}, independent closure {closure:.2e} "
        f"({seconds:.0f} s)",
    )
    # seven neutral directions: the phase, the three turns about the pivot, and the pivot's own
    # three coordinates (a tethered bead stays where it is put)
    unit = int(np.sum(np.abs(mu - 1) < 1e-3))
    unstable = int(np.sum(mu > 1 + 1e-3))
    leading = float(mu[unit]) if unit < len(mu) else None
    report["limit_cycle"].update(
        unit_multipliers=unit, unstable_multipliers=unstable, leading_other=leading
    )
    check(
        "Floquet multipliers",
        unit == 7,
        f"|mu| {np.round(mu[:9], 5)}: {unit} at 1 (the phase, three turns about the pivot and "
        f"the pivot's three coordinates), {unstable} outside the unit circle: "
        f"{'an unstable' if unstable else 'a stable'} beat",
    )
    return checks.finish()


if __name__ == "__main__":
    jax.config.update("jax_enable_x64", True)
    raise SystemExit(main())
