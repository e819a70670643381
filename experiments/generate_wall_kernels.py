"""Generate `jaxfil/_wall_images.py`: the image parts of the wall kernels, in closed form.

The Green's function of Stokes flow above a plane no-slip wall at z = 0 (Blake 1971) is
`G^B(x, y) = G(x - y) + H(x, y)`, with the image part, written with `R = x - y*`,
`y* = (y1, y2, -y3)`, `h = y3` the height of the point force and `M = diag(1, 1, -1)`,

    H_ij = -G_ij(R) + 2 h M_jk d/dR_k [ h R_i / |R|^3 - (delta_i3 / |R| + R_i R_3 / |R|^3) ].

Derivatives with respect to the field point are `d/dx_k = d/dR_k`; with respect to the source
point (through both `R` and `h`) `d/dy_1 = -d/dR_1`, `d/dy_2 = -d/dR_2`,
`d/dy_3 = d/dR_3 + d/dh`. Every wall kernel of `jaxfil.wall` is the unbounded kernel of
`jaxfil._hydro` (the `G(x - y)` part, with its overlap corrections) plus the same Faxen operators
applied to `H`:

    force -> bead velocity        (1 / 8 pi eta) F0_x F0_y H . F        (Rotne-Prager-Blake)
    force -> flow                 (1 / 8 pi eta) F0_y H . F
    stresslet -> bead velocity    (7 a^3 / 6) F0_x F1_y d/dy_k H_ij s_jk
    stresslet -> flow             (7 a^3 / 6) F1_y d/dy_k H_ij s_jk
    quadrupole -> bead velocity   -(a^3 / 4) F0_x lap_y H . q
    quadrupole -> flow            -(a^3 / 4) lap_y H . q
    torque -> bead velocity       (1 / 8 pi eta) F0_x (1/2) eps_jkl d/dy_k H_il T_j
    force -> bead rotation        (1 / 8 pi eta) (1/2) eps_ikl d/dx_k F0_y H_lj F_j
    torque -> bead rotation       (1 / 8 pi eta) (1/4) eps_imn d/dx_m eps_jkl d/dy_k H_nl T_j
    stresslet -> bead rotation    (7 a^3 / 6) (1/2) eps_imn d/dx_m F1_y d/dy_k H_nj s_jk

(a bead's velocity is the F0 average of the flow it sits in, its rotation half the vorticity at
its centre, Faxen's laws; the flow of a rotating sphere is the rotlet itself)

with `F0 = 1 + a^2/6 lap`, `F1 = 1 + a^2/10 lap` (CONVENTIONS). The stresslet kernels are
contracted with the six independent components of a symmetric `s`
(`xx, yy, zz, xy, xz, yz`). Exact rational expressions, common subexpressions shared
(`sympy.cse`); `tests/test_wall.py` checks every one against automatic differentiation of
Blake's tensor written out above, and the self terms against the known single-sphere results.

Run from the project root (needs `sympy`, which jaxfil itself does not):

    python experiments/generate_wall_kernels.py
"""

import pathlib
import time

import sympy as sp

R1, R2, R3, h, a = sp.symbols("R1 R2 R3 h a", positive=True)
R = (R1, R2, R3)
BASE = R1**2 + R2**2 + R3**2
rho = sp.sqrt(BASE)
M = (1, 1, -1)
SYM = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))  # components of a symmetric s


def delta(i, j):
    return 1 if i == j else 0


def G(i, j):
    return delta(i, j) / rho + R[i] * R[j] / rho**3


def H(i, j):
    inner = h * R[i] / rho**3 - (delta(i, 2) / rho + R[i] * R[2] / rho**3)
    return -G(i, j) + 2 * h * M[j] * sp.diff(inner, R[j])


def dx(f, k):
    return sp.diff(f, R[k])


def dy(f, k):
    return -sp.diff(f, R[k]) if k < 2 else sp.diff(f, R[2]) + sp.diff(f, h)


def lap_x(f):
    return sum(dx(dx(f, k), k) for k in range(3))


def lap_y(f):
    return sum(dy(dy(f, k), k) for k in range(3))


def faxen(f, c, d):
    """`(1 + c lap)` with `lap = d` (a Laplacian operator)."""
    return f + c * d(f)


