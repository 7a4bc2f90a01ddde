# Paper 002, item 6: 2-link flexible-joint example (22)-(33), Table 1, equilibrium.
import sympy as sp
# ---------- generic part: (26)-(31) with symbolic M1^{-1} = [[d1,d2],[d2,d3]] -------------
d1, d2, d3, m12, k1, k2, J1, J2 = sp.symbols('d1 d2 d3 m12 k1 k2 J1 J2')
q11, q12, q21, q22, u1, u2, v = sp.symbols('q11 q12 q21 q22 u1 u2 v')
Mi = sp.Matrix([[d1, d2], [d2, d3]]); Ke = sp.diag(k1, k2); M2 = sp.Matrix([[0, m12], [0, 0]])
q2 = sp.Matrix([q21, q22]); uu = sp.Matrix([u1, u2])
q1dd = sp.Matrix([J1, J2]) + Mi*(Ke*q2 - M2*uu)                  # (26)
a2 = sp.solve(sp.Eq(q1dd[0], q12), u2)[0]
a2_pr = (J1 - q12 + (sp.Matrix([[d1, d2]])*Ke*q2)[0])/(d1*m12)     # printed (29)
print('(29) derived - printed:', sp.simplify(a2 - a2_pr))
q12dd = sp.expand(q1dd[1].subs(u2, a2))
rho1_pr = J2 + d2/d1*(q12 - J1); eta1_pr = d3 - d2**2/d1
rho2_pr = (J1 - q12 + d2*k2*q22)/(d1*m12); eta2_pr = d1*k1/(d1*m12)
print('q12dd - (rho1 + eta1*q22) printed :', sp.simplify(q12dd - (rho1_pr + eta1_pr*q22)))
print('q12dd - (rho1 + k2*eta1*q22)      :', sp.simplify(q12dd - (rho1_pr + k2*eta1_pr*q22)))
print('q22dd - (rho2 + eta2*q21) printed :', sp.simplify(a2 - (rho2_pr + eta2_pr*q21)))
print('q12dd has q21?', sp.diff(q12dd, q21), ';  u1 appears in q1dd?', [sp.diff(e.subs(u2, a2), u1) for e in q1dd])
# ---------- concrete model of section 4 -------------------------------------------------
p1, p2, p3, p4, p5, p6, p7 = sp.symbols('p1:8', positive=True)
q11d, q12d, q21d, q22d = sp.symbols('q11d q12d q21d q22d')
q1 = sp.Matrix([q11, q12]); q1d = sp.Matrix([q11d, q12d]); q2d = sp.Matrix([q21d, q22d])
M1 = sp.Matrix([[p1 + p2*sp.cos(q12)**2, 0], [0, p3]]); M2c = sp.Matrix([[0, p4], [0, 0]]); M3 = sp.diag(p5, p6)
C1 = sp.Matrix([[-p2*q12d*sp.sin(2*q12)/2, -p2*q11d*sp.sin(2*q12)/2], [p2*q11d*sp.sin(2*q12)/2, 0]])
# Christoffel check of printed C1
qs = [q11, q12]; qds = [q11d, q12d]
Cch = sp.Matrix(2, 2, lambda i, j: sum(sp.Rational(1, 2)*(sp.diff(M1[i, j], qs[k]) + sp.diff(M1[i, k], qs[j]) - sp.diff(M1[j, k], qs[i]))*qds[k] for k in range(2)))
print('printed C1 - Christoffel(M1):', sp.simplify(C1 - Cch))
Gam1 = sp.Matrix([0, p7*sp.cos(q12)])
N1 = C1*q1d + Ke*(q1 - q2) + Gam1; N2 = Ke*(q2 - q1)
M1i = M1.inv(); Mbar = M3 - M2c.T*M1i*M2c
Jv = -M1i*(C1*q1d + Ke*q1 + Gam1)                                    # (27)
d1c, d2c, d3c = M1i[0, 0], M1i[0, 1], M1i[1, 1]
alpha2 = ((Jv[0] - q12 + (M1i[0, :]*Ke*q2)[0])/(d1c*p4))            # (29)
tau = -M2c.T*M1i*N1 + N2 + Mbar*sp.Matrix([v, alpha2])             # (24) with u = [v, alpha2]
tau_printed32 = -M2c.T*M1i*N1 + N2 + Mbar*sp.Matrix([0, alpha2]) + M3*sp.Matrix([0, 1])*v
tau_fixed32 = -M2c.T*M1i*N1 + N2 + Mbar*sp.Matrix([0, alpha2]) + M3*sp.Matrix([1, 0])*v
print('(32) as printed (M3[0;1]v) - correct:', sp.simplify(tau_printed32 - tau).T)
print('(32) with M3[1;0]v       - correct:', sp.simplify(tau_fixed32 - tau).T)
tau1_pr = k1*q21 - k1*q11 + p5*v
tau2_pr = -(p2*p6*q12*sp.cos(q12)**2 - p2*p6*q11d*q12d*sp.sin(2*q12) + k2*p4*q12 + p6*p1*q12
            - k2*p4*q22 + p6*k1*q11 - p6*k1*q21 - p4**2*q12)/p4
