"""The derivative of a tilted cilium's pumped flux with respect to its activity profile,
through the state it settles into: which beads' activity drives the pumping, once the shape's
own response is counted.

    python experiments/cilium_flux_gradient.py [--n-beads 16] [--activity 250] [--tilt 20]
    python experiments/cilium_flux_gradient.py --n-beads 32 --activity 100 --tilt 45 \
        --from-run experiments/output/cilium_beat_tilt45.npz

A clamped filament standing on the no-slip wall, its clamp tilted from the wall normal by
`--tilt` degrees in the x-z plane (first bead at height 3a, paper parameters), above the
upright cilium's threshold (A_c = 231.6 at N = 16, `experiments/cilium_threshold.py`). A
tilted cilium is asymmetric and pumps a net flux along the wall (an upright one's beat pumps
none on average, by its mirror symmetry). First `jaxfil.simulate` from the tilted straight
shape kicked in its plane (kept under `experiments/output/`, so a rerun skips it), classified
by `classify_run` over the second half; then one of two routes, each step a check:

**A stationary cilium** (what N = 16 does at tilts 10-20 degrees and A_s = 250-350: it bends
over towards the wall, its lowest beads at z = 2.3-2.4a, and stays there, pumping steadily):

1. the state refined by `jaxfil.stationary_state` (Newton), close to the run's last frame,
   stable in its tilt plane (the spectrum of the exact Jacobian's block of the unpinned
   beads' x and z; the kick is in that plane, which the dynamics keeps). Out of the plane it
   is not: at N = 16, A_s = 250, tilt 20 degrees the leading growth rate of the y block is
   +1.14e-3, and a start kicked out of the plane (0.05a) falls over sideways and turns about
   its base along the wall instead (|Omega| = 6.3e-4, its tip 2.1a above the wall, the mean
   flux 0.002 against a swing of +-1.2): the planar state is the steady pumping state of a
   cilium whose beat is held in its plane (as real cilia's internal structure holds theirs);
2. its flux `ActiveFilament.volume_flux`, against the run's last frame;
3. its gradient with respect to the per-bead stresslet profile s0(n) (N entries), by
   `jax.grad` through `stationary_state` (the implicit function theorem of optimistix's root
   find: one adjoint linear solve), checked along two directions (uniform, random) against
   central differences of converged states;
4. the direct part at the frozen shape (`jax.jacfwd` of the flux in s0 at fixed positions),
   against the whole derivative: their difference is the shape's own response.

**A beat** (`--tilt 30 --activity 280`, say: there N = 16 oscillates with its tip on the
wall; that state is quasi-periodic, and `limit_cycle` stops early, saying that no periodic
orbit lies near the guess):

1. its limit cycle by `jaxfil.limit_cycle` from the run's last frame (kept as
   `..._orbit.npz`: a rerun starts Newton from it); an independent solve over one period
   closes the orbit;
2. the mean flux over the orbit's phase grid (`--n-phases`) against the trapezoidal time
   average over the whole periods of the run, and against a grid four times finer;
3. its gradient in s0(n) by `jax.grad` through `limit_cycle` (the implicit function theorem),
   checked against Richardson-extrapolated central differences of converged orbits (steps h
   and 2h);
4. the orbit mean of the direct sensitivity at frozen shapes, against the whole derivative.

Writes `experiments/output/cilium_flux_gradient.json` and `cilium_flux_gradient.png` (names
suffixed `_N{n}_A{A_s}_tilt{tilt}` for another cilium); exits with status 1 if a check fails.
"""

import argparse
import math
import pathlib
import time
import types

import jax
import jax.numpy as jnp
import numpy as np
from _checks import CheckReport

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"
HEIGHT = 3.0


