"""Non-Gibbsian fluctuations of active filaments: the Lyapunov covariance against the Gibbs one,
Brownian simulations against the Lyapunov covariance, and a noise-based estimate of A_c.

Part 1 (`--part lyapunov`, minutes): for tethered and free N = 32 filaments at the paper's
parameters, `jaxfil.stationary_covariance` of the straight stationary state for A_s from 0 to
0.99 A_c: the variance of each of the four softest in-plane bending modes of the passive
filament (eigenvectors of its energy Hessian, y block), divided by its Gibbs value
`jaxfil.gibbs_covariance`; the entropy production rate (`jaxfil.entropy_production_rate`); and
the threshold estimated from the divergence of the critical mode's variance (a straight line
through 1 / variance at the last points, extrapolated to zero), against `stability_threshold`.

Part 2 (`--part brownian`, about 15 minutes on one core): Euler-Maruyama runs
(`jaxfil.simulate_ensemble(..., temperature=kT)`, 16 independent runs per activity) of a free
N = 16 filament at the paper's parameters (its threshold is A_c = 339) at A_s / A_c = 0, 0.5,
0.8, kT = 1e-4, steps dt = 1 (the stiffest rate times dt is 0.6, inside Euler-Maruyama's
stability limit of 2; the slowest bending mode relaxes in ~1.3e4). Frames are moved rigidly
onto the stationary state (the rigid motions diffuse); the variances of the softest bending
modes and of the bond lengths are compared with the Lyapunov covariance of the continuous
process and with the exact stationary covariance of the linearised Euler-Maruyama map
(x -> (I + h J) x + sqrt(2 kT h) B xi, `scipy.linalg.solve_discrete_lyapunov`), which differs
from it by O(h) at the stiff bond modes. Standard errors from the spread of the 16
independent runs (blocking within runs, Flyvbjerg & Petersen 1989, is reported too). The
probability current in the plane of the two softest modes, measured (binned mean velocity
times density) and predicted (the Gaussian marginal of the linear current
`j(x) = (J + D C^-1) x p(x)`), is drawn at the largest activity. `--boundary`, `--n-beads`,
`--bending-rigidity` choose another filament; `--boundary tethered --n-beads 10
--bending-rigidity 1 --tag _tethered` is the pinned case in the README (A_c = 278).

    python experiments/nongibbs_fluctuations.py --part lyapunov
    python experiments/nongibbs_fluctuations.py --part brownian

Outputs in `experiments/output/`: `nongibbs_lyapunov.{json,txt,png}`,
`nongibbs_brownian.{json,txt,png}`, runs cached as `nongibbs_run_*.npz`.
"""

import argparse
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

import jaxfil
from jaxfil._fluctuations import _coordinates, _linear_dynamics

OUT = pathlib.Path(__file__).resolve().parent / "output"
FRACTIONS = (0.0, 0.5, 0.8)  # A_s / A_c of the Brownian runs
SLOWING_FROM = 0.8  # runs closer to A_c than this are lengthened
ESCAPE_SIGMAS = 8.0  # a run beyond this many linear standard deviations has escaped


def bending_modes(fil, r, count):
    """The `count` softest in-plane (y) bending modes of the passive filament's energy at `r`,
    unit vectors in the dynamical coordinates, rigid modes excluded; and their stiffnesses."""
    idx = _coordinates(fil)
    n3 = 3 * fil.n_beads
    hess = np.asarray(jax.hessian(lambda x: fil._energy_impl(x.reshape(-1, 3)))(r.reshape(n3)))
    hess = hess[np.ix_(idx, idx)]
    y = np.arange(1, len(idx), 3)  # y components of the dynamical coordinates
    w, v = np.linalg.eigh(hess[np.ix_(y, y)])
    keep = w > 1e-9 * w.max()
    w, v = w[keep], v[:, keep]
    modes = np.zeros((len(idx), count))
    modes[y] = v[:, :count]
    return modes, w[:count]


