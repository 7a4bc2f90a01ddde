# test a dimensionally consistent variant: 6|x6|/(lam|x5|)+5|x3|/(lam^2 x5^(2/3))+2|x4|/(lam^3 x5^(2/3))<1
import numpy as np
from chained_num import *
rng=np.random.default_rng(2); bad=0; N=200000
for k in range(N):
    l=10**rng.uniform(-2,2); x5=rng.choice([-1,1])*10**rng.uniform(-3,3)
    w=rng.dirichlet([1,1,1])*rng.uniform(0,1)
    x6=rng.choice([-1,1])*w[0]*abs(x5)*l/6; x3=rng.choice([-1,1])*w[1]*abs(x5)**(2/3)*l**2/5; x4=rng.choice([-1,1])*w[2]*abs(x5)**(2/3)*l**3/2
    s=np.cbrt(x5); x=np.array([21/l**2*s,-6/l*s,x3,x4,x5,x6])
    if not inD(x,l): bad+=1
print("variant with lambda in denominators: violations",bad,"/",N)
