"""The rotating state of a tethered filament as a limit cycle, and the derivative of its period.

Runs a tethered filament (paper parameters) from a perturbed straight shape onto its attractor
with `jaxfil.simulate`, classifies it, refines the periodic orbit with `jaxfil.limit_cycle`
(Newton shooting), and differentiates the period with respect to the activity: the uniform
stresslet s0 and a per-bead profile s0(n), by the implicit function theorem, checked against a
central finite difference of two more Newton solves. Prints a table; writes
experiments/output/limit_cycle_tethered.json.

    python experiments/limit_cycle_tethered.py [--n-beads 12] [--activity 400] [--t-settle 3e5]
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


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-beads", type=int, default=12)
    parser.add_argument("--activity", type=float, default=400.0)
    parser.add_argument("--t-settle", type=float, default=3e5)
    parser.add_argument("--tol", type=float, default=1e-4)
    parser.add_argument("--rtol", type=float, default=1e-7)
    parser.add_argument("--fd-step", type=float, default=1e-3, help="relative step of the FD check")
    args = parser.parse_args()

    n = args.n_beads
    fil = jaxfil.ActiveFilament.from_activity_number(args.activity, n_beads=n, boundary="tethered")
    r0 = jaxfil.straight(n, perturbation=0.05, seed=0)
    t0 = time.perf_counter()
    traj = jaxfil.simulate(fil, r0, args.t_settle, n_saves=301, rtol=1e-6, atol=1e-8)
    state = jaxfil.classify_run(fil, traj.t, traj.positions)
    t_settle = time.perf_counter() - t0
    print(f"settled ({t_settle:.1f} s): {state.summary()}", flush=True)
    x_guess = traj.positions[-1]
    omega = jaxfil.angular_velocity(fil, x_guess)
    period_guess = 2 * np.pi / float(jnp.linalg.norm(omega))
    if state.period is not None and np.isfinite(state.period):
        period_guess = float(state.period)

    kw = {"tol": args.tol, "rtol": args.rtol, "atol": args.rtol * 1e-2}
    t0 = time.perf_counter()
    cycle = jaxfil.limit_cycle(fil, x_guess, period_guess, **kw)
    t_cycle = time.perf_counter() - t0
    print(
        f"limit cycle ({t_cycle:.1f} s, {int(cycle.iterations)} Newton iterations): "
        f"T = {float(cycle.period):.8g} (guess {period_guess:.8g}), residual "
        f"{float(cycle.residual):.2e}, |multipliers| {np.round(np.abs(cycle.multipliers[:8]), 6)}",
        flush=True,
    )

    # every further solve starts from the converged orbit (one or two Newton iterations)
    x_orbit, t_orbit = cycle.positions, float(cycle.period)

    def period_of(s0):
        return jaxfil.limit_cycle(
            jaxfil.with_parameters(fil, stresslet=s0), x_orbit, t_orbit, **kw
        ).period

    s0 = float(fil.stresslet)
    t0 = time.perf_counter()
    d_uniform = float(jax.grad(period_of)(s0))
    t_grad = time.perf_counter() - t0
    h = args.fd_step * s0
    t0 = time.perf_counter()
    fd_uniform = (float(period_of(s0 + h)) - float(period_of(s0 - h))) / (2 * h)
    t_fd = time.perf_counter() - t0
    rel = abs(d_uniform - fd_uniform) / abs(fd_uniform)
    print(
        f"dT/ds0: IFT {d_uniform:.8g}, FD {fd_uniform:.8g} (relative difference {rel:.2e}; "
        f"{t_grad:.1f} s for the IFT, {t_fd:.1f} s for the two FD solves)",
        flush=True,
    )

    t0 = time.perf_counter()
    d_profile = np.asarray(jax.grad(period_of)(jnp.full(n, s0)))
    t_profile = time.perf_counter() - t0
    print(f"dT/ds0(n) per bead ({t_profile:.1f} s):", np.array2string(d_profile, precision=5))
    print(f"sum over beads {d_profile.sum():.8g} (= dT/ds0 {d_uniform:.8g})", flush=True)

    result = {
        "n_beads": n,
        "activity_number": args.activity,
        "state": state.as_dict(),
        "period": float(cycle.period),
        "period_guess": period_guess,
        "residual": float(cycle.residual),
        "newton_iterations": int(cycle.iterations),
        "multipliers_abs": np.abs(np.asarray(cycle.multipliers)).tolist(),
        "dT_ds0_ift": d_uniform,
        "dT_ds0_fd": fd_uniform,
        "dT_ds0_rel_diff": rel,
        "fd_step": h,
        "dT_ds0_profile": d_profile.tolist(),
        "seconds": {
            "settle": t_settle,
            "limit_cycle": t_cycle,
            "gradient": t_grad,
            "fd": t_fd,
            "profile_gradient": t_profile,
        },
    }
    OUT.mkdir(exist_ok=True)
    (OUT / "limit_cycle_tethered.json").write_text(json.dumps(result, indent=1, default=float))
    print(json.dumps({k: v for k, v in result.items() if k != "multipliers_abs"}, default=float))


if __name__ == "__main__":
    main()