def start_shape(n, b0, tilt, kick, seed=0):
    """Straight along the tilted clamp direction from (0, 0, HEIGHT), kicked in the x-z plane."""
    d = np.array([math.sin(tilt), 0.0, math.cos(tilt)])
    normal = np.array([math.cos(tilt), 0.0, -math.sin(tilt)])
    rng = np.random.default_rng(seed)
    r = np.array([0.0, 0.0, HEIGHT]) + b0 * np.arange(n)[:, None] * d
    r[2:] += kick * rng.normal(size=(n - 2, 1)) * normal
    return jnp.asarray(r), d


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n-beads", type=int, default=16)
    p.add_argument("--activity", type=float, default=250.0, help="activity number A_s")
    p.add_argument("--tilt", type=float, default=20.0, help="clamp tilt from the normal (deg)")
    p.add_argument("--t-settle", type=float, default=3e6)
    p.add_argument("--step", type=float, default=1e-3, help="relative central-difference step")
    p.add_argument(
        "--n-phases", type=int, default=256, help="a beat's phase grid (the orbit means)"
    )
    p.add_argument(
        "--fd-tol",
        type=float,
        default=1e-8,
        help="a beat's Newton tolerance for the central differences' orbits (their mean flux is "
        "as accurate as the orbit: at 1e-7 and a step of 1e-3, about 6e-4 of noise in the "
        "derivative)",
    )
    p.add_argument(
        "--from-run",
        type=pathlib.Path,
        default=None,
        help="an .npz of a settled run of the same cilium (arrays t and positions, e.g. "
        "experiments/output/cilium_beat_tilt45.npz from cilium_beat.py) instead of the settle",
    )
    args = p.parse_args()
    n = args.n_beads
    checks = CheckReport(
        OUT / f"{output_stem(args)}.json",
        args={k: str(v) if isinstance(v, pathlib.Path) else v for k, v in vars(args).items()},
    )
    report, check = checks.report, checks.check

    r0, d = start_shape(n, 4.0, math.radians(args.tilt), kick=0.05)
    fil = jaxfil.ActiveFilament.from_activity_number(
        args.activity, n_beads=n, boundary="clamped", fluid="wall", clamp_direction=tuple(d)
    )
    s0 = float(fil.stresslet)
    profile0 = jnp.full((n,), s0)
    fil_p = jaxfil.with_parameters(fil, stresslet=profile0)

    # 1. the beat
    t0 = time.perf_counter()
    cache = OUT / f"cilium_flux_settle_N{n}_A{args.activity:g}_tilt{args.tilt:g}.npz"
    if args.from_run is not None:
        saved = np.load(args.from_run)
        if saved["positions"].shape[1:] != (n, 3):
            raise ValueError(
                f"--from-run {args.from_run}: positions of shape {saved['positions'].shape}, "
                f"not (frames, {n}, 3) for --n-beads {n}"
            )
        run = types.SimpleNamespace(
            t=jnp.asarray(saved["t"]), positions=jnp.asarray(saved["positions"])
        )
    elif cache.exists() and float(np.load(cache)["t"][-1]) == args.t_settle:
        saved = np.load(cache)
        run = types.SimpleNamespace(t=jnp.asarray(saved["t"]), positions=jnp.asarray(saved["r"]))
    else:
        run = jaxfil.simulate(
            fil_p, r0, args.t_settle, n_saves=801, rtol=1e-7, atol=1e-9, max_steps=400_000
        )
        OUT.mkdir(exist_ok=True)
        np.savez(cache, t=np.asarray(run.t), r=np.asarray(run.positions))
    half = run.t.shape[0] // 2
    state = jaxfil.classify_run(fil_p, run.t[half:], run.positions[half:])
    report["beat"] = dict(summary=state.summary(), seconds=time.perf_counter() - t0)
    if state.state == "stationary":
        print(
            f"N = {n}, A_s = {args.activity:g}, tilt {args.tilt:g} deg: {state.summary()}: "
            "the steady route",
            flush=True,
        )
        return steady(fil, fil_p, profile0, s0, run, checks, args)
    check(
        "a tilted beat at the wall",
        state.state == "oscillating",
        f"N = {n}, A_s = {args.activity:g}, tilt {args.tilt:g} deg: {state.summary()} "
        f"({time.perf_counter() - t0:.0f} s)",
    )
    if state.state != "oscillating":
        return checks.finish()

    # 2. its limit cycle (kept under experiments/output/: a rerun starts from it)
    kw = dict(rtol=1e-9, atol=1e-11, tol=1e-7, n_phases=args.n_phases)
    t0 = time.perf_counter()
    orbit_file = OUT / f"{output_stem(args)}_orbit.npz"
    if orbit_file.exists():
        saved = np.load(orbit_file)
        guess, t_guess, window = jnp.asarray(saved["positions"]), float(saved["period"]), None
    else:
        guess, t_guess, window = run.positions[-1], float(state.period), (0.8, 1.2)
    cyc = jaxfil.limit_cycle(
        fil_p, guess, t_guess, verbose=True, throw=False, period_window=window, **kw
    )
    if int(cyc.status) != 0:  # e.g. a quasi-periodic state: Newton stops early and says so
        check(
            "limit cycle of the tilted beat",
            False,
            f"status {int(cyc.status)} after {int(cyc.iterations)} Newton passes, residual "
            f"{float(cyc.residual):.2e} ({time.perf_counter() - t0:.0f} s)",
        )
        return checks.finish()
    period = float(cyc.period)
    np.savez(orbit_file, positions=np.asarray(cyc.positions), period=period)
    back = jaxfil.simulate(fil_p, cyc.positions, period, n_saves=2, rtol=1e-10, atol=1e-12)
    closure = float(jnp.max(jnp.abs(back.positions[-1] - cyc.positions)))
    mu = np.abs(np.asarray(cyc.multipliers))
    # the unstable multipliers' Floquet vectors: their share out of the tilt plane (y), where a
    # run kicked in the plane never goes (the dynamics keeps a planar state planar)
    vectors = np.asarray(cyc.floquet_vectors).reshape(len(mu), n, 3)
    unstable = np.flatnonzero(mu > 1 + 1e-3)
    out_of_plane = [
        float(np.linalg.norm(vectors[k][:, 1]) / np.linalg.norm(vectors[k])) for k in unstable
    ]
    report["limit_cycle"] = dict(
        period=period, closure=closure, iterations=int(cyc.iterations),
        multipliers=mu[:8].tolist(), unstable_out_of_plane_share=out_of_plane,
        seconds=time.perf_counter() - t0,
    )  # fmt: skip
    print(
        f"{len(unstable)} multipliers outside the unit circle, their vectors' share out of the "
        f"tilt plane: {np.round(out_of_plane, 6)}",
        flush=True,
    )
    check(
        "limit cycle of the tilted beat",
        int(cyc.status) == 0 and closure < 1e-4,
        f"T = {period:.8g} (classify_run {float(state.period):.6g}), closure {closure:.1e}, "
        f"|multipliers| {np.round(mu[:5], 4)} ({time.perf_counter() - t0:.0f} s)",
    )

    # 3. the mean flux: orbit phases against the run's whole periods, and against a grid four
    # times finer (the states between the phases from the orbit's dense output): the
    # harmonics that alias into the grid's mean
    flux = jax.jit(jax.vmap(fil_p.volume_flux))
    q_orbit = float(jnp.mean(flux(cyc.orbit)))
    fine = jnp.arange(4 * args.n_phases) * (period / (4 * args.n_phases))
    q_fine = float(jnp.mean(flux(jax.jit(jax.vmap(cyc.at))(fine))))
    report["mean_flux_fine_grid"] = dict(phases=4 * args.n_phases, mean=q_fine)
    print(
        f"mean flux on {args.n_phases} phases {q_orbit:.10g}, on {4 * args.n_phases} "
        f"{q_fine:.10g} (relative {abs(q_fine / q_orbit - 1):.1e})",
        flush=True,
    )
    t, qs = np.asarray(run.t), np.asarray(flux(run.positions))
    n_per = int((t[-1] - t[half]) // period)
    sel = t >= t[-1] - n_per * period
    q_run = float(np.trapezoid(qs[sel], t[sel]) / (t[sel][-1] - t[sel][0]))
    amp = 0.5 * float(qs[sel].max() - qs[sel].min())
    report["mean_flux"] = dict(orbit=q_orbit, run=q_run, periods=n_per, swing=amp)
    check(
        "mean flux: orbit against the run",
        q_orbit != 0.0 and abs(q_run - q_orbit) < 0.02 * abs(q_orbit) + 1e-3 * amp,
        f"orbit mean {q_orbit:.6g}, run average over {n_per} periods {q_run:.6g} "
        f"(instantaneous swing +-{amp:.3g})",
    )

    # 4. its gradient in the stresslet profile, through the limit cycle
    def mean_flux(profile, tol=kw["tol"]):
        f = jaxfil.with_parameters(fil, stresslet=profile)
        c = jaxfil.limit_cycle(f, cyc.positions, period, period_window=None, **dict(kw, tol=tol))
        return jnp.mean(jax.vmap(f.volume_flux)(c.orbit))

    t0 = time.perf_counter()
    grad = np.asarray(jax.grad(mean_flux)(profile0))
    check_gradient(
        checks,
        "mean flux",
        lambda p: mean_flux(p, args.fd_tol),
        grad,
        profile0,
        args.step * s0,
        1e-4,
        t0,
        richardson=True,
    )

    # 5. the frozen-shape part: the direct sensitivity at fixed shapes, averaged over the orbit
    sensitivity = jax.jit(jax.vmap(jax.jacfwd(lambda p, r: flux_at(fil, p, r)), in_axes=(None, 0)))
    frozen = np.asarray(jnp.mean(sensitivity(profile0, cyc.orbit), 0))
    report["frozen_shape"] = frozen.tolist()
    print(
        "dQ/ds0_n through the beat:", np.round(grad, 3), "\n  at frozen shapes:",
        np.round(frozen, 3),
    )  # fmt: skip
    figure(grad, frozen, q_orbit, s0, args)
    return checks.finish()


def steady(fil, fil_p, profile0, s0, run, checks, args):
    """The steady route: the run settled into a stationary bent cilium, which pumps a steady
    flux. Its derivative in the activity profile through `jaxfil.stationary_state` (Newton;
    the implicit function theorem through optimistix's root find, one adjoint linear solve
    whatever the profile's length), checked against central differences of converged states,
    and against the direct part at the frozen shape."""
    report, check = checks.report, checks.check
    t0 = time.perf_counter()
    st = jaxfil.stationary_state(fil_p, run.positions[-1])
    x_s = st.positions
    drift = float(jnp.max(jnp.abs(x_s - run.positions[-1])))
    # the pinned bead's rows vanish: the spectrum of the other beads' block, split into the
    # motions in the tilt plane (x, z) and out of it (y), which decouple at a planar state
    jac = np.asarray(jaxfil.jacobian(fil_p, x_s))[3:, 3:]
    comp = np.arange(jac.shape[0]) % 3
    planar = float(jnp.max(jnp.abs(x_s[:, 1]))) < 1e-12 * float(jnp.max(jnp.abs(x_s)))

    def leading(sel):
        return float(np.max(np.linalg.eigvals(jac[np.ix_(sel, sel)]).real))

    growth = leading(np.arange(jac.shape[0]))
    in_plane = leading(np.flatnonzero(comp != 1)) if planar else growth
    out_of_plane = leading(np.flatnonzero(comp == 1)) if planar else None
    report["stationary"] = dict(
        residual=float(st.residual), newton_steps=int(st.num_steps), drift_from_run=drift,
        growth_rate=growth, growth_rate_in_plane=in_plane,
        growth_rate_out_of_plane=out_of_plane, min_height=float(jnp.min(x_s[:, 2])),
        seconds=time.perf_counter() - t0,
    )  # fmt: skip
    check(
        "the stationary cilium, refined" + (", stable in its tilt plane" if planar else ""),
        float(st.residual) < 1e-10 and drift < 1e-4 and in_plane < 0,
        f"max |velocity| {float(st.residual):.1e} after {int(st.num_steps)} Newton steps, "
        f"{drift:.1e} from the run's last frame, leading growth rate {in_plane:.3e}"
        + (" in the plane" if planar else "")
        + f", lowest bead at z = {float(jnp.min(x_s[:, 2])):.3f} "
        f"({time.perf_counter() - t0:.0f} s)",
    )
    if planar:
        print(
            f"out of its plane the state is {'un' if out_of_plane > 0 else ''}stable: leading "
            f"growth rate {out_of_plane:.3e} (a start kicked out of the plane leaves it)",
            flush=True,
        )
    q_run = float(fil_p.volume_flux(run.positions[-1]))

    def steady_flux(profile):
        f = jaxfil.with_parameters(fil, stresslet=profile)
        return f.volume_flux(jaxfil.stationary_state(f, x_s).positions)

    q0 = float(steady_flux(profile0))
    report["mean_flux"] = dict(steady=q0, run_last_frame=q_run)
    check(
        "steady flux: refined state against the run's last frame",
        q0 != 0.0 and abs(q0 - q_run) < 1e-4 * abs(q0),
        f"Q = {q0:.8g} a^3 per unit time (the run's last frame: {q_run:.8g})",
    )
    t0 = time.perf_counter()
    grad = np.asarray(jax.jit(jax.grad(steady_flux))(profile0))
    check_gradient(
        checks, "steady flux", jax.jit(steady_flux), grad, profile0, args.step * s0, 1e-5, t0
    )
    frozen = np.asarray(jax.jit(jax.jacfwd(lambda p, r: flux_at(fil, p, r)))(profile0, x_s))
    report["frozen_shape"] = frozen.tolist()
    print(
        "dQ/ds0_n through the steady shape:", np.round(grad, 3), "\n  at the frozen shape:",
        np.round(frozen, 3),
    )  # fmt: skip
    figure(grad, frozen, q0, s0, args, "the steady shape (stationary state, IFT)")
    return checks.finish()


def output_stem(args):
    """`cilium_flux_gradient` at the default cilium, else with its size, activity and tilt."""
    if (args.n_beads, args.activity, args.tilt) == (16, 250.0, 20.0):
        return "cilium_flux_gradient"
    return f"cilium_flux_gradient_N{args.n_beads}_A{args.activity:g}_tilt{args.tilt:g}"


def flux_at(fil, profile, r):
    """The flux at fixed positions `r` with the stresslet profile `profile`."""
    return jaxfil.with_parameters(fil, stresslet=profile).volume_flux(r)


def check_gradient(checks, label, fn, grad, profile0, h, tol, t0, richardson=False):
    """`grad` (computed since `t0`) of `fn` at `profile0` against central differences with
    step `h` along the uniform direction and a random one, each a check at relative `tol`.
    With `richardson`, also at step `2 h`, and the check is on the extrapolation
    `(4 D(h) - D(2h)) / 3`, whose truncation error is O(h^4) instead of O(h^2) (the orbits of
    a beat are converged only to the solve's tolerance, so h cannot be made very small)."""
    t_grad = time.perf_counter() - t0
    rng = np.random.default_rng(3)
    checks.report["gradient"] = dict(profile=grad.tolist(), seconds=t_grad, directions={})

    def central(v, step):
        return (float(fn(profile0 + step * jnp.asarray(v))) - float(fn(profile0 - step * v))) / (
            2 * step
        )

    for name, v in {"uniform": np.ones(len(grad)), "random": rng.normal(size=len(grad))}.items():
        v = v / np.linalg.norm(v)
        t1 = time.perf_counter()
        d_h = central(v, h)
        entry = dict(central=d_h)
        ref, how = d_h, f"central differences {d_h:.8g} (h = {h:.2g})"
        if richardson:
            d_2h = central(v, 2 * h)
            ref = (4 * d_h - d_2h) / 3
            entry.update(central_2h=d_2h, richardson=ref)
            how = (
                f"central differences {d_h:.8g} (h = {h:.2g}) and {d_2h:.8g} (2h), "
                f"extrapolated {ref:.8g}"
            )
        ift = float(grad @ v)
        rel = abs(ift / ref - 1)
        entry.update(ift=ift, relative=rel, relative_plain=abs(ift / d_h - 1))
        checks.report["gradient"]["directions"][name] = entry
        checks.check(
            f"d({label})/d(s0 profile) along the {name} direction",
            rel < tol,
            f"IFT {ift:.8g}, {how}, relative {rel:.1e} ({time.perf_counter() - t1:.0f} s; the "
            f"gradient: {t_grad:.0f} s with compiling)",
        )


def figure(grad, frozen, q, s0, args, through="the beat (limit cycle, IFT)"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(grad)
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    beads = np.arange(1, n + 1)
    ax.bar(beads - 0.2, grad * s0 / q, 0.4, label=f"through {through}")
    ax.bar(beads + 0.2, frozen * s0 / q, 0.4, label="at frozen shapes")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("bead n (1: clamped base)")
    ax.set_ylabel(r"$(s_0/\bar Q)\,\partial \bar Q/\partial s_{0,n}$")
    ax.set_title(
        f"pumped flux, N = {n}, A_s = {args.activity:g}, tilt {args.tilt:g} deg",
        fontsize=10,
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    OUT.mkdir(exist_ok=True)
    fig.savefig(OUT / f"{output_stem(args)}.png", dpi=130)


if __name__ == "__main__":
    jax.config.update("jax_enable_x64", True)
    main()
