"""Paper Fig. 3: the dynamical steady states of free and tethered active filaments.

Sweeps the activity number A_s for free filaments (N = 48, 80, 128) and tethered ones (N = 64)
at the paper's parameters (a = 1, b0 = 4, k = 1, kbar = 0.4, eta = 1/6, WCA self-avoidance
eps = 1, sigma = 2a), from a straight shape with a small random transverse perturbation
(`initial.perturbation` 0.05, seed 1), and classifies each run's long-time state
(`jaxfil.classify`, see below).

Each member of the sweep is a `jaxfil.run` (Kvaerno5, rtol 1e-6, chord-Newton `kappa` 0.5 with
up to 30 iterations: 2.2-2.5x fewer steps than diffrax's default on beating and curling states)
written to its own HDF5 file chunk by chunk, so an interrupted sweep keeps every chunk computed:
rerunning the command resumes unfinished members and skips finished ones. A member whose state
is still aperiodic at its end (not settled: slow beats need two periods in the window) is
continued from its last frame, doubling its duration, up to `--t-max`; each continuation is
another file (`<member>.cont<k>.h5`), joined to the others when the member is read. (Integrating
the members of one (boundary, N) together under `jax.vmap` is `--vmap`: it shares the
compilation, but every member then takes the smallest member's steps, and one member's failure
loses all of them.)

Writes `experiments/output/fig3_runs/<boundary>_N<n>_A<A_s>.h5` (each trajectory, with its
classification as attributes), `fig3_states.json` (the state diagram data: label, period,
speeds, deformation, planarity and the rms `jaxfil.bending_modes` amplitudes of every member),
`fig3_state_diagram.png` and `fig3_conformations.png` (late conformations in their best-fit
plane, one panel a member).

The first duration of each member is `--e-folds` (40) e-foldings of its linear instability,
within [`--t-min`, `--t-max` / 2]; the state is classified on the last `--window` (0.4) of the
frames (longer windows, up to 0.7, when that one is aperiodic; see `classify_member`).

    python experiments/fig3_state_diagram.py [--quick] [--cases free:48 tethered:64 ...]
        [--plot-only]
"""

import argparse
import json
import pathlib
import time

import equinox as eqx
import h5py
import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"
RUNS = OUT / "fig3_runs"
# A_s well above the thresholds (free 39.9 at N = 48, 22.5 at N = 80, 12.2 at N = 128; tethered
# 12.2 at N = 64): near threshold the growth rates are ~1e-7 and the instability needs ~1e8
# time units to saturate. s0 = A_s kappa / L stays within the paper's 0 - 0.5.
ACTIVITY = {
    ("free", 48): [240.0, 480.0, 960.0],
    ("tethered", 64): [144.0, 288.0, 576.0],
    ("free", 80): [280.0, 560.0, 1120.0],
    ("free", 128): [480.0, 960.0, 1920.0],
}
QUICK = {("free", 16): [400.0, 800.0], ("tethered", 16): [200.0, 400.0]}
MARKERS = {
    "stationary": ("s", "0.6"),
    "translating": (">", "C0"),
    "rotating": ("o", "C1"),
    "translating and rotating": ("D", "C2"),
    "oscillating": ("*", "C3"),
    "aperiodic": ("x", "k"),
    "unfinished": ("$?$", "m"),
}


def duration(base, activities, e_folds, t_min, t_max):
    """Per member: `e_folds` e-foldings of its linear instability, at least `t_min`, at most
    `t_max`. From the 0.05 perturbation the instability saturates after 8 - 16 e-foldings
    (free N = 48 at A_s = 240: 13.5; tethered N = 64 at A_s = 144: still growing after 16);
    the rest of the run is the long-time state that is classified."""
    rates = np.asarray(jaxfil.scan(base, np.asarray(activities)).eigenvalues[:, 0].real)
    return [float(t_max) if r <= 0 else float(np.clip(e_folds / r, t_min, t_max)) for r in rates]


def member_path(boundary, n, a_s):
    return RUNS / f"{boundary}_N{n}_A{a_s:g}.h5"


def config(boundary, n, a_s, t_final, args):
    return {
        "filament": {"n_beads": n, "boundary": boundary},
        "activity": {"activity_number": a_s},
        "initial": {"shape": "straight", "perturbation": 0.05, "seed": 1},
        "run": {
            "t_final": t_final,
            "n_saves": args.n_saves,
            "chunks": args.chunks,
            "rtol": args.rtol,
            "root_find_kappa": args.root_find_kappa,
            "root_find_max_steps": args.root_find_max_steps,
        },
        "output": {"picture": False, "movie": False},
    }


