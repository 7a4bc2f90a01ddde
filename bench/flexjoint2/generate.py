#!/usr/bin/env python3
"""Generates the C right-hand side of the 2-link flexible-joint robot in closed loop
with integrator backstepping, by sympy (common-subexpression elimination + ccode).

Robot: section 4 of Z. Sun, S. S. Ge and T. H. Lee, "Stabilization of underactuated
mechanical systems: a non-regular backstepping approach", (22)-(23) with the
parameters of Table 1 except the stiffness k2 of joint 2, which stays a symbol (a
runtime parameter: nrfl's scenarios/flexjoint2-stiffness.toml sweeps it):
  M qdd + N = [0; I] tau,  q = (q11, q12, q21, q22) (links q1*, motors q2*),
  M = [[p1 + p2 cos^2 q12, 0, 0, p4], [0, p3, 0, 0], [0, 0, p5, 0], [p4, 0, 0, p6]],
  N = (C1 qd1 + Ke (q1 - q2) + Gamma1, Ke (q2 - q1)), Gamma1 = (0, p7 cos q12).

Controller: the nonregular partial feedback (29)-(30) with the torque (32) and the chain
(31)/(33), both as corrected in nrfl's docs/errata.md (E002-C1: eta1 = k2/p3; E002-C2:
M3 [1; 0] v), so the closed loop is the chain of double integrators
  q11'' = q12,  q12'' = rho1 + eta1 q22,  q22'' = rho2 + eta2 q21,  q21'' = v,
and integrator backstepping with every gain c_i = 4 on its first-order form
xi_j' = F_j + G_j xi_{j+1} (xi_9 = v):
  z_j = xi_j - alpha_{j-1},  alpha_j = (-c z_j - F_j + d/dt alpha_{j-1} - G_{j-1} z_{j-1}) / G_j,
  v = alpha_8, which gives V = sum z_j^2 / 2 with V' = -sum c z_j^2.
  --law scaled:   the chain scaled to unit couplings first (xi~ = diag(1,1,1,1,eta1,eta1,
                  eta1 eta2, eta1 eta2) xi), as nrfl's `backstepping` controller does;
  --law unscaled: the chain as it stands (couplings eta1 = k2/p3, eta2 = k1/p4), as nrfl's
                  `triangular-backstepping` with scaled = false.
The derivatives d/dt alpha_{j-1} are taken symbolically along the chain, in its
coordinates X (then X = scale * xi is substituted). The generated
function evaluates the robot model and the torque, as a closed-loop simulation does (not
the chain form above); the script checks numerically, in 30- to 50-digit arithmetic,
that the two agree and that V' = -c sum z_j^2 along the generated right-hand side.

  python3 bench/flexjoint2/generate.py [--law scaled|unscaled] [--out FILE]

Writes fj2_rhs_<law>.h beside this script (or FILE). Needs sympy (pip install sympy).
"""
import argparse
import os
import random
import sys
import time

try:
    import sympy as sp
except ImportError:
    sys.exit("error: this generator needs sympy: python3 -m pip install sympy")

HERE = os.path.dirname(os.path.abspath(__file__))
R = sp.Rational
# Table 1 (k2 symbolic)
P = dict(p1=R(3, 2), p2=R(1, 2), p3=R(2), p4=R(1, 5), p5=R(1), p6=R(1), p7=R(50), k1=R(100))
GAIN = 4


