"""Inference from a beat: activity and rigidities from a noisy, sparse movie of the N = 32 beat.

The truth is the tethered N = 32 filament at A_s = 200 (paper parameters), beating (Fig. 3).
The "microscopy": `--frames` frames (default 24) spread over `--periods` (2.5) periods, seen in
an unknown rotated and shifted frame, starting at an unknown phase, each bead coordinate with
Gaussian noise of `--noise` (0.5) bead radii. The data are made by `jaxfil.simulate` from a
point of the true orbit (the model below uses `jaxfil.limit_cycle` instead: two routes to the
same states). A second data set, `--data kymograph`: only the tangent angles of the 31 bonds
in the beat plane (as a 2D microscope sees it), at an unknown in-plane rotation and phase, with
noise of `--angle-noise` (0.1) rad.

Parameters, fitted in log space: the stresslet s0, the bending rigidity kbar and the spring
constant k (weakly identifiable: the springs barely stretch). Nuisance: the time offset of the
first frame on the orbit, and the rigid motion of the frame (rotation vector, shift; for the
kymograph the in-plane angle and the mirror image), re-fitted at every iterate (a grid over the
phase, Kabsch, then Gauss-Newton) and kept in the Jacobian, so the Laplace covariance
sigma^2 (J^T J)^-1 is marginal over them.

Routes:

- `limit-cycle` (the default): the model frames are `LimitCycle.at(t0 + t_k)` of the orbit of
  the current parameters, converged from the previous iterate's orbit; the Jacobian by forward
  mode through `limit_cycle` (the implicit function theorem, three tangents).
- `time-domain`: the model frames are a `jaxfil.simulate` run from the first (noisy) frame, in
  the data's own frame (the pivot is bead 1 of that frame); the Jacobian by forward mode through
  the solve (`diffrax.ForwardMode`).

Both use the same Levenberg-Marquardt loop. `--part landscape` evaluates both losses along the
line from the truth to the start (how wide each basin is); `--part coverage` refits the
limit-cycle route for `--seeds` noise realisations from the truth and counts how often the
truth lies inside the 95 % Laplace intervals.

    python experiments/infer_beat.py --part fit [--route limit-cycle|time-domain]
        [--data positions|kymograph] [--start 1.3,0.75,1.0]
    python experiments/infer_beat.py --part landscape
    python experiments/infer_beat.py --part coverage --seeds 10

Writes `experiments/output/infer_beat/<part>_<route>_<data>.json` (coverage: one entry per
seed, resumable).
"""

import argparse
import json
import pathlib
import time

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxfil
from jaxfil._fitting import _kabsch_rotation
from jaxfil._limit_cycle import _exp_rigid
from jaxfil._observables import best_fit_plane

OUT = pathlib.Path(__file__).resolve().parent / "output"
DIR = OUT / "infer_beat"
ORBIT = OUT / "limit_cycle_seeds" / "tethered32_orbit.npz"
N, ACTIVITY = 32, 200.0
NAMES = ("stresslet", "bending_rigidity", "spring_constant")
MAX_STEP = 0.1  # the largest change of a log parameter in one step


def parse():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--part", choices=("fit", "landscape", "coverage"), default="fit")
    p.add_argument("--route", choices=("limit-cycle", "time-domain"), default="limit-cycle")
    p.add_argument("--data", choices=("positions", "kymograph"), default="positions")
    p.add_argument("--frames", type=int, default=24)
    p.add_argument("--periods", type=float, default=2.5)
    p.add_argument("--noise", type=float, default=0.5, help="position noise (bead radii)")
    p.add_argument("--angle-noise", type=float, default=0.1, help="kymograph noise (rad)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--start", default="1.25,1.1,1.5", help="start / truth factors for s0, kbar, k")
    p.add_argument("--rtol", type=float, default=1e-7)
    p.add_argument("--tol", type=float, default=1e-4, help="limit-cycle tolerance (length)")
    p.add_argument("--max-iterations", type=int, default=15)
    return p.parse_args()


