# Paper 002, item 4: partial feedback linearization (1)-(3) for a general 2+2 block M.
import sympy as sp
def sym(name, r, c, symmetric=False):
    if symmetric:
        A = sp.zeros(r, r)
        for i in range(r):
            for j in range(i, r):
                A[i, j] = A[j, i] = sp.Symbol(f'{name}{i+1}{j+1}')
        return A
    return sp.Matrix(r, c, lambda i, j: sp.Symbol(f'{name}{i+1}{j+1}'))
M1 = sym('a', 2, 2, True); M2 = sym('b', 2, 2); M3 = sym('c', 2, 2, True)
N1 = sp.Matrix(sp.symbols('n11 n12')); N2 = sp.Matrix(sp.symbols('n21 n22'))
Lam = sym('L', 2, 2); u = sp.Matrix(sp.symbols('u1 u2'))
M = sp.BlockMatrix([[M1, M2], [M2.T, M3]]).as_explicit()
assert M == M.T
Mbar = M3 - M2.T*M1.inv()*M2
tau = Lam.inv()*(N2 - M2.T*M1.inv()*N1 + Mbar*u)          # printed (2)
J = -M1.inv()*M2; R = -M1.inv()*N1                         # printed (3)
qdd = sp.Matrix.vstack(J*u + R, u)
res = M*qdd + sp.Matrix.vstack(N1, N2) - sp.Matrix.vstack(sp.zeros(2, 1), Lam*tau)
print('residual of (1) with (2),(3):', sp.simplify(res).T)
# Direct derivation: unknowns qdd1 (2) and tau (2), with qdd2 = u imposed; solve (1)
a = sp.Matrix(sp.symbols('w1 w2')); tt = sp.Matrix(sp.symbols('t1 t2'))
eqs = M*sp.Matrix.vstack(a, u) + sp.Matrix.vstack(N1, N2) - sp.Matrix.vstack(sp.zeros(2, 1), Lam*tt)
sol = sp.solve(list(eqs), list(a) + list(tt), dict=True)[0]
tau_d = sp.Matrix([sol[t] for t in tt])
print('tau derived - tau printed:', sp.simplify(tau_d - tau).T)
print('qdd1 derived - (J u + R):', sp.simplify(sp.Matrix([sol[w] for w in a]) - (J*u + R)).T)
# wrong variants for contrast: M2 instead of M2^T, or M3^{-1} instead of M1^{-1}
bad = Lam.inv()*(N2 - M2*M1.inv()*N1 + Mbar*u)
print('variant with M2 (not M2^T) equals derived?', sp.simplify(tau_d - bad) == sp.zeros(2, 1))
