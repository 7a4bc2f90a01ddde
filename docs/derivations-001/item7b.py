import numpy as np
from chained_num import *
rng=np.random.default_rng(1)
def run(lo,hi,N=100000):
    bad=0; W=0; ex=None
    for k in range(N):
        l=10**rng.uniform(lo,hi); x5=rng.choice([-1,1])*10**rng.uniform(-3,3)
        w=rng.dirichlet([1,1,1])*rng.uniform(0,1)
        x6=rng.choice([-1,1])*w[0]*abs(x5)/(6*l); x3=rng.choice([-1,1])*w[1]*abs(x5)**(2/3)/(5*l**2); x4=rng.choice([-1,1])*w[2]*abs(x5)**(2/3)/(2*l**3)
        s=np.cbrt(x5); x=np.array([21/l**2*s,-6/l*s,x3,x4,x5,x6])
        if not inD(x,l):
            bad+=1
            if z3_first_zero(x,l) is not None: W+=1
    return bad,W
print("lambda in [1,100]: (not in D, also leaves W)", run(0,2))
print("lambda in [0.1,1]:", run(-1,0))
# clean single-coordinate counterexamples, lambda=0.5, x5=1
l=0.5
for x in [np.array([21/l**2,-6/l,0,0,1,0.3]),np.array([21/l**2,-6/l,0,0,1,-0.3]),np.array([21/l**2,-6/l,0.7,0,1,0]),np.array([21/l**2,-6/l,-0.7,0,1,0]),
          np.array([21/l**2,-6/l,0,1.0,1,0]),np.array([21/l**2,-6/l,0,-1.0,1,0])]:
    cond=6*l*abs(x[5])/abs(x[4])+5*l**2*abs(x[2])/abs(x[4])**(2/3)+2*l**3*abs(x[3])/abs(x[4])**(2/3)
    z=T(x); print("lam=0.5 x=",x," cond=%.3f"%cond," sign z3a_i",np.sign(z[2]*acoef(z,l)).astype(int)," z3 zero at",z3_first_zero(x,l))
# symbolic: z3*a_i at x* as functions
import sympy as sp
lam=sp.symbols('lambda',positive=True); s,x3,x4,x6=sp.symbols('s x3 x4 x6',real=True)
R=sp.Rational
z=[21*s/lam**2,-6*s/lam,s,x6/(3*s**2),x3/(3*s)-R(2,9)*x6**2/s**5,x4/(3*s)-R(5,9)*x3*x6/s**4+R(10,27)*x6**3/s**8]
Z=z
a=[Z[2],lam*Z[2]+Z[3],R(1,2)*(lam**2*Z[2]+2*lam*Z[3]+Z[4]),R(1,6)*(lam**3*Z[2]+3*lam**2*Z[3]+3*lam*Z[4]+Z[5]),
 -R(1,24)*(lam**6*Z[0]+6*lam**5*Z[1]+14*lam**4*Z[2]+16*lam**3*Z[3]+9*lam**2*Z[4]+2*lam*Z[5]),
 R(1,120)*(lam**7*Z[0]+5*lam**6*Z[1]+10*lam**5*Z[2]+10*lam**4*Z[3]+5*lam**3*Z[4]+lam**2*Z[5])]
for i in range(6):
    print("x*: z3*a%d / s^2 ="%(i+1), sp.expand(z[2]*a[i]/s**2))