class Problem:
    """The truth, the data and the two model routes."""

    def __init__(self, args):
        self.args = args
        self.base = jaxfil.ActiveFilament.from_activity_number(
            ACTIVITY, n_beads=N, boundary="tethered"
        )
        self.truth = np.log([float(getattr(self.base, name)) for name in NAMES])  # log parameters
        orbit = np.load(ORBIT)
        self.x_orbit, self.t_orbit = jnp.asarray(orbit["positions"]), float(orbit["period"])
        # a trial step too far for Newton from the last orbit fails fast (and is shortened)
        self.kw = dict(
            tol=args.tol,
            rtol=args.rtol,
            atol=args.rtol * 1e-2,
            method="dense",
            throw=False,
            max_iterations=4,
        )
        self.dt = args.periods * self.t_orbit / args.frames
        self.times = jnp.asarray(self.dt * np.arange(args.frames))  # float64, not weakly typed
        self._clean = None

    def model(self, logp):
        values = dict(zip(NAMES, jnp.exp(logp), strict=True))
        return jaxfil.with_parameters(self.base, **values)

    # -- data ----------------------------------------------------------------------------------
    def clean_frames(self):
        """The noiseless movie in the model frame: frames 3..3 + F - 1 of a run from the orbit
        point (the first frame is at 3 dt, about 0.3 periods on: the unknown phase)."""
        cache = DIR / f"clean_{self.args.frames}_{self.args.periods:g}.npz"
        if self._clean is None and cache.exists():
            self._clean = (np.load(cache)["frames"], 3 * self.dt)
        if self._clean is None:
            f = self.args.frames
            run = jaxfil.simulate(
                self.base,
                self.x_orbit,
                (f + 2) * self.dt,
                n_saves=f + 3,
                rtol=1e-10,
                atol=1e-12,
                max_steps=1_000_000,
            )
            self._clean = (np.asarray(run.positions[3:]), 3 * self.dt)
            np.savez(cache, frames=self._clean[0])
        return self._clean

    def data(self, seed):
        """`(positions (F, N, 3), kymograph (F, N - 1))` seen in the lab, with noise; and the
        true nuisance."""
        clean, t_first = self.clean_frames()
        rng = np.random.default_rng(seed)
        rotvec = rng.normal(size=3)
        rotvec *= 2.0 / np.linalg.norm(rotvec)
        rot = np.asarray(_exp_rigid(jnp.concatenate([jnp.asarray(rotvec), jnp.zeros(3)]))[0])
        shift = rng.normal(scale=50.0, size=3)
        seen = clean @ rot.T + shift
        positions = seen + self.args.noise * rng.standard_normal(seen.shape)
        # the kymograph: tangent angles in the beat plane, seen rotated by an unknown angle
        _, _, e1, e2 = best_fit_plane(clean)
        angle0 = rng.uniform(-np.pi, np.pi)
        kymo = _wrap(_plane_angles(jnp.asarray(clean), e1, e2) + angle0)
        kymo = kymo + self.args.angle_noise * rng.standard_normal(kymo.shape)
        return (
            jnp.asarray(positions),
            jnp.asarray(_wrap(kymo)),
            dict(t_first=t_first, rotvec=rotvec.tolist(), shift=shift.tolist(), angle=angle0),
        )

    # -- the model frames ------------------------------------------------------------------------
    def cycle(self, logp, guess):
        x0, t0 = guess
        return jaxfil.limit_cycle(self.model(logp), x0, t0, period_window=None, **self.kw)


@eqx.filter_jit
def _at(cycle, t):
    return cycle.at(t)


def _wrap(a):
    return jnp.angle(jnp.exp(1j * a))


def _plane_angles(frames, e1, e2):
    """Bond angles `(F, N - 1)` in the plane spanned by e1, e2."""
    b = frames[:, 1:] - frames[:, :-1]
    return jnp.arctan2(b @ jnp.asarray(e2), b @ jnp.asarray(e1))


def _rotation(w):
    return _exp_rigid(jnp.concatenate([w, jnp.zeros(3)]))[0]


