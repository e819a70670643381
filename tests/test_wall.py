"""The wall kernels (`jaxfil.wall`): Blake's image system with Rotne-Prager-Blake corrections.

Independent truths: automatic differentiation of Blake's tensor written out directly in the
field and source points (the generated closed forms use a chain rule through `R = x - y*` and
`h`); no-slip on z = 0; the single-sphere wall mobilities; Onsager symmetry and positive
definiteness; Blake's far field; the unbounded limit; Faxen's laws between bead velocities and
flows; PyStokes 2.3.2 `wallBounded` where its formulas coincide with ours.
"""

import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfil
import jaxfil.wall as wall
from jaxfil import _wall_images as images

A, ETA = 1.0, 1.0 / 6.0
REFERENCE = pathlib.Path(__file__).parent / "data" / "pystokes_2_3_2_wall_reference.npz"


def _configuration(seed, n, min_sep=2.5, box=8.0, lo=1.5, hi=9.0):
    rng = np.random.default_rng(seed)
    pts = []
    while len(pts) < n:
        x = np.r_[rng.uniform(-box, box, 2), rng.uniform(lo, hi)]
        if all(np.linalg.norm(x - p) > min_sep for p in pts):
            pts.append(x)
    return np.array(pts)


def _symmetric(rng, n, traceless=True):
    s = rng.normal(size=(n, 3, 3))
    s = 0.5 * (s + np.swapaxes(s, 1, 2))
    if traceless:
        s = s - np.trace(s, axis1=1, axis2=2)[:, None, None] * np.eye(3) / 3.0
    return s


# ----------------------------------------------------------------------------------------------
# Blake's tensor by automatic differentiation, in the field point x and the source point y.


def _oseen(x):
    r = jnp.linalg.norm(x)
    return jnp.eye(3) / r + jnp.outer(x, x) / r**3


def _blake_image(x, y):
    """H(x, y) = G^B(x, y) - G(x - y), Blake (1971), written out."""
    h = y[2]
    R = x - y * jnp.array([1.0, 1.0, -1.0])

    def inner(R):
        rr = jnp.linalg.norm(R)
        return h * R / rr**3 - (jnp.array([0.0, 0.0, 1.0]) / rr + R * R[2] / rr**3)

    d = jax.jacfwd(inner)(R)  # d[i, k] = d inner_i / d R_k at fixed h
    return -_oseen(R) + 2.0 * h * d * jnp.array([1.0, 1.0, -1.0])[None, :]


def _lap(f, argnum):
    """The Laplacian in argument `argnum`, as the sum of three second directional derivatives."""

    def lap(*args):
        def along(e):
            def g(t):
                moved = list(args)
                moved[argnum] = args[argnum] + t * e
                return f(*moved)

            return jax.jvp(lambda t: jax.jvp(g, (t,), (1.0,))[1], (0.0,), (1.0,))[1]

        return sum(along(e) for e in jnp.eye(3))

    return lap


def _faxen(f, c, argnum):
    return lambda *args: f(*args) + c * _lap(f, argnum)(*args)


def _reference_kernels(x, y, a):
    """The flow kernels of `jaxfil._wall_images` (and the rotlet's) at one pair, by autodiff.

    The bead-velocity and rotation kernels are the Faxen averages and half-vorticities of
    these flows, which `test_faxen_laws...` checks on the public functions.
    """
    H = _blake_image

    def dipole(x, y):  # d/dy_k H_ij -> [i, j, k]
        return jax.jacfwd(H, argnums=1)(x, y)

    eps = np.zeros((3, 3, 3))
    for i, j, k in [(0, 1, 2), (1, 2, 0), (2, 0, 1)]:
        eps[i, j, k], eps[i, k, j] = 1.0, -1.0

    def rotlet(x, y):  # (1/2) eps_jkl d/dy_k H_il -> [i, j]
        return 0.5 * jnp.einsum("jkl,ilk->ij", eps, dipole(x, y))

    return {
        "force_flow": _faxen(H, a**2 / 6, 1)(x, y),
        "quadrupole_flow": _lap(H, 1)(x, y),
        "stresslet_flow": _faxen(dipole, a**2 / 10, 1)(x, y),
        "torque_velocity": _faxen(rotlet, a**2 / 6, 0)(x, y),
        "torque_rotation": 0.5 * jnp.einsum("imn,nmj->ij", eps, _move(jax.jacfwd(rotlet)(x, y))),
    }


