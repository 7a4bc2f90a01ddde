import numpy as np
def cbrt(x): return np.cbrt(x)
def T(x):
    x1,x2,x3,x4,x5,x6=x; s=cbrt(x5)
    return np.array([x1,x2,s,x6/(3*s**2),x3/(3*s)-2*x6**2/(9*s**5),x4/(3*s)-5*x3*x6/(9*s**4)+10*x6**3/(27*s**8)])
def acoef(z,l):
    z1,z2,z3,z4,z5,z6=z
    return np.array([z3,l*z3+z4,(l**2*z3+2*l*z4+z5)/2,(l**3*z3+3*l**2*z4+3*l*z5+z6)/6,
      -(l**6*z1+6*l**5*z2+14*l**4*z3+16*l**3*z4+9*l**2*z5+2*l*z6)/24,
      (l**7*z1+5*l**6*z2+10*l**5*z3+10*l**4*z4+5*l**3*z5+l**2*z6)/120])
def inD(x,l):   # corrected D == z3*a_i>0 for all i
    z=T(x); return bool(np.all(z[2]*acoef(z,l)>0))
def inD_printed(x,l):
    x1,x2,x3,x4,x5,x6=x; s=cbrt(x5); s4=s**4; s5=s**5
    c1=x5*(3*l+x6)>0
    c2=9*l**2*x5**2+6*l*x5*x6+3*x3*s4-2*x6**2>0
    c3=l**3*x5**2+l**2*x5*x6+l*x3*s4-2/3*l*x6**2+0.5*x4*s4-5/9*x3*s*x6+10/27*x6**3/x5>0
    c4=(l**5*x1+5*l**4*x2)*s5+10*l**3*x5**2+10/3*l**2*x5*x6+(5/3*l*x3+x4/3)*s4-10/9*l*x6**2-5/9*x3*s*x6+10/27*x6**3/x5>0
    c5=(l**5*x1+6*l**4*x2)*s5+14*l**3*x5**2+16/3*l**2*x5*x6+(3*l*x3+2/3*x4)*s4-2*l*x6**2-10/9*x3*s*x6+20/27*x6**3/x5<0
    return bool(c1 and c2 and c3 and c4 and c5)
def z3_first_zero(x,l):
    z=T(x); a=acoef(z,l)
    r=np.roots(a[::-1])
    pos=[rr.real for rr in r if abs(rr.imag)<1e-9*max(1,abs(rr)) and rr.real>1e-12]
    return min(pos) if pos else None
