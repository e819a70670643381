# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Beats: the limit cycle, inference from a movie, and design of the rigidity profile
#
# Above its Hopf threshold the straight state of a clamped active filament (Laskar & Adhikari
# 2015) loses stability to an oscillating mode. In three dimensions the oscillation saturates
# into whirling, a bent shape turning rigidly about the clamp axis; within a plane (a planar
# start stays planar: the dynamics are symmetric under reflection through the plane), into a
# beat, a periodic orbit, as of a cilium whose beat is held in its plane. This notebook works
# *on the orbit* rather than on simulated time series:
#
# 1. `jaxfil.limit_cycle` converges on the beat by Newton shooting from the last frame of a
#    run, and returns its period, its Floquet multipliers and the orbit on a phase grid;
#    `jaxfil.cycle_observables` gives the cycle means (dissipated power, the force the
#    filament pumps with, its thrust along the body axis) and the waveform (the tangent-angle
#    kymograph, its harmonics, the bending waves' speed).
# 2. **Inference from a movie.** Sparse, noisy frames of the beat seen in an unknown frame at
#    an unknown phase; the activity $s_0$ and the rigidity $\bar\kappa$ are fitted by
#    Levenberg-Marquardt on the orbit (the model frames are `LimitCycle.at` of the orbit of
#    the current parameters; its Jacobian is exact, by the implicit function theorem through
#    `limit_cycle`), with Laplace intervals marginal over the phase and the rigid motion.
# 3. **Design.** The bending-rigidity profile (at fixed mean rigidity, so $\mathcal{A}_s$
#    is unchanged) that maximises the thrust per dissipated power, by gradient ascent through
#    the limit cycle; the gradient is checked against central differences of converged orbits,
#    and the design against a fresh run from a perturbed straight start.
# 4. Where the same runs at the paper's size (the tethered N = 32 beat at $\mathcal{A}_s = 200$:
#    hours on two cores, in `experiments/`).
#
# The filament here is clamped, N = 12 at $\mathcal{A}_s = 320$ (its Hopf threshold is 254):
# a planar beat of period $4.1\times10^4$ that a laptop converges in a minute.
# **Test mode** (`JAXFIL_TEST_MODE=1`, run by the test suite) uses looser tolerances and fewer
# iterations; the full mode tightens them.

# %%
import os
import pathlib
import time

import jax
import jax.numpy as jnp
import matplotlib

if os.environ.get("JAXFIL_TEST_MODE"):
    matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import optax
from jax.scipy.linalg import expm
from numpy.polynomial import legendre

import jaxfil

TEST_MODE = bool(os.environ.get("JAXFIL_TEST_MODE"))
OUT = pathlib.Path(os.environ.get("JAXFIL_NOTEBOOK_OUTPUT", "."))
T_START = time.perf_counter()
N, A_S = 12, 320.0
if TEST_MODE:
    RTOL, TOL = 1e-6, 1e-4  # solver tolerance; Newton tolerance on the orbit (length)
    FIT_ITERATIONS, DESIGN_STEPS = 5, 1
else:
    RTOL, TOL = 1e-9, 1e-7
    FIT_ITERATIONS, DESIGN_STEPS = 15, 12
# Newton from the last orbit, at nearby parameters: no first-return scan, a failure reported in
# `status` (and a step that loses the orbit shortened) rather than raised, after few passes
NEAR = dict(
    rtol=RTOL,
    atol=RTOL * 1e-2,
    tol=TOL,
    method="dense",
    period_window=None,
    throw=False,
    max_iterations=6,
)
TRUTH = jaxfil.ActiveFilament.from_activity_number(A_S, n_beads=N, boundary="clamped")
print(f"clamped N = {N}, A_s = {A_S}: s0 = {float(TRUTH.stresslet):.6g}, ", end="")
print(f"kbar = {float(TRUTH.bending_rigidity):.6g}, b0 = {float(TRUTH.bond_length):g}")
F, SIGMA = 24, 0.5  # the movie of section 2: frames, noise (bead radii)
# every time-domain run below saves the same number of frames with the same step limit, so that
# all of them are one compiled solve (the movie of section 2 takes every 26th of its frames)
EVERY, MAX_STEPS = 26, 200_000
N_SAVES = EVERY * (F - 1) + 1