def _move(j):
    """A Jacobian `(3, ..., 3_m)` of a tensor `f[n, ...]` -> `[n, m, ...]`."""
    return jnp.moveaxis(j, -1, 1)


SYM = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


def _generated(name, x, y, a):
    R = x - y * np.array([1.0, 1.0, -1.0])
    rows = getattr(images, name)(R[0], R[1], R[2], y[2], a)
    return np.array([[float(e) for e in row] for row in rows])


def _on_symmetric(t):
    """`[i, j, k] (, ...)` contracted on the six symmetric components -> `(3, 6, ...)`."""
    cols = [t[:, j, k] if j == k else t[:, j, k] + t[:, k, j] for j, k in SYM]
    return np.stack(cols, axis=1)


def test_generated_image_kernels_equal_autodiff_of_blake():
    rng = np.random.default_rng(0)
    a = 1.3
    x, y = (np.c_[rng.uniform(-4, 4, (2, 2)), rng.uniform(1.5, 6, 2)] for _ in range(2))
    xs = np.r_[x, y[:1]]  # two pairs and a self term (x = y)
    ys = np.r_[y, y[:1]]
    for xx, yy in zip(xs, ys, strict=True):
        for name, value in _reference_kernels(jnp.asarray(xx), jnp.asarray(yy), a).items():
            value = np.asarray(value)
            value = np.asarray(value)
            if value.ndim == 3:
                value = _on_symmetric(value)
            ours = _generated(name, xx, yy, a)
            scale = np.abs(value).max()
            np.testing.assert_allclose(ours, value, rtol=0, atol=1e-12 * scale, err_msg=name)


def test_generated_kernel_derivatives_equal_forward_mode_of_the_kernels():
    """`*_grad` (the kernel and its four partial derivatives in R1, R2, R3, h, generated in
    closed form for `image_sum_jacobian`) against `jax.jvp` of the kernel itself, at pairs
    and a self term; evaluated eagerly (nothing to compile)."""
    rng = np.random.default_rng(1)
    a = 1.2
    x, y = (np.c_[rng.uniform(-5, 5, (3, 2)), rng.uniform(1.5, 7, 3)] for _ in range(2))
    x[2] = y[2]  # a self term: R = (0, 0, 2h)
    args = (x[:, 0] - y[:, 0], x[:, 1] - y[:, 1], x[:, 2] + y[:, 2], y[:, 2])
    args = tuple(jnp.asarray(v) for v in args)
    names = [n[: -len("_grad")] for n in dir(images) if n.endswith("_grad")]
    assert {"force_velocity", "force_flow", "stresslet_velocity", "stresslet_flow"} <= set(names)
    for name in names:
        kernel = getattr(images, name)
        value, *partials = getattr(images, name + "_grad")(*args, a)
        plain = np.array(kernel(*args, a))
        np.testing.assert_allclose(np.array(value), plain, rtol=0, atol=1e-13 * np.abs(plain).max())
        for k in range(4):
            tangent = tuple(jnp.full(3, float(i == k)) for i in range(4))
            want = np.array(jax.jvp(lambda *v: kernel(*v, a), args, tangent)[1])
            got = np.array(partials[k])
            np.testing.assert_allclose(
                got, want, rtol=0, atol=1e-12 * np.abs(want).max(), err_msg=f"{name} d{k}"
            )


