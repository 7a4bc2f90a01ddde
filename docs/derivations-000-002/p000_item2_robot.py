# Paper 000, item 2: flexible-joint robot (17)-(19), Assumption 4, (20)-(27).
# Builds the PRINTED formulas and checks them against the true dynamics.
import sympy as sp, random, sys
n = int(sys.argv[1]) if len(sys.argv) > 1 else 2
q1 = sp.Matrix(sp.symbols(f'q1_1:{n+1}')); q1d = sp.Matrix(sp.symbols(f'q1d_1:{n+1}'))
q2 = sp.Matrix(sp.symbols(f'q2_1:{n+1}')); q2d = sp.Matrix(sp.symbols(f'q2d_1:{n+1}'))
k = sp.symbols(f'k1:{n+1}', positive=True); Ke = sp.diag(*k)
w, v = sp.symbols('w v')     # w = u1 (free), v = new input
if n == 2:   # planar 2R arm: configuration dependent, non-diagonal M1
    a1, a2, a3 = sp.Rational(3), sp.Rational(1, 2), sp.Rational(1)
    c2 = sp.cos(q1[1])
    M1 = sp.Matrix([[a1 + 2*a2*c2, a3 + a2*c2], [a3 + a2*c2, a3]])
    G1 = sp.Matrix([5*sp.cos(q1[0]) + 2*sp.cos(q1[0] + q1[1]), 2*sp.cos(q1[0] + q1[1])])
else:        # n = 3: constant but full M1 (keeps expression swell manageable), nonlinear gravity
    M1 = sp.Matrix([[4, 1, sp.Rational(1, 2)], [1, 3, sp.Rational(1, 3)], [sp.Rational(1, 2), sp.Rational(1, 3), 2]])
    G1 = sp.Matrix([3*sp.sin(q1[0]), 2*sp.sin(q1[1]) + q1[2]**3/5, sp.sin(q1[2])])
F1 = sp.Matrix([sp.Rational(1, 10)*q1d[i] + q1d[i]**3/20 for i in range(n)])
F2 = sp.Matrix([sp.Rational(1, 5)*q2d[i] + sp.atan(q2d[i])/10 for i in range(n)])
M2 = sp.zeros(n, n)
for i in range(n):
    for j in range(i+1, n):
        M2[i, j] = sp.Rational(1 + i + j, 7) if j == i+1 else sp.Rational(1, 9)
M3 = sp.diag(*[sp.Rational(3 + i, 2) for i in range(n)])
# Christoffel Coriolis of M1
def coriolis(Mq, qq, qqd):
    N_ = Mq.shape[0]; C = sp.zeros(N_, N_)
    for i in range(N_):
        for j in range(N_):
            C[i, j] = sum(sp.Rational(1, 2)*(sp.diff(Mq[i, j], qq[kk]) + sp.diff(Mq[i, kk], qq[j]) - sp.diff(Mq[j, kk], qq[i]))*qqd[kk] for kk in range(N_))
    return C
C1 = coriolis(M1, q1, q1d)
M1i = sp.simplify(M1.inv())
# ---------------- printed (20),(21) ----------------
N = -M1i*(C1*q1d + Ke*q1 + G1 + F1)
u = sp.Matrix(sp.symbols(f'u1:{n+1}'))
tau20 = M2.T*(N + M1i*Ke*q2) + Ke*(q2 - q1) + F2 + (M3 - M2.T*M1i*M2)*u
# true dynamics (19) with q2dd = u: residuals
q1dd21 = N + M1i*(Ke*q2 - M2*u)
r1 = M1*q1dd21 + M2*u + C1*q1d + Ke*(q1 - q2) + G1 + F1
r2 = M2.T*q1dd21 + M3*u + Ke*(q2 - q1) + F2 - tau20
print('n =', n)
print('(19)+(20)+(21) residuals:', sp.simplify(r1).T, sp.simplify(r2).T)
# ---------------- printed (22),(23) ----------------
delta = N
D = [M1[i, :] for i in range(n)]
an = (k[n-1]*q2[n-1] - sum(M1[n-1, i]*(q1[i+1] - delta[i]) for i in range(n-1)))/M1[n-1, n-1]
eta1 = an + delta[n-1]
rho = sp.Matrix([q1[i+1] - delta[i] for i in range(n-1)] + [eta1 - delta[n-1]])
A = M2[:n-1, 1:]
theta = sp.Matrix([k[i]*q2[i] - (D[i]*rho)[0] for i in range(n-1)])
alpha_rest = A.inv()*theta       # u2..un
state = []
for i in range(n): state += [q1[i], q1d[i]]
for i in range(n): state += [q2[i], q2d[i]]
def Xfield(sign):
    X = {}
    for i in range(n):
        X[q1[i]] = q1d[i]
        X[q1d[i]] = q1[i+1] if i < n-1 else an + sign*delta[n-1]
        X[q2[i]] = q2d[i]
        X[q2d[i]] = 0 if i == 0 else alpha_rest[i-1]
    return X
