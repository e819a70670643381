"""Optimal design of a beating filament: the bending-rigidity profile that pumps most per power.

The tethered N = 32 filament at A_s = 200 (paper parameters) beats (Fig. 3). Its mean pumping
force along the body axis (`CycleObservables.thrust`, bead forces plus the tether's constraint
force, averaged over the limit cycle) and its mean dissipated power set an efficiency
`eta = thrust / power`. Here the rigidity of every joint is free, at a fixed mean over the
joints (so the activity number A_s = L mean(s0) / kappa stays 200):

    kbar_j = kbar * exp(sum_k theta_k P_k(x_j)) / mean_j exp(...),   x_j in [-1, 1] base to tip,

with Legendre polynomials P_1..P_K (K = `--modes`). Gradient ascent on `eta` (optax Adam).
Each step linearises `theta -> (eta, orbit point, period)` through `jaxfil.limit_cycle` (the
implicit function theorem; K forward tangents, which for K = 4 cost what one adjoint does):
the gradient of `eta`, and the orbit's first-order move, from which Newton starts at the next
design. (From the last orbit itself Newton did not converge in six passes after an Adam step
of 0.03, the orbit having moved too far.) A step whose orbit does not converge, whose orbit
is a rigid rotation rather than a beat (the beat lost: measured by `shape_change`), or whose
period is more than 2 % from the predicted one (Newton went to another orbit: one step did
reach a state with no thrust at all) is halved up to four times; then the run stops: rerun
with a smaller `--lr` (it resumes from the last accepted step).

The design is then checked by a fresh run: `jaxfil.simulate` of the designed filament from a
perturbed straight start through buckling into its beat, then `jaxfil.limit_cycle` from the
run's last frame, whose efficiency must be the optimiser's. A design can be a stable beat that
the straight start does not reach: from step 10 (lr 0.05-0.1) on, the efficiency rises
steeply towards a bifurcation of the beat (the leading non-unit multiplier 2e-5, 0.069, 0.59
at steps 9-11), and the step-11 filament, started straight, settles into a rigid rotation.

Resumable: every accepted step is appended to `experiments/output/design_rigidity/log.json`
with its orbit (`orbit_<k>.npz`) and the learning rate of the Adam step that reached it; a
rerun continues from the last one (with its own `--lr`: Adam's moments do not depend on it).

    python experiments/design_rigidity_profile.py [--steps 12] [--modes 4] [--lr 0.03]
        [--verify-only] [--verify-step K]

The fresh-run check (after the steps, or alone with `--verify-only`) is of the best logged
design, or of step K; it writes `fresh_run_step<K>.json`.
"""

import argparse
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
from numpy.polynomial.legendre import legvander

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"
DIR = OUT / "design_rigidity"
ORBIT = OUT / "limit_cycle_seeds" / "tethered32_orbit.npz"
N, ACTIVITY = 32, 200.0
BRANCH_TOL = 0.02  # an orbit whose period is further than this from the prediction is another