def test_no_slip_on_the_wall():
    rng = np.random.default_rng(3)
    r = _configuration(3, 6)
    F, q = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    s = _symmetric(rng, 6)
    pts = np.c_[rng.uniform(-20, 20, (25, 2)), np.zeros(25)]
    scale = np.abs(wall.flow_from_forces(pts + [0, 0, 3.0], r, F, A, ETA)).max()
    for v in (
        wall.flow_from_forces(pts, r, F, A, ETA),
        wall.flow_from_stresslets(pts, r, s, A),
        wall.flow_from_quadrupoles(pts, r, q, A),
    ):
        assert np.abs(v).max() < 1e-14 * scale


def test_single_sphere_self_mobilities():
    a, eta = 1.3, 0.7
    for h in (1.5, 3.1, 10.0):
        r = jnp.array([[0.4, -2.0, h]])
        mu = np.asarray(wall.mobility_matrix(r, a, eta))
        q = a / h
        mu0 = 1.0 / (6 * np.pi * eta * a)
        par = mu0 * (1 - 9 / 16 * q + q**3 / 8 - q**5 / 16)
        nor = mu0 * (1 - 9 / 8 * q + q**3 / 2 - q**5 / 8)
        np.testing.assert_allclose(mu, np.diag([par, par, nor]), rtol=1e-13, atol=1e-16)
        np.testing.assert_allclose(wall.self_mobility(h, a, eta), (par, nor), rtol=1e-14)
        m6 = np.asarray(wall.rotation_mobility_matrix(r, a, eta))
        mr0 = 1.0 / (8 * np.pi * eta * a**3)
        rot = mr0 * np.diag([1 - 5 / 16 * q**3, 1 - 5 / 16 * q**3, 1 - q**3 / 8])
        np.testing.assert_allclose(m6[3:, 3:], rot, rtol=1e-13, atol=1e-16)
        # translation-rotation coupling of a sphere near a wall: (3/32) q^4 / (6 pi eta a^2)
        c = 3.0 / 32.0 * q**4 / (6 * np.pi * eta * a**2)
        coupling = np.array([[0.0, c, 0.0], [-c, 0.0, 0.0], [0.0, 0.0, 0.0]])
        np.testing.assert_allclose(m6[:3, 3:], coupling, rtol=1e-12, atol=1e-16)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mobilities_symmetric_positive_definite(seed):
    r = _configuration(seed, 12, min_sep=2.05, box=5.0, lo=1.05, hi=6.0)
    mu = np.asarray(wall.mobility_matrix(r, A, ETA))
    np.testing.assert_allclose(mu, mu.T, rtol=0, atol=1e-15)
    assert np.linalg.eigvalsh(mu).min() > 0
    m6 = np.asarray(wall.rotation_mobility_matrix(r, A, ETA))
    np.testing.assert_allclose(m6, m6.T, rtol=0, atol=1e-15)
    assert np.linalg.eigvalsh(m6).min() > 0
    rng = np.random.default_rng(seed)
    F, T = rng.normal(size=(12, 3)), rng.normal(size=(12, 3))
    np.testing.assert_allclose(
        mu @ F.ravel(), np.ravel(wall.velocity_from_forces(r, F, A, ETA)), atol=1e-14
    )
    v = np.r_[F.ravel(), T.ravel()]
    out = m6 @ v
    np.testing.assert_allclose(
        out[:36],
        np.ravel(
            wall.velocity_from_forces(r, F, A, ETA) + wall.velocity_from_torques(r, T, A, ETA)
        ),
        atol=1e-14,
    )
    np.testing.assert_allclose(
        out[36:],
        np.ravel(
            wall.angular_velocity_from_forces(r, F, A, ETA)
            + wall.angular_velocity_from_torques(r, T, A, ETA)
        ),
        atol=1e-14,
    )


@pytest.mark.parametrize(
    ("force", "where", "power"),
    [
        ((1.0, 0.0, 0.0), "away", 2),
        ((0.0, 0.0, 1.0), "away", 3),
        ((1.0, 0.0, 0.0), "along", 3),
        ((0.0, 0.0, 1.0), "along", 4),
    ],
)
def test_blake_far_field(force, where, power):
    src = np.array([[0.0, 0.0, 5.0]])
    F = np.array([force])

    def speed(d):
        p = [0.6 * d, 0.0, 0.8 * d] if where == "away" else [0.6 * d, 0.8 * d, 5.0]
        return np.linalg.norm(wall.flow_from_forces(np.array([p]), src, F, A, ETA))

    slope = np.log(speed(4e3) / speed(2e3)) / np.log(2.0)
    assert abs(slope + power) < 5e-3