def stored_config(f):
    """The configuration a run file stores (TOML text in its attributes), as a dict."""
    import tomllib

    return tomllib.loads(f.attrs["config"])


def status(path):
    if not path.exists():
        return None
    try:
        with h5py.File(path, "r") as f:
            return str(f.attrs["status"])
    except (OSError, KeyError):
        return None


def segment_path(boundary, n, a_s, k):
    """Segment k of a member: 0 is the run from the straight shape, k >= 1 its continuations."""
    base = member_path(boundary, n, a_s)
    return base if k == 0 else base.with_name(f"{base.stem}.cont{k}.h5")


def load_member(boundary, n, a_s):
    """The member's frames, its complete segments joined end to end, and their totals:
    `(t, positions, {"num_steps", "wall_time_s", "segments"})`, or `(None, None, None)`."""
    ts, ps, offset = [], [], 0.0
    totals = {"num_steps": 0, "wall_time_s": 0.0, "segments": 0}
    k = 0
    while status(segment_path(boundary, n, a_s, k)) == "complete":
        with h5py.File(segment_path(boundary, n, a_s, k), "r") as f:
            t, pos = f["t"][...], f["positions"][...]
            totals["num_steps"] += int(f.attrs["num_steps"])
            totals["wall_time_s"] += float(f.attrs["wall_time_s"])
        skip = 0 if k == 0 else 1  # a continuation starts at its parent's last frame
        ts.append(t[skip:] + offset)
        ps.append(pos[skip:])
        offset += float(t[-1])
        k += 1
    if not ts:
        return None, None, None
    totals["segments"] = k
    return np.concatenate(ts), np.concatenate(ps), totals


