# Paper 000, item 1: Theorem 1, backward solution (9), coordinates (11), input (12).
# Implements the PRINTED recursion and checks it against direct time derivatives.
import sympy as sp, random, sys
n = int(sys.argv[1]) if len(sys.argv) > 1 else 2
x  = sp.symbols(f'x1:{n+1}');  xd = sp.symbols(f'xd1:{n+1}')
y  = sp.symbols(f'y1:{n+1}');  yd = sp.symbols(f'yd1:{n+1}')
v = sp.Symbol('v')
# state ordering used by the paper's fbar: (x1,xd1,...,xn,xdn, y1,yd1,...,yn,ydn)
state = [s for pair in zip(x, xd) for s in pair] + [s for pair in zip(y, yd) for s in pair]
# simple nonlinear f, p (upper triangular, p_ii(0)!=0), g (strictly upper, g_{i,i+1}(0)!=0)
f = sp.Matrix([sp.sin(x[i])*xd[(i+1) % n] + xd[i]**2 * x[(i+1) % n] for i in range(n)])
p = sp.zeros(n, n); g = sp.zeros(n, n)
for i in range(n):
    p[i, i] = 2 + i + x[i]**2 + xd[i]*x[0]
    for j in range(i+1, n):
        p[i, j] = x[j]*xd[i] + 1
        g[i, j] = (1 + sp.Rational(j, 3)*x[i]**2) if j == i+1 else xd[j] - x[i]
assert all(p[i, i].subs({s: 0 for s in x+xd}) != 0 for i in range(n))
# ---- printed backward solution (9) -> c_i, d_i, alpha_i -------------------
alpha = {}; c = {}; d = {}
for i in range(n, 1, -1):          # alpha_i from row i-1
    r = i-1-1                      # 0-based row index of row (i-1)
    c[i] = (x[i-1] - f[r] - sum(p[r, j]*y[j] for j in range(i-1, n))
            - sum(g[r, j]*alpha[j+1] for j in range(i, n)))/g[r, i-1]
    d[i] = -p[r, r]/g[r, i-1]
    alpha[i] = c[i] + d[i]*y[i-2]
# check (8): closed loop xdd_i = x_{i+1}
u_part = sp.Matrix([sp.Symbol('u1')] + [alpha[i] for i in range(2, n+1)])
xdd = f + p*sp.Matrix(y) + g*u_part
print('n =', n)
print('(8)/(9) chain xdd_i - x_{i+1}:', [sp.simplify(xdd[i] - x[i+1]) for i in range(n-1)])
print('xdd_n - (f_n + p_nn y_n):', sp.simplify(xdd[n-1] - f[n-1] - p[n-1, n-1]*y[n-1]))
# ---- printed fbar and phi/psi recursion ----------------------------------
fbar_map = {}
for i in range(n):
    fbar_map[x[i]] = xd[i]
    fbar_map[xd[i]] = x[i+1] if i < n-1 else f[n-1] + p[n-1, n-1]*y[n-1]
    fbar_map[y[i]] = yd[i]
    fbar_map[yd[i]] = 0 if i == 0 else c[i+1] + d[i+1]*y[i-1]
L = lambda e: sum(sp.diff(e, s)*fbar_map[s] for s in state)
phi = {1: f[n-1]}; psi = {1: p[n-1, n-1]}
for i in range(1, n+1):
    phi[2*i] = L(phi[2*i-1]) + L(psi[2*i-1])*y[n-i]         # y_{n+1-i}
    psi[2*i] = psi[2*i-1]
    if i <= n-1:
        phi[2*i+1] = L(phi[2*i]) + L(psi[2*i])*yd[n-i] + psi[2*i]*c[n+1-i]
        psi[2*i+1] = psi[2*i]*d[n+1-i]
alpha1 = -(L(phi[2*n]) + L(psi[2*n])*yd[0])/psi[2*n]; beta1 = 1/psi[2*n]
# printed z (11)
z = [s for pair in zip(x, xd) for s in pair]
for k in range(1, 2*n+1):
    i = (k+1)//2
    z.append(phi[k] + psi[k]*(y[n-i] if k % 2 else yd[n-i]))
# ---- independent check: true closed-loop vector field with u1 = alpha1 + beta1 v
u1 = alpha1 + beta1*v
F = dict(fbar_map); F[yd[0]] = u1
Lc = lambda e: sum(sp.diff(e, s)*F[s] for s in state) + 0*v
random.seed(1)
pts = [{s: sp.Rational(random.randint(-9, 9), 10) for s in state} | {v: sp.Rational(random.randint(-9, 9), 7)} for _ in range(3)]
hk = x[0]; ok = True
for k in range(4*n):
    for P in pts:
        diff = (hk - z[k]).subs(P)
        if sp.nsimplify(sp.N(diff, 30), tolerance=1e-20) != 0:
            ok = False; print('  mismatch at z', k+1, sp.N(diff))
    if k < 4*n-1:
        hk = Lc(hk)    # next derivative along the closed loop
# hk = d^{4n-1}h/dt^{4n-1}; check its derivative equals v and that z_k has no u1 dependence
last = Lc(hk)
print('z(11) equals [h, dh/dt, ..., d^{4n-1}h]:', ok)
print('d^{4n}h/dt^{4n} - v at sample points:', [sp.N((last - v).subs(P), 15) for P in pts])
print('psi_{2n} at origin (must be !=0):', sp.simplify(psi[2*n].subs({s: 0 for s in state})))
print('alpha(0):', sp.simplify(alpha1.subs({s: 0 for s in state})), [sp.simplify(alpha[i].subs({s: 0 for s in state})) for i in alpha])
