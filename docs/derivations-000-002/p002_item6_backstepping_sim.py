# Paper 002, item 6: backstepping for the chain (33) (Table 1 values), torque via printed
# tau1, tau2 (32 explicit), simulated on the ORIGINAL dynamics (22).  Gains are ours (not printed).
import sympy as sp, numpy as np
p1, p2, p3, p4, p5, p6, p7 = 1.5, 0.5, 2.0, 0.2, 1.0, 1.0, 50.0
k1, k2 = 100.0, 200.0
x = sp.symbols('x1:9')   # x = (q11, q11d, q12, q12d, q22, q22d, q21, q21d)  chain order of (31)
v = sp.Symbol('v')
rho1 = -(p2*x[1]**2*sp.sin(2*x[2]) + 2*k2*x[2] + 2*p7*sp.cos(x[2]))/(2*p3)
rho2 = -(-p2*x[1]*x[3]*sp.sin(2*x[2]) + k1*x[0] + x[2]*p1 + x[2]*p2*sp.cos(x[2])**2)/p4
a = [0, 0, 0, rho1, 0, rho2, 0, 0]; b = [1, 1, 1, k2/p3, 1, k1/p4, 1, 1]
f = [a[i] + b[i]*(x[i+1] if i < 7 else v) for i in range(8)]
c = [2.0]*8
alphas = []; z = []
for i in range(8):
    zi = x[i] - (alphas[i-1] if i else 0); z.append(zi)
    adot = sum(sp.diff(alphas[i-1], x[j])*f[j] for j in range(i)) if i else 0
    ai = (-a[i] + adot - c[i]*zi - (b[i-1]*z[i-1] if i else 0))/b[i]
    alphas.append(ai)
vlaw = alphas[7]
vfun = sp.lambdify(x, vlaw, 'numpy')
print('equilibrium of chain (alpha_i at z=0): q22* =', float(alphas[3].subs({x[0]: 0, x[1]: 0, x[2]: 0, x[3]: 0})), ' p7/k2 =', p7/k2)
def tau_of(q, qd, vv):
    q11, q12, q21, q22 = q; q11d, q12d = qd[0], qd[1]
    t1 = k1*q21 - k1*q11 + p5*vv
    t2 = -(p2*p6*q12*np.cos(q12)**2 - p2*p6*q11d*q12d*np.sin(2*q12) + k2*p4*q12 + p6*p1*q12
           - k2*p4*q22 + p6*k1*q11 - p6*k1*q21 - p4**2*q12)/p4
    return np.array([t1, t2])
def rhs(s):
    q, qd = s[:4], s[4:]
    q11, q12, q21, q22 = q; q11d, q12d, q21d, q22d = qd
    xs = [q11, q11d, q12, q12d, q22, q22d, q21, q21d]
    vv = vfun(*xs); tau = tau_of(q, qd, vv)
    M = np.array([[p1 + p2*np.cos(q12)**2, 0, 0, p4], [0, p3, 0, 0], [0, 0, p5, 0], [p4, 0, 0, p6]])
    C1 = np.array([[-0.5*p2*q12d*np.sin(2*q12), -0.5*p2*q11d*np.sin(2*q12)], [0.5*p2*q11d*np.sin(2*q12), 0]])
    Ke = np.diag([k1, k2])
    N1 = C1 @ qd[:2] + Ke @ (q[:2] - q[2:]) + np.array([0, p7*np.cos(q12)])
    N2 = Ke @ (q[2:] - q[:2])
    qdd = np.linalg.solve(M, np.concatenate([-N1, tau - N2]))
    return np.concatenate([qd, qdd]), tau
s = np.array([0, np.pi/4, 0, np.pi/8, 0, 0, 0, 0.0])   # q(0) = [0, pi/4, 0, pi/8], qdot(0) = 0
h = 1e-4; T = 30.0
for it in range(int(T/h)):
    k_1, _ = rhs(s); k_2, _ = rhs(s + h/2*k_1); k_3, _ = rhs(s + h/2*k_2); k_4, _ = rhs(s + h*k_3)
    s = s + h/6*(k_1 + 2*k_2 + 2*k_3 + k_4)
    if it % int(5/h) == 0: print(f't={it*h:5.1f} q={np.round(s[:4], 5)}')
_, tau = rhs(s)
print('final q =', np.round(s[:4], 6), ' qdot =', np.round(s[4:], 6), ' tau =', np.round(tau, 4))