# %% [markdown]
# **One compiled program for the whole notebook.** Every orbit below comes from
# `evaluate(p, nuisance, ...)`: the limit cycle of the filament with parameters
# $p = (\log s_0, \log\bar\kappa, \theta_1, \theta_2)$ (the $\theta_k$ shape the rigidity
# profile of section 3), Newton started from a given guess; the residuals of the movie of
# section 2 against frames on that orbit; the thrust per power of section 3; and the Jacobians
# of both in $(p, \text{nuisance})$ by forward mode through `limit_cycle` (the implicit
# function theorem: eleven tangents). Compiling a program that contains a limit-cycle solve
# takes a minute or more; this one is compiled once and serves every fit, design step,
# gradient check and fresh-run check.

# %%
K_REF = float(TRUTH.bending_rigidity)
BASIS = jnp.asarray(legendre.legvander(np.linspace(-1.0, 1.0, N - 2), 2)[:, 1:].T)  # (2, N - 2)


def rigidity(theta):
    """Joint rigidities kbar exp(theta . P(x_j)) / mean_j exp(...), ends at kbar: (N,)."""
    w = jnp.exp(theta @ BASIS)
    return jnp.concatenate([jnp.full(1, K_REF), K_REF * w / jnp.mean(w), jnp.full(1, K_REF)])


def model(p):
    """The filament at p = (log s0, log kbar, theta_1, theta_2)."""
    return jaxfil.with_parameters(
        TRUTH, stresslet=jnp.exp(p[0]), bending_rigidity=jnp.exp(p[1]) / K_REF * rigidity(p[2:])
    )


def skew(w):
    return jnp.cross(jnp.eye(3), w)  # [w]_x: skew(w) @ v = w x v


def outputs(z, q0, times, data, guess):
    """((movie residuals (F * N * 3,), thrust / power), orbit) at z = (p (4), t0, w (3), c (3)):
    the frames Q0 exp([w]_x) phi_{t0 + t_k}(x*) + c against `data`, whitened."""
    fil = model(z[:4])
    cyc = jaxfil.limit_cycle(fil, *guess, **NEAR)
    o = jaxfil.cycle_observables(fil, cyc)
    frames = cyc.at(z[4] + times)
    rot = q0 @ expm(skew(z[5:8]))
    r = ((frames @ rot.T + z[None, None, 8:11] - data) / SIGMA).ravel()
    return (r, jnp.abs(o.thrust) / o.power), cyc


@jax.jit
def evaluate(z, q0, times, data, guess):
    """Residuals, efficiency, their Jacobians in z (forward mode, 11 tangents), the orbit."""
    (r, eta), f_jvp, cyc = jax.linearize(
        lambda v: outputs(v, q0, times, data, guess), z, has_aux=True
    )
    jac_r, jac_eta = jax.vmap(f_jvp, out_axes=-1)(jnp.eye(z.size))
    return r, eta, jac_r, jac_eta, cyc


P_TRUE = jnp.array([jnp.log(TRUTH.stresslet), jnp.log(TRUTH.bending_rigidity), 0.0, 0.0])
# the truth as the model writes it (a uniform rigidity profile): the time-domain runs and the
# observables of the truth and of the designs are then the same compiled programs
TRUE_FIL = model(P_TRUE)
NO_MOVIE = (jnp.eye(3), jnp.zeros(F), jnp.zeros((F, N, 3)))  # q0, times, data: unused


def as_guess(positions, period):
    """A guess `(positions, period)` as float64 arrays: a Python float would be weakly typed,
    and `evaluate` compiled a second time for it."""
    return jnp.asarray(positions, jnp.float64), jnp.asarray(period, jnp.float64)