def derive(law):
    q11, q12, q21, q22, w11, w12, w21, w22, k2 = sp.symbols("q11 q12 q21 q22 w11 w12 w21 w22 k2", real=True)
    p1, p2, p3, p4, p5, p6, p7, k1 = (P[k] for k in ("p1", "p2", "p3", "p4", "p5", "p6", "p7", "k1"))
    s2 = sp.sin(2 * q12)
    # (33): the drifts of the chain (31)
    rho1 = -(p2 * w11**2 * s2 + 2 * k2 * q12 + 2 * p7 * sp.cos(q12)) / (2 * p3)
    rho2 = -(-p2 * w11 * w12 * s2 + k1 * q11 + q12 * (p1 + p2 * sp.cos(q12)**2)) / p4
    eta1, eta2 = k2 / p3, k1 / p4  # (31) corrected: eta1 = k2 (d3 - d2^2/d1) = k2/p3
    xi = [q11, w11, q12, w12, q22, w22, q21, w21]
    v_sym = sp.Symbol("v")
    # the first-order chain X_j' = F_j + G_j X_{j+1} (X_9 = v) in its own coordinates
    # X = scale * xi; F depends on X_1..X_4 = xi_1..xi_4 (scale 1) only
    F = [0, 0, 0, rho1, 0, rho2, 0, 0]
    G = [1, 1, 1, eta1, 1, eta2, 1, 1]
    scale = [1] * 8
    if law == "scaled":
        scale = [1, 1, 1, 1, eta1, eta1, eta1 * eta2, eta1 * eta2]
        F = [f * s for f, s in zip(F, scale)]
        G = [1] * 7 + [eta1 * eta2]
    X = xi[:4] + list(sp.symbols("X5:9", real=True))
    X_dot = [F[j] + G[j] * (X[j + 1] if j < 7 else v_sym) for j in range(8)]
    # backstepping, step by step; d/dt alpha_{j-1} along the chain, in X (smaller
    # expressions than in xi: k2 then enters through F and G only)
    alpha, z_prev, G_prev = sp.Integer(0), sp.Integer(0), sp.Integer(0)
    zs = []
    for j in range(8):
        z = X[j] - alpha
        alpha_dot = sum(sp.diff(alpha, s) * d for s, d in zip(X, X_dot))
        assert not alpha_dot.has(v_sym)  # alpha_{j-1} depends on X_1..X_{j-1} only
        alpha = (-GAIN * z - F[j] + alpha_dot - G_prev * z_prev) / G[j]
        z_prev, G_prev = z, G[j]
        zs.append(z)
    to_xi = {X[k]: scale[k] * xi[k] for k in range(4, 8)}
    v = alpha.subs(to_xi)
    zs = [z.subs(to_xi) for z in zs]
    # the torque (32), corrected, in the explicit form printed after Table 1
    c12 = sp.cos(q12)
    tau1 = k1 * q21 - k1 * q11 + p5 * v
    tau2 = -(p2 * p6 * q12 * c12**2 - p2 * p6 * w11 * w12 * s2 + k2 * p4 * q12 + p6 * p1 * q12 - k2 * p4 * q22
             + p6 * k1 * q11 - p6 * k1 * q21 - p4**2 * q12) / p4
    # the robot (22)-(23): M qdd = [0; I] tau - N
    m11 = p1 + p2 * c12**2
    M = sp.Matrix([[m11, 0, 0, p4], [0, p3, 0, 0], [0, 0, p5, 0], [p4, 0, 0, p6]])
    C1qd = sp.Matrix([-p2 * s2 * w11 * w12, p2 * s2 * w11**2 / 2])  # C1 qd1 of section 4
    N = sp.Matrix([C1qd[0] + k1 * (q11 - q21), C1qd[1] + k2 * (q12 - q22) + p7 * c12,
                   k1 * (q21 - q11), k2 * (q22 - q12)])
    forces = sp.Matrix([0, 0, tau1, tau2]) - N
    # block solve: q12 and q21 decouple; (q11, q22) through the 2x2 block [[m11, p4], [p4, p6]]
    det = m11 * p6 - p4**2
    qdd = [(p6 * forces[0] - p4 * forces[3]) / det, forces[1] / p3, forces[2] / p5,
           (m11 * forces[3] - p4 * forces[0]) / det]
    assert sp.simplify(M * sp.Matrix(qdd) - forces) == sp.zeros(4, 1)
    state = [q11, q12, q21, q22, w11, w12, w21, w22]
    rhs = [w11, w12, w21, w22, *qdd]
    chain = {"qdd": [q12, rho1 + eta1 * q22, v_sym, rho2 + eta2 * q21], "z": zs}
    return state, k2, rhs, [tau1, tau2], v, v_sym, chain


def check_closed_loop(state, k2, rhs, v, v_sym, chain):
    """Second route: under the torque the robot must follow the chain (31)/(33)."""
    rng = random.Random(7)
    worst = 0.0
    for _ in range(5):
        sub = {s: sp.Float(rng.uniform(-1, 1), 30) for s in state}
        sub[k2] = sp.Float(rng.uniform(5, 400), 30)
        vv = v.evalf(30, subs=sub)
        sub_v = dict(sub)
        sub_v[v_sym] = vv
        for got, want in zip(rhs[4:], chain["qdd"]):
            g, w = got.evalf(30, subs=sub), want.evalf(30, subs=sub_v)
            worst = max(worst, float(abs(g - w) / max(1, abs(w))))
    if worst > 1e-20:
        sys.exit(f"error: the closed loop does not reduce to the chain (31): relative mismatch {worst:g}")
    return worst


