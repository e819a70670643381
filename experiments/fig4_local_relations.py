r"""Paper Fig. 4 (Eqs. 23-24): rigid motion of active filaments against the local curvature terms.

The paper approximates the centre-of-mass velocity of a free filament by its mean curvature
vector and the angular velocity by the first moment of the curvature vector,

    V_CM ~ chi   = -s0 / (4 pi eta b0) <kappa n>                   (Eq. 23)
    Omega ~ omega = -s0 / (8 pi eta b0) <kappa n x (R - R_CM)>     (Eq. 24)

(for a tethered filament the cross product is taken about the pivot and the prefactor is
halved). This script compares, frame by frame over a run, (a) V_CM with chi for a free
filament, (b) Omega with omega for the same free filament and (c) Omega with omega for a
tethered filament, as `jaxfil.centre_of_mass_velocity`, `jaxfil.angular_velocity`,
`jaxfil.curvature_chi` and `jaxfil.curvature_omega` define them (the paper's formulas taken
literally; velocities from the model at the saved frames). Only frames after the instability
has grown are used: the buckling amplitude (rms distance of the beads from their best-fit
straight line) first falls as the random initial kinks relax, then grows; the window starts at
the first frame after its minimum where it reaches `--onset` (default one half) of its later
maximum.

The runs are those of `experiments/output/fig3_runs.h5` when it holds suitable ones (a free
run that translates and rotates, or a translating and a rotating one; a tethered run that
rotates or oscillates); otherwise they are simulated here at the paper's parameters (a = 1,
b0 = 4, k = 1, kbar = 0.4, eta = 1/6, WCA on) from a straight shape with a small random
transverse perturbation: free N = 32, A_s = 200 (it settles into steady translation plus
rotation, an asymmetric C) and tethered N = 32, A_s = 100 (steady rigid rotation about the
pivot), both above threshold (A_c = 70.0 free and 27.8 tethered at N = 32).

Agreement, for each comparison of a measured vector a(t) with its estimate b(t): the
least-squares slope through the origin (sum a.b / sum b.b over all frames and components), the
Pearson correlation coefficient of all the components, the median over frames of the relative
deviation |a - b| / |b|, and the median cosine of the angle between a and b (-1 is a sign
flip). The numbers are reported as they come out; nothing is rescaled to make them match.
As a supplement (table and JSON only, not drawn), Omega is also compared with
`jaxfil.local_angular_velocity` where the installed jaxfil has it: the best rigid rotation of
the local velocities whose mean is chi, a dimensionally consistent local estimate (not Eq. 24).

Writes `experiments/output/fig4_local_relations.png` (top: scatter of the components of a
against those of b with the line y = x and the fitted slope; bottom: the dominant component of
both against time) and `experiments/output/fig4_local_relations.json`.

    python experiments/fig4_local_relations.py            # full: about 2 min on 2 CPU cores
    python experiments/fig4_local_relations.py --quick    # N = 16 smoke test, about 1 min
    python experiments/fig4_local_relations.py --source simulate --free 32:200:5e6 \
        --tethered 32:100:3e6 --n-saves 601
"""

import argparse
import json
import pathlib
import textwrap
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"
RUNS = OUT / "fig3_runs.h5"
# (N, A_s, t_final) simulated when fig3_runs.h5 has nothing suitable
FULL = {"free": (32, 200.0, 5e6), "tethered": (32, 100.0, 3e6)}
QUICK = {"free": (16, 800.0, 1e6), "tethered": (16, 200.0, 4e5)}
# preferred states, best first, for each panel
WANTED = {
    "a": ("free", ("translating and rotating", "translating")),
    "b": ("free", ("translating and rotating", "rotating")),
    "c": ("tethered", ("rotating", "oscillating", "translating and rotating")),
}
GOOD = {"slope": (0.8, 1.25), "correlation": 0.9, "median_relative_deviation": 0.25}


