# Paper 002, item 5: Theorem 1 -- feedback (10),(17)-(19) built from the PRINTED formulas,
# substituted into (6)-(7), must give the chain (20).  Cases (n,m) given on command line.
import sympy as sp, sys, random
n, m = (int(a) for a in sys.argv[1:3]) if len(sys.argv) > 2 else (2, 3)
x = sp.symbols(f'x1:{n+1}'); xd = sp.symbols(f'xd1:{n+1}')
y = sp.symbols(f'y1:{m+1}'); yd = sp.symbols(f'yd1:{m+1}'); v = sp.Symbol('v')
X = list(x) + list(xd)
f = sp.Matrix([sp.sin(x[i])*xd[(i+1) % n] + x[(i+1) % n]*xd[i]**2 for i in range(n)])
# P positive definite, non-diagonal, state dependent
Lm = sp.eye(n)
for i in range(n):
    for j in range(i):
        Lm[i, j] = sp.Rational(1, 3)*sp.sin(x[j] + xd[i])
P = Lm*Lm.T + sp.diag(*[1 + x[i]**2 for i in range(n)])
H0 = sp.zeros(n, m); G0 = sp.zeros(n, m)
for i in range(n):
    H0[i, i] = 2 + sp.cos(x[i])*sp.Rational(1, 2) + xd[0]**2
    for j in range(i+1, m):
        H0[i, j] = sp.Rational(j - i, 5)*x[i] + sp.Rational(1, 3)
    for j in range(i+1, m):
        G0[i, j] = (3 + xd[i]**2) if j == i+1 else sp.Rational(1, 4)*x[j % n] + sp.Rational(1, 7)
H = P*H0; G = P*G0
# user-chosen arbitrary functions
vs = [s for pair in zip(y[n:], yd[n:]) for s in pair]       # varsigma
phi = {i: sp.Rational(1, 5)*sp.sin(x[i-1]) + sum(sp.Rational(1, 7)*s for s in vs)*x[0] for i in range(1, n)}
psi = {j: sp.Rational(1, 3)*sp.tanh(sum(y[n:j])) for j in range(n+1, m+1)}
# (10)
alpha = {}
for j in range(n+1, m):
    alpha[j] = y[j] + psi[j]                  # y_{j+1} + psi_j(y_{n+1..j})
if m > n: alpha[m] = x[0] + psi[m]
Pi = P.inv(); dd = lambda i, j: Pi[i-1, j-1]; drow = lambda i: Pi[i-1, :]
h = lambda i, j: H0[i-1, j-1]; g = lambda i, j: G0[i-1, j-1]
# (15)
l = h(n, n)/dd(n, n)
kappa = f[n-1] + (sum(h(n, j)*y[j-1] + g(n, j)*alpha[j] for j in range(n+1, m+1))
                  - sum(dd(n, j)*(x[j] + phi[j] - f[j-1]) for j in range(1, n)))/dd(n, n)
sigma = sp.Matrix([x[i] + phi[i] for i in range(1, n)] + [l*y[n-1] + kappa])
# (17) backwards: c_i, e_i from row i-1
c = {}; e = {}
for i in range(n, 1, -1):
    r = i - 1
    c[i] = ((drow(r)*(sigma - f))[0] - sum(h(r, j)*y[j-1] for j in range(i, m+1))
            - sum(g(r, j)*alpha[j] for j in range(i+1, m+1)))/g(r, i)
    e[i] = -h(r, r)/g(r, i)
    alpha[i] = c[i] + e[i]*y[i-2]
alpha[1] = v                                       # (18)
u = sp.Matrix([alpha[j] for j in range(1, m+1)])   # (19)
xdd = f + H*sp.Matrix(y) + G*u                      # (6); ydd = u  (7)
random.seed(5)
pts = [{s: sp.Rational(random.randint(-9, 9), 10) for s in X + list(y) + list(yd) + [v]} for _ in range(3)]
chk = lambda expr: max(abs(sp.N(expr.subs(Pt), 25)) for Pt in pts)
res = {}
for i in range(1, n):   res[f'xdd{i} - (x{i+1}+phi{i})'] = chk(xdd[i-1] - sigma[i-1])
res[f'xdd{n} - (l y{n} + kappa)'] = chk(xdd[n-1] - sigma[n-1])
for i in range(2, n+1): res[f'ydd{i} - (e{i} y{i-1} + c{i})'] = chk(u[i-1] - (e[i]*y[i-2] + c[i]))
for j in range(n+1, m+1): res[f'ydd{j} chain'] = chk(u[j-1] - alpha[j])
print(f'n={n}, m={m}: max |residual| of (20) at sample points:')
for kk, vv in res.items(): print('  ', kk, sp.N(vv, 3))
# structural checks of (20): dependencies
print('  c_n free of y_{n-1}, yd_*:', all(sp.diff(c[n], s) == 0 for s in [y[n-2]] + list(yd[:n])))
print('  c_2 free of y_1:', sp.diff(c[2], y[0]) == 0, ' kappa free of y_1..y_n:', all(sp.diff(kappa, y[i]) == 0 for i in range(n)))
print('  d_nn = (P^-1)_nn, l =', sp.simplify(l.subs({s: 0 for s in X})), 'at 0')