def check_lyapunov(state, k2, rhs, chain):
    """Third route, the design's claim along the generated closed loop: with
    V = sum z_j^2 / 2, dV/dt = -c sum z_j^2. dV/dt by a central difference along the
    generated right-hand side f, V(x + e f) - V(x - e f) over 2e, in 50-digit
    arithmetic (e = 1e-15: truncation ~1e-30). Returns the largest relative mismatch."""
    import mpmath
    mpmath.mp.dps = 50
    args = [*state, k2]
    f = sp.lambdify(args, rhs, "mpmath")
    V = sp.lambdify(args, sum(z**2 for z in chain["z"]) / 2, "mpmath")
    zsq = sp.lambdify(args, sum(z**2 for z in chain["z"]), "mpmath")
    rng = random.Random(11)
    worst = 0.0
    for _ in range(5):
        x = [mpmath.mpf(rng.uniform(-1, 1)) for _ in state]
        kk = mpmath.mpf(rng.uniform(5, 400))
        fx, e = f(*x, kk), mpmath.mpf("1e-15")
        xp = [a + e * b for a, b in zip(x, fx)]
        xm = [a - e * b for a, b in zip(x, fx)]
        dv = (V(*xp, kk) - V(*xm, kk)) / (2 * e)
        want = -GAIN * zsq(*x, kk)
        worst = max(worst, float(abs(dv - want) / abs(want)))
    if worst > 1e-20:
        sys.exit(f"error: dV/dt != -c sum z^2 along the generated closed loop: relative mismatch {worst:g}")
    return worst


def emit(law, state, k2, rhs, u, out):
    t0 = time.time()
    exprs = rhs + u
    reps, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("t"), optimizations="basic")
    ops = sum(sp.count_ops(e) for _, e in reps) + sum(sp.count_ops(e) for e in reduced)
    lines = [
        f"/* GENERATED by bench/flexjoint2/generate.py --law {law}; do not edit (regenerate instead).",
        " * Closed-loop right-hand side of the 2-link flexible-joint robot of Sun, Ge and Lee,",
        " * \"Stabilization of underactuated mechanical systems: a non-regular backstepping approach\",",
        f" * section 4 (Table 1 but k2), under integrator backstepping (c_i = {GAIN}, law: {law}).",
        f" * sympy {sp.__version__} cse: {len(reps)} temporaries, {ops} operations after cse (sympy count_ops).",
        " * x = [q11, q12, q21, q22, dq11, dq12, dq21, dq22]; writes dx[8] and the torques u[2]. */",
        f"#define FJ2_LAW \"{law}\"",
        f"#define FJ2_OPS_AFTER_CSE {ops}",
        f"#define FJ2_CSE_TEMPORARIES {len(reps)}",
        "static inline void fj2_rhs(const double *restrict x, const double k2, double *restrict dx, double *restrict u) {",
    ]
    names = ["q11", "q12", "q21", "q22", "w11", "w12", "w21", "w22"]
    for i, n in enumerate(names):
        lines.append(f"    const double {n} = x[{i}];")
    for sym, e in reps:
        lines.append(f"    const double {sym} = {sp.ccode(e)};")
    for i, e in enumerate(reduced[:8]):
        lines.append(f"    dx[{i}] = {sp.ccode(e)};")
    for i, e in enumerate(reduced[8:]):
        lines.append(f"    u[{i}] = {sp.ccode(e)};")
    lines.append("}")
    with open(out, "w") as f:
        f.write("\n".join(lines) + "\n")
    return len(reps), ops, time.time() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--law", choices=["scaled", "unscaled"], default="scaled")
    ap.add_argument("--out", help="output header (default: fj2_rhs_<law>.h beside this script)")
    a = ap.parse_args()
    out = a.out or os.path.join(HERE, f"fj2_rhs_{a.law}.h")
    t0 = time.time()
    state, k2, rhs, u, v, v_sym, chain = derive(a.law)
    worst = check_closed_loop(state, k2, rhs, v, v_sym, chain)
    worst_v = check_lyapunov(state, k2, rhs, chain)
    t1 = time.time()
    n_tmp, ops, t_cse = emit(a.law, state, k2, rhs, u, out)
    print(f"{os.path.relpath(out)}: law {a.law}, {n_tmp} cse temporaries, {ops} operations after cse; "
          f"closed loop = chain (31) to {worst:.1e}, dV/dt = -c sum z^2 to {worst_v:.1e}; derivation {t1 - t0:.1f} s, cse {t_cse:.1f} s")


if __name__ == "__main__":
    main()