def json_safe(obj):
    """`obj` with every non-finite float replaced by None (strict JSON has no NaN)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


class Run:
    """One trajectory and the filament that made it."""

    def __init__(self, boundary, n, activity, t, positions, source, state=None):
        self.filament = jaxfil.ActiveFilament.from_activity_number(
            activity, n_beads=n, boundary=boundary
        )
        self.boundary, self.n, self.activity = boundary, n, activity
        self.t, self.positions = np.asarray(t), np.asarray(positions)
        self.source = source
        self.state = state
        self.classification = None

    @property
    def label(self):
        return f"{self.boundary} N = {self.n}, A_s = {self.activity:g}"

    def classify(self):
        if self.classification is None:
            self.classification = jaxfil.classify_run(self.filament, self.t, self.positions)
            self.state = self.classification.state
        return self.classification


def read_h5_runs(path):
    """Every run in a single-file sweep output (groups of runs), with its recorded state."""
    import h5py

    runs = []
    with h5py.File(path, "r") as f:
        for name, g in f.items():
            try:
                record = json.loads(g.attrs["classification"])
                runs.append(
                    Run(
                        str(g.attrs["boundary"]),
                        int(g.attrs["n_beads"]),
                        float(g.attrs["activity_number"]),
                        g["t"][...],
                        g["positions"][...],
                        f"{path.name}:{name}",
                        record["state"],
                    )
                )
            except (KeyError, ValueError) as err:
                print(f"  skipping {name} in {path.name}: {err}")
    return runs


def pick(runs, boundary, states):
    """The run of `boundary` in the first of `states` found (largest N, then A_s)."""
    for state in states:
        found = [r for r in runs if r.boundary == boundary and r.state == state]
        if found:
            return max(found, key=lambda r: (r.n, r.activity))
    return None


def simulate(boundary, n, activity, t_final, n_saves):
    fil = jaxfil.ActiveFilament.from_activity_number(activity, n_beads=n, boundary=boundary)
    r0 = jaxfil.straight(n, 4.0, perturbation=0.05, seed=1)
    start = time.perf_counter()
    traj = jaxfil.simulate(fil, r0, t_final, n_saves=n_saves, max_steps=400_000)
    run = Run(boundary, n, activity, traj.t, traj.positions, "simulated")
    c = run.classify()
    print(f"  simulated {run.label}, t = {t_final:g}: {c.summary()} ", end="")
    print(f"({time.perf_counter() - start:.0f} s)", flush=True)
    return run


def onset_frame(run, fraction):
    """The end of the initial transient: the buckling amplitude (the rms distance of the beads
    from their best-fit straight line) first relaxes (the random initial kinks decay) and then
    grows; the first frame after its minimum where it reaches `fraction` of its later maximum."""
    rel = run.positions - run.positions.mean(axis=1, keepdims=True)
    sv = np.linalg.svd(rel, compute_uv=False)  # (T, 3)
    amplitude = np.sqrt(np.sum(sv[:, 1:] ** 2, axis=1) / run.n)
    k_min = int(np.argmin(amplitude))
    later = amplitude[k_min:]
    return k_min + int(np.argmax(later >= fraction * later.max()))


def agreement(a, b):
    """How well the vectors `a` `(T, 3)` agree with `b` `(T, 3)` (see the module docs)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    na, nb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    ok = (na > 0) & (nb > 0)
    out = {
        "slope": float(np.sum(a * b) / np.sum(b * b)),
        "correlation": float(np.corrcoef(a.ravel(), b.ravel())[0, 1]),
        "median_relative_deviation": float(np.median(np.linalg.norm(a - b, axis=1) / nb)),
        "median_cosine": float(np.median(np.sum(a * b, axis=1)[ok] / (na * nb)[ok])),
        "median_norm_ratio": float(np.median(na[ok] / nb[ok])),
        "mean_norm_measured": float(na.mean()),
        "mean_norm_estimate": float(nb.mean()),
    }
    per = {}
    spread = b.std(axis=0)
    for i, axis in enumerate("xyz"):
        if spread[i] > 1e-3 * spread.max() and a[:, i].std() > 0:
            per[axis] = {
                "slope": float(a[:, i] @ b[:, i] / (b[:, i] @ b[:, i])),
                "correlation": float(np.corrcoef(a[:, i], b[:, i])[0, 1]),
            }
    out["components"] = per
    return out


def verdict(stats):
    lo, hi = GOOD["slope"]
    problems = []
    if stats["slope"] < 0:
        problems.append(f"sign flip (slope {stats['slope']:.3g})")
    elif not lo <= stats["slope"] <= hi:
        problems.append(f"scale off by a factor {stats['slope']:.3g}")
    if not stats["correlation"] >= GOOD["correlation"]:
        problems.append(f"correlation {stats['correlation']:.2f} (< {GOOD['correlation']})")
    if not stats["median_relative_deviation"] <= GOOD["median_relative_deviation"]:
        problems.append(f"median relative deviation {stats['median_relative_deviation']:.2g}")
    return "good" if not problems else "poor: " + "; ".join(problems)