# ----------------------------------------------------------------------------------------------
# Residuals. `nuis` for positions: (t0, w (3), c (3)) with frames R0 exp(w) x + c; for the
# kymograph: (t0, alpha) with angles mirror * psi + alpha, mirror = +-1 fixed.


def position_residuals(frames, nuis, data, rot0, sigma):
    rot = rot0 @ _rotation(nuis[1:4])
    model = frames @ rot.T + nuis[4:7]
    return ((model - data) / sigma).ravel()


def kymograph_residuals(frames, nuis, data, plane, mirror, sigma):
    psi = _plane_angles(frames, *plane)
    return (_wrap(mirror * psi + nuis[1] - data) / sigma).ravel()


def _rigid_fit(x, y):
    """R, c minimising |x R^T + c - y|^2 over stacked points (M, 3)."""
    xm, ym = x.mean(0), y.mean(0)
    rot = np.asarray(_kabsch_rotation(jnp.asarray(y - ym), jnp.asarray(x - xm)))
    return rot, ym - xm @ rot.T


class Route:
    """The residuals of one data set through one route, with the nuisance profiled at each
    iterate."""

    def __init__(self, problem, kind, data_kind, data, sigma):
        if kind == "time-domain" and data_kind != "positions":
            raise ValueError("the time-domain route needs positions (its initial state)")
        self.p, self.kind, self.data_kind = problem, kind, data_kind
        self.data, self.sigma = data, sigma
        self.times = problem.times

    # model frames as a function of the log parameters (and the phase for the limit cycle)
    def frames_of(self, logp, t0, guess):
        if self.kind == "limit-cycle":
            cycle = self.p.cycle(logp, guess)
            return _at(cycle, t0 + self.times), cycle
        first = self.data_first
        run = jaxfil.simulate(
            self.p.model(logp),
            first,
            float(self.times[-1]),
            n_saves=self.times.size,
            rtol=self.p.args.rtol,
            atol=self.p.args.rtol * 1e-2,
            adjoint=diffrax.ForwardMode(),
            max_steps=1_000_000,
        )
        return run.positions, None

    @property
    def data_first(self):
        return self.data[0]  # positions data only: the first frame is the initial state

    def residuals(self, frames, nuis, aux):
        if self.data_kind == "positions":
            if self.kind == "time-domain":  # simulated in the data's frame: no nuisance
                return ((frames[1:] - self.data[1:]) / self.sigma).ravel()
            return position_residuals(frames, nuis, self.data, aux["rot0"], self.sigma)
        return kymograph_residuals(frames, nuis, self.data, aux["plane"], aux["mirror"], self.sigma)

    def profile(self, cycle, nuis, aux):
        """Re-fit the nuisance at fixed parameters: a grid over the phase with the closed-form
        rigid fit, then Gauss-Newton on all of it."""
        if self.kind == "time-domain":
            return nuis, aux
        period = float(cycle.period)
        data = np.asarray(self.data)
        if self.data_kind == "kymograph":
            _, _, e1, e2 = best_fit_plane(np.asarray(cycle.orbit))
        candidates = []
        for t0 in np.linspace(0.0, period, 128, endpoint=False):
            frames = np.asarray(_at(cycle, t0 + self.times))
            if self.data_kind == "positions":
                rot, c = _rigid_fit(frames.reshape(-1, 3), data.reshape(-1, 3))
                candidates.append((dict(rot0=jnp.asarray(rot)), [t0, 0, 0, 0, *c], frames))
                continue
            psi = np.asarray(_plane_angles(jnp.asarray(frames), e1, e2))
            for mirror in (1.0, -1.0):
                alpha = np.angle(np.mean(np.exp(1j * (data - mirror * psi))))
                candidates.append((dict(plane=(e1, e2), mirror=mirror), [t0, alpha], frames))
        losses = [
            float(np.sum(np.asarray(self.residuals(jnp.asarray(f), jnp.asarray(nu), aux)) ** 2))
            for aux, nu, f in candidates
        ]
        aux, nuis, _ = candidates[int(np.argmin(losses))]
        nuis = jnp.asarray(nuis, jnp.float64)

        def res(nu):
            return self.residuals(_at(cycle, nu[0] + self.times), nu, aux)

        jac = jax.jacfwd(res)
        for _ in range(8):
            r, j = res(nuis), jac(nuis)
            step = np.linalg.lstsq(np.asarray(j), -np.asarray(r), rcond=None)[0]
            nuis = nuis + step
            if np.max(np.abs(step[1:])) < 1e-8 and abs(step[0]) < 1e-6 * period:
                break
        return nuis, aux

    def loss_and_jacobian(self, logp, nuis, aux, guess):
        """0.5 |r|^2, r, J = [dr/dlogp, dr/dnuis] and the new orbit (limit-cycle route)."""

        def of_params(lp):
            frames, cycle = self.frames_of(lp, nuis[0], guess)
            point = (cycle.positions, cycle.period) if cycle is not None else (lp, lp)
            return (self.residuals(frames, nuis, aux), *point), cycle

        (r, *point), (jp, *d_point), cycle = _jacfwd_aux(of_params, jnp.asarray(logp))
        # the orbit's first-order move with the parameters: the guess for the trial steps
        self.predict = lambda d: (point[0] + d_point[0] @ d, point[1] + d_point[1] @ d)
        if self.kind == "limit-cycle":

            def of_nuis(nu):
                return self.residuals(_at(cycle, nu[0] + self.times), nu, aux)

            jn = jax.jacfwd(of_nuis)(nuis)
            jac = np.concatenate([np.asarray(jp), np.asarray(jn)], axis=1)
        else:
            jac = np.asarray(jp)
        return 0.5 * float(np.sum(r**2)), np.asarray(r), jac, cycle

    def loss(self, logp, nuis, aux, guess):
        frames, cycle = self.frames_of(logp, nuis[0] if nuis is not None else 0.0, guess)
        if cycle is not None:
            if int(cycle.status) != 0:
                return np.inf, cycle, (nuis, aux)
            nuis, aux = self.profile(cycle, nuis, aux)
            frames = _at(cycle, nuis[0] + self.times)
        r = self.residuals(frames, nuis, aux)
        return 0.5 * float(np.sum(np.asarray(r) ** 2)), cycle, (nuis, aux)


