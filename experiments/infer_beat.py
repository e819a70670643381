"""Inference from a beat: activity and rigidities from a noisy, sparse movie of the N = 32 beat.

The truth is the tethered N = 32 filament at A_s = 200 (paper parameters), beating (Fig. 3).
The "microscopy": `--frames` frames (default 24) spread over `--periods` (2.5) periods, seen in
an unknown rotated and shifted frame, starting at an unknown phase, each bead coordinate with
Gaussian noise of `--noise` (0.5) bead radii. The data are made by `jaxfil.simulate` from a
point of the true orbit (the limit-cycle model below uses `jaxfil.limit_cycle` instead: two
routes to the same states). A second data set, `--data kymograph`: only the tangent angles of
the 31 bonds in the beat plane (as a 2D microscope sees it), at an unknown in-plane rotation
and phase, with noise of `--angle-noise` (0.1) rad.

Parameters, fitted in log space: the stresslet s0, the bending rigidity kbar and the spring
constant k. Nuisance: the time t0 of the first frame on the orbit and the rigid motion of the
frame, `Q0 exp([w]x) x + c` (for the kymograph the in-plane angle alpha, with the mirror image
chosen once). Their start comes from a grid of 128 phases over the period with the closed-form
fit at each (Kabsch; the circular mean for the angles); from there Levenberg-Marquardt fits the
parameters and the nuisance together, so that the Laplace covariance (J^T J)^-1 of the
whitened residuals is marginal over the nuisance.

Routes:

- `limit-cycle` (the default): the model frames are `LimitCycle.at(t0 + t_k)` of the orbit of
  the current parameters, Newton started from the orbit of the last accepted iterate moved to
  first order with the step; the Jacobian by forward mode through `limit_cycle` (the implicit
  function theorem, three tangents).
- `time-domain`: the model frames are a `jaxfil.simulate` run from the first (noisy) frame, in
  the data's own frame (the pivot is bead 1 of that frame), so no nuisance; the Jacobian by
  forward mode through the solve (`diffrax.ForwardMode`, three tangents).

Each route is one compiled program (`evaluate`), compiled once and called at every iterate:
compiling a limit-cycle solve with its tangents takes minutes, and a program rebuilt for each
call would spend most of the fit compiling.

    python experiments/infer_beat.py --part fit [--route limit-cycle|time-domain]
        [--data positions|kymograph] [--start 1.25,1.1,1.5]
    python experiments/infer_beat.py --part landscape
    python experiments/infer_beat.py --part coverage --seeds 10
    python experiments/infer_beat.py --part profile [--seed 0]
    python experiments/infer_beat.py --part jacobian

The limit-cycle route's orbit at the start comes by continuation from the true orbit (steps
of at most 0.1 in each log parameter, Newton from the first-order move). `--part landscape`
evaluates both routes' losses along the line from the truth to 1.5 times the start (the width
of each basin, and the cost of one evaluation); `--part coverage` refits the limit-cycle route
from the truth for `--seeds` noise realisations (seeds 1000, 1001, ...; the truth's orbit and
its tangents are shared: computed once) and counts how often the truth lies inside the 95 %
Laplace intervals; `--part profile` refits seed 1000 + `--seed` and evaluates the loss at -2,
-1, 1, 2 standard deviations along the least determined direction of the Laplace covariance,
the nuisance re-fitted at each point (a Gaussian likelihood rises by k^2 / 2); `--part
jacobian` checks the Jacobian's parameter columns against central differences of converged
orbits (seed 1000, at the truth).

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
from jax.scipy.linalg import expm

import jaxfil
from jaxfil._fitting import _kabsch_rotation
from jaxfil._observables import best_fit_plane

OUT = pathlib.Path(__file__).resolve().parent / "output"
DIR = OUT / "infer_beat"
ORBIT = OUT / "limit_cycle_seeds" / "tethered32_orbit.npz"
N, ACTIVITY = 32, 200.0
NAMES = ("stresslet", "bending_rigidity", "spring_constant")
N_GRID = 128  # phases of the nuisance's starting grid
MAX_STEP = 0.1  # the largest change of a log parameter in one step
GN_DECREASE = 1e-3  # convergence: the decrease of chi^2 / 2 a full Gauss-Newton step predicts


def parse():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--part", choices=("fit", "landscape", "coverage", "profile"), default="fit")
    p.add_argument("--route", choices=("limit-cycle", "time-domain"), default="limit-cycle")
    p.add_argument("--data", choices=("positions", "kymograph"), default="positions")
    p.add_argument("--frames", type=int, default=24)
    p.add_argument("--periods", type=float, default=2.5)
    p.add_argument("--noise", type=float, default=0.5, help="position noise (bead radii)")
    p.add_argument("--angle-noise", type=float, default=0.1, help="kymograph noise (rad)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--start", default="1.25,1.1,1.5", help="start / truth factors for s0, kbar, k")
    p.add_argument("--fractions", default="0,0.25,0.5,0.75,1,1.25,1.5", help="landscape points")
    p.add_argument("--rtol", type=float, default=1e-7)
    p.add_argument("--tol", type=float, default=1e-4, help="limit-cycle tolerance (length)")
    p.add_argument("--max-iterations", type=int, default=15)
    return p.parse_args()


def _wrap(a):
    return jnp.angle(jnp.exp(1j * a))


def _plane_angles(frames, e1, e2):
    """Bond angles `(..., N - 1)` in the plane spanned by e1, e2."""
    b = frames[..., 1:, :] - frames[..., :-1, :]
    return jnp.arctan2(b @ e2, b @ e1)


def _skew(w):
    return jnp.cross(jnp.eye(3), w)  # [w]_x: skew(w) @ v = w x v


class Problem:
    """The truth, the data, and the compiled model programs of both routes."""

    def __init__(self, args):
        self.args = args
        self.base = jaxfil.ActiveFilament.from_activity_number(
            ACTIVITY, n_beads=N, boundary="tethered"
        )
        self.truth = np.log([float(getattr(self.base, name)) for name in NAMES])  # log parameters
        orbit = np.load(ORBIT)
        self.true_guess = (
            jnp.asarray(orbit["positions"], jnp.float64),
            jnp.asarray(float(orbit["period"]), jnp.float64),
        )
        self.t_orbit = float(orbit["period"])
        self.dt = args.periods * self.t_orbit / args.frames
        self.times = jnp.asarray(self.dt * np.arange(args.frames))  # float64, not weakly typed
        self.near = dict(
            tol=args.tol,
            rtol=args.rtol,
            atol=args.rtol * 1e-2,
            method="dense",
            period_window=None,
            throw=False,
            max_iterations=4,  # a trial step too far fails fast (and is shortened)
        )
        self._clean = None
        # the compiled programs (one each, whatever the data)
        self.cycle_tangents = jax.jit(self._cycle_tangents)
        self.residual_jacobian = jax.jit(self._residual_jacobian, static_argnames="kind")
        self.time_domain = jax.jit(self._time_domain)
        self.grid_frames = jax.jit(lambda cyc, t: cyc.at(t))

    def model(self, logp):
        values = dict(zip(NAMES, jnp.exp(logp), strict=True))
        return jaxfil.with_parameters(self.base, **values)

    # -- data ----------------------------------------------------------------------------------
    def clean_frames(self):
        """The noiseless movie in the model frame: frames 3..3 + F - 1 of a run from the orbit
        point (the first frame is at 3 dt, about 0.3 periods on: the unknown phase)."""
        cache = DIR / f"clean_{self.args.frames}_{self.args.periods:g}.npz"
        if self._clean is None and cache.exists():
            self._clean = np.load(cache)["frames"]
        if self._clean is None:
            f = self.args.frames
            run = jaxfil.simulate(
                self.base,
                self.true_guess[0],
                (f + 2) * self.dt,
                n_saves=f + 3,
                rtol=1e-10,
                atol=1e-12,
                max_steps=1_000_000,
            )
            self._clean = np.asarray(run.positions[3:])
            np.savez(cache, frames=self._clean)
        return self._clean

    def data(self, seed):
        """`(positions (F, N, 3), kymograph (F, N - 1))` seen in the lab, with noise; and the
        true nuisance."""
        clean = self.clean_frames()
        rng = np.random.default_rng(seed)
        rotvec = rng.normal(size=3)
        rotvec *= 2.0 / np.linalg.norm(rotvec)
        rot = np.asarray(expm(_skew(jnp.asarray(rotvec))))
        shift = rng.normal(scale=50.0, size=3)
        seen = clean @ rot.T + shift
        positions = seen + self.args.noise * rng.standard_normal(seen.shape)
        # the kymograph: tangent angles in the beat plane, seen rotated by an unknown angle
        _, _, e1, e2 = best_fit_plane(clean)
        angle0 = rng.uniform(-np.pi, np.pi)
        kymo = np.asarray(_plane_angles(jnp.asarray(clean), e1, e2)) + angle0
        kymo = kymo + self.args.angle_noise * rng.standard_normal(kymo.shape)
        truth = dict(t_first=3 * self.dt, rotvec=rotvec.tolist(), shift=shift.tolist())
        return jnp.asarray(positions), jnp.asarray(_wrap(kymo)), dict(truth, angle=angle0)

    # -- the limit-cycle route -------------------------------------------------------------------
    def _cycle_tangents(self, logp, guess):
        """The orbit at `logp` (Newton from `guess`), and the derivatives of its phase grid,
        period and base point along each log parameter (forward mode through `limit_cycle`)."""

        def f(lp):
            cyc = jaxfil.limit_cycle(self.model(lp), *guess, **self.near)
            return (cyc.orbit, cyc.period, cyc.positions), cyc

        _, f_jvp, cyc = jax.linearize(f, logp, has_aux=True)
        tangents = jax.vmap(f_jvp)(jnp.eye(logp.size, dtype=logp.dtype))
        return cyc, tangents

    def _residual_jacobian(self, cyc, tangents, nuis, fixed, data, sigma, kind):
        """Whitened residuals and their Jacobian `[d/dlogp, d/dnuisance]` on the orbit `cyc`.

        `nuis`: positions `(t0, w (3), c (3))` with `fixed = Q0 (3, 3)`; kymograph
        `(t0, alpha)` with `fixed = (e1, e2, mirror)`."""

        def residuals(orbit, period, nu):
            frames = eqx.tree_at(lambda c: (c.orbit, c.period), cyc, (orbit, period)).at(
                nu[0] + self.times
            )
            if kind == "positions":
                rot = fixed @ expm(_skew(nu[1:4]))
                return ((frames @ rot.T + nu[None, None, 4:7] - data) / sigma).ravel()
            e1, e2, mirror = fixed
            psi = _plane_angles(frames, e1, e2)
            return (_wrap(mirror * psi + nu[1] - data) / sigma).ravel()

        r = residuals(cyc.orbit, cyc.period, nuis)
        d_orbit, d_period, _ = tangents

        def along(d_o, d_t):
            return jax.jvp(lambda o, t: residuals(o, t, nuis), (cyc.orbit, cyc.period), (d_o, d_t))[
                1
            ]

        jac_p = jax.vmap(along, out_axes=-1)(d_orbit, d_period)
        jac_n = jax.jacfwd(lambda nu: residuals(cyc.orbit, cyc.period, nu))(nuis)
        return r, jnp.concatenate([jac_p, jac_n], axis=1)

    def start_nuisance(self, cyc, data, kind):
        """The nuisance at its best on a grid of phases over the period, with the closed-form
        rigid (or in-plane) fit at each."""
        period = float(cyc.period)
        grid = np.linspace(0.0, period, N_GRID, endpoint=False)
        movies = np.asarray(self.grid_frames(cyc, jnp.asarray(grid[:, None]) + self.times))
        data = np.asarray(data)
        best = (np.inf, None, None)
        if kind == "positions":
            y = data.reshape(-1, 3)
            for t0, frames in zip(grid, movies, strict=True):
                x = frames.reshape(-1, 3)
                xm, ym = x.mean(0), y.mean(0)
                rot = np.asarray(_kabsch_rotation(jnp.asarray(y - ym), jnp.asarray(x - xm)))
                c = ym - xm @ rot.T
                loss = np.sum((x @ rot.T + c - y) ** 2)
                if loss < best[0]:
                    best = (loss, np.r_[t0, 0.0, 0.0, 0.0, c], jnp.asarray(rot))
            return jnp.asarray(best[1]), best[2]
        _, _, e1, e2 = best_fit_plane(np.asarray(cyc.orbit))
        e1, e2 = jnp.asarray(e1), jnp.asarray(e2)
        psis = np.asarray(_plane_angles(jnp.asarray(movies), e1, e2))
        for t0, psi in zip(grid, psis, strict=True):
            for mirror in (1.0, -1.0):
                alpha = np.angle(np.mean(np.exp(1j * (data - mirror * psi))))
                loss = np.sum(np.asarray(_wrap(jnp.asarray(mirror * psi + alpha - data))) ** 2)
                if loss < best[0]:
                    best = (loss, np.r_[t0, alpha], (e1, e2, jnp.asarray(mirror)))
        return jnp.asarray(best[1]), best[2]

    # -- the time-domain route -------------------------------------------------------------------
    def _time_domain(self, logp, data, sigma):
        """Residuals of frames 1.. of a run from the data's first frame, and their Jacobian in
        the log parameters (forward mode through the solve)."""

        def residuals(lp):
            run = jaxfil.simulate(
                self.model(lp),
                data[0],
                self.times[-1],
                n_saves=self.times.size,
                rtol=self.args.rtol,
                atol=self.args.rtol * 1e-2,
                adjoint=diffrax.ForwardMode(),
                max_steps=1_000_000,
            )
            return ((run.positions[1:] - data[1:]) / sigma).ravel()

        r, f_jvp = jax.linearize(residuals, logp)
        return r, jax.vmap(f_jvp, out_axes=-1)(jnp.eye(logp.size, dtype=logp.dtype))


class Route:
    """One data set through one route: `evaluate(logp, nuis)` -> residuals, Jacobian in
    `(logp, nuis)`, and whether the model exists there (an orbit was found, the solve ran)."""

    def __init__(self, problem, kind, data_kind, data, sigma):
        if kind == "time-domain" and data_kind != "positions":
            raise ValueError("the time-domain route needs positions (its initial state)")
        self.p, self.kind, self.data_kind = problem, kind, data_kind
        self.data, self.sigma = data, jnp.asarray(sigma, jnp.float64)
        self.fixed = None
        self.orbit = None  # (cycle, tangents) of the last accepted iterate

    def start(self, logp, guess, shared=None):
        """Converge the orbit at `logp` (or take `shared` = (cycle, tangents) computed
        already) and the nuisance's start. Returns the nuisance (empty for time-domain)."""
        if self.kind == "time-domain":
            return jnp.zeros(0)
        cyc, tangents = self.p.cycle_tangents(logp, guess) if shared is None else shared
        if int(cyc.status) != 0:
            raise RuntimeError(f"no orbit at the start (status {int(cyc.status)})")
        self.orbit = (cyc, tangents)
        nuis, self.fixed = self.p.start_nuisance(cyc, self.data, self.data_kind)
        return nuis

    def advance(self, logp, step):
        """(cycle, tangents) at `logp` by Newton from the accepted orbit moved to first order
        by `step` (the change of logp since it); None where Newton finds no orbit."""
        cyc, tangents = self.orbit
        step = jnp.asarray(step)
        guess = (
            cyc.positions + jnp.tensordot(step, tangents[2], axes=1),
            cyc.period + step @ tangents[1],
        )
        cyc, tangents = self.p.cycle_tangents(logp, guess)
        return (cyc, tangents) if int(cyc.status) == 0 else None

    def evaluate(self, logp, nuis, step=None):
        """Residuals, Jacobian and (cycle, tangents) at `logp`: on the orbit found by
        `advance(logp, step)`, or on the accepted orbit itself when `step` is None. None where
        there is no model (no orbit found, a failed solve)."""
        if self.kind == "time-domain":
            try:
                r, jac = self.p.time_domain(logp, self.data, self.sigma)
            except Exception as e:  # a failed solve: no model there
                print(f"  time-domain solve failed: {str(e).splitlines()[0]}", flush=True)
                return None
            return np.asarray(r), np.asarray(jac), None
        orbit = self.orbit if step is None else self.advance(logp, step)
        if orbit is None:
            return None
        r, jac = self.p.residual_jacobian(
            *orbit, nuis, self.fixed, self.data, self.sigma, kind=self.data_kind
        )
        return np.asarray(r), np.asarray(jac), orbit

    def loss(self, logp, step=None):
        """0.5 |r|^2 at logp, the nuisance started afresh from its grid there (the landscape;
        the limit-cycle route then keeps the orbit at logp as its accepted one)."""
        if self.kind == "limit-cycle":
            orbit = self.advance(logp, step)
            if orbit is None:
                return np.inf
            nuis = self.start(logp, None, shared=orbit)
        else:
            nuis = None
        out = self.evaluate(logp, nuis)
        return np.inf if out is None else 0.5 * float(np.sum(out[0] ** 2))


