"""The solver capabilities at the wall, on a small cilium: the checks whose programs take
minutes to compile at the wall (the image kernels' derivatives), too long for the test suite.

    python experiments/wall_capabilities.py [--n-beads 16] [--factor 1.2]

A clamped filament standing on the no-slip wall (`fluid="wall"`, paper parameters, first bead
at height 3a), checked through each route a user takes:

1. **Threshold**: `jaxfil stability --fluid wall --boundary clamped --json` (the CLI, in a
   subprocess), against the library's `jaxfil.stability_threshold` as recorded by
   `experiments/cilium_threshold.py` (`output/cilium_threshold_N{n}.txt`, where there is one);
   the crossing must be a Hopf bifurcation (a complex pair), for a beat above it (at N = 8 it
   is a simple one: the cilium buckles and stays bent).
2. **The beat**: `jaxfil.simulate` (default implicit solver, `Rodas5P`) from the straight
   shape kicked in the x-z plane at `--factor` times A_c, classified by `classify_run` (at
   1.5 A_c the N = 16 cilium instead falls over and stays bent, its tip at height 5.5a on
   the wall: a static state).
3. **Limit cycle**: `jaxfil.limit_cycle` from the run's last frame and `classify_run`'s
   period; the orbit closed by an independent solve over one period; the multipliers.
4. **Cycle derivative**: d(period)/d(s0) by the implicit function theorem through
   `limit_cycle` (`jax.grad`), against central differences of two converged orbits.
5. **Gradient through a wall solve**: `jax.grad` of a loss on the end shape of a short run
   (`default_solver()`, the differentiable route) in (log s0, log kbar), against central
   differences of forward runs.
6. **Fit**: `jaxfil.fit` of (log s0, log kbar) to noisy frames (0.1 bead radii) of a run at
   the wall, from 10 % off; the truth against the Laplace 95 % intervals.

Writes `experiments/output/wall_capabilities.json` and prints a summary; exits with status 1
if a check fails.
"""

import argparse
import json
import pathlib
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from _checks import CheckReport

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"
HEIGHT = 3.0


