import numpy as np, math
from chained_num import *
l=1.0; K=[l**6,6*l**5,15*l**4,20*l**3,15*l**2,6*l]
A=np.zeros((6,6)); A[np.arange(5),np.arange(1,6)]=1; A[5,:]=-np.array(K); N=A+l*np.eye(6)
def z_at(z0,t): return math.exp(-l*t)*sum(np.linalg.matrix_power(N*t,k)/math.factorial(k) for k in range(6))@z0
for nm,x in [("printed #1",np.array([5.5,-2.5,-2.2,0,1,0])),("printed #2",np.array([0.029,0,0.714,0,4.949,0])),("Table1 #1",np.array([5.43,2.5,-2.0518,0,0.93,0]))]:
    z0=T(x); ts=np.linspace(0,30,30001); z3=np.array([z_at(z0,t)[2] for t in ts])
    idx=np.where(np.sign(z3[1:])!=np.sign(z3[:-1]))[0]
    print(nm,"z3 sign changes at t≈",ts[idx][:3], " min z3 before=",z3[:idx[0]+1].min() if len(idx) else None)
