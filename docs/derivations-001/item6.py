import sympy as sp
R=sp.Rational
x1,x2,x3,x4,x6,s=sp.symbols('x1 x2 x3 x4 x6 s',real=True)  # s = x5^(1/3) (real cube root), x5=s**3
lam=sp.symbols('lambda',positive=True)
z=[x1,x2,s,x6/(3*s**2),x3/(3*s)-R(2,9)*x6**2/s**5,x4/(3*s)-R(5,9)*x3*x6/s**4+R(10,27)*x6**3/s**8]
Z=z
a=[Z[2],lam*Z[2]+Z[3],R(1,2)*(lam**2*Z[2]+2*lam*Z[3]+Z[4]),R(1,6)*(lam**3*Z[2]+3*lam**2*Z[3]+3*lam*Z[4]+Z[5]),
 -R(1,24)*(lam**6*Z[0]+6*lam**5*Z[1]+14*lam**4*Z[2]+16*lam**3*Z[3]+9*lam**2*Z[4]+2*lam*Z[5]),
 R(1,120)*(lam**7*Z[0]+5*lam**6*Z[1]+10*lam**5*Z[2]+10*lam**4*Z[3]+5*lam**3*Z[4]+lam**2*Z[5])]
x5=s**3
# printed D inequalities written as expr>0 (the last one printed '<0' -> negate)
P=[x5*(3*lam+x6),
   9*lam**2*x5**2+6*lam*x5*x6+3*x3*s**4-2*x6**2,
   lam**3*x5**2+lam**2*x5*x6+lam*x3*s**4-R(2,3)*lam*x6**2+R(1,2)*x4*s**4-R(5,9)*x3*s*x6+R(10,27)*x6**3/x5,
   (lam**5*x1+5*lam**4*x2)*s**5+10*lam**3*x5**2+R(10,3)*lam**2*x5*x6+(R(5,3)*lam*x3+R(1,3)*x4)*s**4-R(10,9)*lam*x6**2-R(5,9)*x3*s*x6+R(10,27)*x6**3/x5,
   -((lam**5*x1+6*lam**4*x2)*s**5+14*lam**3*x5**2+R(16,3)*lam**2*x5*x6+(3*lam*x3+R(2,3)*x4)*s**4-2*lam*x6**2-R(10,9)*x3*s*x6+R(20,27)*x6**3/x5)]
der=[]
for i in range(6):
    e=sp.expand(z[2]*a[i])
    # normalise: multiply by s^(2m) so the x6**2 term (or lowest) is s-free like the paper's normalisation
    der.append(e)
def show(e): return sp.expand(e.subs(s**3,sp.Symbol('x5')))
for i in range(6):
    e=der[i]
    print("z3*a%d ="%(i+1), e)
print()
for j,p in enumerate(P):
    for i in range(6):
        r=sp.simplify(p/der[i])
        if r.free_symbols<= {s,lam}: print("printed D#%d  /  z3*a%d  = %s"%(j+1,i+1,r))
    # best candidate: compare against normalized
print()
# normalized corrected forms: multiply z3*a_i by c*s^(2m)/lam^p
norm={2:3*s**4,3:18*s**4,4:6*s**4,5:24*s**4/lam,6:120*s**4/lam**2}
for i,fac in norm.items():
    e=sp.expand(der[i-1]*fac)
    print("i=%d: %s > 0"%(i, e))
# difference printed vs corrected
print()
corr={1:(2,3*s**4),2:(3,18*s**4),3:(4,6*s**4),4:(6,120*s**4/lam**2),5:(5,24*s**4/lam)}
for j,(i,fac) in corr.items():
    e=sp.expand(der[i-1]*fac)
    print("printed D#%d vs z3*a%d normalised: printed - correct = %s"%(j,i,sp.expand(P[j-1]-e)))