def test_unbounded_limit():
    rng = np.random.default_rng(5)
    r0 = _configuration(5, 5)
    F, s, q = rng.normal(size=(5, 3)), _symmetric(rng, 5), rng.normal(size=(5, 3))
    differences = []
    for lift in (1e3, 2e3):
        r = r0 + [0.0, 0.0, lift]
        differences.append(
            [
                np.abs(
                    wall.velocity_from_forces(r, F, A, ETA)
                    - jaxfil.velocity_from_forces(r, F, A, ETA)
                ).max(),
                np.abs(
                    wall.velocity_from_stresslets(r, s, A)
                    - jaxfil.velocity_from_stresslets(r, s, A)
                ).max(),
                np.abs(
                    wall.velocity_from_quadrupoles(r, q, A)
                    - jaxfil.velocity_from_quadrupoles(r, q, A)
                ).max(),
            ]
        )
    near, far = np.array(differences)
    # the images fall off as 1 / h (force), 1 / h^2 (stresslet), 1 / h^3 (quadrupole)
    np.testing.assert_allclose(near / far, [2.0, 4.0, 8.0], rtol=2e-2)


def test_faxen_laws_bead_velocities_are_averages_of_the_flow():
    """V_n = F0 average of the whole flow at R_n (inside its own sphere the direct part of a
    force is its rigid velocity, of a stresslet zero, of a quadrupole q_n: constants), and
    Omega_n = half the vorticity there."""
    rng = np.random.default_rng(7)
    n = 4
    r = jnp.asarray(_configuration(7, n))
    F, q = jnp.asarray(rng.normal(size=(n, 3))), jnp.asarray(rng.normal(size=(n, 3)))
    s = jnp.asarray(_symmetric(rng, n))

    @jax.jit
    def averages(r, F, s, q):
        flows = (
            lambda p: wall.flow_from_forces(p[None], r, F, A, ETA)[0],
            lambda p: wall.flow_from_stresslets(p[None], r, s, A)[0],
            lambda p: wall.flow_from_quadrupoles(p[None], r, q, A)[0],
        )

        def at(x):
            faxen = [f(x) + A**2 / 6 * _lap(f, 0)(x) for f in flows]
            half_vorticity = []
            for f in flows[:2]:
                j = jax.jacfwd(f)(x)
                half_vorticity.append(
                    0.5 * jnp.array([j[2, 1] - j[1, 2], j[0, 2] - j[2, 0], j[1, 0] - j[0, 1]])
                )
            return faxen, half_vorticity

        return jax.vmap(at)(r)

    (v_f, v_s, v_q), (w_f, w_s) = averages(r, F, s, q)
    np.testing.assert_allclose(v_f, wall.velocity_from_forces(r, F, A, ETA), atol=1e-13)
    np.testing.assert_allclose(v_s, wall.velocity_from_stresslets(r, s, A), atol=1e-13)
    np.testing.assert_allclose(v_q - q, wall.velocity_from_quadrupoles(r, q, A), atol=1e-13)
    np.testing.assert_allclose(w_f, wall.angular_velocity_from_forces(r, F, A, ETA), atol=1e-13)
    np.testing.assert_allclose(w_s, wall.angular_velocity_from_stresslets(r, s, A), atol=1e-13)


