import sympy as sp
x1,x2,x3,x4,x6=sp.symbols('x1 x2 x3 x4 x6',real=True)
x5=sp.symbols('x5',positive=True)
lam=sp.symbols('lambda',positive=True)
u2=sp.symbols('u2')
X=[x1,x2,x3,x4,x5,x6]
c=sp.cbrt(x5)  # x5**(1/3)
phi=x5**sp.Rational(1,3)
f0=sp.Matrix([x2,phi,x4,0,x6,x3*phi]); g2=sp.Matrix([0,0,0,1,0,0])
L=lambda F,V: sp.simplify(sum(sp.diff(F,X[i])*V[i] for i in range(6)))
z=[x1]
for i in range(5): z.append(L(z[-1],f0))
z=[sp.expand(sp.simplify(zi)) for zi in z]
R=sp.Rational
z_paper=[x1,x2,x5**R(1,3),R(1,3)*x6/x5**R(2,3),R(1,3)*x3/x5**R(1,3)-R(2,9)*x6**2/x5**R(5,3),
 R(1,3)*x4/x5**R(1,3)-R(5,9)*x3*x6/x5**R(4,3)+R(10,27)*x6**3/x5**R(8,3)]
print("== item1 z")
for i in range(6): print(i+1, z[i], ' | diff vs (18):', sp.simplify(z[i]-z_paper[i]))
L6=sp.expand(L(z[5],f0)); Lg=sp.expand(L(z[5],g2))
print("L^6 h =",L6); print("Lg2 L5h =",Lg)
v_paper_drift=-R(5,9)*x3**2/x5+R(50,27)*x3*x6**2/x5**3-R(2,3)*x4*x6/x5**R(4,3)-R(80,81)*x6**4/x5**R(11,3)
print("L6 - printed drift:", sp.expand(L6-v_paper_drift))
for term,pt in [(x3**2,None)]: pass
# term-by-term
for mon in [x3**2, x3*x6**2, x4*x6, x6**4]:
    print(' coeff',mon,': derived', sp.simplify(sp.Poly(L6,x3,x4,x6).coeff_monomial(mon)), ' printed', sp.simplify(sp.Poly(v_paper_drift,x3,x4,x6).coeff_monomial(mon)))
# ---------- item 2
print("== item2")
Z=sp.symbols('z1:7'); v=sp.symbols('v')
Tinv=[Z[0],Z[1],3*Z[2]*Z[4]+6*Z[3]**2,3*Z[2]*Z[5]+15*Z[3]*Z[4],Z[2]**3,3*Z[2]**2*Z[3]]
# T(Tinv(z)) for z3>0
zp=sp.symbols('zp3',positive=True)
sub={x1:Tinv[0],x2:Tinv[1],x3:Tinv[2].subs(Z[2],zp),x4:Tinv[3].subs(Z[2],zp),x5:zp**3,x6:Tinv[5].subs(Z[2],zp)}
print("T(Tinv(z)) - z:",[sp.simplify(z[i].subs(sub)-[Z[0],Z[1],zp,Z[3],Z[4],Z[5]][i]) for i in range(6)])
# Tinv(T(x))
print("Tinv(T(x)) - x:",[sp.simplify(Tinv[i].subs({Z[j]:z[j] for j in range(6)})-X[i]) for i in range(6)])
# u2 from (19) solved, expressed in z
u2sol=sp.solve(sp.Eq(v,L6+Lg*u2),u2)[0]
u2z=sp.simplify(u2sol.subs(sub).subs(zp,Z[2]))
print("u2 in z:",sp.expand(u2z), " | minus (22):",sp.expand(u2z-(3*Z[2]*v+18*Z[3]*Z[5]+45*Z[4]**2)))
u2z_true=sp.expand(u2z)
# ---------- item 3
print("== item3")
s=sp.symbols('s'); print(sp.Poly((s+lam)**6,s).all_coeffs()[::-1])
K=[lam**6,6*lam**5,15*lam**4,20*lam**3,15*lam**2,6*lam]
# ---------- item 4
print("== item4")
k=sp.symbols('k1:7')
u2fb=sp.expand(u2sol.subs(v,-sum(k[i]*z[i] for i in range(6))))
u2_25=(-k[4]*x3-k[5]*x4-3*k[0]*x1*c-3*k[1]*x2*c-3*k[2]*x5**R(2,3)-k[3]*x6/c+R(5,3)*x3**2/x5**R(2,3)
 +R(5,3)*k[5]*x3*x6/x5+2*x4*x6/x5+R(2,3)*k[4]*x6**2/x5**R(4,3)-R(50,9)*x3*x6**2/x5**2-R(10,9)*k[5]*x6**3/x5**R(7,3)+R(80,27)*x6**4/x5**R(10,3))
print("derived u2 =",u2fb)
print("derived - (25) =",sp.simplify(sp.expand(u2fb-u2_25)))
# ---------- item 5
print("== item5")
t=sp.symbols('t')
A=sp.zeros(6,6)
for i in range(5): A[i,i+1]=1
for i in range(6): A[5,i]=-K[i]
Z0=sp.Matrix(Z)
# solve via z1 recursion: z1(t)=e^{-lam t} poly; z3 = z1''
cs=sp.symbols('c0:6')
z1t=sp.exp(-lam*t)*sum(cs[i]*t**i for i in range(6))
eqs=[sp.diff(z1t,t,i).subs(t,0)-Z[i] for i in range(6)]
cs_sol=sp.solve(eqs,cs)
z3t=sp.simplify(sp.diff(z1t,t,2).subs(cs_sol)*sp.exp(lam*t))
P=sp.Poly(sp.expand(z3t),t)
a=[sp.factor(P.coeff_monomial(t**i)) for i in range(6)]
ap=[Z[2],lam*Z[2]+Z[3],R(1,2)*(lam**2*Z[2]+2*lam*Z[3]+Z[4]),R(1,6)*(lam**3*Z[2]+3*lam**2*Z[3]+3*lam*Z[4]+Z[5]),
 -R(1,24)*(lam**6*Z[0]+6*lam**5*Z[1]+14*lam**4*Z[2]+16*lam**3*Z[3]+9*lam**2*Z[4]+2*lam*Z[5]),
 R(1,120)*(lam**7*Z[0]+5*lam**6*Z[1]+10*lam**5*Z[2]+10*lam**4*Z[3]+5*lam**3*Z[4]+lam**2*Z[5])]
for i in range(6): print('a%d derived:'%(i+1),sp.expand(a[i]),' | derived-printed:',sp.expand(a[i]-ap[i]))
# check with numeric expm
import numpy as np
An=np.array(A.subs(lam,1.3),dtype=float)