def shape_change(orbit):
    """The largest change of shape over an orbit `(K, N, 3)`: the rms change of all the bead
    pair distances from the first phase (length). Zero for a rigid motion."""
    return jnp.sqrt(jnp.max(jaxfil.pair_distance_distance(orbit, orbit[0])))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=12)
    parser.add_argument("--modes", type=int, default=4)
    parser.add_argument("--lr", type=float, default=0.03)
    parser.add_argument("--rtol", type=float, default=1e-8)
    parser.add_argument("--tol", type=float, default=1e-5)
    parser.add_argument("--verify-only", action="store_true")
    parser.add_argument("--verify-step", type=int, default=None)
    args = parser.parse_args()
    DIR.mkdir(parents=True, exist_ok=True)
    base = jaxfil.ActiveFilament.from_activity_number(ACTIVITY, n_beads=N, boundary="tethered")
    k_ref = float(base.bending_rigidity)
    x = np.linspace(-1.0, 1.0, N - 2)  # the joints, beads 2..N-1
    basis = jnp.asarray(legvander(x, args.modes)[:, 1:].T)  # P_1..P_K at the joints
    kw = dict(
        tol=args.tol,
        rtol=args.rtol,
        atol=args.rtol * 1e-2,
        method="dense",
        throw=False,
        max_iterations=6,
    )

    def rigidity(theta):
        w = jnp.exp(theta @ basis)
        joints = k_ref * w / jnp.mean(w)
        return jnp.concatenate([jnp.full(1, k_ref), joints, jnp.full(1, k_ref)])

    def model(theta):
        return jaxfil.with_parameters(base, bending_rigidity=rigidity(theta))

    log_path = DIR / "log.json"
    log = json.loads(log_path.read_text()) if log_path.exists() else []
    if log:
        theta = jnp.asarray(log[-1]["theta"])
        orbit = np.load(DIR / f"orbit_{len(log) - 1}.npz")
        x0, period0 = jnp.asarray(orbit["positions"]), float(orbit["period"])
    else:
        theta = jnp.zeros(args.modes)
        orbit = np.load(ORBIT)
        x0, period0 = jnp.asarray(orbit["positions"]), float(orbit["period"])

    def solve(theta, x_guess, t_guess, window):
        fil = model(theta)
        cycle = jaxfil.limit_cycle(fil, x_guess, t_guess, period_window=window, **kw)
        obs = jaxfil.cycle_observables(fil, cycle)
        return obs, cycle

    def thrust_per_power(theta, x_guess, t_guess):
        # Newton from the predicted orbit and period (no first-return scan: the prediction
        # has the period's change to second order, and the scan may pick another orbit)
        obs, cycle = solve(theta, x_guess, t_guess, None)
        return (obs.thrust / obs.power, cycle.positions, cycle.period), (obs, cycle)

    @jax.jit
    def linearised(theta, x_guess, t_guess):
        """eta, d eta / d theta, (x, dx/dtheta), (T, dT/dtheta) and the orbit."""
        y, f_jvp, aux = jax.linearize(
            lambda th: thrust_per_power(th, x_guess, t_guess), theta, has_aux=True
        )
        d = jax.vmap(f_jvp, out_axes=-1)(jnp.eye(theta.size, dtype=theta.dtype))
        return y[0], d[0], (y[1], d[1]), (y[2], d[2]), aux

    def predicted(point, d_theta):
        (x, dx), (t, dt) = point
        return x + dx @ d_theta, t + dt @ d_theta

    if not args.verify_only:
        optimizer = optax.adam(args.lr)
        state = optimizer.init(theta)
        # the efficiency counts the pumping force in the direction the first design pumps
        sign = log[0]["sign"] if log else None
        previous, last_point = theta, None
        for entry in log:  # replay the optimiser over the logged steps, to the next design
            updates, state = optimizer.update(-jnp.asarray(entry["grad"]), state)
            previous = jnp.asarray(entry["theta"])
            theta = optax.apply_updates(previous, updates)
        if log:
            last = np.load(DIR / f"orbit_{len(log) - 1}.npz")
            last_point = tuple(
                (jnp.asarray(last[k]), jnp.asarray(last[f"d_{k}"])) for k in ("positions", "period")
            )
            x0, period0 = predicted(last_point, theta - previous)
        while len(log) < args.steps:
            t0 = time.perf_counter()
            value, grad, *point, (obs, cycle) = linearised(theta, x0, period0)
            for _ in range(4):
                # a step that loses the beat (Newton from the last orbit fails, or the orbit
                # found does not change shape: a rigid rotation, which pumps nothing) is
                # halved: the design follows the beating branch by continuation
                # (and one whose orbit is not the predicted one: another branch)
                off = abs(float(cycle.period) / float(period0) - 1.0)
                if (
                    int(cycle.status) == 0
                    and float(shape_change(cycle.orbit)) > 1.0
                    and off < BRANCH_TOL
                ):
                    break
                print(
                    f"step {len(log)}: not the beat followed (status {int(cycle.status)}, shape "
                    f"change {float(shape_change(cycle.orbit)):.3g}, period {off:.2%} off the "
                    "prediction); halving it",
                    flush=True,
                )
                theta = previous + 0.5 * (theta - previous)
                if last_point is not None:
                    x0, period0 = predicted(last_point, theta - previous)
                value, grad, *point, (obs, cycle) = linearised(theta, x0, period0)
            if sign is None:
                sign = 1.0 if float(value) > 0 else -1.0
            value, grad = sign * value, sign * grad
            entry = dict(
                sign=sign,
                step=len(log),
                lr=args.lr,  # of the step that led here (a resumed run may change it)
                theta=np.asarray(theta).tolist(),
                rigidity=np.asarray(rigidity(theta)).tolist(),
                efficiency=float(value),
                thrust=float(obs.thrust),
                power=float(obs.power),
                period=float(obs.period),
                amplitude=float(obs.amplitude),
                grad=np.asarray(grad).tolist(),
                residual=float(cycle.residual),
                stable=bool(cycle.stable),
                multipliers_abs=np.abs(np.asarray(cycle.multipliers[:8])).tolist(),
                seconds=time.perf_counter() - t0,
            )
            np.savez(
                DIR / f"orbit_{len(log)}.npz",
                positions=np.asarray(cycle.positions),
                period=float(cycle.period),
                orbit=np.asarray(cycle.orbit),
                d_positions=np.asarray(point[0][1]),
                d_period=np.asarray(point[1][1]),
            )
            log.append(entry)
            log_path.write_text(json.dumps(log, indent=1))
            print(
                f"step {entry['step']}: thrust/power {entry['efficiency']:.6e} (thrust "
                f"{entry['thrust']:.5e}, power {entry['power']:.5f}, T {entry['period']:.6g}, "
                f"amplitude {entry['amplitude']:.4g}), |grad| {np.linalg.norm(grad):.3e}, "
                f"{entry['seconds']:.0f} s",
                flush=True,
            )
            previous, last_point = theta, point
            updates, state = optimizer.update(-grad, state)
            theta = optax.apply_updates(theta, updates)
            # Newton starts at the next design from the orbit's first-order move
            x0, period0 = predicted(point, theta - previous)

    # the fresh-run check of the best design
    if args.verify_step is None:
        best = max(log, key=lambda e: e["efficiency"])
    else:
        best = log[args.verify_step]
    fil = model(jnp.asarray(best["theta"]))
    start = jaxfil.straight(N, float(fil.bond_length), perturbation=0.05, seed=0)
    t0 = time.perf_counter()
    run = jaxfil.simulate(fil, start, 3.0e6, n_saves=601, rtol=1e-8, atol=1e-10)
    state = jaxfil.classify_run(fil, run.t, run.positions)
    print(f"fresh run: {state.summary()}, {time.perf_counter() - t0:.0f} s", flush=True)
    check = dict(
        step=best["step"],
        state=str(state.state),
        efficiency_design=best["efficiency"],
        period_design=best["period"],
        multipliers_abs_design=best["multipliers_abs"],
    )
    if check["state"] != "oscillating":  # the straight start does not reach a beat
        check["summary"] = state.summary()
    else:
        guess = float(state.period) if np.isfinite(state.period) else best["period"]
        cycle = jaxfil.limit_cycle(fil, run.positions[-1], guess, **dict(kw, throw=True))
        obs = jaxfil.cycle_observables(fil, cycle)
        check.update(
            efficiency_fresh=float(best["sign"] * obs.thrust / obs.power),
            period_fresh=float(cycle.period),
            amplitude_design=best["amplitude"],
            amplitude_fresh=float(obs.amplitude),
            multipliers_abs_fresh=np.abs(np.asarray(cycle.multipliers[:8])).tolist(),
        )
    (DIR / f"fresh_run_step{best['step']}.json").write_text(json.dumps(check, indent=1))
    print(check)


if __name__ == "__main__":
    main()
