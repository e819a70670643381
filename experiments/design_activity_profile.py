"""Inverse design of a beat: the activity profile that beats 25 % faster at the same amplitude.

The tethered N = 32 filament at A_s = 200 (paper parameters) beats with period T0 and tip
amplitude A0 (`jaxfil.cycle_observables`). Its bending rigidity stays as it is; its stresslet
becomes a profile along the chain,

    s0(n) = sbar * exp(theta_0 + sum_k theta_k P_k(x_n)),   x_n in [-1, 1] pivot to tip,

(Legendre polynomials P_1..P_K, K = `--modes`; positive everywhere, so every bead stays
extensile), and the targets are T = (1 - `--faster`) T0 and the same amplitude A0. The residuals
log(T / T*), log(A / A*) and a small ridge sqrt(lambda) theta_k (k >= 1: of the profiles that
meet the targets, the least shaped) are solved by Gauss-Newton with a trust region on the
predicted change of log T (`--max-step`), the Jacobian of (T, A) by forward mode through
`jaxfil.limit_cycle` (the implicit function theorem: K + 1 tangents replayed along one
recorded period). The same tangents give the orbit's first-order move, from which Newton
starts at the next design.

The design is then checked by a fresh run: `jaxfil.simulate` of the designed filament from a
perturbed straight start through buckling into its beat, then `jaxfil.limit_cycle` from the
run's last frame, whose period and amplitude must be the design's.

Resumable: every accepted step is appended to `experiments/output/design_activity/log.json`
with its orbit.

    python experiments/design_activity_profile.py [--faster 0.25] [--modes 3] [--steps 12]
        [--verify-only]
"""