def _jacfwd_aux(f, x):
    """f(x) -> (y, aux): y, dy/dx (forward mode, one tangent per entry of x) and aux."""

    y, f_jvp, aux = jax.linearize(f, x, has_aux=True)
    cols = jax.vmap(f_jvp, out_axes=-1)(jnp.eye(x.size, dtype=x.dtype))
    return y, cols, aux


def levenberg_marquardt(route, logp0, guess, max_iterations, log):
    """Levenberg-Marquardt on (logp, nuisance), the nuisance re-profiled after every accepted
    step. Returns the estimate, its Laplace covariance (marginal over the nuisance) and the
    history."""
    logp = jnp.asarray(logp0)
    lam, radius = 1e-3, MAX_STEP
    t0 = time.perf_counter()
    value, cycle, prof = route.loss(
        logp, jnp.zeros(7 if route.data_kind == "positions" else 2), {}, guess
    )
    if not np.isfinite(value):
        raise RuntimeError("no orbit at the start")
    nuis, aux = prof
    if cycle is not None:
        guess = (cycle.positions, cycle.period)
    history = [dict(logp=np.asarray(logp).tolist(), loss=value, s=time.perf_counter() - t0)]
    log(f"start: loss {value:.6g}")
    converged = False
    for it in range(max_iterations):
        value, r, jac, cycle_j = route.loss_and_jacobian(logp, nuis, aux, guess)
        g = jac.T @ r
        h = jac.T @ jac
        while True:
            step = np.linalg.solve(h + lam * np.diag(np.diag(h)), -g)
            big = np.max(np.abs(step[: logp.size]))
            if big > radius:  # a trust region on the log parameters
                step *= radius / big
            trial = logp + step[: logp.size]
            trial_guess = route.predict(jnp.asarray(step[: logp.size]))
            trial_value, trial_cycle, trial_prof = route.loss(trial, nuis, aux, trial_guess)
            if trial_value < value:
                lam, radius = max(lam / 3.0, 1e-7), min(1.5 * radius, MAX_STEP)
                break
            # no orbit there (Newton from the prediction failed) or no decrease: shorter
            lam, radius = 4.0 * lam, 0.5 * radius
            log(f"  trial rejected ({trial_value:.6g}); radius {radius:.3g}, lambda {lam:.1e}")
            if lam > 1e6 or radius < 1e-6:
                break
        if not trial_value < value:
            log(f"iteration {it}: no decrease (lambda {lam:.1e}); stop")
            converged = np.max(np.abs(step[: logp.size])) < 1e-5
            break
        predicted = -(g @ step + 0.5 * step @ h @ step)
        logp = trial
        if trial_cycle is not None:
            nuis, aux = trial_prof
            guess = (trial_cycle.positions, trial_cycle.period)
        history.append(
            dict(
                logp=np.asarray(logp).tolist(),
                loss=trial_value,
                step=np.asarray(step[: logp.size]).tolist(),
                s=time.perf_counter() - t0,
            )
        )
        log(
            f"iteration {it}: loss {trial_value:.6g} (predicted decrease {predicted:.3g}, "
            f"actual {value - trial_value:.3g}), factors "
            f"{np.round(np.exp(np.asarray(logp) - route.p.truth), 5)}, "
            f"{time.perf_counter() - t0:.0f} s"
        )
        if (
            value - trial_value < 1e-6 * max(value, 1.0)
            and np.max(np.abs(step[: logp.size])) < 1e-4
        ):
            converged = True
            break
    # the Laplace covariance at the estimate (Gauss-Newton Hessian, r scaled by sigma)
    value, r, jac, cycle_j = route.loss_and_jacobian(logp, nuis, aux, guess)
    cov = np.linalg.inv(jac.T @ jac)
    n_p = logp.size
    return dict(
        logp=np.asarray(logp).tolist(),
        std=np.sqrt(np.diag(cov)[:n_p]).tolist(),
        covariance=cov[:n_p, :n_p].tolist(),
        loss=value,
        gradient=np.asarray(jac.T @ r)[:n_p].tolist(),
        n_residuals=int(r.size),
        chi2_per_dof=2 * value / (r.size - jac.shape[1]),
        nuisance=np.asarray(nuis).tolist(),
        period=float(cycle_j.period) if cycle_j is not None else None,
        converged=bool(converged),
        iterations=len(history) - 1,
        seconds=time.perf_counter() - t0,
        history=history,
    )


