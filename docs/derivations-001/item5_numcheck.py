# numeric cross-check of (26) a_i via matrix exponential (sympy exp of nilpotent-shifted matrix)
import sympy as sp, random
lam=sp.Rational(13,10)
K=[lam**6,6*lam**5,15*lam**4,20*lam**3,15*lam**2,6*lam]
A=sp.zeros(6,6)
for i in range(5): A[i,i+1]=1
for i in range(6): A[5,i]=-K[i]
z0=sp.Matrix([sp.Rational(random.randint(-9,9),3) for _ in range(6)])
t=sp.Rational(7,10)
N=A+lam*sp.eye(6)  # nilpotent
assert N**6==sp.zeros(6,6)
E=sp.exp(-lam*t)*sum(((N*t)**k/sp.factorial(k) for k in range(6)),sp.zeros(6,6))
z3=(E*z0)[2]
Z=list(z0)
a=[Z[2],lam*Z[2]+Z[3],sp.Rational(1,2)*(lam**2*Z[2]+2*lam*Z[3]+Z[4]),sp.Rational(1,6)*(lam**3*Z[2]+3*lam**2*Z[3]+3*lam*Z[4]+Z[5]),
 -sp.Rational(1,24)*(lam**6*Z[0]+6*lam**5*Z[1]+14*lam**4*Z[2]+16*lam**3*Z[3]+9*lam**2*Z[4]+2*lam*Z[5]),
 sp.Rational(1,120)*(lam**7*Z[0]+5*lam**6*Z[1]+10*lam**5*Z[2]+10*lam**4*Z[3]+5*lam**3*Z[4]+lam**2*Z[5])]
print(sp.N(z3), sp.N(sp.exp(-lam*t)*sum(a[i]*t**i for i in range(6))))