def compare(run, panel, onset):
    fil, pos = run.filament, run.positions
    k0 = onset_frame(run, onset)
    t, pos = run.t[k0:], pos[k0:]
    if panel == "a":
        a = np.asarray(jaxfil.centre_of_mass_velocity(fil, pos))
        b = np.asarray(jaxfil.curvature_chi(fil, pos))
    else:
        a = np.asarray(jaxfil.angular_velocity(fil, pos))
        b = np.asarray(jaxfil.curvature_omega(fil, pos))
    ref = pos.mean(axis=1, keepdims=True) if run.boundary == "free" else pos[:, :1]
    mean_sq = float(np.mean(np.sum((pos - ref) ** 2, axis=-1)))
    stats = agreement(a, b)
    stats["verdict"] = verdict(stats)
    record = {
        "run": run.label,
        "boundary": run.boundary,
        "n_beads": run.n,
        "activity_number": run.activity,
        "source": run.source,
        "state": run.state,
        "frames": [int(k0), int(run.t.size)],
        "t_window": [float(t[0]), float(t[-1])],
        **stats,
    }
    if panel != "a":
        # Eq. 24 has the units of Eq. 23 times a length, Omega those of V_CM over a length
        record["inverse_mean_square_radius"] = 1.0 / mean_sq
        if hasattr(jaxfil, "local_angular_velocity"):
            # not Eq. 24: the rigid rotation of the local field whose mean is chi (supplement)
            local = agreement(a, np.asarray(jaxfil.local_angular_velocity(fil, pos)))
            local["verdict"] = verdict(local)
            record["supplement_Omega_vs_local_angular_velocity"] = local
    return record, t, a, b


TITLES = {
    "a": (r"(a) free: $\mathbf{V}_{CM}$ vs $\boldsymbol{\chi}$", r"$\chi_{}$", r"$V_{{CM,{}}}$"),
    "b": (
        r"(b) free: $\boldsymbol{\Omega}$ vs $\boldsymbol{\omega}$",
        r"$\omega_{}$",
        r"$\Omega_{}$",
    ),
    "c": (
        r"(c) tethered: $\boldsymbol{\Omega}$ vs $\boldsymbol{\omega}$ (about the pivot)",
        r"$\omega_{}$",
        r"$\Omega_{}$",
    ),
}