def test_blocked_equals_direct():
    rng = np.random.default_rng(11)
    n = 40
    r = jnp.asarray(_configuration(11, n, min_sep=2.2, box=14.0))
    F, s = jnp.asarray(rng.normal(size=(n, 3))), jnp.asarray(_symmetric(rng, n))
    pts = jnp.asarray(np.c_[rng.uniform(-10, 10, (30, 2)), rng.uniform(0, 10, 30)])
    for fn, args in [
        (wall.velocity_from_forces, (r, F, A, ETA)),
        (wall.velocity_from_stresslets, (r, s, A)),
        (wall.flow_from_forces, (pts, r, F, A, ETA)),
        (wall.flow_from_stresslets, (pts, r, s, A)),
    ]:
        np.testing.assert_allclose(fn(*args, block_size=7), fn(*args, block_size=0), atol=1e-14)


def test_point_particle_limit_has_no_faxen_terms():
    """`faxen=False`: Blake's tensor (Oseen + image) and point force dipoles."""
    rng = np.random.default_rng(2)
    r = _configuration(2, 4)
    F, s = rng.normal(size=(4, 3)), _symmetric(rng, 4)
    for x_n, x_m in [(0, 1), (2, 3)]:
        mu_point = wall.velocity_from_forces(r, np.eye(4)[x_m][:, None] * F, A, ETA, faxen=False)
        H = np.asarray(_blake_image(jnp.asarray(r[x_n]), jnp.asarray(r[x_m])))
        d = r[x_n] - r[x_m]
        G = np.eye(3) / np.linalg.norm(d) + np.outer(d, d) / np.linalg.norm(d) ** 3
        np.testing.assert_allclose(mu_point[x_n], (G + H) @ F[x_m] / (8 * np.pi * ETA), rtol=1e-12)
    v = wall.velocity_from_stresslets(r, s, A, faxen=False)
    dip = np.zeros((4, 3))
    for n in range(4):
        for m in range(4):
            t = np.asarray(
                jax.jacfwd(_blake_image, argnums=1)(jnp.asarray(r[n]), jnp.asarray(r[m]))
            )
            if n != m:
                d = r[n] - r[m]
                t = t + np.asarray(jax.jacfwd(lambda y, x=r[n]: _oseen(x - y))(jnp.asarray(r[m])))
            dip[n] += 7 / 6 * A**3 * np.einsum("ijk,jk->i", t, s[m])
    np.testing.assert_allclose(v, dip, rtol=1e-11, atol=1e-15)


def test_a_pusher_is_drawn_to_the_wall_when_parallel_and_pushed_off_when_normal():
    r = jnp.array([[0.0, 0.0, 4.0]])
    for t, sign in (((1.0, 0.0, 0.0), -1.0), ((0.0, 0.0, 1.0), 1.0)):
        t = np.array(t)
        s = 0.2 * (np.outer(t, t) - np.eye(3) / 3)[None]
        v = np.asarray(wall.velocity_from_stresslets(r, s, A))[0]
        assert np.sign(v[2]) == sign and abs(v[0]) + abs(v[1]) < 1e-16
        assert np.sign(np.asarray(wall.velocity_from_stresslets(r, -s, A))[0, 2]) == -sign


def _half_plane_flux(flow, c, e, y0=0.0, n_rho=160, n_phi=96, scale=12.0):
    """Quadrature of e . u over the half-plane {x . e = c, z > 0} (e horizontal): polar
    coordinates about its foot (rho mapped to [0, 1) by rho = L t / (1 - t)), Gauss-Legendre
    in t and in the angle from the wall."""
    t, wt = np.polynomial.legendre.leggauss(n_rho)
    t, wt = 0.5 * (t + 1), 0.5 * wt
    rho, drho = scale * t / (1 - t), scale * wt / (1 - t) ** 2
    phi, wp = np.polynomial.legendre.leggauss(n_phi)
    phi, wp = 0.5 * np.pi * (phi + 1), 0.5 * np.pi * wp
    e = np.asarray(e, float) / np.linalg.norm(e)
    side = np.array([-e[1], e[0], 0.0])
    rr, pp = np.meshgrid(rho, phi, indexing="ij")
    pts = (
        c * e[None]
        + (y0 + (rr * np.cos(pp)).ravel())[:, None] * side[None]
        + (rr * np.sin(pp)).ravel()[:, None] * np.array([0.0, 0.0, 1.0])
    )
    u = np.asarray(flow(jnp.asarray(pts))) @ e
    return float(np.sum(u.reshape(rr.shape) * rr * drho[:, None] * wp[None, :]))