def orbit_of(p, guess):
    """The orbit at p from the guess `(positions, period)` (its status checked)."""
    cyc = evaluate(jnp.concatenate([p, jnp.zeros(7)]), *NO_MOVIE, as_guess(*guess))[4]
    if int(cyc.status) != 0:
        raise RuntimeError(f"no orbit found at p = {np.asarray(p)} (status {int(cyc.status)})")
    return cyc


# %% [markdown]
# ## 1. The beat and its limit cycle
#
# A run from a straight shape perturbed within the $xy$ plane grows into the beat;
# `classify_run` over its second half measures the period; `limit_cycle` then converges on
# the orbit from the run's last frame. The multipliers of the monodromy matrix: 1 for the
# flow direction and for the symmetries (the rotation about the clamp axis among them); the
# in-plane ones inside the unit circle (the beat attracts planar states); and one outside,
# whose Floquet vector points out of the plane: the beat is unstable to whirling. Newton
# shooting converges on an unstable orbit as well as on a stable one (a time-domain fit of
# a three-dimensional movie could not follow it).

# %%
T_SETTLE = 4e5 if TEST_MODE else 1.5e6


def planar_start(seed):
    """A straight shape along x with a random kick of 0.05 radii in y only."""
    r = jaxfil.straight(N, float(TRUTH.bond_length), perturbation=0.05, seed=seed)
    return r.at[:, 2].set(0.0)


def settle_from(fil, seed):
    """A run of `fil` from `planar_start(seed)` to T_SETTLE, and the classification of its
    second half."""
    run = jaxfil.simulate(
        fil,
        planar_start(seed),
        T_SETTLE,
        n_saves=N_SAVES,
        rtol=1e-7,
        atol=1e-9,
        max_steps=MAX_STEPS,
    )
    half = run.t.shape[0] // 2
    return run, jaxfil.classify_run(fil, run.t[half:], run.positions[half:])


t0 = time.perf_counter()
settle, state = settle_from(TRUE_FIL, 0)
print(f"run to t = {T_SETTLE:g} in {time.perf_counter() - t0:.1f} s: {state.summary()}")
assert state.state == "oscillating", state.summary()

t0 = time.perf_counter()
cycle = orbit_of(P_TRUE, (settle.positions[-1], float(state.period)))
obs = jaxfil.cycle_observables(TRUE_FIL, cycle)
PERIOD = float(cycle.period)
mu = np.asarray(cycle.multipliers)
print(
    f"limit cycle (compiled and run) in {time.perf_counter() - t0:.1f} s ("
    f"{int(cycle.iterations)} Newton passes, "
    f"residual {float(cycle.residual):.1e}): T = {PERIOD:.8g} (classify_run: "
    f"{float(state.period):.6g})"
)
print("|multipliers|:", np.round(np.abs(mu[:6]), 6), "stable:", bool(cycle.stable))
print(
    f"power {float(obs.power):.6g}, thrust {float(obs.thrust):.6g}, tip amplitude "
    f"{float(obs.amplitude):.4g}, wave speed {float(obs.wave_speed):.4g} (bending waves "
    f"{'base to tip' if float(obs.wave_number) > 0 else 'tip to base'})"
)
assert int(cycle.status) == 0
# one multiplier outside the unit circle, out of the plane; the others, within it, inside
vectors = np.asarray(cycle.floquet_vectors)
unstable = np.abs(mu) > 1 + 1e-3
assert unstable.sum() == 1, np.abs(mu[:6])
out_of_plane = np.linalg.norm(vectors[unstable][0][:, 2]) / np.linalg.norm(vectors[unstable][0])
print(
    f"unstable multiplier {np.abs(mu[unstable][0]):.4f}: out-of-plane part of its vector "
    f"{out_of_plane:.6f}"
)
assert out_of_plane > 0.999
in_plane = ~unstable & (np.abs(mu - 1) > 1e-4)
assert np.all(np.abs(mu[in_plane]) < 1)
# the orbit closes: one more period from its point comes back to it
back = jaxfil.simulate(
    TRUE_FIL,
    cycle.positions,
    PERIOD,
    n_saves=N_SAVES,
    rtol=RTOL,
    atol=RTOL * 1e-2,
    max_steps=MAX_STEPS,
)
closure = float(jnp.max(jnp.abs(back.positions[-1] - cycle.positions)))
print(f"closure after one period: {closure:.1e} (tol {TOL:g})")
assert closure < 10 * TOL
# on a periodic orbit without swimming the elastic energy comes back: <dU/dt> = 0
assert abs(float(obs.elastic_power)) < 1e-3 * float(obs.power)