def levenberg_marquardt(route, logp0, nuis0, max_iterations, log, first=None, lam=1e-3):
    """Levenberg-Marquardt on (logp, nuisance) with a trust region on logp. `first`: the
    evaluation at the start, if made already; `lam`: the first damping (relative to the
    diagonal of J^T J; a start at the optimum's scale takes the Gauss-Newton step, lam ~ 0).
    Returns the estimate, its Laplace covariance (marginal over the nuisance) and the
    history."""
    n_p = logp0.size
    z = np.concatenate([np.asarray(logp0), np.asarray(nuis0)])
    radius = MAX_STEP
    t_start = time.perf_counter()
    r, jac, orbit = (
        route.evaluate(jnp.asarray(z[:n_p]), jnp.asarray(z[n_p:])) if first is None else first
    )
    value = 0.5 * float(np.sum(r**2))
    history = [dict(logp=z[:n_p].tolist(), loss=value, s=time.perf_counter() - t_start)]
    log(f"start: loss {value:.6g} for {r.size} residuals")
    converged, evaluations = False, 1
    for it in range(max_iterations):
        g, h = jac.T @ r, jac.T @ jac
        # converged when the full Gauss-Newton step would lower chi^2 / 2 by less than
        # GN_DECREASE: a step of Mahalanobis length sqrt(2 GN_DECREASE) = 0.045 standard
        # deviations at most, which changes no interval
        if 0.5 * g @ np.linalg.solve(h, g) < GN_DECREASE:
            converged = True
            log(f"iteration {it}: converged (Gauss-Newton decrease below {GN_DECREASE:g})")
            break
        while True:
            step = np.linalg.solve(h + lam * np.diag(np.diag(h)), -g)
            big = np.max(np.abs(step[:n_p]))
            if big > radius:  # a trust region on the log parameters
                step *= radius / big
            trial = z + step
            out = route.evaluate(jnp.asarray(trial[:n_p]), jnp.asarray(trial[n_p:]), step[:n_p])
            evaluations += 1
            trial_value = np.inf if out is None else 0.5 * float(np.sum(out[0] ** 2))
            if trial_value < value:
                lam, radius = max(lam / 3.0, 1e-9), min(1.5 * radius, MAX_STEP)
                break
            # no orbit there (Newton from the prediction failed) or no decrease: shorter
            lam, radius = 4.0 * lam, 0.5 * radius
            log(f"  trial rejected ({trial_value:.6g}); radius {radius:.3g}, lambda {lam:.1e}")
            if lam > 1e6 or radius < 1e-6:
                break
        if not trial_value < value:
            log(f"iteration {it}: no decrease (lambda {lam:.1e}); stop")
            converged = bool(np.max(np.abs(step[:n_p])) < 1e-5)
            break
        predicted = -(g @ step + 0.5 * step @ h @ step)
        z, (r, jac, orbit) = trial, out
        if orbit is not None:
            route.orbit = orbit
        history.append(
            dict(
                logp=z[:n_p].tolist(),
                loss=trial_value,
                step=step[:n_p].tolist(),
                s=time.perf_counter() - t_start,
            )
        )
        log(
            f"iteration {it}: loss {trial_value:.6g} (predicted decrease {predicted:.3g}, "
            f"actual {value - trial_value:.3g}), factors "
            f"{np.round(np.exp(z[:n_p] - route.p.truth), 5)}, "
            f"{time.perf_counter() - t_start:.0f} s"
        )
        value = trial_value
    # the Laplace covariance at the estimate (Gauss-Newton Hessian of the whitened residuals)
    cov = np.linalg.inv(jac.T @ jac)
    return dict(
        logp=z[:n_p].tolist(),
        std=np.sqrt(np.diag(cov)[:n_p]).tolist(),
        covariance=cov[:n_p, :n_p].tolist(),
        loss=value,
        gradient=(jac.T @ r)[:n_p].tolist(),
        n_residuals=int(r.size),
        chi2_per_dof=2 * value / (r.size - jac.shape[1]),
        nuisance=z[n_p:].tolist(),
        period=float(orbit[0].period) if orbit is not None else None,
        converged=converged,
        iterations=len(history) - 1,
        evaluations=evaluations,
        seconds=time.perf_counter() - t_start,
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


def start_orbit(problem, start, log, max_change=0.1):
    """(cycle, tangents) at the start's parameters, by continuation from the true orbit:
    steps of at most `max_change` in every log parameter along the line to the start, each
    Newton started from the last orbit moved to first order (halved where Newton fails). The
    start's orbit is cached (positions and period)."""
    factors = ",".join(f"{f:g}" for f in np.exp(start - problem.truth))
    cached = DIR / f"start_orbit_{factors}_{problem.args.rtol:g}.npz"
    if cached.exists():
        c = np.load(cached)
        guess = (jnp.asarray(c["positions"]), jnp.asarray(float(c["period"]), jnp.float64))
        orbit = problem.cycle_tangents(jnp.asarray(start), guess)
        if int(orbit[0].status) == 0:
            return orbit
    route = Route(problem, "limit-cycle", "positions", None, 1.0)
    route.orbit = problem.cycle_tangents(jnp.asarray(problem.truth), problem.true_guess)
    if np.all(start == problem.truth):
        return route.orbit
    current, done = problem.truth.copy(), 0.0
    while done < 1.0:
        frac = min(1.0, done + max_change / np.max(np.abs(start - problem.truth)))
        while True:
            target = problem.truth + frac * (start - problem.truth)
            orbit = route.advance(jnp.asarray(target), target - current)
            if orbit is not None:
                break
            frac = done + 0.5 * (frac - done)
            log(f"  continuation: Newton failed, a shorter step (to {frac:.3f} of the way)")
            if frac - done < 1e-3:
                raise RuntimeError("continuation to the start stalled: no orbit found")
        route.orbit, current, done = orbit, target, frac
        log(f"  continuation: {frac:.3f} of the way, T = {float(orbit[0].period):.6g}")
    cyc = route.orbit[0]
    np.savez(cached, positions=np.asarray(cyc.positions), period=float(cyc.period))
    log(f"orbit at the start: T = {float(cyc.period):.6g} (truth {problem.t_orbit:.6g})")
    return route.orbit


def main():
    args = parse()
    DIR.mkdir(parents=True, exist_ok=True)
    problem = Problem(args)
    positions, kymo, nuisance_true = problem.data(args.seed)
    sigma = args.noise if args.data == "positions" else args.angle_noise
    data = positions if args.data == "positions" else kymo
    truth = problem.truth
    factors = np.array([float(f) for f in args.start.split(",")])

    def log(msg):
        print(msg, flush=True)

    if args.part == "fit":
        route = Route(problem, args.route, args.data, data, sigma)
        start = truth + np.log(factors)
        t0 = time.perf_counter()
        nuis = jnp.zeros(0)
        if args.route == "limit-cycle":
            nuis = route.start(jnp.asarray(start), None, shared=start_orbit(problem, start, log))
        log(f"start ready in {time.perf_counter() - t0:.0f} s")
        result = levenberg_marquardt(route, start, nuis, args.max_iterations, log)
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
        t0 = time.perf_counter()
        shared = problem.cycle_tangents(jnp.asarray(truth), problem.true_guess)
        log(f"the truth's orbit and tangents in {time.perf_counter() - t0:.0f} s")
        for seed in range(len(entries), args.seeds):
            positions, kymo, _ = problem.data(1000 + seed)
            d = positions if args.data == "positions" else kymo
            route = Route(problem, "limit-cycle", args.data, d, sigma)
            nuis = route.start(jnp.asarray(truth), None, shared=shared)
            first = route.evaluate(jnp.asarray(truth), nuis)
            result = levenberg_marquardt(
                route, truth, nuis, args.max_iterations, log, first, lam=1e-9
            )
            rows = table(result, truth)
            entries.append(
                dict(
                    seed=1000 + seed,
                    table=rows,
                    converged=result["converged"],
                    chi2_per_dof=result["chi2_per_dof"],
                    evaluations=result["evaluations"],
                    seconds=result["seconds"],
                    logp=result["logp"],
                    covariance=result["covariance"],
                    nuisance=result["nuisance"],
                )
            )
            path.write_text(json.dumps(entries, indent=1))
            log(f"seed {seed}: z {[round(r['z'], 2) for r in rows]}")
        inside = np.array([[r["inside"] for r in e["table"]] for e in entries])
        log(f"coverage of the 95 % intervals over {len(entries)} seeds: {inside.mean(axis=0)}")
    elif args.part == "jacobian":
        # the Jacobian's parameter columns against central differences of converged orbits
        # (h = 1e-3 in the log parameter, Newton from the first-order move), seed 1000's data
        # at the truth with its start nuisance held fixed
        positions, _, _ = problem.data(1000)
        shared = problem.cycle_tangents(jnp.asarray(truth), problem.true_guess)
        route = Route(problem, "limit-cycle", "positions", positions, args.noise)
        nuis = route.start(jnp.asarray(truth), None, shared=shared)
        _, jac, _ = route.evaluate(jnp.asarray(truth), nuis)
        h, rows = 1e-3, []
        for i, name in enumerate(NAMES):
            sides = []
            for sign in (1.0, -1.0):
                step = np.zeros(3)
                step[i] = sign * h
                route.orbit = shared
                orbit = route.advance(jnp.asarray(truth + step), step)
                r, _ = problem.residual_jacobian(
                    *orbit, nuis, route.fixed, route.data, route.sigma, kind="positions"
                )
                sides.append(np.asarray(r))
            fd = (sides[0] - sides[1]) / (2 * h)
            rel = float(np.linalg.norm(fd - jac[:, i]) / np.linalg.norm(jac[:, i]))
            rows.append(dict(parameter=name, norm=float(np.linalg.norm(jac[:, i])), relative=rel))
            log(f"{name}: |J column| {rows[-1]['norm']:.6g}, central differences {rel:.2e} off")
            (DIR / "jacobian_check.json").write_text(json.dumps(rows, indent=1))
    elif args.part == "profile":
        # the loss along the least determined direction of the Laplace covariance, the
        # nuisance re-fitted at each point: a Gaussian likelihood rises by k^2 / 2 at k sd
        seed = 1000 + args.seed
        positions, kymo, _ = problem.data(seed)
        shared = problem.cycle_tangents(jnp.asarray(truth), problem.true_guess)
        route = Route(problem, "limit-cycle", "positions", positions, args.noise)
        nuis = route.start(jnp.asarray(truth), None, shared=shared)
        first = route.evaluate(jnp.asarray(truth), nuis)
        result = levenberg_marquardt(route, truth, nuis, args.max_iterations, log, first, lam=1e-9)
        est, nu_est = np.asarray(result["logp"]), jnp.asarray(result["nuisance"])
        values, vectors = np.linalg.eigh(np.asarray(result["covariance"]))
        direction = vectors[:, -1] * np.sqrt(values[-1])
        log(f"least determined direction (1 sd): {direction}, sd {np.sqrt(values)}")
        accepted = route.orbit
        rows = []
        for k in (-2.0, -1.0, 1.0, 2.0):
            lp = est + k * direction
            route.orbit = accepted
            orbit = route.advance(jnp.asarray(lp), lp - est)
            if orbit is None:
                log(f"k = {k}: no orbit")
                continue
            nu = nu_est
            for _ in range(6):  # Gauss-Newton on the nuisance alone
                r, jac = problem.residual_jacobian(
                    *orbit, nu, route.fixed, route.data, route.sigma, kind="positions"
                )
                r, jac = np.asarray(r), np.asarray(jac)
                nu = nu - jnp.asarray(np.linalg.lstsq(jac[:, 3:], r, rcond=None)[0])
            r, _ = problem.residual_jacobian(
                *orbit, nu, route.fixed, route.data, route.sigma, kind="positions"
            )
            rise = 0.5 * float(np.sum(np.asarray(r) ** 2)) - result["loss"]
            rows.append(dict(k=k, rise=rise, gaussian=0.5 * k**2, logp=lp.tolist()))
            log(f"k = {k:+.0f} sd: loss rise {rise:.4g} (Gaussian {0.5 * k**2:g})")
            (DIR / f"profile_seed{seed}.json").write_text(
                json.dumps(dict(seed=seed, estimate=result["logp"], rows=rows), indent=1)
            )
    else:  # landscape: both losses along the line truth -> 1.5 x start
        path = DIR / "landscape.json"
        rows = json.loads(path.read_text()) if path.exists() else []
        done = {row["fraction"] for row in rows}
        lc = Route(problem, "limit-cycle", "positions", positions, args.noise)
        td = Route(problem, "time-domain", "positions", positions, args.noise)
        lc.orbit = problem.cycle_tangents(jnp.asarray(truth), problem.true_guess)
        last = truth
        for frac in (float(f) for f in args.fractions.split(",")):
            lp = truth + frac * np.log(factors)
            if frac in done:
                continue
            t0 = time.perf_counter()
            v_lc = lc.loss(jnp.asarray(lp), lp - last)
            s_lc = time.perf_counter() - t0
            if np.isfinite(v_lc):
                last = lp
            t0 = time.perf_counter()
            v_td = td.loss(jnp.asarray(lp))
            s_td = time.perf_counter() - t0
            rows.append(
                dict(
                    fraction=frac,
                    factors=np.exp(lp - truth).tolist(),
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
            path.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
