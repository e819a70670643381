"""Pictures of the designed beats at the paper's size (the README's), from the experiments' logs.

Reads, without solving anything:

- `experiments/output/design_activity/` (`design_activity_profile.py`): the tethered N = 32 beat
  at A_s = 200 with the uniform activity and with the designed profile s0(n) (25 % shorter
  period at equal tip amplitude): their kymographs on a common time axis, and the profile;
- `experiments/output/design_rigidity/` (`design_rigidity_profile.py`): the uniform and the
  best rigidity profile (thrust per power) among the steps that a fresh run from a perturbed
  straight start reaches (`fresh_run_step<K>.json`), their waveforms in the body frame, and the
  efficiency over the design steps;
- `experiments/output/bench_limit_cycle.json` (`bench_limit_cycle.py`): the leading Floquet
  multipliers of the N = 32 beat, dense and Newton-Picard routes.

Writes `experiments/output/beats_design.png`.

    python experiments/fig_beats.py
"""

import json
import pathlib

import matplotlib

matplotlib.use("Agg")
import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

import jaxfil
from jaxfil._cycle_observables import _body_frame, _tangent_angles

OUT = pathlib.Path(__file__).resolve().parent / "output"


# the body frame and tangent angles of `jaxfil.cycle_observables`, on orbits read from disk
TETHERED = jaxfil.ActiveFilament.from_activity_number(200.0, n_beads=32, boundary="tethered")


def body_frame(orbit):
    """Orbit `(K, N, 3)` in its body frame (`jaxfil.cycle_observables`' definition)."""
    origin, frame = _body_frame(TETHERED, jnp.asarray(orbit))
    return (np.asarray(orbit) - np.asarray(origin)) @ np.asarray(frame).T


def tangent_angles(orbit):
    """`(K, N - 1)` bond angles in the body frame's (e1, e2) plane (rad)."""
    _, frame = _body_frame(TETHERED, jnp.asarray(orbit))
    return np.asarray(jax.vmap(lambda r: _tangent_angles(frame, r))(jnp.asarray(orbit)))


def kymograph(ax, orbit, period, title, vmax=None):
    """The tangent-angle kymograph of an orbit over one period; the colour scale +-vmax
    (default: the orbit's own largest angle)."""
    psi = tangent_angles(orbit)
    vmax = np.abs(psi).max() if vmax is None else vmax
    psi = np.concatenate([psi, psi[:1]])  # close the period
    ax.imshow(
        psi.T,
        aspect="auto",
        origin="lower",
        cmap="RdBu_r",
        vmin=-vmax,
        vmax=vmax,
        extent=(0, period, 0.5, orbit.shape[1] - 0.5),
    )
    ax.set(xlabel="time", ylabel="bond (pivot at 1)", title=title)


def main():
    fig, axes = plt.subplots(2, 4, figsize=(20, 8))
    multipliers = axes[0, 3]
    activity = OUT / "design_activity" / "log.json"
    if activity.exists():
        log = json.loads(activity.read_text())
        first, last = log[0], log[-1]
        orbits = [
            np.load(OUT / "design_activity" / f"orbit_{e['step']}.npz") for e in (first, last)
        ]
        vmax = max(np.abs(tangent_angles(o["orbit"])).max() for o in orbits)
        for ax, o, e, label in zip(
            axes[0, :2], orbits, (first, last), ("uniform s0", "designed s0(n)"), strict=True
        ):
            kymograph(ax, o["orbit"], e["period"], f"{label}: T = {e['period']:.4g}", vmax)
            ax.set_xlim(0, first["period"])
        s_ref = first["stresslet"][0]
        axes[0, 2].plot(np.asarray(first["stresslet"]) / s_ref, "k--", label="uniform")
        axes[0, 2].plot(np.asarray(last["stresslet"]) / s_ref, "o-", ms=3, label="designed")
        axes[0, 2].set(
            xlabel="bead (pivot at 0)",
            ylabel="s0(n) / s0",
            title=f"activity for T x {last['period'] / first['period']:.3f}, amplitude "
            f"{first['amplitude']:.4g} -> {last['amplitude']:.4g}",
        )
        axes[0, 2].legend(loc="lower right")
    rigidity = OUT / "design_rigidity" / "log.json"
    if rigidity.exists():
        log = json.loads(rigidity.read_text())
        checks = [
            json.loads(f.read_text())
            for f in sorted((OUT / "design_rigidity").glob("fresh_run_step*.json"))
        ]
        reached = {c["step"] for c in checks if c["state"] == "oscillating"}
        verified = [e for e in log if e["step"] in reached] or log
        first, best = log[0], max(verified, key=lambda e: e["efficiency"])
        for e, style, label in ((first, "k", "uniform"), (best, "C3", f"step {best['step']}")):
            orbit = body_frame(np.load(OUT / "design_rigidity" / f"orbit_{e['step']}.npz")["orbit"])
            for k in range(0, orbit.shape[0], orbit.shape[0] // 8):
                axes[1, 0].plot(orbit[k, :, 0], orbit[k, :, 1], color=style, lw=0.8, alpha=0.8)
            axes[1, 0].plot([], [], color=style, label=label)
        axes[1, 0].set_aspect("equal")
        axes[1, 0].set(xlabel="e1", ylabel="e2", title="waveforms over a period (body frame)")
        axes[1, 0].legend()
        k_ref = first["rigidity"][0]
        axes[1, 1].plot(np.asarray(first["rigidity"]) / k_ref, "k--", label="uniform")
        axes[1, 1].plot(np.asarray(best["rigidity"]) / k_ref, "o-", ms=3, color="C3", label="best")
        axes[1, 1].set(xlabel="bead (pivot at 0)", ylabel="kappa_n / kbar", title="rigidity")
        axes[1, 1].legend()
        ax = axes[1, 2]
        ax.plot([e["step"] for e in log], [e["efficiency"] for e in log], "o-")
        for c in checks:
            ok = c["state"] == "oscillating"
            ax.plot(
                c["step"],
                c["efficiency_design"],
                "s" if ok else "x",
                ms=11,
                mfc="none",
                color="C2" if ok else "C3",
                label=f"fresh run: {'the beat' if ok else c['state']}",
            )
        ax.set(xlabel="design step", ylabel="thrust / power", title="efficiency")
        handles, labels = ax.get_legend_handles_labels()
        unique = dict(zip(labels, handles, strict=True))
        ax.legend(unique.values(), unique.keys())
        orbit = np.load(OUT / "design_rigidity" / f"orbit_{best['step']}.npz")["orbit"]
        kymograph(
            axes[1, 3],
            orbit,
            best["period"],
            f"rigidity design, step {best['step']}: T = {best['period']:.4g}",
        )
    bench = OUT / "bench_limit_cycle.json"
    if bench.exists():
        ring = np.exp(1j * np.linspace(0.0, 2.0 * np.pi, 256))
        multipliers.plot(ring.real, ring.imag, "k-", lw=0.6)
        for row, marker in zip(json.loads(bench.read_text()), "o+", strict=False):
            mu = np.asarray(row["leading_multipliers"])
            multipliers.plot(mu[:, 0], mu[:, 1], marker, ms=8, label=row["method"])
        multipliers.set_aspect("equal")
        multipliers.set(xlabel="Re", ylabel="Im", title="uniform beat: leading Floquet multipliers")
        multipliers.legend(loc="lower left")
    fig.tight_layout()
    fig.savefig(OUT / "beats_design.png", dpi=100)
    print(f"wrote {OUT / 'beats_design.png'}")


if __name__ == "__main__":
    main()