def plot_beat(ax_shape, ax_kymo, fil, cyc, title):
    """Snapshots in the body frame over one period, and the tangent-angle kymograph."""
    o = jaxfil.cycle_observables(fil, cyc)
    frame, origin = np.asarray(o.body_frame), np.asarray(o.origin)
    orbit = (np.asarray(cyc.orbit) - origin) @ frame.T
    for k in range(0, orbit.shape[0], orbit.shape[0] // 8):
        ax_shape.plot(
            orbit[k, :, 0], orbit[k, :, 1], "-", lw=1.2, color=plt.cm.viridis(k / orbit.shape[0])
        )
    ax_shape.set_aspect("equal")
    ax_shape.set(xlabel="$e_1$", ylabel="$e_2$", title=title)
    im = ax_kymo.imshow(
        np.asarray(o.tangent_angle).T,
        aspect="auto",
        origin="lower",
        cmap="RdBu_r",
        extent=(0, 1, 0.5, fil.n_beads - 0.5),
    )
    ax_kymo.set(xlabel="phase t / T", ylabel="bond", title="tangent angle (rad)")
    plt.colorbar(im, ax=ax_kymo)


fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
plot_beat(axes[0], axes[1], TRUE_FIL, cycle, f"clamped N = {N}, T = {PERIOD:.4g}")
ring = np.exp(1j * np.linspace(0, 2 * np.pi, 200))
axes[2].plot(ring.real, ring.imag, "k-", lw=0.6)
axes[2].plot(mu.real, mu.imag, "o", ms=4)
axes[2].set_aspect("equal")
axes[2].set(title="Floquet multipliers", xlabel="Re", ylabel="Im")
fig.tight_layout()
fig.savefig(OUT / "05_beat.png", dpi=110)

# %% [markdown]
# ## 2. Inference from a movie of the beat
#
# **The data.** `F` frames over 2.5 periods, made by a time-domain run of the true filament
# from a point a third of a period along the orbit (so a second route to the same states),
# seen in a random rotated and shifted frame, with Gaussian noise of 0.5 bead radii on every
# coordinate.
#
# **The model.** $z = (\log s_0, \log\bar\kappa, t_0, \mathbf{w}, \mathbf{c})$: the frames
# $\mathbf{Q}_0 e^{[\mathbf{w}]_\times}\,\varphi_{t_0 + t_k}(\mathbf{x}^*(s_0, \bar\kappa))
# + \mathbf{c}$ on the orbit of the current parameters. The start of the phase $t_0$, of
# $\mathbf{Q}_0$ and of $\mathbf{c}$ comes from a grid over the period with the closed-form
# (Kabsch) fit of all frames at each point, at the starting parameters; from there all of $z$
# is fitted together, so that the Laplace covariance $(\mathbf{J}^\top\mathbf{J})^{-1}$ of
# the whitened residuals is marginal over the phase and the frame. Each Levenberg-Marquardt
# step starts Newton from the last orbit; a trial step for which Newton finds no orbit within
# six passes is shortened like one that does not lower the loss.

# %%
PERIODS = 2.5
rng = np.random.default_rng(1)
DT = PERIODS * PERIOD / F
TIMES = jnp.asarray(DT * np.arange(F))  # (a NumPy product: DT * jnp.arange is weakly typed)
T_FIRST = PERIOD / 3
movie = jaxfil.simulate(
    TRUE_FIL,
    cycle.at(T_FIRST),
    float(TIMES[-1]),
    n_saves=N_SAVES,
    rtol=1e-10,
    atol=1e-12,
    max_steps=MAX_STEPS,
).positions[::EVERY]
assert movie.shape[0] == F
rotvec = rng.normal(size=3)
Q_TRUE = np.asarray(expm(skew(jnp.asarray(rotvec))))
DATA = jnp.asarray(
    np.asarray(movie) @ Q_TRUE.T
    + rng.normal(scale=30.0, size=3)
    + SIGMA * rng.standard_normal(movie.shape)
)
PARAMS = ("stresslet", "bending_rigidity")
LOG_TRUE = np.asarray(P_TRUE[:2])


def kabsch(x, y):
    """Q, c minimising |x Q^T + c - y|^2 over all points of the frames (..., 3)."""
    x, y = np.asarray(x).reshape(-1, 3), np.asarray(y).reshape(-1, 3)
    xm, ym = x.mean(0), y.mean(0)
    u, _, vt = np.linalg.svd((y - ym).T @ (x - xm))
    d = np.sign(np.linalg.det(u @ vt))
    q = u @ np.diag([1.0, 1.0, d]) @ vt
    return q, ym - xm @ q.T


FITTED = np.r_[0, 1, 4:11]  # the columns of z fitted here: log s0, log kbar, the nuisance


orbit_at = jax.jit(lambda cyc, t: cyc.at(t))


def profile_frame(cyc):
    """The phase, from a grid over the period, and the rigid fit there."""
    grid = np.linspace(0.0, float(cyc.period), 64, endpoint=False)
    movies = np.asarray(orbit_at(cyc, grid[:, None] + TIMES[None, :]))  # (64, F, N, 3)
    fits = []
    for t, frames in zip(grid, movies, strict=True):
        q, c = kabsch(frames, DATA)
        fits.append((np.sum((frames @ q.T + c - np.asarray(DATA)) ** 2), t, q, c))
    _, t, q, c = min(fits, key=lambda f: f[0])
    return jnp.concatenate([jnp.array([t]), jnp.zeros(3), jnp.asarray(c)]), jnp.asarray(q)


START = LOG_TRUE + np.log([1.04, 0.96] if TEST_MODE else [1.1, 0.9])  # too active, too soft
logp = jnp.asarray(START)
t0 = time.perf_counter()
p_start = jnp.concatenate([logp, jnp.zeros(2)])
# the start's own orbit, from the true one with the period scaled as 1 / s0 (the active rate)
cyc = orbit_of(p_start, (cycle.positions, cycle.period * float(jnp.exp(P_TRUE[0] - logp[0]))))
guess = (cyc.positions, cyc.period)
nuisance, q0 = profile_frame(cyc)
z = jnp.concatenate([p_start, nuisance])


def fit_evaluate(z, guess):
    r, _, jac, _, cyc = evaluate(z, q0, TIMES, DATA, as_guess(*guess))
    return r, jac[:, FITTED], cyc


r, jac, cyc = fit_evaluate(z, guess)
lam, history = 1e-3, [0.5 * float(jnp.sum(r**2))]
for it in range(FIT_ITERATIONS):
    loss = history[-1]
    print(
        f"iteration {it}: loss {loss:.2f} (n / 2 = {r.size / 2:.0f}), s0, kbar / truth = "
        f"{np.round(np.exp(np.asarray(z[:2]) - LOG_TRUE), 5)}, {time.perf_counter() - t0:.0f} s"
    )
    g, h = np.asarray(jac.T @ r), np.asarray(jac.T @ jac)
    while lam < 1e6:
        step = np.zeros(z.size)
        step[FITTED] = np.linalg.solve(h + lam * np.diag(np.diag(h)), -g)
        trial = fit_evaluate(z + step, guess)
        new_loss = 0.5 * float(jnp.sum(trial[0] ** 2))
        if int(trial[2].status) == 0 and new_loss < loss:
            lam = max(lam / 3, 1e-7)
            break
        lam *= 4  # no orbit found from the last one, or no decrease: a shorter step
    else:
        break
    z, (r, jac, cyc) = z + step, trial
    guess = (cyc.positions, cyc.period)
    history.append(new_loss)
    if loss - new_loss < 1e-4:  # the loss is chi^2 / 2: a change far below 1 is converged
        break

cov = np.linalg.inv(np.asarray(jac.T @ jac))[:2, :2]
std = np.sqrt(np.diag(cov))
estimate = np.asarray(z[:2])
inside = np.abs(estimate - LOG_TRUE) < 1.96 * std
print(
    f"fit in {time.perf_counter() - t0:.0f} s; loss {0.5 * float(jnp.sum(r**2)):.1f} for "
    f"{r.size} residuals"
)
print("| parameter | truth | start | estimate | 95 % interval | truth inside |")
print("|---|---|---|---|---|---|")
for i, name in enumerate(PARAMS):
    lo, hi = np.exp(estimate[i] - 1.96 * std[i]), np.exp(estimate[i] + 1.96 * std[i])
    print(
        f"| {name} | {np.exp(LOG_TRUE[i]):.6g} | {np.exp(START[i]):.6g} | "
        f"{np.exp(estimate[i]):.6g} | [{lo:.6g}, {hi:.6g}] | {bool(inside[i])} |"
    )
print(f"correlation of log s0 and log kbar: {cov[0, 1] / (std[0] * std[1]):+.3f}")
# the fit reaches the noise floor, chi^2 / n about 1, and the truth lies inside its intervals
assert 0.8 < float(jnp.sum(r**2)) / r.size < 1.2
assert np.all(inside), (estimate, LOG_TRUE, std)

fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
ax[0].semilogy(history, "o-")
ax[0].axhline(r.size / 2, color="k", lw=0.6, ls="--", label="n / 2")
ax[0].set(xlabel="Levenberg-Marquardt iteration", ylabel="loss", title="fit on the orbit")
ax[0].legend()
seen = np.asarray(DATA)
fitted = np.asarray(cyc.at(z[4] + TIMES) @ (q0 @ expm(skew(z[5:8]))).T + z[None, None, 8:11])
_, _, e1, e2 = jaxfil.best_fit_plane(jnp.asarray(fitted))
for k in range(0, F, 4):
    ax[1].plot(seen[k] @ np.asarray(e1), seen[k] @ np.asarray(e2), ".", ms=3, color="0.5")
    ax[1].plot(fitted[k] @ np.asarray(e1), fitted[k] @ np.asarray(e2), "-", lw=1)
ax[1].set_aspect("equal")
ax[1].set(title="data (dots) and fitted frames", xlabel="in-plane 1", ylabel="in-plane 2")
fig.tight_layout()
fig.savefig(OUT / "05_inference.png", dpi=110)

# %% [markdown]
# ## 3. Design: the rigidity profile that pumps most per power
#
# The joints' rigidities $\kappa_j = \bar\kappa\, e^{\theta\cdot P(x_j)} /
# \langle e^{\theta\cdot P}\rangle$ ($P_1, P_2$ the Legendre polynomials on $x\in[-1,1]$ from
# clamp to tip) keep the mean rigidity. The objective is $\eta = |\langle F\rangle\cdot
# \mathbf{e}_1| / \langle P\rangle$, the thrust per dissipated power, its gradient by forward
# mode through `limit_cycle` (the $\theta$ columns of `evaluate`'s Jacobian), every Newton
# started from the previous orbit.
# First the gradient, against central differences of two converged orbits.


# %%
def design_evaluate(theta, guess):
    """eta, d eta / d theta and the orbit, at the rigidity profile theta (true s0, kbar)."""
    z = jnp.concatenate([P_TRUE[:2], theta, jnp.zeros(7)])
    _, eta, _, jac_eta, cyc = evaluate(z, *NO_MOVIE, as_guess(*guess))
    return eta, jac_eta[2:4], cyc


theta = jnp.zeros(2)
guess = (cycle.positions, cycle.period)
uniform = design_evaluate(theta, guess)  # also the design's step 0
value, grad, _ = uniform
direction = np.asarray(grad) / np.linalg.norm(grad)
H = 0.01
plus = float(design_evaluate(theta + H * direction, guess)[0])
minus = float(design_evaluate(theta - H * direction, guess)[0])
central = (plus - minus) / (2 * H)
exact = float(np.linalg.norm(grad))
print(
    f"eta = {float(value):.8g}; d eta along the gradient: IFT {exact:.8g}, central "
    f"differences (h = {H}) {central:.8g}, relative {abs(central / exact - 1):.1e}"
)
assert abs(central / exact - 1) < 1e-2

# %% [markdown]
# Then Adam on $-\eta$, logging each design.

# %%
optimizer = optax.adam(0.05)
opt_state = optimizer.init(theta)
designs = []
t0 = time.perf_counter()
for step in range(DESIGN_STEPS + 1):
    value, grad, cyc = uniform if step == 0 else design_evaluate(theta, guess)
    if int(cyc.status) != 0:
        raise RuntimeError(f"design step {step}: the orbit was lost (status {int(cyc.status)})")
    designs.append(dict(theta=np.asarray(theta), eta=float(value), period=float(cyc.period)))
    print(
        f"step {step}: eta {float(value):.6e}, theta {np.round(np.asarray(theta), 4)}, "
        f"T {float(cyc.period):.6g}, {time.perf_counter() - t0:.0f} s"
    )
    if step == DESIGN_STEPS:
        break
    updates, opt_state = optimizer.update(-grad, opt_state)
    theta = optax.apply_updates(theta, updates)
    guess = (cyc.positions, cyc.period)
best = max(designs, key=lambda d: d["eta"])
assert best["eta"] > designs[0]["eta"]

# %% [markdown]
# **The fresh-run check.** The designed filament from a perturbed straight start (in the
# plane), not from the optimiser's last orbit: does it reach the designed beat?

# %%
p_best = jnp.concatenate([P_TRUE[:2], jnp.asarray(best["theta"])])
fil_best = model(p_best)
fresh, fresh_state = settle_from(fil_best, 3)
fresh_cycle = orbit_of(p_best, (fresh.positions[-1], float(fresh_state.period)))
fresh_obs = jaxfil.cycle_observables(fil_best, fresh_cycle)
eta_fresh = float(jnp.abs(fresh_obs.thrust) / fresh_obs.power)
print(f"fresh run: {fresh_state.summary()}")
print(
    f"eta: uniform {designs[0]['eta']:.6e}, design {best['eta']:.6e}, fresh run "
    f"{eta_fresh:.6e} (relative {abs(eta_fresh / best['eta'] - 1):.1e}); period design "
    f"{best['period']:.8g}, fresh {float(fresh_cycle.period):.8g}"
)
assert abs(eta_fresh / best["eta"] - 1) < 1e-4
assert abs(float(fresh_cycle.period) / best["period"] - 1) < 1e-5

fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
plot_beat(
    axes[0],
    axes[1],
    fil_best,
    fresh_cycle,
    f"designed (fresh run), T = {float(fresh_cycle.period):.4g}",
)
axes[2].plot(np.asarray(rigidity(jnp.zeros(2))) / K_REF, "k--", label="uniform")
axes[2].plot(np.asarray(rigidity(jnp.asarray(best["theta"]))) / K_REF, "o-", label="designed")
axes[2].set(
    xlabel="bead (clamp at 0)",
    ylabel=r"$\kappa_n / \bar\kappa$",
    title=f"eta {designs[0]['eta']:.3e} -> {best['eta']:.3e}",
)
axes[2].legend()
fig.tight_layout()
fig.savefig(OUT / "05_design.png", dpi=110)

# %% [markdown]
# ## 4. At the paper's size
#
# The same tools on the tethered N = 32 beat at $\mathcal{A}_s = 200$ (Fig. 3), where a period
# is $6.6\times10^5$ and a Newton pass takes minutes: `experiments/design_activity_profile.py`
# (an activity profile for a 25 % shorter period at equal tip amplitude, verified by a fresh
# run), `experiments/design_rigidity_profile.py` (this section's design at N = 32, four
# Legendre modes) and `experiments/infer_beat.py` (this inference, with a time-domain route
# and a kymograph-only data set for comparison); `python experiments/fig_beats.py` draws
# their results (the README's pictures).

# %%
print(f"notebook ran in {time.perf_counter() - T_START:.0f} s")