def figure(results, path):
    fig, axes = plt.subplots(2, 3, figsize=(15.5, 8.5), dpi=110)
    for col, (panel, (record, t, a, b)) in enumerate(results.items()):
        title, xlabel, ylabel = TITLES[panel]
        ax = axes[0, col]
        for i, axis in enumerate("xyz"):
            ax.scatter(b[:, i], a[:, i], s=7, alpha=0.6, color=f"C{i}", label=axis)
        xlim = np.array([b.min(), b.max()]) + np.array([-0.05, 0.05]) * np.ptp(b)
        ylim = np.array([a.min(), a.max()]) + np.array([-0.05, 0.05]) * np.ptp(a)
        span = np.linspace(min(xlim[0], ylim[0]), max(xlim[1], ylim[1]), 2)
        ax.plot(span, span, "k-", lw=1, label="y = x")
        ax.plot(
            xlim, record["slope"] * xlim, "r--", lw=1, label=f"fit, slope {record['slope']:.3g}"
        )
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_xlabel(xlabel.format("i") + " (estimate)")
        ax.set_ylabel(ylabel.format("i") + " (measured)")
        ax.ticklabel_format(style="sci", scilimits=(-2, 3))
        ax.set_title(
            f"{title}\n{record['run']} ({record['state']})\n"
            f"slope {record['slope']:.3g}, r = {record['correlation']:.3f}, "
            f"med |a-b|/|b| = {record['median_relative_deviation']:.2g}",
            fontsize=9,
        )
        ax.legend(fontsize=7, loc="best")

        ax = axes[1, col]
        i = int(np.argmax(a.std(axis=0) + np.abs(a.mean(axis=0))))
        axis = "xyz"[i]
        ax.plot(t, a[:, i], "C0-", lw=1.2)
        ax.set_xlabel("t")
        ax.set_ylabel(ylabel.format(axis) + " (measured)", color="C0")
        ax.ticklabel_format(style="sci", scilimits=(-2, 3))
        twin = ax.twinx()
        twin.plot(t, b[:, i], "C3--", lw=1.2)
        twin.set_ylabel(xlabel.format(axis) + " (estimate, own scale)", color="C3")
        twin.ticklabel_format(style="sci", scilimits=(-2, 3))
        verdict_text = textwrap.fill(f"agreement: {record['verdict']}", 70)
        ax.set_title(f"{axis} component against time\n{verdict_text}", fontsize=8)
    fig.suptitle(
        "Paper Fig. 4: rigid motion against the local curvature relations, Eqs. (23)-(24), "
        "as defined (no rescaling)",
        fontsize=11,
    )
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def parse_case(text):
    n, a_s, t_final = text.split(":")
    return int(n), float(a_s), float(t_final)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--quick", action="store_true", help="N = 16 runs (a smoke test, ~1 min)")
    p.add_argument(
        "--source",
        choices=("auto", "h5", "simulate"),
        default="auto",
        help="auto: fig3_runs.h5 where it has suitable runs, else simulate",
    )
    p.add_argument("--free", type=parse_case, help="N:A_s:t_final of the simulated free run")
    p.add_argument("--tethered", type=parse_case, help="N:A_s:t_final of the tethered run")
    p.add_argument("--n-saves", type=int, default=None, help="saved frames (default 601; 201)")
    p.add_argument("--onset", type=float, default=0.5, help="transient cut (see the docs)")
    p.add_argument("--out", type=pathlib.Path, default=OUT, help="output folder")
    args = p.parse_args(argv)
    if not 0 < args.onset <= 1:
        p.error("--onset must be in (0, 1]")
    cases = dict(QUICK if args.quick else FULL)
    if args.free:
        cases["free"] = args.free
    if args.tethered:
        cases["tethered"] = args.tethered
    n_saves = args.n_saves or (201 if args.quick else 601)
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()

    stored = []
    if args.source != "simulate" and not args.quick and RUNS.exists():
        print(f"reading {RUNS}")
        try:
            stored = read_h5_runs(RUNS)
        except OSError as err:  # e.g. locked while a sweep is writing it
            if args.source == "h5":
                p.error(f"cannot read {RUNS}: {err}")
            print(f"  cannot read it ({err}); simulating instead")
    elif args.source == "h5":
        p.error(f"--source h5, but {RUNS} does not exist (or --quick was given)")
    chosen, simulated = {}, {}
    for panel, (boundary, states) in WANTED.items():
        run = pick(stored, boundary, states)
        if run is None:
            if args.source == "h5":
                p.error(f"{RUNS.name} has no {boundary} run in a state among {states}")
            if boundary not in simulated:
                simulated[boundary] = simulate(boundary, *cases[boundary], n_saves)
            run = simulated[boundary]
        chosen[panel] = run

    results = {panel: compare(run, panel, args.onset) for panel, run in chosen.items()}
    figure(results, args.out / "fig4_local_relations.png")

    names = {
        "a": "a_free_V_CM_vs_chi",
        "b": "b_free_Omega_vs_omega",
        "c": "c_tethered_Omega_vs_omega",
    }
    notes = [
        "slope: least-squares slope through the origin of measured against estimate over all "
        "frames and components (1 for agreement); correlation: Pearson r of all components; "
        "median_relative_deviation: median over frames of |a - b| / |b|; median_cosine: of the "
        "angle between a and b (-1: opposite directions).",
        "Eq. 24 as written has the units of Eq. 23 times a length, while Omega has those of "
        "V_CM over a length; a slope of order one is not implied by the formula. "
        "inverse_mean_square_radius (1 / <|R - R_ref|^2> over the window) is given to compare "
        "the slope with; it is not used to rescale anything.",
        "jaxfil's s0 is a rate (the stresslet flow 7 a^3/6 F1 grad G : s carries no eta), so "
        "the prefactor s0 / (4 pi eta b0) of Eqs. 23-24 is the paper's literal number at "
        "eta = 1/6, a = 1, not a dimensionally consistent velocity scale.",
        "supplement_Omega_vs_local_angular_velocity (where jaxfil has it): Omega against "
        "jaxfil.local_angular_velocity, the best rigid rotation of the local velocities "
        "-s0/(4 pi eta b0) kappa_n n_n whose mean is chi; not the paper's Eq. 24 and not "
        "drawn in the figure.",
    ]
    report = {
        "figure": "paper Fig. 4 (Eqs. 23-24)",
        "quick": args.quick,
        "onset_fraction": args.onset,
        "criteria_for_good": GOOD,
        "comparisons": {names[k]: v[0] for k, v in results.items()},
        "notes": notes,
    }
    (args.out / "fig4_local_relations.json").write_text(
        json.dumps(json_safe(report), indent=1) + "\n"
    )

    print()
    header = f"{'comparison':28s} {'run':30s} {'slope':>10s} {'r':>7s} {'med rel':>8s}"
    print(header + f" {'med cos':>8s}  verdict")
    for k, (record, *_) in results.items():
        print(
            f"{names[k]:28s} {record['run']:30s} {record['slope']:10.4g} "
            f"{record['correlation']:7.3f} {record['median_relative_deviation']:8.3g} "
            f"{record['median_cosine']:8.3f}  {record['verdict']}"
        )
        if "inverse_mean_square_radius" in record:
            print(f"{'':28s} (1/<|R - R_ref|^2> = {record['inverse_mean_square_radius']:.3g})")
        local = record.get("supplement_Omega_vs_local_angular_velocity")
        if local:
            print(
                f"{'  supplement: vs':28s} {'jaxfil.local_angular_velocity':30s} "
                f"{local['slope']:10.4g} {local['correlation']:7.3f} "
                f"{local['median_relative_deviation']:8.3g} {local['median_cosine']:8.3f}  "
                f"{local['verdict']}"
            )
    print(
        f"\nwrote {args.out / 'fig4_local_relations.png'} and fig4_local_relations.json "
        f"({time.perf_counter() - start:.0f} s)"
    )


if __name__ == "__main__":
    main()