Xc = Xfield(+1); Xp = Xfield(-1)   # corrected / printed ("a_n - delta_n")
LX = lambda e, X: sum(sp.diff(e, s)*X[s] for s in state)
# true closed-loop field: (21) with u = [w, alpha_rest]
ufull = sp.Matrix([w] + list(alpha_rest))
q1dd_true = N + M1i*(Ke*q2 - M2*ufull)
T = {}
for i in range(n):
    T[q1[i]] = q1d[i]; T[q1d[i]] = q1dd_true[i]; T[q2[i]] = q2d[i]; T[q2d[i]] = ufull[i]
LT = lambda e: sum(sp.diff(e, s)*T[s] for s in state)
random.seed(3)
pts = [{s: sp.Rational(random.randint(-9, 9), 10) for s in state} | {k[i]: 10*(i+1)+random.randint(0, 9) for i in range(n)} for _ in range(2)]
num = lambda e, P: sp.N(e.subs(P), 20)
# (a) the chain q1dd_i = q1_{i+1} (i<n) and q1dd_n = eta1 under the true dynamics
print('true q1dd_i - q1_{i+1}:', [sp.N(num(q1dd_true[i] - q1[i+1], P), 8) for i in range(n-1) for P in pts])
print('true q1dd_n - (a_n + delta_n):', [num(q1dd_true[n-1] - eta1, P) for P in pts],
      ' vs printed a_n - delta_n:', [num(q1dd_true[n-1] - (an - delta[n-1]), P) for P in pts])
# (b) eta chain with the corrected X; z vs true derivatives.
# The true closed-loop field T equals the corrected X in every component except d(q2d_1)/dt
# (= u1 = w in T, 0 in X).  Hence d^k q11/dt^k = eta_k along T as long as eta_k (k<2n) does not
# depend on q2d_1; we check that and the components of T - X numerically (mpmath, 30 digits).
import mpmath; mpmath.mp.dps = 30
syms = state + list(k) + [w, v]
def ev(e, P):
    f_ = sp.lambdify(syms, e, modules='mpmath')
    return f_(*[P.get(s, 0) for s in syms])
print('T - Xc components (except q2d_1):', [float(abs(ev(T[s] - Xc[s], pts[0]))) for s in state if s != q2d[0]])
etas = [eta1]
for i in range(2*n-1):
    etas.append(sp.expand(LX(etas[-1], Xc)) if n == 3 else LX(etas[-1], Xc))
print('max |d eta_i / d q2d_1| (i<2n):', max(float(abs(ev(sp.diff(etas[i], q2d[0]), P))) for i in range(2*n-1) for P in pts))
eta2_printedX = LX(eta1, Xp)
print('|eta_2(printed X) - eta_2(correct)| at pts:', [float(abs(ev(eta2_printedX - etas[1], P))) for P in pts])
gamma1 = sp.diff(etas[-1], q2d[0])
LXeta = LX(etas[-1], Xc)
print('d eta_2n/dt along T minus (L_X eta_2n + gamma1*w):', [float(abs(ev(LX(etas[-1], T) - LXeta - gamma1*w, P | {w: sp.Rational(2, 3)}))) for P in pts])
alpha1 = -LXeta/gamma1
# 4n-th derivative with u1 = alpha1 + v/gamma1 :  L_T eta_2n = LXeta + gamma1*(alpha1 + v/gamma1) = v
P0 = pts[0] | {v: sp.Rational(3, 7)}
print('d^{4n} q11/dt^{4n} - v with (23):', float(abs(ev(LXeta + gamma1*(alpha1 + v/gamma1) - v, P0))))
g_expected = k[n-1]/M1[n-1, n-1]*sp.prod([k[j-1]/M2[j-1, j] for j in range(1, n)])
print('gamma1 - k_n/(M1)_nn * prod_j k_{j-1}/m_{j-1,j} =', [float(abs(ev(gamma1 - g_expected, P))) for P in pts])
# (24) term check: M3[1/gamma1;0]v == Mbar[1/gamma1;0]v because first column of M2 is 0
Mbar = M3 - M2.T*M1i*M2
e1 = sp.zeros(n, 1); e1[0] = 1
print('Mbar*e1 - M3*e1 =', sp.simplify(Mbar*e1 - M3*e1).T)
# triangularity of z in the motor variables (global invertibility): coefficient of the newly
# appearing motor variable in each eta
order = []
for j in range(n, 0, -1): order += [q2[j-1], q2d[j-1]]
for i in range(2*n):
    coeff = sp.diff(etas[i], order[i])
    later = [s for s in order[i+1:]]
    dep = [str(s) for s in later if any(abs(ev(sp.diff(etas[i], s), P)) > 1e-20 for P in pts)]
    print(f'  eta_{i+1}: d/d{order[i]} =', sp.nsimplify(float(ev(coeff, pts[0])), rational=False) if True else '', ' depends on later motor vars:', dep)