def eps(i, j, k):
    return sp.LeviCivita(i, j, k)


def contract_symmetric(t):
    """`t[i][j][k] s_jk` for symmetric `s` -> rows `i`, columns the six components."""
    out = []
    for i in range(3):
        row = []
        for j, k in SYM:
            row.append(t[i][j][k] if j == k else t[i][j][k] + t[i][k][j])
        out.append(row)
    return out


def kernels():
    Hm = [[H(i, j) for j in range(3)] for i in range(3)]
    f0x = lambda f: faxen(f, a**2 / 6, lap_x)  # noqa: E731
    f0y = lambda f: faxen(f, a**2 / 6, lap_y)  # noqa: E731
    f1y = lambda f: faxen(f, a**2 / 10, lap_y)  # noqa: E731
    out = {}
    out["force_velocity"] = [[f0x(f0y(Hm[i][j])) for j in range(3)] for i in range(3)]
    out["force_flow"] = [[f0y(Hm[i][j]) for j in range(3)] for i in range(3)]
    dyh = [[[dy(Hm[i][j], k) for k in range(3)] for j in range(3)] for i in range(3)]
    s_flow = [[[f1y(dyh[i][j][k]) for k in range(3)] for j in range(3)] for i in range(3)]
    out["stresslet_flow"] = contract_symmetric(s_flow)
    out["stresslet_velocity"] = contract_symmetric(
        [[[f0x(s_flow[i][j][k]) for k in range(3)] for j in range(3)] for i in range(3)]
    )
    ly = [[lap_y(Hm[i][j]) for j in range(3)] for i in range(3)]
    out["quadrupole_flow"] = ly
    out["quadrupole_velocity"] = [[f0x(ly[i][j]) for j in range(3)] for i in range(3)]
    # rotlet image: v_i = (1/2) eps_jkl d/dy_k H_il T_j  ->  matrix [i][j]
    rot = [
        [
            sum(
                eps(j, k, l) * dyh[i][l][k] / 2
                for k in range(3)
                for l in range(3)  # noqa: E741
            )
            for j in range(3)
        ]
        for i in range(3)
    ]
    out["torque_velocity"] = [[f0x(rot[i][j]) for j in range(3)] for i in range(3)]
    fy = out["force_flow"]
    out["force_rotation"] = [
        [
            sum(eps(i, k, l) * dx(fy[l][j], k) / 2 for k in range(3) for l in range(3))  # noqa: E741
            for j in range(3)
        ]
        for i in range(3)
    ]
    out["torque_rotation"] = [
        [
            sum(eps(i, m, n) * dx(rot[n][j], m) / 2 for m in range(3) for n in range(3))
            for j in range(3)
        ]
        for i in range(3)
    ]
    sf = s_flow
    curl = [
        [
            [
                sum(eps(i, m, n) * dx(sf[n][j][k], m) / 2 for m in range(3) for n in range(3))
                for k in range(3)
            ]
            for j in range(3)
        ]
        for i in range(3)
    ]
    out["stresslet_rotation"] = contract_symmetric(curl)
    return out


IR = sp.Symbol("ir", positive=True)  # 1 / |R|


def _powers_of_ir(expr):
    def repl(p):
        return IR ** sp.Integer(-2 * p.exp)

    return expr.replace(lambda e: e.is_Pow and e.base == BASE, repl)


def _collected(matrix):
    # expanded, then collected in powers of 1/|R|: half the operations of the expanded form
    return [sp.collect(sp.expand(_powers_of_ir(e)), IR) for row in matrix for e in row]


def _derivative(expr, v):
    """d expr / d v of an expression in `ir` = 1/|R| (d ir/dR_k = -R_k ir^3), collected."""
    out = sp.diff(expr, v)
    if v in R:
        out = out + sp.diff(expr, IR) * (-v * IR**3)
    return sp.collect(sp.expand(out), IR)


