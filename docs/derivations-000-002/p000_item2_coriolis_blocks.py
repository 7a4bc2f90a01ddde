# Paper 000, model (17): check the printed block decomposition C1..C4 of C(q,qdot)
# against Christoffel symbols, for n = 2 with a NON-constant M2(q1) (Assumption 4 not used).
import sympy as sp
n = 2
q1 = sp.symbols('q11 q12'); q2 = sp.symbols('q21 q22')
q1d = sp.symbols('q11d q12d'); q2d = sp.symbols('q21d q22d')
q = list(q1) + list(q2); qd = list(q1d) + list(q2d)
F = sp.Function
M1 = sp.Matrix([[F('a')(*q1), F('b')(*q1)], [F('b')(*q1), F('c')(*q1)]])
M2 = sp.Matrix([[0, F('m12')(q1[0])], [0, 0]])
M3 = sp.diag(sp.Symbol('J1'), sp.Symbol('J2'))
M = sp.BlockMatrix([[M1, M2], [M2.T, M3]]).as_explicit()
Cfull = sp.zeros(4, 4)
for i in range(4):
    for j in range(4):
        Cfull[i, j] = sum(sp.Rational(1, 2)*(sp.diff(M[i, j], q[kk]) + sp.diff(M[i, kk], q[j]) - sp.diff(M[j, kk], q[i]))*qd[kk] for kk in range(4))
cor_true = sp.expand(Cfull*sp.Matrix(qd))
row = lambda A, i: A[i, :]
C1 = sp.Matrix(n, n, lambda i, j: sp.Rational(1, 2)*(sum(qd[kk]*sp.diff(M1[i, j], q1[kk]) for kk in range(n)) + ((sp.diff(row(M1, i), q1[j]) - sp.diff(row(M1, j), q1[i]))*sp.Matrix(q1d))[0]))
C2 = sp.Matrix(n, n, lambda i, j: sp.Rational(1, 2)*((sp.diff(row(M2, i), q1[j]) - sp.diff(row(M2, j), q1[i]))*sp.Matrix(q2d))[0])
C3 = sp.Matrix(n, n, lambda i, j: sp.Rational(1, 2)*(sum(q1d[kk]*sp.diff(M2[i, j], q1[kk]) for kk in range(n)) - (sp.diff(row(M2.T, j), q1[i])*sp.Matrix(q1d))[0]))
def C4(sign):
    return sp.Matrix(n, n, lambda i, j: sp.Rational(1, 2)*(sum(q1d[kk]*sp.diff(M2[j, i], q1[kk]) for kk in range(n)) + sign*(sp.diff(row(M2.T, i), q1[j])*sp.Matrix(q1d))[0]))
for sign, lab in [(-1, 'printed (minus)'), (+1, 'corrected (plus)')]:
    Cp = sp.BlockMatrix([[C1 + C2, C3], [C4(sign), sp.zeros(n, n)]]).as_explicit()
    d = sp.simplify(sp.expand(Cp*sp.Matrix(qd)) - cor_true)
    Mdot = M.applyfunc(lambda e: sum(sp.diff(e, q[kk])*qd[kk] for kk in range(4)))
    S = sp.simplify(Mdot - 2*Cp)
    print(lab, ': C qdot - Christoffel =', d.T, '; Mdot-2C skew:', sp.simplify(S + S.T) == sp.zeros(4, 4))
print('C4 (corrected) =', sp.simplify(C4(+1)))
