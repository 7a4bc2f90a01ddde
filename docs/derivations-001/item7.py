import numpy as np
from chained_num import *
rng=np.random.default_rng(0)
N=200000; bad=[]; badi=np.zeros(6,int)
for k in range(N):
    l=10**rng.uniform(-1,1); x5=rng.choice([-1,1])*10**rng.uniform(-3,3)
    w=rng.dirichlet([1,1,1])*rng.uniform(0,1)
    x6=rng.choice([-1,1])*w[0]*abs(x5)/(6*l)
    x3=rng.choice([-1,1])*w[1]*abs(x5)**(2/3)/(5*l**2)
    x4=rng.choice([-1,1])*w[2]*abs(x5)**(2/3)/(2*l**3)
    s=np.cbrt(x5); x=np.array([21/l**2*s,-6/l*s,x3,x4,x5,x6])
    z=T(x); p=z[2]*acoef(z,l)
    if not np.all(p>0):
        badi+= (p<=0); bad.append((l,x,p))
print("samples",N,"violations",len(bad),"per-i failures",badi)
for b in bad[:4]:
    l,x,p=b; print(" lam=%.4g x=%s  z3*a_i=%s  cond=%.3f"%(l,np.array2string(x,precision=4),np.array2string(p,precision=3),
      6*l*abs(x[5])/abs(x[4])+5*l**2*abs(x[2])/abs(x[4])**(2/3)+2*l**3*abs(x[3])/abs(x[4])**(2/3)))
# same but only x5 large / small to see pattern
import collections
if bad:
    ls=np.array([b[0] for b in bad]); x5s=np.array([abs(b[1][4]) for b in bad])
    print(" violating lambda range",ls.min(),ls.max()," |x5| range",x5s.min(),x5s.max())
# u^4 targets with x3=x4=x6=0
for l in [0.5,1,2]:
  for x5 in [1,-1,8]:
    s=np.cbrt(x5)
    for name,(c1,c2) in {'21/l^2,-6/l':(21/l**2,-6/l),'6/l^2,-3/l':(6/l**2,-3/l),'6/l^2,+3/l':(6/l**2,3/l)}.items():
        x=np.array([c1*s,c2*s,0,0,x5,0]); z=T(x)
        print("lam=%g x5=%g %-12s sign(z3 a_i)=%s inD=%s first z3 zero t=%s"%(l,x5,name,np.sign(z[2]*acoef(z,l)).astype(int),inD(x,l),z3_first_zero(x,l)))