def test_volume_flux_equals_quadrature_of_the_flow_over_any_half_plane():
    """Two routes to the pumped flux: the closed form (F_e h / (pi eta) per force, 28a^3/3
    e.s.z per stresslet, nothing from quadrupoles) against quadrature of the flows over
    half-planes standing on the wall, at two positions and in two directions (the same flux
    through each: incompressibility and no-slip)."""
    rng = np.random.default_rng(3)
    r = jnp.asarray(_configuration(4, 6, box=4.0, lo=1.6, hi=7.0))
    f = jnp.asarray(rng.normal(size=(6, 3)))
    s = jnp.asarray(_symmetric(rng, 6))
    q = jnp.asarray(rng.normal(size=(6, 3)))
    for e in ((1.0, 0.0, 0.0), (0.6, -0.8, 0.0)):
        exact_f = float(wall.volume_flux(r, f, None, A, ETA, e))
        exact_s = float(wall.volume_flux(r, 0 * f, s, A, ETA, e))
        np.testing.assert_allclose(
            wall.volume_flux(r, f, s, A, ETA, e), exact_f + exact_s, rtol=1e-14
        )
        for c in (-9.0, 13.0):  # planes clear of every sphere (|x.e| < 3.6 at the centres)
            quad_f = _half_plane_flux(lambda p: wall.flow_from_forces(p, r, f, A, ETA), c, e)
            quad_s = _half_plane_flux(lambda p: wall.flow_from_stresslets(p, r, s, A), c, e)
            quad_q = _half_plane_flux(lambda p: wall.flow_from_quadrupoles(p, r, q, A), c, e)
            np.testing.assert_allclose(quad_f, exact_f, rtol=1e-11)  # quadrature: 2e-13
            np.testing.assert_allclose(quad_s, exact_s, rtol=1e-11)
            assert abs(quad_q) < 1e-12 * np.abs(q).max() * A**3  # a source doublet pumps none
    assert abs(exact_f) > 0.1 and abs(exact_s) > 0.1
    # one Stokeslet: Liron's F h / (pi eta)
    one = jnp.array([[0.0, 0.0, 3.0]])
    np.testing.assert_allclose(
        wall.volume_flux(one, jnp.array([[2.0, 0.0, 0.0]]), None, A, ETA), 6.0 / (np.pi * ETA)
    )
    with pytest.raises(ValueError, match="horizontal"):
        wall.volume_flux(r, f, None, A, ETA, (1.0, 0.0, 0.1))


def test_bad_input_names_the_bead():
    r = np.array([[0.0, 0.0, 3.0], [0.0, 4.0, 0.9]])
    with pytest.raises(ValueError, match="bead 1 .* z = 0.9"):
        wall.mobility_matrix(r, A, ETA)
    with pytest.raises(ValueError, match="field point 0 .*below the wall"):
        wall.flow_from_forces(np.array([[0.0, 0.0, -1.0]]), r[:1], np.ones((1, 3)), A, ETA)


# ----------------------------------------------------------------------------------------------
# PyStokes 2.3.2 `pystokes.wallBounded` (data from tests/data/make_pystokes_wall_reference.py).


def _pystokes_cases():
    ref = np.load(REFERENCE)
    return ref, [{k[5:]: ref[k] for k in ref.files if k.startswith(f"cfg{i}_")} for i in (0, 1)]


def test_pystokes_flows_where_the_formulas_coincide():
    """`flowField1s` is ours to round-off; `flowField3t(D)` is ours with `q = 2 a^2 D / 5`
    (twice the normalisation of PyStokes's own unbounded 3t flow, `q = a^2 D / 5`), over the
    whole field, wall points included."""
    _, cases = _pystokes_cases()
    for c in cases:
        r, a, eta, pts = c["positions"], float(c["radius"]), float(c["eta"]), c["field_points"]
        scale = np.abs(c["flowField1s"]).max()
        np.testing.assert_allclose(
            wall.flow_from_forces(pts, r, c["F"], a, eta), c["flowField1s"], atol=1e-12 * scale
        )
        ours = wall.flow_from_quadrupoles(pts, r, 2 * a**2 * c["D"] / 5, a)
        np.testing.assert_allclose(ours, c["flowField3t"], atol=1e-12 * np.abs(ours).max())