def lyapunov_part():
    rows = []
    for boundary in ("tethered", "free"):
        base = jaxfil.ActiveFilament(32, boundary=boundary, stresslet=0.0)
        th = jaxfil.stability_threshold(base, (0.0, 1500.0), n_scan=31)
        a_c = th.activity_number
        r0 = np.asarray(jaxfil.straight_stationary_state(base).positions)
        kt = 1e-3
        gibbs = np.asarray(jaxfil.gibbs_covariance(base, r0, kt))
        idx = _coordinates(base)
        g = gibbs[np.ix_(idx, idx)]
        modes, stiff = bending_modes(base, r0, 4)
        var_g = np.einsum("ik,ij,jk->k", modes, g, modes)
        # the critical mode: the threshold's eigenvector, in the dynamical coordinates
        crit = np.zeros(len(idx))
        m = np.real(np.asarray(th.mode))
        crit[np.arange(1, len(idx), 3)] = m[1:] if base.boundary != "free" else m
        crit /= np.linalg.norm(crit)
        fractions = (0.0, 0.2, 0.4, 0.6, 0.8, 0.9, 0.95, 0.98, 0.99)
        out = []
        for f in fractions:
            fil = jaxfil.with_parameters(base, stresslet=f * a_c * base.kappa / base.contour_length)
            r = jaxfil.straight_stationary_state(fil).positions
            c = np.asarray(jaxfil.stationary_covariance(fil, r, kt))[np.ix_(idx, idx)]
            var = np.einsum("ik,ij,jk->k", modes, c, modes)
            sdot = float(jaxfil.entropy_production_rate(fil, r, kt))
            out.append(
                {
                    "fraction": f,
                    "A_s": f * a_c,
                    "ratio_to_gibbs": (var / var_g).tolist(),
                    "critical_variance": float(crit @ c @ crit),
                    "entropy_production": sdot,
                }
            )
            print(boundary, f, np.round(var / var_g, 4), f"{sdot:.3e}", flush=True)
        # noise-based threshold: 1 / variance of the critical mode, straight line through the
        # points at 0.8 and 0.9 A_c, extrapolated to zero
        sel = [o for o in out if o["fraction"] in (0.8, 0.9)]
        xs = np.array([o["A_s"] for o in sel])
        ys = np.array([1.0 / o["critical_variance"] for o in sel])
        slope, icpt = np.polyfit(xs, ys, 1)
        rows.append(
            {
                "boundary": boundary,
                "A_c": a_c,
                "kind": th.kind,
                "A_c_from_variance_0.8_0.9": float(-icpt / slope),
                "mode_stiffness": stiff.tolist(),
                "gibbs_variance": var_g.tolist(),
                "points": out,
            }
        )
    OUT.mkdir(exist_ok=True)
    (OUT / "nongibbs_lyapunov.json").write_text(json.dumps(rows, indent=1))
    lines = [
        "Linearised Brownian N = 32 filaments, paper parameters, kT = 1e-3: variance of the "
        "four softest passive bending modes",
        "over its Gibbs value, entropy production rate (k_B / time), and A_c from the "
        "divergence of the critical mode's variance.",
        "",
    ]
    for row in rows:
        lines.append(
            f"{row['boundary']}: A_c = {row['A_c']:.4f} ({row['kind']}); from 1/variance at "
            f"0.8 and 0.9 A_c: {row['A_c_from_variance_0.8_0.9']:.4f}"
        )
        lines.append(
            f"  {'A_s/A_c':>8s} {'mode 1':>9s} {'mode 2':>9s} {'mode 3':>9s} "
            f"{'mode 4':>9s} {'crit var':>10s} {'dS/dt':>10s}"
        )
        for o in row["points"]:
            r_ = o["ratio_to_gibbs"]
            lines.append(
                f"  {o['fraction']:8.2f} {r_[0]:9.4f} {r_[1]:9.4f} {r_[2]:9.4f} {r_[3]:9.4f} "
                f"{o['critical_variance']:10.3e} {o['entropy_production']:10.3e}"
            )
        lines.append("")
    (OUT / "nongibbs_lyapunov.txt").write_text("\n".join(lines))
    print("\n".join(lines))
    plot_lyapunov(rows)


def plot_lyapunov(rows):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for row, ls in zip(rows, ("-", "--"), strict=True):
        f = np.array([o["fraction"] for o in row["points"]])
        ratio = np.array([o["ratio_to_gibbs"] for o in row["points"]])
        for k in range(ratio.shape[1]):
            axes[0].plot(f, ratio[:, k], ls, color=f"C{k}", label=f"{row['boundary']} mode {k + 1}")
        crit = np.array([o["critical_variance"] for o in row["points"]])
        axes[1].semilogy(1 - f, crit, ls + "o", ms=3, label=row["boundary"])
        sdot = np.array([o["entropy_production"] for o in row["points"]])
        axes[2].plot(f, sdot, ls + "o", ms=3, label=row["boundary"])
    axes[0].set_yscale("log")
    axes[0].set_xlabel("A_s / A_c")
    axes[0].set_ylabel("variance / Gibbs variance")
    axes[0].legend(fontsize=6)
    axes[1].set_xscale("log")
    axes[1].set_xlabel("1 - A_s / A_c")
    axes[1].set_ylabel("critical mode variance (a^2)")
    axes[1].legend(fontsize=7)
    axes[2].set_xlabel("A_s / A_c")
    axes[2].set_ylabel("entropy production (k_B / time)")
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / "nongibbs_lyapunov.png", dpi=120)


# ----------------------------------------------------------------------------------------------