def emit(name, matrix, doc, grad=False):
    flat = _collected(matrix)
    rows = len(matrix)
    cols = len(matrix[0])
    blocks = [flat]
    if grad:
        # the value and its four derivatives, d/dR1, d/dR2, d/dR3, d/dh, sharing subexpressions
        # (about 4x the operations of the value; forward mode through it costs about 7x per
        # direction)
        blocks += [[_derivative(e, v) for e in flat] for v in (R1, R2, R3, h)]
        flat = [e for block in blocks for e in block]
    reps, reduced = sp.cse(flat, symbols=sp.numbered_symbols("t"), optimizations="basic")
    lines = [
        f"def {name}(R1, R2, R3, h, a):",
        f'    """{doc}"""',
        "    ir = 1.0 / jnp.sqrt(R1 * R1 + R2 * R2 + R3 * R3)",
    ]
    for sym, e in reps:
        lines.append(f"    {sym} = {sp.pycode(e)}")
    entries = [sp.pycode(e) for e in reduced]

    def matrix_lines(block, indent):
        out = []
        for i in range(rows):
            start = block * rows * cols + i * cols
            out.append(f"{indent}({', '.join(entries[start : start + cols])}),")
        return out

    lines.append("    return (")
    if grad:
        for block in range(len(blocks)):
            lines.append("        (")
            lines.extend(matrix_lines(block, "            "))
            lines.append("        ),")
    else:
        lines.extend(matrix_lines(0, "        "))
    lines.append("    )")
    return "\n".join(lines), len(reps)


GRADIENTS = (
    "force_velocity",
    "force_flow",
    "stresslet_velocity",
    "stresslet_flow",
    "quadrupole_velocity",
)
GRAD_DOC = " With its derivatives: `(K, dK/dR1, dK/dR2, dK/dR3, dK/dh)`, each as `{0}` returns it."


DOCS = {
    "force_velocity": "`F0_x F0_y H` (3, 3): Rotne-Prager-Blake image part, without 1/(8 pi eta).",
    "force_flow": "`F0_y H` (3, 3): flow of a force's image, without 1/(8 pi eta).",
    "stresslet_velocity": (
        "`F0_x F1_y d_yk H_ij`, (3, 6) on `s` (xx, yy, zz, xy, xz, yz); times 7a^3/6."
    ),
    "stresslet_flow": "`F1_y d_yk H_ij`, (3, 6) on `s` (xx, yy, zz, xy, xz, yz); times 7a^3/6.",
    "quadrupole_velocity": "`F0_x lap_y H` (3, 3); times -a^3/4.",
    "quadrupole_flow": "`lap_y H` (3, 3); times -a^3/4.",
    "torque_velocity": "`F0_x (1/2) eps_jkl d_yk H_il` (3, 3) on `T_j`; without 1/(8 pi eta).",
    "force_rotation": "`(1/2) curl_x F0_y H` (3, 3) on `F_j`; without 1/(8 pi eta).",
    "torque_rotation": "`(1/2) curl_x` of the rotlet image (3, 3) on `T_j`; without 1/(8 pi eta).",
    "stresslet_rotation": "`(1/2) curl_x F1_y d_yk H_ij`, (3, 6) on `s`; times 7a^3/6.",
}


def main():
    start = time.perf_counter()
    ks = kernels()
    body = []
    jobs = [(name, matrix, DOCS[name], False) for name, matrix in ks.items()]
    jobs += [
        (f"{name}_grad", ks[name], DOCS[name] + GRAD_DOC.format(name), True) for name in GRADIENTS
    ]
    for name, matrix, doc, grad in jobs:
        code, n = emit(name, matrix, doc, grad)
        body.append(code)
        print(f"{name}: {n} subexpressions ({time.perf_counter() - start:.1f} s)")
    header = (
        '"""Image parts of the kernels of spheres above a no-slip wall, in closed form.\n\n'
        "GENERATED by `experiments/generate_wall_kernels.py` (see its docstring for the\n"
        "formulas); "
        "do not edit. Arguments: `R = x - y*` (field point minus the mirror image of the source,\n"
        "`y* = (y1, y2, -y3)`), `h = y3` the source's height, `a` the sphere radius; any\n"
        "broadcastable arrays. Each function returns a tuple of rows of a tuple of entries.\n"
        '"""\n\n# ruff: noqa\n\nimport jax.numpy as jnp\n\n'
    )
    path = pathlib.Path(__file__).resolve().parents[1] / "jaxfil" / "_wall_images.py"
    path.write_text(header + "\n\n\n".join(body) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