print('tau1 printed - derived:', sp.simplify(tau[0] - tau1_pr))
print('tau2 printed - derived:', sp.simplify(tau[1] - tau2_pr))
# closed loop of the TRUE dynamics (22) with this tau:  M qdd = [-N1; tau - N2]
M = sp.BlockMatrix([[M1, M2c], [M2c.T, M3]]).as_explicit()
qdd = sp.simplify(M.LUsolve(sp.Matrix.vstack(-N1, tau - N2)))
pr33 = [q12,
        k2/p3*q22 - (p2*q11d**2*sp.sin(2*q12) + 2*k2*q12 + 2*p7*sp.cos(q12))/(2*p3),
        k1/p4*q21 - (-p2*q11d*q12d*sp.sin(2*q12) + k1*q11 + q12*p1 + q12*p2*sp.cos(q12)**2)/p4,
        v]
true = [qdd[0], qdd[1], qdd[3], qdd[2]]   # q11dd, q12dd, q22dd, q21dd
for lab, a, b in zip(['q11dd', 'q12dd', 'q22dd', 'q21dd'], true, pr33):
    print(f'(33) {lab}: true - printed =', sp.simplify(a - b))
# equilibria of (33) with v = 0 and zero velocities
z0 = {q11d: 0, q12d: 0, q21d: 0, q22d: 0, v: 0}
eqs = [sp.simplify(e.subs(z0)) for e in pr33]
print('equilibria of (33) with v=0 (q12 real):', sp.solve(eqs[:3], [q12, q22, q21], dict=True))
# the claimed q_e = [q11,q12,q21,q22] = [0,0,0,p7/k2] in the ORIGINAL dynamics (22)
qe = {q11: 0, q12: 0, q21: 0, q22: p7/k2} | z0
print('tau at q_e (v=0):', sp.simplify(tau.subs(qe)).T)
print('qdd of (22) at q_e with that tau:', sp.simplify(qdd.subs(qe)).T)
print('q_e in chain order (q11,q12,q22,q21) would read [0,0,p7/k2,0]')
# Table 1 and M > 0
tab = {p1: 1.5, p2: 0.5, p3: 2.0, p4: 0.2, p5: 1.0, p6: 1.0, p7: 50.0, k1: 100, k2: 200}
Mn = M.subs(tab)
print('min eigenvalue of M over q12 grid:', min(min(sp.Matrix(Mn.subs(q12, t)).evalf().eigenvals()) for t in [0, 0.7, 1.5708, 2.5, 3.1416]))
print('q22_e = p7/k2 =', tab[p7]/tab[k2], ' tau2_e =', tab[p7])