def kicked(n, b0, kick, seed=0):
    """Straight along +z from (0, 0, HEIGHT), beads 3.. kicked along x."""
    rng = np.random.default_rng(seed)
    r = np.c_[np.zeros((n, 2)), HEIGHT + b0 * np.arange(n)]
    r[2:, 0] += kick * rng.normal(size=n - 2)
    return jnp.asarray(r)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n-beads", type=int, default=16)
    p.add_argument("--factor", type=float, default=1.2, help="activity / threshold of the beat")
    p.add_argument("--activity-range", type=float, nargs=2, default=[0.0, 2000.0])
    args = p.parse_args()
    n = args.n_beads
    checks = CheckReport(OUT / "wall_capabilities.json", args=vars(args))
    report, check = checks.report, checks.check

    # 1. the threshold by the CLI and by the library
    t0 = time.perf_counter()
    cli = subprocess.run(
        [sys.executable, "-m", "jaxfil", "stability", "--fluid", "wall", "--boundary",
         "clamped", "--n-beads", str(n), "--activity-range", *map(str, args.activity_range),
         "--json"],
        capture_output=True, text=True,
    )  # fmt: skip
    t_cli = time.perf_counter() - t0
    if cli.returncode != 0:
        print(cli.stderr)
        raise SystemExit("`jaxfil stability --fluid wall` failed")
    cli = json.loads(cli.stdout.strip().splitlines()[-1])
    a_c = cli["activity_threshold"]
    if a_c is None:
        raise SystemExit(f"no instability in A_s {args.activity_range}")
    kind = cli["unstable_mode"]["kind"]
    hopf = kind == "hopf"
    omega = abs(cli["eigenvalue"]["imag"])
    report["threshold"] = dict(cli=cli, seconds=t_cli)
    # the library's route, `jaxfil.stability_threshold`, as run by experiments/cilium_threshold.py
    library = OUT / f"cilium_threshold_N{n}.txt"
    detail = f"A_c = {a_c:.6g} ({kind}, eigenvalue {cli['eigenvalue']['real']:.1e} "
    detail += f"{cli['eigenvalue']['imag']:+.5g}i; {t_cli:.0f} s)"
    if library.exists():
        line = next(x for x in library.read_text().splitlines() if x.startswith("wall"))
        a_lib = float(line.split("A_c =")[1].split()[0])
        rel = abs(a_c / a_lib - 1)
        detail += f"; the library route in {library.name}: {a_lib:.6g} (relative {rel:.1e})"
        ok = rel < 1e-5
    else:
        ok = True
    check("threshold at the wall, `jaxfil stability --fluid wall`", ok and hopf, detail)

    # 2. the beat above threshold
    a_s = args.factor * a_c
    fil = jaxfil.ActiveFilament.from_activity_number(
        a_s, n_beads=n, boundary="clamped", fluid="wall"
    )
    period0 = 2 * np.pi / omega if hopf else None
    t_settle = 40 * period0 if period0 else 2e6
    t0 = time.perf_counter()
    run = jaxfil.simulate(
        fil, kicked(n, float(fil.bond_length), 0.05), t_settle, n_saves=801, rtol=1e-7,
        atol=1e-9, max_steps=400_000,
    )  # fmt: skip
    half = run.t.shape[0] // 2
    state = jaxfil.classify_run(fil, run.t[half:], run.positions[half:])
    t_run = time.perf_counter() - t0
    report["beat"] = dict(activity_number=a_s, t=t_settle, summary=state.summary())
    check(
        "beat at the wall (simulate, Rodas5P)",
        state.state == "oscillating" and float(run.positions[:, :, 2].min()) > 1.0,
        f"A_s = {a_s:.4g}, t = {t_settle:.3g}: {state.summary()} ({t_run:.0f} s)",
    )
    if state.state != "oscillating":
        return checks.finish()

    # 3. the limit cycle
    t0 = time.perf_counter()
    kw = dict(rtol=1e-9, atol=1e-11, tol=1e-6)
    cyc = jaxfil.limit_cycle(fil, run.positions[-1], float(state.period), **kw)
    t_lc = time.perf_counter() - t0
    period = float(cyc.period)
    back = jaxfil.simulate(fil, cyc.positions, period, n_saves=2, rtol=1e-10, atol=1e-12)
    closure = float(jnp.max(jnp.abs(back.positions[-1] - cyc.positions)))
    mu = np.abs(np.asarray(cyc.multipliers))
    report["limit_cycle"] = dict(
        period=period, classify_period=float(state.period), closure=closure,
        iterations=int(cyc.iterations), residual=float(cyc.residual),
        multipliers=mu[:8].tolist(), stable=bool(cyc.stable), seconds=t_lc,
    )  # fmt: skip
    check(
        "limit cycle at the wall",
        int(cyc.status) == 0 and closure < 1e-4,
        f"T = {period:.8g} (classify_run {float(state.period):.6g}), {int(cyc.iterations)} "
        f"Newton passes, closure of an independent solve {closure:.1e}, |multipliers| "
        f"{np.round(mu[:6], 5)}, stable {bool(cyc.stable)} ({t_lc:.0f} s)",
    )

    # 4. the period's derivative in s0 through limit_cycle, against converged orbits
    s0 = float(fil.stresslet)

    def period_at(s):
        f = jaxfil.with_parameters(fil, stresslet=s)
        return jaxfil.limit_cycle(f, cyc.positions, period, period_window=None, **kw).period

    t0 = time.perf_counter()
    dt_ds = float(jax.grad(period_at)(jnp.asarray(s0)))
    h = 1e-4 * s0
    central = (float(period_at(s0 + h)) - float(period_at(s0 - h))) / (2 * h)
    rel = abs(dt_ds / central - 1)
    report["period_derivative"] = dict(ift=dt_ds, central=central, relative=rel)
    check(
        "d(period)/d(s0) through limit_cycle",
        rel < 1e-4,
        f"IFT {dt_ds:.8g}, central differences {central:.8g}, relative {rel:.1e} "
        f"({time.perf_counter() - t0:.0f} s)",
    )

    # 5. the gradient of a loss through a wall solve
    r0 = cyc.positions
    target = cyc.at(0.25 * period)

    def loss(logp):
        f = jaxfil.with_parameters(
            fil, stresslet=jnp.exp(logp[0]), bending_rigidity=jnp.exp(logp[1])
        )
        traj = jaxfil.simulate(f, r0, 0.1 * period, n_saves=2, rtol=1e-10, atol=1e-12)
        return jnp.sum((traj.positions[-1] - target) ** 2)

    logp = jnp.log(jnp.array([s0, float(fil.bending_rigidity)]))
    t0 = time.perf_counter()
    g = np.asarray(jax.grad(loss)(logp))
    fd = np.array([
        (float(loss(logp.at[i].add(1e-5))) - float(loss(logp.at[i].add(-1e-5)))) / 2e-5
        for i in range(2)
    ])  # fmt: skip
    rel = float(np.max(np.abs(g - fd)) / np.max(np.abs(fd)))
    report["solve_gradient"] = dict(reverse=g.tolist(), central=fd.tolist(), relative=rel)
    check(
        "gradient through a wall solve",
        rel < 1e-5,
        f"reverse {g}, central {fd}, relative {rel:.1e} ({time.perf_counter() - t0:.0f} s)",
    )

    # 6. a fit of (log s0, log kbar) to noisy frames of a run at the wall
    sigma, times = 0.1, 0.5 * period
    rng = np.random.default_rng(1)

    def frames(logp):
        f = jaxfil.with_parameters(
            fil, stresslet=jnp.exp(logp[0]), bending_rigidity=jnp.exp(logp[1])
        )
        return jaxfil.simulate(f, r0, times, n_saves=11, rtol=1e-9, atol=1e-11).positions[1:]

    data = frames(logp) + sigma * rng.standard_normal((10, n, 3))
    t0 = time.perf_counter()
    res = jaxfil.fit(
        lambda q: (frames(jnp.stack([q["log_s0"], q["log_kbar"]])) - data) / sigma,
        {"log_s0": logp[0] + np.log(1.1), "log_kbar": logp[1] + np.log(0.9)},
    )
    est = np.array([float(res.params["log_s0"]), float(res.params["log_kbar"])])
    std = np.array([float(res.std["log_s0"]), float(res.std["log_kbar"])])
    inside = np.abs(est - np.asarray(logp)) < 1.96 * std
    report["fit"] = dict(
        truth=np.exp(logp).tolist(), estimate=np.exp(est).tolist(), std_log=std.tolist(),
        inside=inside.tolist(), converged=bool(res.converged), steps=int(res.n_steps),
    )  # fmt: skip
    check(
        "fit at the wall",
        bool(res.converged) and bool(np.all(inside)),
        f"s0, kbar: truth {np.round(np.exp(logp), 6)}, estimate {np.round(np.exp(est), 6)}, "
        f"Laplace std of the logs {np.round(std, 6)}, inside the 95 % intervals {inside} "
        f"({res.n_steps} steps, {time.perf_counter() - t0:.0f} s)",
    )
    return checks.finish()


if __name__ == "__main__":
    jax.config.update("jax_enable_x64", True)
    main()