def run_member(boundary, n, a_s, t_final, args):
    """Run (or resume) one member, then continue it, doubling its duration each time, while
    its classified state is aperiodic (not yet settled) and it is shorter than `--t-max`.
    Every segment is its own `jaxfil.run` file, so nothing computed is lost."""
    log = None if args.quiet else (lambda msg: print(f"  {boundary} N{n} A{a_s:g}: {msg}"))
    t0 = time.perf_counter()
    k = 0
    try:
        while True:
            path = segment_path(boundary, n, a_s, k)
            state = status(path)
            if state == "running":
                jaxfil.resume(path, log=log)
            elif state is None:
                if k == 0:
                    jaxfil.run(config(boundary, n, a_s, t_final, args), path, log=log)
                else:
                    t, pos, _ = load_member(boundary, n, a_s)
                    c, _ = classify_member(boundary, n, a_s, t, pos, args.window)
                    dt = float(t[1] - t[0])
                    frames = int(round(min(t[-1], args.t_max - t[-1]) / dt))
                    if c.state != "aperiodic" or frames < 1:
                        break
                    start = path.with_suffix(".initial.npy")
                    np.save(start, pos[-1])
                    cfg = config(boundary, n, a_s, frames * dt, args)
                    cfg["initial"] = {"positions_file": str(start)}
                    cfg["run"]["n_saves"] = frames + 1
                    cfg["run"]["chunks"] = max(1, frames // 16)
                    if log is not None:
                        log(
                            f"{c.state} at t = {t[-1]:.4g}: continuing to {t[-1] + frames * dt:.4g}"
                        )
                    jaxfil.run(cfg, path, log=log)
            k += 1
    except jaxfil.SolveError as e:  # the files keep every chunk before the failed one
        print(f"  {boundary} N{n} A{a_s:g}: solve failed ({e}); kept what was computed")
    print(f"  {boundary} N{n} A{a_s:g}: {time.perf_counter() - t0:.0f} s", flush=True)


def run_vmapped(boundary, n, activities, t_final, args):
    """All members of one (boundary, N) in one vmapped solve of the longest duration."""
    base = jaxfil.ActiveFilament(n_beads=n, boundary=boundary, stresslet=0.0)
    s0 = jnp.asarray(activities) * base.kappa / base.contour_length
    r0 = jaxfil.straight(n, base.bond_length, perturbation=0.05, seed=1)

    @eqx.filter_jit
    def solve(s):
        fil = eqx.tree_at(lambda f: f.stresslet, base, s)
        traj = jaxfil.simulate(
            fil, r0, t_final, n_saves=args.n_saves, rtol=args.rtol, max_steps=1_000_000
        )
        return traj.t, traj.positions

    t, pos = jax.vmap(solve)(s0)
    for k, a_s in enumerate(activities):
        fil = eqx.tree_at(lambda f: f.stresslet, base, s0[k])
        c = jaxfil.classify_run(fil, t[k], pos[k])
        with h5py.File(member_path(boundary, n, a_s), "w") as f:
            f["t"], f["positions"] = np.asarray(t[k]), np.asarray(pos[k])
            f.attrs.update(
                status="complete",
                state=c.state,
                state_summary=c.summary(),
                classification=json.dumps(c.as_dict()),
            )


def classify_member(boundary, n, a_s, t, positions, window):
    """The member's state on the last `window` of its frames; if that is aperiodic, on longer
    windows (0.5, 0.6, 0.7), the first that is not. A transient in a window can only spoil a
    steady or periodic call, not make one, so a longer window that settles the call is
    trusted; slow beats need two periods in the window. Returns `(Classification, window)`."""
    fil = jaxfil.ActiveFilament.from_activity_number(a_s, n_beads=n, boundary=boundary)
    v = jaxfil.bead_velocities(fil, positions)
    for w in [window] + [x for x in (0.5, 0.6, 0.7) if x > window]:
        c = jaxfil.classify(t, positions, v, boundary=boundary, window=w)
        if c.state != "aperiodic":
            break
    return c, w


def collect(table, window):
    """Every member's record (state, observables, cost) and, for finished members, the frames
    of its classified window: `(rows, {(boundary, n, a_s): late frames})`."""
    rows, late_frames = [], {}
    for (boundary, n), activities in table.items():
        for a_s in activities:
            record = {"boundary": boundary, "n_beads": n, "activity_number": a_s}
            t, pos, totals = load_member(boundary, n, a_s)
            if t is not None:
                record["t_final"] = float(t[-1])
                record.update(totals)
                c, used = classify_member(boundary, n, a_s, t, pos, window)
                record.update(c.as_dict())
                if status(segment_path(boundary, n, a_s, totals["segments"])) == "running":
                    # a continuation is under way: the call so far is not the member's state
                    record["state_so_far"] = record["state"]
                    record["state"] = "unfinished"
                record["window_fraction"] = used
                # which elastic modes the long-time shapes excite: rms amplitude of each
                late = pos[int(np.floor((1 - used) * (t.size - 1))) :]
                rms = np.sqrt(np.mean(jaxfil.bending_modes(late, n_modes=6) ** 2, axis=0))
                record["bending_mode_rms"] = [float(x) for x in rms]
                record["dominant_mode"] = int(np.argmax(rms) + 1)
                late_frames[(boundary, n, a_s)] = late
            else:
                record["state"] = "unfinished"
                base = member_path(boundary, n, a_s)
                if base.exists():
                    with h5py.File(base, "r") as f:
                        record["t_reached"] = float(f["t"][-1])
                        record["t_planned"] = float(stored_config(f)["run"]["t_final"])
            rows.append(record)
    return rows, late_frames


def draw(table, rows, late_frames, suffix=""):
    cases = list(table)
    fig, ax = plt.subplots(figsize=(7, 0.9 + 0.7 * len(cases)), dpi=130)
    for y, (boundary, n) in enumerate(cases):
        for r in rows:
            if (r["boundary"], r["n_beads"]) == (boundary, n):
                m, col = MARKERS.get(r["state"], ("$?$", "m"))
                ax.scatter(r["activity_number"], y, marker=m, color=col, s=90)
    for state, (m, col) in MARKERS.items():
        if any(r["state"] == state for r in rows):
            ax.scatter([], [], marker=m, color=col, label=state)
    ax.set_yticks(range(len(cases)), [f"{b}, N = {n}" for b, n in cases])
    ax.set_ylim(-0.5, len(cases) - 0.5)
    ax.set_xscale("log")
    lo, hi = min(min(v) for v in table.values()), max(max(v) for v in table.values())
    ticks = [x for x in (10, 20, 50, 100, 200, 500, 1000, 2000, 5000) if lo / 2 <= x <= 2 * hi]
    ax.set_xticks(ticks, [f"{x:g}" for x in ticks])
    ax.minorticks_off()
    ax.set_xlabel(r"$\mathcal{A}_s = L s_0/\kappa$")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    ax.set_title("long-time states (jaxfil.classify_run)")
    fig.tight_layout()
    fig.savefig(OUT / f"fig3_state_diagram{suffix}.png")
    plt.close(fig)

    done = {(r["boundary"], r["n_beads"]) for r in rows if r["state"] != "unfinished"}
    cases = [c for c in cases if c in done]
    if not cases:
        return
    cols = max(len(table[c]) for c in cases)
    fig, axes = plt.subplots(
        len(cases), cols, figsize=(3 * cols, 2.6 * len(cases)), dpi=110, squeeze=False
    )
    for y, (boundary, n) in enumerate(cases):
        for x in range(cols):
            axes[y, x].set_axis_off()
        for x, a_s in enumerate(table[(boundary, n)]):
            if (boundary, n, a_s) not in late_frames:
                continue
            late = late_frames[(boundary, n, a_s)]
            (rec,) = [
                r
                for r in rows
                if (r["boundary"], r["n_beads"], r["activity_number"]) == (boundary, n, a_s)
            ]
            state, mode = rec["state"], rec["dominant_mode"]
            # tethered: about the fixed pivot; free: about the centre of mass of each frame,
            # in the plane that fits these shapes best
            ref = late[:, :1] if boundary != "free" else late.mean(axis=1, keepdims=True)
            rel = late - ref
            _, _, e1, e2 = jaxfil.best_fit_plane(rel)
            ax = axes[y, x]
            ax.set_axis_on()
            for j, k in enumerate(np.linspace(0, late.shape[0] - 1, 6).astype(int)):
                ax.plot(rel[k] @ e1, rel[k] @ e2, "-", lw=1.2, color=plt.cm.viridis(j / 5))
            ax.set_title(f"{boundary} N={n} A={a_s:g}\n{state}, mode {mode}", fontsize=8)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
    fig.tight_layout()
    fig.savefig(OUT / f"fig3_conformations{suffix}.png")
    plt.close(fig)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--quick", action="store_true", help="four short members (a smoke test)")
    p.add_argument("--cases", nargs="*", help="boundary:N to run, e.g. free:48 tethered:64")
    p.add_argument("--e-folds", type=float, default=40.0, help="duration in e-foldings")
    p.add_argument("--t-min", type=float, default=1e6, help="shortest duration")
    p.add_argument("--t-max", type=float, default=1.6e7, help="longest duration")
    p.add_argument("--window", type=float, default=0.4, help="fraction of frames classified")
    p.add_argument("--n-saves", type=int, default=401)
    p.add_argument("--chunks", type=int, default=24, help="chunks written to disk per member")
    p.add_argument("--rtol", type=float, default=1e-6)
    # a looser chord-Newton stopping rule: 2.2-2.5x fewer steps on beating and curling states
    p.add_argument("--root-find-kappa", type=float, default=0.5, help="run.root_find_kappa")
    p.add_argument("--root-find-max-steps", type=int, default=30, help="run.root_find_max_steps")
    p.add_argument("--vmap", action="store_true", help="one vmapped solve per (boundary, N)")
    p.add_argument("--plot-only", action="store_true", help="draw from the files present")
    p.add_argument("--quiet", action="store_true", help="no per-chunk messages")
    args = p.parse_args()
    table = QUICK if args.quick else ACTIVITY
    if args.quick:
        args.t_min, args.t_max = min(args.t_min, 2e5), min(args.t_max, 6e5)
        args.n_saves = min(args.n_saves, 121)
    if args.cases:
        keep = {(c.split(":")[0], int(c.split(":")[1])) for c in args.cases}
        table = {k: v for k, v in table.items() if k in keep}
        if not table:
            known = list(QUICK if args.quick else ACTIVITY)
            p.error(f"--cases {args.cases} matches none of {known}")
    RUNS.mkdir(parents=True, exist_ok=True)
    if not args.plot_only:
        for (boundary, n), activities in table.items():
            base = jaxfil.ActiveFilament(n_beads=n, boundary=boundary, stresslet=0.0)
            t_finals = duration(base, activities, args.e_folds, args.t_min, args.t_max / 2)
            print(
                f"{boundary} N = {n}: t_final = " + ", ".join(f"{t:.3g}" for t in t_finals),
                flush=True,
            )
            if args.vmap:
                run_vmapped(boundary, n, activities, max(t_finals), args)
            else:
                for a_s, t_final in zip(activities, t_finals, strict=True):
                    run_member(boundary, n, a_s, t_final, args)
    rows, late_frames = collect(table, args.window)
    for r in rows:
        print(
            f"{r['boundary']:9s} N = {r['n_beads']:4d} A_s = {r['activity_number']:7.1f}: "
            f"{r['state']}"
            + (
                f", period {r['period']:.4g}"
                if r.get("period") == r.get("period") and r.get("period") is not None
                else ""
            ),
            flush=True,
        )
    suffix = "_quick" if args.quick else ""
    (OUT / f"fig3_states{suffix}.json").write_text(json.dumps(rows, indent=1))
    draw(table, rows, late_frames, suffix)
    print(
        f"{len(rows)} members; wrote {OUT}/fig3_states{suffix}.json, "
        f"fig3_state_diagram{suffix}.png, fig3_conformations{suffix}.png"
    )


if __name__ == "__main__":
    main()