def blocking_error(samples):
    """Standard error of the mean of a correlated series by blocking: the largest estimate
    over block levels that keep at least 32 blocks."""
    x = np.asarray(samples, float)
    best = x.std(ddof=1) / np.sqrt(len(x))
    while len(x) >= 64:
        x = 0.5 * (x[: len(x) // 2 * 2 : 2] + x[1 : len(x) // 2 * 2 : 2])
        best = max(best, x.std(ddof=1) / np.sqrt(len(x)))
    return float(best)


def transient_mean(step, c_inf, save_every, burn, n_frames):
    """Mean over frames j = burn..n_frames-1 of C_k = C - S^k C S^kT, k = (j + 1) save_every:
    the covariance of the linear map x -> S x + noise started at x = 0."""
    hop = np.linalg.matrix_power(step, save_every)
    power = np.linalg.matrix_power(step, (burn + 1) * save_every)
    acc = np.zeros_like(c_inf)
    for _ in range(burn, n_frames):
        acc += power @ c_inf @ power.T
        power = hop @ power
    return c_inf - acc / (n_frames - burn)


def var_matrix(modes, c):
    """The covariance of the mode amplitudes, `modes^T C modes`."""
    return modes.T @ c @ modes


def measured_current(amps, lag):
    """The mode amplitudes' covariance and the antisymmetric part of their correlation at one
    frame's lag, `<a(t+h) a^T(t) - a(t) a^T(t+h)> / 2h`, pooled over the runs `amps`."""
    frames = sum(len(a) for a in amps)
    pairs = sum(len(a) - 1 for a in amps)
    c = sum(a.T @ a for a in amps) / frames
    w = sum(a[1:].T @ a[:-1] - a[:-1].T @ a[1:] for a in amps) / (2 * lag * pairs)
    return c, w


def mode_entropy_production(c, w, d):
    """`tr(C^-1 W^T D^-1 W)`: the entropy production rate (units of k_B per time) of a
    stationary Gaussian Markov process with covariance `C`, diffusion `D` and irreversible
    flux `W = Q C` (the current is `j(x) = W C^-1 x p(x)`)."""
    return float(np.trace(np.linalg.solve(c, w.T) @ np.linalg.solve(d, w)))


def jackknife(estimate, runs):
    """The estimate from all `runs` and its jackknife standard error (leaving one run out)."""
    full = estimate(runs)
    loo = np.array([estimate(runs[:b] + runs[b + 1 :]) for b in range(len(runs))])
    return full, float(np.sqrt((len(runs) - 1) * np.mean((loo - loo.mean()) ** 2)))


def line_threshold(a1, v1, e1, a2, v2, e2):
    """The zero of the straight line through `1 / v` at the activities `a1`, `a2`, and its
    error propagated from the variances' independent errors `e1`, `e2`."""
    y1, y2 = 1.0 / v1, 1.0 / v2
    est = a1 + y1 * (a2 - a1) / (y1 - y2)
    d1 = -(a2 - a1) * y2 / (y1 - y2) ** 2
    d2 = (a2 - a1) * y1 / (y1 - y2) ** 2
    return float(est), float(np.hypot(d1 * e1 * y1**2, d2 * e2 * y2**2))


def two_point_threshold(lo, hi):
    """`line_threshold` through the critical mode's simulated variances of two result rows,
    with its error, and through their Lyapunov variances: `(estimate, error, Lyapunov's)`."""
    est, err = line_threshold(
        lo["A_s"], lo["mode_var_sim"][0], lo["mode_var_err"][0],
        hi["A_s"], hi["mode_var_sim"][0], hi["mode_var_err"][0],
    )  # fmt: skip
    exact, _ = line_threshold(
        lo["A_s"], lo["mode_var_lyapunov"][0], 0.0, hi["A_s"], hi["mode_var_lyapunov"][0], 0.0
    )
    return est, err, exact


def align(frames, ref, pinned):
    """Each frame moved rigidly onto the straight `ref` (along x): translated to its centroid
    (or pivot, bead 1, when `pinned`) and turned by the smallest rotation that takes its
    principal axis about that point onto x. To first order this removes the rigid modes by
    orthogonal projection, as the linear theory does; no spin about the axis is chosen (a
    Kabsch fit to a straight reference has none defined, and would pick one that turns the
    bend into a fixed plane)."""
    out = np.empty_like(frames)
    origin = ref[0] if pinned else ref.mean(axis=0)
    ex = np.array([1.0, 0.0, 0.0])
    for i, r in enumerate(frames):
        x = r - (r[0] if pinned else r.mean(axis=0))
        w, v = np.linalg.eigh(x.T @ x)
        u = v[:, -1] * np.sign(v[:, -1] @ (x[-1] - x[0]))
        axis_, c = np.cross(u, ex), float(u @ ex)
        k = np.array([[0, -axis_[2], axis_[1]], [axis_[2], 0, -axis_[0]], [-axis_[1], axis_[0], 0]])
        rot = np.eye(3) + k + k @ k / (1.0 + c)  # Rodrigues, u -> x (c > -1)
        out[i] = x @ rot.T + origin
    return out


def brownian_part(t_final, dt, kt, chunks, members, boundary, n, kbar, fractions, tag, current_at):
    base = jaxfil.ActiveFilament(n, boundary=boundary, stresslet=0.0, bending_rigidity=kbar)
    pinned = boundary != "free"
    th = jaxfil.stability_threshold(base, (0.0, 1500.0), n_scan=31)
    a_c = th.activity_number
    print(f"{boundary} N = {n}, kbar = {kbar}: A_c = {a_c:.4f} ({th.kind})", flush=True)
    if not np.isfinite(a_c):
        raise SystemExit("no threshold below A_s = 1500: choose another filament")
    n_zero = jaxfil.count_zero_modes(base, jaxfil.straight_stationary_state(base).positions)
    r_pass = np.asarray(jaxfil.straight_stationary_state(base).positions)
    modes, _ = bending_modes(base, r_pass, 3)
    idx = _coordinates(base)
    save_every = 20  # steps between saved frames
    lag = dt * save_every
    results = []
    for frac in fractions:
        fil = jaxfil.with_parameters(base, stresslet=frac * a_c * base.kappa / base.contour_length)
        rstar = np.asarray(jaxfil.straight_stationary_state(fil).positions)
        jac, mob, _, q, _ = (
            np.asarray(m) for m in _linear_dynamics(fil, jnp.asarray(rstar), n_zero)
        )
        c_cont = np.asarray(jaxfil.stationary_covariance(fil, rstar, kt))[np.ix_(idx, idx)]
        # the Euler-Maruyama map on the complement of the rotations
        step = np.eye(q.shape[1]) + dt * (q.T @ jac @ q)
        c_em_r = scipy.linalg.solve_discrete_lyapunov(step, 2 * kt * dt * (q.T @ mob @ q))
        c_em = q @ c_em_r @ q.T
        # critical slowing down: the critical mode relaxes in a time ~ 1 / (1 - A_s/A_c), so
        # runs above SLOWING_FROM A_c are lengthened in proportion (the same number of
        # relaxation times, and so about the same relative error, at every activity)
        stretch = max(1, int(round((1 - SLOWING_FROM) / (1 - frac))))
        t_run, n_chunks = stretch * t_final, stretch * chunks
        npz = OUT / (
            f"nongibbs_run_{boundary}_N{n}_k{kbar:g}_f{frac:g}_B{members}_T{t_run:g}"
            f"_dt{dt:g}_kT{kt:g}.npz"
        )
        if npz.exists():
            frames = np.load(npz)["positions"]
            wall = float(np.load(npz)["seconds"])
        else:
            r = jnp.broadcast_to(jnp.asarray(rstar), (members, n, 3))
            pieces = []
            t0 = time.perf_counter()
            per = t_final / chunks
            n_saves = int(round(per / (dt * save_every))) + 1
            for k in range(n_chunks):
                # a seed per (chunk, member, activity); the hundredths digit keeps 0.9 and
                # 0.95 apart while the tenths keep the seeds of the first runs
                f_id = int(frac * 10) + 10 * (int(round(frac * 100)) % 10)
                keys = [10_000 * k + 100 * b + f_id for b in range(members)]
                tr = jaxfil.simulate_ensemble(
                    fil, r, per, keys=keys, temperature=kt, dt=dt, n_saves=n_saves
                )
                pieces.append(np.asarray(tr.positions[:, 1:]))
                r = tr.positions[:, -1]
                print(
                    f"  f={frac}: chunk {k + 1}/{n_chunks} ({time.perf_counter() - t0:.0f} s)",
                    flush=True,
                )
            frames = np.concatenate(pieces, axis=1)  # (B, T, N, 3)
            wall = time.perf_counter() - t0
            np.savez_compressed(npz, positions=frames, seconds=wall)
        burn = frames.shape[1] // 20
        amps, xs, aligned_all = [], [], []
        # a run that leaves the straight state's basin (a mode beyond ESCAPE_SIGMAS of its
        # linear standard deviation, probability ~1e-15 a frame for the Gaussian) is not the
        # linear process: near A_c the instability is subcritical and noise carries the
        # filament over the barrier onto a large-amplitude state (the tethered one's rotation,
        # a free one's S shape). Such runs are counted, with their first-passage times, and
        # left out of the statistics
        # (the bond lengths too: a strongly bent active filament is stretched)
        t_hat = np.diff(rstar, axis=0)
        t_hat /= np.linalg.norm(t_hat, axis=1, keepdims=True)
        e = np.zeros((n - 1, 3 * n))
        for b in range(n - 1):
            e[b, 3 * b : 3 * b + 3] -= t_hat[b]
            e[b, 3 * b + 3 : 3 * b + 6] += t_hat[b]
        e = e[:, idx]
        sigma = np.sqrt(np.einsum("ik,ij,jk->k", modes, c_em, modes))
        sigma_bond = np.sqrt(np.einsum("bi,ij,bj->b", e, c_em, e))
        bond0 = np.linalg.norm(np.diff(rstar, axis=0), axis=1)
        escape_times = []
        for member in frames:
            aligned = align(member[burn:], rstar, pinned)
            x = (aligned - rstar).reshape(len(aligned), -1)[:, idx]
            stretch_ = np.linalg.norm(np.diff(aligned, axis=1), axis=2) - bond0
            out = np.flatnonzero(
                np.any(np.abs(x @ modes) > ESCAPE_SIGMAS * sigma, axis=1)
                | np.any(np.abs(stretch_) > ESCAPE_SIGMAS * sigma_bond, axis=1)
            )
            if out.size:
                escape_times.append(float((burn + out[0] + 1) * lag))
                continue
            xs.append(x)
            aligned_all.append(aligned)
        escaped = {"escaped": len(escape_times), "escape_times": sorted(escape_times)}
        if escape_times:
            print(f"  f={frac}: {len(escape_times)} of {members} runs escaped", flush=True)
        if len(xs) < 4:
            results.append({"fraction": frac, "A_s": frac * a_c, "members": members, **escaped})
            continue
        mean = np.mean([x.mean(axis=0) for x in xs], axis=0)
        amps = [(x - mean) @ modes for x in xs]  # per member (T, 3) mode amplitudes
        amp = np.concatenate(amps)
        var_sim = (amp**2).mean(axis=0)
        # standard error from the spread of the independent members' means (each member's
        # series is correlated over the slowest relaxation time); blocking within members
        # (at least 32 blocks each) is reported too, and is an underestimate when a member
        # spans few relaxation times
        member_means = np.array([(a**2).mean(axis=0) for a in amps])  # (B, modes)
        err_sim = member_means.std(axis=0, ddof=1) / np.sqrt(len(amps))
        err_block = np.array(
            [
                np.sqrt(np.sum([blocking_error(a[:, k] ** 2) ** 2 for a in amps])) / len(amps)
                for k in range(modes.shape[1])
            ]
        )
        aligned = np.concatenate(aligned_all)
        x = np.concatenate(xs)
        var_cont = np.einsum("ik,ij,jk->k", modes, c_cont, modes)
        var_em = np.einsum("ik,ij,jk->k", modes, c_em, modes)
        # every run starts at the stationary state, so the window holds the approach too:
        # the Euler-Maruyama map's covariance after k steps is C - S^k C S^kT; its mean over
        # the analysed frames (frame j is step (j + 1) save_every)
        c_win = q @ transient_mean(step, c_em_r, save_every, burn, frames.shape[1]) @ q.T
        var_win = np.einsum("ik,ij,jk->k", modes, c_win, modes)
        # bond lengths: their variance, pooled over the bonds
        bl = np.linalg.norm(np.diff(aligned, axis=1), axis=2)
        bond_var = float(np.mean(bl.var(axis=0)))
        # error of the bond-pooled variance: the spread of the members' values
        per_member = ((bl - bl.mean(axis=0)) ** 2).mean(axis=1).reshape(len(amps), -1)
        bond_err = float(per_member.mean(axis=1).std(ddof=1) / np.sqrt(len(amps)))
        bond_cont = float(np.mean(np.einsum("bi,ij,bj->b", e, c_cont, e)))
        bond_em = float(np.mean(np.einsum("bi,ij,bj->b", e, c_em, e)))
        # entropy production in the space of the softest modes, from the measured current:
        # the antisymmetric part of the lagged correlation, W = <a(t+h) a^T(t) - a(t) a^T(t+h)>
        # / 2h, is Q C projected (h -> 0), so tr(C^-1 W^T D^-1 W) with the projected diffusion
        # D = kT P M P^T is the entropy production of the modes' Gaussian Markov process (a
        # lower bound on the whole filament's), compared with the same quantity of the
        # Euler-Maruyama map over the same window and lag
        d_k = kt * modes.T @ mob @ modes
        hop = np.linalg.matrix_power(step, save_every)
        c_win_r = q.T @ c_win @ q
        w_pred = modes.T @ q @ (hop @ c_win_r - c_win_r @ hop.T) @ q.T @ modes / (2 * lag)
        ep_pred = mode_entropy_production(var_matrix(modes, c_win), w_pred, d_k)
        ep_sim, ep_err = jackknife(
            lambda sub, d=d_k: mode_entropy_production(*measured_current(sub, lag), d), amps
        )
        results.append(
            {
                "fraction": frac,
                "A_s": frac * a_c,
                "frames": int(len(x)),
                "members": members,
                **escaped,
                "seconds": wall,
                "mode_var_sim": var_sim.tolist(),
                "mode_var_err": err_sim.tolist(),
                "mode_var_err_blocking": err_block.tolist(),
                "mode_var_lyapunov": var_cont.tolist(),
                "mode_var_em": var_em.tolist(),
                "mode_var_em_window": var_win.tolist(),
                "bond_var_sim": bond_var,
                "bond_var_err": bond_err,
                "bond_var_lyapunov": bond_cont,
                "bond_var_em": bond_em,
                "entropy_production": float(jaxfil.entropy_production_rate(fil, rstar, kt)),
                "entropy_production_modes_sim": ep_sim,
                "entropy_production_modes_err": ep_err,
                "entropy_production_modes_em": ep_pred,
            }
        )
        print(json.dumps(results[-1]), flush=True)
        if abs(frac - current_at) < 1e-9:
            # the two softest modes of the same parity under the filament's reversal (a
            # current between modes of opposite parity vanishes by that symmetry)
            y = np.arange(1, len(idx), 3)
            parity = [np.sign(modes[y, k] @ modes[y, k][::-1]) for k in range(modes.shape[1])]
            pair = [k for k in range(modes.shape[1]) if parity[k] == parity[0]][:2]
            current_picture(
                fil,
                rstar,
                amp[:, pair],
                modes[:, pair],
                c_cont,
                jac,
                mob,
                kt,
                q,
                dt * save_every,
                [k + 1 for k in pair],
                frac,
                tag,
            )
    # noise-based threshold from the simulated critical-mode variances (mode 1): the line
    # through 1 / variance at the two activities closest to A_c (the variance is
    # ~ 1 / (A_c - A) only near A_c, so farther points bias the line)
    # (only activities where no run escaped: the runs that stay are a selection)
    linear = [r_ for r_ in results if r_["escaped"] == 0]
    active = sorted((r_ for r_ in linear if r_["fraction"] > 0), key=lambda r_: r_["A_s"])
    estimate = estimate_err = estimate_l = float("nan")
    if len(active) >= 2:
        estimate, estimate_err, estimate_l = two_point_threshold(active[-2], active[-1])
    # the same from the runs that stayed, where some escaped (conditioned on staying)
    kept = sorted((r_ for r_ in results if r_["fraction"] > 0 and "mode_var_sim" in r_),
                  key=lambda r_: r_["A_s"])  # fmt: skip
    conditioned = conditioned_err = conditioned_l = float("nan")
    if len(kept) >= 2 and kept[-2:] != active[-2:]:
        conditioned, conditioned_err, conditioned_l = two_point_threshold(kept[-2], kept[-1])
    summary = {
        "boundary": boundary,
        "n_beads": n,
        "bending_rigidity": kbar,
        "kT": kt,
        "dt": dt,
        "t_final": t_final,
        "A_c": a_c,
        "A_c_from_simulated_variance": estimate,
        "A_c_from_simulated_variance_err": estimate_err,
        "A_c_from_runs_that_stayed": conditioned,
        "A_c_from_runs_that_stayed_err": conditioned_err,
        "A_c_from_lyapunov_variance_same_points": estimate_l,
        "runs": results,
    }
    (OUT / f"nongibbs_brownian{tag}.json").write_text(json.dumps(summary, indent=1))
    lines = [
        f"{boundary} N = {n}, kbar = {kbar}, kT = {kt:g}, Euler-Maruyama dt = {dt:g}, "
        f"t = {t_final:g} for each of {members} runs per activity; A_c = {a_c:.3f}.",
        "Mode variances (softest passive bending modes, a^2): simulated +- standard error "
        "(spread of the runs), Lyapunov (continuous),",
        "the Euler-Maruyama map's stationary covariance, and its mean over the analysed window "
        "of runs started at the stationary state.",
        "",
    ]
    for r_ in results:
        if r_["escaped"]:
            times_ = ", ".join(f"{t_:.3g}" for t_ in r_["escape_times"])
            lines.append(
                f"A_s/A_c = {r_['fraction']:g}: {r_['escaped']} of {r_['members']} runs left "
                f"the straight state (first passage beyond {ESCAPE_SIGMAS:g} sigma at t = "
                f"{times_}); {'the others are' if 'mode_var_sim' in r_ else 'too few left:'} "
                f"{'analysed below' if 'mode_var_sim' in r_ else 'no statistics'}"
            )
        if "mode_var_sim" not in r_:
            continue
        lines.append(
            f"A_s/A_c = {r_['fraction']:g} (A_s = {r_['A_s']:.2f}), "
            f"{r_['frames']} frames, dS/dt = {r_['entropy_production']:.3e} k_B per unit time"
        )
        lines.append(
            f"  entropy production of the {len(r_['mode_var_sim'])} softest modes from the "
            f"measured current: {r_['entropy_production_modes_sim']:.3e} +- "
            f"{r_['entropy_production_modes_err']:.1e}   EM map "
            f"{r_['entropy_production_modes_em']:.3e}"
        )
        for k in range(len(r_["mode_var_sim"])):
            s, e_, c, m, w = (
                r_["mode_var_sim"][k],
                r_["mode_var_err"][k],
                r_["mode_var_lyapunov"][k],
                r_["mode_var_em"][k],
                r_["mode_var_em_window"][k],
            )
            lines.append(
                f"  mode {k + 1}: {s:.4e} +- {e_:.1e}   Lyapunov {c:.4e}   EM {m:.4e}"
                f"   EM window {w:.4e}   (sim - EM window) / err = {(s - w) / e_:+.2f}"
            )
        lines.append(
            f"  bond length variance: {r_['bond_var_sim']:.4e} +- {r_['bond_var_err']:.1e}   "
            f"Lyapunov {r_['bond_var_lyapunov']:.4e}   EM {r_['bond_var_em']:.4e}"
        )
    lines.append("")
    lines.append(
        f"A_c from a line through 1 / (mode 1 variance) at A_s/A_c = "
        f"{[r_['fraction'] for r_ in active[-2:]]}: simulated "
        f"{estimate:.2f} +- {estimate_err:.2f}, Lyapunov at the same points "
        f"{summary['A_c_from_lyapunov_variance_same_points']:.2f}, deterministic {a_c:.2f}"
    )
    if np.isfinite(conditioned):
        lines.append(
            f"the same through {[r_['fraction'] for r_ in kept[-2:]]}, from the runs that did "
            f"not escape: {conditioned:.2f} +- {conditioned_err:.2f}, Lyapunov at the same "
            f"points {conditioned_l:.2f}"
        )
    (OUT / f"nongibbs_brownian{tag}.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def sag(r):
    """Contour length minus end-to-end distance of one frame `(N, 3)` (bead radii)."""
    return float(np.linalg.norm(np.diff(r, axis=0), axis=1).sum() - np.linalg.norm(r[-1] - r[0]))


def hysteresis_part(t_final, dt, kt, members, boundary, n, kbar, frac, fractions, tag):
    """The state the escaped runs reached, followed without noise as the activity is lowered:
    from the last frame of an escaped run at `frac` A_c, deterministic runs of 4e5 at each of
    `fractions` (descending), each started from the previous one's end, classified on their
    second half. A state other than straight below A_c is the subcritical branch."""
    base = jaxfil.ActiveFilament(n, boundary=boundary, stresslet=0.0, bending_rigidity=kbar)
    a_c = jaxfil.stability_threshold(base, (0.0, 1500.0), n_scan=31).activity_number
    stretch = max(1, int(round((1 - SLOWING_FROM) / (1 - frac))))
    npz = OUT / (
        f"nongibbs_run_{boundary}_N{n}_k{kbar:g}_f{frac:g}_B{members}_T{stretch * t_final:g}"
        f"_dt{dt:g}_kT{kt:g}.npz"
    )
    frames = np.load(npz)["positions"]
    # the escaped run whose end is farthest from straight
    x = jnp.asarray(frames[int(np.argmax([sag(m[-1]) for m in frames]))][-1])
    rows = []
    for f in sorted(fractions, reverse=True):
        fil = jaxfil.with_parameters(base, stresslet=f * a_c * base.kappa / base.contour_length)
        run = jaxfil.simulate(fil, x, 4e5, n_saves=201, rtol=1e-8, atol=1e-10)
        c = jaxfil.classify_run(fil, run.t[100:], run.positions[100:])
        sag_end = sag(np.asarray(run.positions[-1]))
        rows.append(
            {"fraction": f, "A_s": f * a_c, "state": c.state, "sag": float(sag_end),
             "angular_speed": float(c.angular_speed)}
        )  # fmt: skip
        print(json.dumps(rows[-1]), flush=True)
        x = run.positions[-1]
    (OUT / f"nongibbs_hysteresis{tag}.json").write_text(json.dumps(rows, indent=1))
    lines = [
        f"{boundary} N = {n}, kbar = {kbar}, A_c = {a_c:.3f}: from an escaped run at {frac:g} A_c, "
        "noiseless runs of 4e5 at descending activity (each from the last one's end)",
        "sag = contour length - end-to-end distance (a)",
    ] + [
        f"  A_s/A_c = {r_['fraction']:g}: {r_['state']}, sag {r_['sag']:.3f}, "
        f"|Omega| {r_['angular_speed']:.3e}"
        for r_ in rows
    ]
    (OUT / f"nongibbs_hysteresis{tag}.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def current_picture(fil, rstar, amp, plane, c, jac, mob, kt, q, lag, labels, frac, tag=""):
    """Probability current in the plane of two modes: measured and predicted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # prediction: j(y) = K y p(y), K = W^T Q C W S^-1 in the reduced coordinates
    a_r, d_r, c_r = q.T @ jac @ q, kt * (q.T @ mob @ q), q.T @ c @ q
    qop = a_r + d_r @ np.linalg.inv(c_r)
    w = q.T @ plane
    s = w.T @ c_r @ w
    k = w.T @ qop @ c_r @ w @ np.linalg.inv(s)
    y = amp[:, :2]
    vel = (y[2:] - y[:-2]) / (2 * lag)
    ymid = y[1:-1]
    edges = [np.linspace(-3 * np.sqrt(s[i, i]), 3 * np.sqrt(s[i, i]), 13) for i in range(2)]
    ix = np.digitize(ymid[:, 0], edges[0]) - 1
    iy = np.digitize(ymid[:, 1], edges[1]) - 1
    nb = len(edges[0]) - 1
    ok = (ix >= 0) & (ix < nb) & (iy >= 0) & (iy < nb)
    jm = np.zeros((nb, nb, 2))
    count = np.zeros((nb, nb))
    np.add.at(jm, (ix[ok], iy[ok]), vel[ok])
    np.add.at(count, (ix[ok], iy[ok]), 1)
    area = np.diff(edges[0])[0] * np.diff(edges[1])[0]
    jm = jm / (len(ymid) * area)  # mean velocity x density = sum of velocities / (T area)
    cx = 0.5 * (edges[0][1:] + edges[0][:-1])
    cy = 0.5 * (edges[1][1:] + edges[1][:-1])
    gx, gy = np.meshgrid(cx, cy, indexing="ij")
    pts = np.stack([gx, gy], axis=-1)
    dens = np.exp(-0.5 * np.einsum("...i,ij,...j->...", pts, np.linalg.inv(s), pts))
    dens /= 2 * np.pi * np.sqrt(np.linalg.det(s))
    jp = np.einsum("ij,...j->...i", k, pts) * dens[..., None]
    fig, ax = plt.subplots(1, 2, figsize=(9, 4.2), sharex=True, sharey=True)
    ax[0].contour(gx, gy, dens, 6, colors="0.7", linewidths=0.6)
    ax[1].contour(gx, gy, dens, 6, colors="0.7", linewidths=0.6)
    scale = np.abs(jp).max() * 12
    ax[0].quiver(gx, gy, jm[..., 0], jm[..., 1], scale=scale, color="C3")
    ax[0].set_title("Brownian simulation (binned)")
    ax[1].quiver(gx, gy, jp[..., 0], jp[..., 1], scale=scale, color="C0")
    ax[1].set_title("linear theory (Lyapunov)")
    for a in ax:
        a.set_xlabel(f"mode {labels[0]} amplitude (a)")
    ax[0].set_ylabel(f"mode {labels[1]} amplitude (a)")
    fig.suptitle(
        f"probability current in the plane of two bending modes, {fil.boundary} "
        f"N = {fil.n_beads} at {frac:g} A_c",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(OUT / f"nongibbs_current{tag}.png", dpi=120)
    p2, j2 = pts.reshape(-1, 2), jm.reshape(-1, 2)
    circulation = float(np.mean(np.sign(p2[:, 0] * j2[:, 1] - p2[:, 1] * j2[:, 0])))
    print(
        f"measured current circulation sign (mean of sign(y x j)): {circulation:+.2f}; "
        f"predicted K antisymmetric part {0.5 * (k[0, 1] - k[1, 0]):+.3e}",
        flush=True,
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--part", choices=("lyapunov", "brownian", "hysteresis"), required=True)
    parser.add_argument(
        "--escaped-at", type=float, default=0.95, help="hysteresis: A_s / A_c of the escaped runs"
    )
    parser.add_argument("--t-final", type=float, default=2e5, help="per member")
    parser.add_argument("--dt", type=float, default=1.0)
    parser.add_argument("--kT", type=float, default=1e-4)
    parser.add_argument("--boundary", default="free", choices=("free", "tethered", "clamped"))
    parser.add_argument("--n-beads", type=int, default=16)
    parser.add_argument("--bending-rigidity", type=float, default=0.4)
    parser.add_argument(
        "--fractions", type=float, nargs="+", default=FRACTIONS, help="A_s / A_c of the runs"
    )
    parser.add_argument("--tag", default="", help="suffix of the output files")
    parser.add_argument(
        "--current-at", type=float, default=0.8, help="A_s / A_c of the current picture"
    )
    parser.add_argument("--chunks", type=int, default=10)
    parser.add_argument("--members", type=int, default=16, help="independent runs per activity")
    args = parser.parse_args()
    OUT.mkdir(exist_ok=True)
    if args.part == "lyapunov":
        lyapunov_part()
    elif args.part == "hysteresis":
        hysteresis_part(
            args.t_final,
            args.dt,
            args.kT,
            args.members,
            args.boundary,
            args.n_beads,
            args.bending_rigidity,
            args.escaped_at,
            tuple(args.fractions),
            args.tag,
        )
    else:
        brownian_part(
            args.t_final,
            args.dt,
            args.kT,
            args.chunks,
            args.members,
            args.boundary,
            args.n_beads,
            args.bending_rigidity,
            tuple(args.fractions),
            args.tag,
            args.current_at,
        )


if __name__ == "__main__":
    main()