def table(result, truth):
    rows = []
    for i, name in enumerate(NAMES):
        est, sd = result["logp"][i], result["std"][i]
        lo, hi = np.exp(est - 1.96 * sd), np.exp(est + 1.96 * sd)
        true = np.exp(truth[i])
        rows.append(
            dict(
                parameter=name,
                true=float(true),
                estimate=float(np.exp(est)),
                relative_std=float(sd),
                interval_95=[float(lo), float(hi)],
                inside=bool(lo <= true <= hi),
                z=float((est - truth[i]) / sd),
            )
        )
    return rows


def main():
    args = parse()
    DIR.mkdir(parents=True, exist_ok=True)
    problem = Problem(args)
    positions, kymo, nuisance_true = problem.data(args.seed)
    if args.data == "positions":
        data, sigma = positions, args.noise
    else:
        data, sigma = kymo, args.angle_noise
    truth = problem.truth
    guess = (problem.x_orbit, problem.t_orbit)

    def log(msg):
        print(msg, flush=True)

    if args.part == "fit":
        route = Route(problem, args.route, args.data, data, sigma)
        factors = np.array([float(f) for f in args.start.split(",")])
        start = truth + np.log(factors)
        if args.route == "limit-cycle" and np.any(factors != 1.0):
            # the orbit at the start: two periods of a run of the start's filament from the
            # true orbit (its multipliers are ~0.002 per period: it settles fast), then
            # Newton from the run's end with the first-return scan
            fil = problem.model(jnp.asarray(start))
            period_guess = problem.t_orbit * float(np.exp(truth[0] - start[0]))
            cached = DIR / f"start_orbit_{args.start}_{args.rtol:g}.npz"
            if cached.exists():
                c = np.load(cached)
                cycle = problem.cycle(
                    jnp.asarray(start), (jnp.asarray(c["positions"]), float(c["period"]))
                )
            else:
                run = jaxfil.simulate(
                    fil,
                    problem.x_orbit,
                    2 * period_guess,
                    n_saves=2,
                    rtol=args.rtol,
                    atol=args.rtol * 1e-2,
                    max_steps=1_000_000,
                )
                cycle = jaxfil.limit_cycle(
                    fil,
                    run.positions[-1],
                    period_guess,
                    **dict(problem.kw, period_window=(0.7, 1.4)),
                )
                if int(cycle.status) != 0:
                    raise RuntimeError(f"no orbit at the start (status {int(cycle.status)})")
                np.savez(cached, positions=np.asarray(cycle.positions), period=float(cycle.period))
            log(f"orbit at the start: T = {float(cycle.period):.6g} (truth {problem.t_orbit:.6g})")
            guess = (cycle.positions, cycle.period)
        result = levenberg_marquardt(route, start, guess, args.max_iterations, log)
        result.update(
            route=args.route,
            data=args.data,
            start_factors=factors.tolist(),
            truth_logp=truth.tolist(),
            nuisance_true=nuisance_true,
            table=table(result, truth),
        )
        name = f"fit_{args.route}_{args.data}.json"
        (DIR / name).write_text(json.dumps(result, indent=1))
        for row in result["table"]:
            log(str(row))
    elif args.part == "coverage":
        path = DIR / f"coverage_{args.data}.json"
        entries = json.loads(path.read_text()) if path.exists() else []
        for seed in range(len(entries), args.seeds):
            positions, kymo, _ = problem.data(1000 + seed)
            d = positions if args.data == "positions" else kymo
            route = Route(problem, "limit-cycle", args.data, d, sigma)
            result = levenberg_marquardt(route, truth, guess, args.max_iterations, log)
            rows = table(result, truth)
            entries.append(
                dict(
                    seed=1000 + seed,
                    table=rows,
                    converged=result["converged"],
                    chi2_per_dof=result["chi2_per_dof"],
                    seconds=result["seconds"],
                )
            )
            path.write_text(json.dumps(entries, indent=1))
            log(f"seed {seed}: z {[round(r['z'], 2) for r in rows]}")
        inside = np.array([[r["inside"] for r in e["table"]] for e in entries])
        log(f"coverage of the 95 % intervals over {len(entries)} seeds: {inside.mean(axis=0)}")
    else:  # landscape: both losses along the line truth -> start
        factors = np.array([float(f) for f in args.start.split(",")])
        rows = []
        lc = Route(problem, "limit-cycle", "positions", positions, args.noise)
        td = Route(problem, "time-domain", "positions", positions, args.noise)
        g = guess
        for frac in np.linspace(0.0, 1.5, 13):
            lp = jnp.asarray(truth + frac * np.log(factors))
            t0 = time.perf_counter()
            v_lc, cycle, _ = lc.loss(lp, jnp.zeros(7), {}, g)
            s_lc = time.perf_counter() - t0
            if cycle is not None and int(cycle.status) == 0:
                g = (cycle.positions, cycle.period)
            t0 = time.perf_counter()
            v_td, _, _ = td.loss(lp, None, {}, None)
            s_td = time.perf_counter() - t0
            rows.append(
                dict(
                    fraction=float(frac),
                    limit_cycle=v_lc,
                    time_domain=v_td,
                    seconds_limit_cycle=s_lc,
                    seconds_time_domain=s_td,
                )
            )
            log(
                f"{frac:.3f}: limit-cycle loss {v_lc:.6g} ({s_lc:.0f} s), time-domain "
                f"{v_td:.6g} ({s_td:.0f} s)"
            )
            (DIR / "landscape.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