def test_pystokes_self_terms():
    """One sphere above the wall: mobilityTT, RR, TR, RT equal ours (PyStokes's PI literal is
    3.14159265359); the self images of propulsionT2s and propulsionT3t have our form with
    PyStokes's normalisations: 5/(7a) of our 2s (our 7a^3/6 is the paper's prefactor, 5a^3/6
    the isolated sphere's, and PyStokes's 2s strength is a times ours, as in its unbounded
    routines) and q = D / 5 for 3t."""
    ref, _ = _pystokes_cases()
    a, eta, h = float(ref["single_radius"]), float(ref["single_eta"]), float(ref["single_height"])
    r = jnp.array([[0.0, 0.0, h]])
    eye = np.eye(3)

    def columns(fn, sources):
        return np.stack([np.asarray(fn(src))[0] for src in sources], axis=1)

    rtol = 1e-11
    for name, fn in [
        ("mobilityTT", wall.velocity_from_forces),
        ("mobilityRR", wall.angular_velocity_from_torques),
        ("mobilityTR", wall.velocity_from_torques),
        ("mobilityRT", wall.angular_velocity_from_forces),
    ]:
        ours = columns(lambda source, fn=fn: fn(r, source[None], a, eta), eye)
        np.testing.assert_allclose(ours, ref[f"single_{name}"], rtol=rtol, atol=1e-15, err_msg=name)
    # PyStokes's 2s packing: Sxx, Syy, Sxy, Sxz, Syz with Szz = -(Sxx + Syy)
    basis = []
    for j in range(5):
        s = np.zeros((3, 3))
        if j < 2:
            s[j, j], s[2, 2] = 1.0, -1.0
        else:
            p, q = [(0, 1), (0, 2), (1, 2)][j - 2]
            s[p, q] = s[q, p] = 1.0
        basis.append(s)
    ours_2s = columns(lambda s: wall.velocity_from_stresslets(r, s[None], a), basis)
    np.testing.assert_allclose(
        5 / (7 * a) * ours_2s, ref["single_propulsionT2s"], rtol=rtol, atol=1e-15
    )
    ours_3t = columns(lambda d: wall.velocity_from_quadrupoles(r, d[None] / 5, a), eye)
    np.testing.assert_allclose(ours_3t, ref["single_propulsionT3t"], rtol=rtol, atol=1e-15)


def test_pystokes_pair_terms_where_they_differ():
    """Documented differences, asserted so that they are not mistaken for references:
    PyStokes 2.3.2's wall `flowField2s` does not vanish on the wall (its 2s image system is
    incomplete), and its `mobilityTT` pair terms differ from the Rotne-Prager-Blake tensor
    (ours equals F0_x F0_y of Blake's tensor, checked by autodiff above) by 1e-3 of their
    size, while both agree on the self terms (above). Their far fields agree: the relative
    difference of the whole TT velocity is below 2e-3 here."""
    _, cases = _pystokes_cases()
    for c in cases:
        r, a, eta, pts = c["positions"], float(c["radius"]), float(c["eta"]), c["field_points"]
        on_wall = pts[:, 2] == 0.0
        assert on_wall.sum() >= 4
        assert np.abs(c["flowField2s"][on_wall]).max() > 1e-3 * np.abs(c["flowField2s"]).max()
        assert np.abs(wall.flow_from_stresslets(pts, r, c["S"], a)[on_wall]).max() < 1e-15
        ours = np.asarray(wall.velocity_from_forces(r, c["F"], a, eta))
        rel = np.abs(ours - c["mobilityTT"]).max() / np.abs(ours).max()
        assert 1e-5 < rel < 2e-3