import argparse
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np
from numpy.polynomial.legendre import legvander

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"
DIR = OUT / "design_activity"
ORBIT = OUT / "limit_cycle_seeds" / "tethered32_orbit.npz"
N, ACTIVITY = 32, 200.0


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faster", type=float, default=0.25, help="relative period reduction")
    parser.add_argument("--modes", type=int, default=3)
    parser.add_argument("--steps", type=int, default=12)
    parser.add_argument("--ridge", type=float, default=1e-3)
    parser.add_argument("--max-step", type=float, default=0.08, help="largest change of log T")
    parser.add_argument("--rtol", type=float, default=1e-8)
    parser.add_argument("--tol", type=float, default=1e-5)
    parser.add_argument("--verify-only", action="store_true")
    args = parser.parse_args()
    DIR.mkdir(parents=True, exist_ok=True)
    base = jaxfil.ActiveFilament.from_activity_number(ACTIVITY, n_beads=N, boundary="tethered")
    s_ref = float(base.stresslet)
    basis = jnp.asarray(legvander(np.linspace(-1.0, 1.0, N), args.modes).T)  # P_0..P_K
    kw = dict(tol=args.tol, rtol=args.rtol, atol=args.rtol * 1e-2, method="dense", throw=False)

    def profile(theta):
        return s_ref * jnp.exp(theta @ basis)

    def model(theta):
        return jaxfil.with_parameters(base, stresslet=profile(theta))

    orbit = np.load(ORBIT)
    x0, period0 = jnp.asarray(orbit["positions"]), float(orbit["period"])

    def observe(theta, x_guess, t_guess):
        fil = model(theta)
        cycle = jaxfil.limit_cycle(fil, x_guess, t_guess, period_window=None, **kw)
        obs = jaxfil.cycle_observables(fil, cycle)
        logs = jnp.log(jnp.stack([obs.period, obs.amplitude]))
        return (logs, cycle.positions, cycle.period), cycle

    @jax.jit
    def value_and_jacobian(theta, x_guess, t_guess):
        """log (T, A), its Jacobian, the orbit point's first-order move and the orbit."""
        y, f_jvp, cycle = jax.linearize(
            lambda th: observe(th, x_guess, t_guess), theta, has_aux=True
        )
        d = jax.vmap(f_jvp, out_axes=-1)(jnp.eye(theta.size))
        return y[0], d[0], ((y[1], d[1]), (y[2], d[2])), cycle

    def predicted(point, step):
        (x, dx), (t, dt) = point
        return x + dx @ step, t + dt @ step

    log_path = DIR / "log.json"
    log = json.loads(log_path.read_text()) if log_path.exists() else []
    theta = jnp.zeros(args.modes + 1)
    target, first, last_step = None, None, None
    if log:
        theta = jnp.asarray(log[-1]["next_theta"])
        last = np.load(DIR / f"orbit_{len(log) - 1}.npz")
        last_point = tuple((jnp.asarray(last[k]), jnp.asarray(last[f"d_{k}"])) for k in "xt")
        last_theta = jnp.asarray(log[-1]["theta"])
        last_step = theta - last_theta
        x0, period0 = predicted(last_point, last_step)
        target = np.asarray(log[0]["target_log"])
    elif not args.verify_only:
        first = value_and_jacobian(theta, x0, period0)
        target = np.asarray(first[0]) + np.array([np.log(1.0 - args.faster), 0.0])
    ridge = np.sqrt(args.ridge)

    while not args.verify_only and len(log) < args.steps:
        t0 = time.perf_counter()
        if first is None:
            first = value_and_jacobian(theta, x0, period0)
        y, jac, point, cycle = first
        first = None
        for _ in range(4):  # a step whose orbit Newton cannot reach is halved
            if int(cycle.status) == 0 or last_step is None:
                break
            print(f"step {len(log)}: no orbit (status {int(cycle.status)}); halving", flush=True)
            last_step = 0.5 * last_step
            theta = last_theta + last_step
            x0, period0 = predicted(last_point, last_step)
            y, jac, point, cycle = value_and_jacobian(theta, x0, period0)
        if int(cycle.status) != 0:
            raise RuntimeError(
                f"the orbit at step {len(log)} did not converge (status {int(cycle.status)}); "
                "lower --max-step and rerun"
            )
        y, jac = np.asarray(y), np.asarray(jac)
        r = np.concatenate([y - target, ridge * np.asarray(theta[1:])])
        j = np.concatenate([jac, ridge * np.eye(theta.size)[1:]])
        step = np.linalg.lstsq(j, -r, rcond=None)[0]
        change = abs(float(jac[0] @ step))
        if change > args.max_step:
            step *= args.max_step / change
        entry = dict(
            step=len(log),
            theta=np.asarray(theta).tolist(),
            stresslet=np.asarray(profile(theta)).tolist(),
            period=float(np.exp(y[0])),
            amplitude=float(np.exp(y[1])),
            target_log=target.tolist(),
            misfit=(y - target).tolist(),
            residual=float(cycle.residual),
            stable=bool(cycle.stable),
            multipliers_abs=np.abs(np.asarray(cycle.multipliers[:8])).tolist(),
            next_theta=(np.asarray(theta) + step).tolist(),
            seconds=time.perf_counter() - t0,
        )
        np.savez(
            DIR / f"orbit_{len(log)}.npz",
            positions=np.asarray(cycle.positions),
            period=float(cycle.period),
            orbit=np.asarray(cycle.orbit),
            x=np.asarray(point[0][0]),
            d_x=np.asarray(point[0][1]),
            t=np.asarray(point[1][0]),
            d_t=np.asarray(point[1][1]),
        )
        log.append(entry)
        log_path.write_text(json.dumps(log, indent=1))
        print(
            f"step {entry['step']}: T {entry['period']:.7g} (target {np.exp(target[0]):.7g}), "
            f"amplitude {entry['amplitude']:.6g} (target {np.exp(target[1]):.6g}), theta "
            f"{np.round(np.asarray(theta), 4)}, {entry['seconds']:.0f} s",
            flush=True,
        )
        last_theta, last_step, last_point = theta, jnp.asarray(step), point
        theta = theta + last_step
        x0, period0 = predicted(point, last_step)
        if np.max(np.abs(y - target)) < 1e-4:
            break

    # the fresh-run check of the last design
    best = log[-1]
    fil = model(jnp.asarray(best["theta"]))
    start = jaxfil.straight(N, float(fil.bond_length), perturbation=0.05, seed=1)
    t0 = time.perf_counter()
    run = jaxfil.simulate(fil, start, 3.0e6, n_saves=601, rtol=1e-8, atol=1e-10)
    state = jaxfil.classify_run(fil, run.t, run.positions)
    print(f"fresh run: {state.summary()}, {time.perf_counter() - t0:.0f} s", flush=True)
    guess = float(state.period) if np.isfinite(state.period) else best["period"]
    cycle = jaxfil.limit_cycle(fil, run.positions[-1], guess, **dict(kw, throw=True))
    obs = jaxfil.cycle_observables(fil, cycle)

    def remeasured(theta, step):
        # an orbit of the log re-converged and measured on the phase grid of this run's
        # `limit_cycle` (the log's may be coarser: see `limit_cycle`'s `n_phases`)
        saved = np.load(DIR / f"orbit_{step}.npz")
        f = model(jnp.asarray(theta))
        c = jaxfil.limit_cycle(
            f, jnp.asarray(saved["positions"]), float(saved["period"]), **dict(kw, throw=True)
        )
        return jaxfil.cycle_observables(f, c)

    original = remeasured(log[0]["theta"], 0)
    designed = remeasured(best["theta"], best["step"])
    check = dict(
        step=best["step"],
        state=str(state.state),
        n_phases=int(cycle.orbit.shape[0]),
        period_original=float(original.period),
        period_target=float(np.exp(best["target_log"][0])),
        period_design=float(designed.period),
        period_fresh=float(cycle.period),
        amplitude_original=float(original.amplitude),
        amplitude_target=float(np.exp(best["target_log"][1])),
        amplitude_design=float(designed.amplitude),
        amplitude_fresh=float(obs.amplitude),
        amplitude_design_log=best["amplitude"],
        stable_fresh=bool(cycle.stable),
    )
    (DIR / "fresh_run.json").write_text(json.dumps(check, indent=1))
    print(check)


if __name__ == "__main__":
    main()
