# Section 4 (28): phi = y1^(1/n) (printed) vs y_l^(1/n); relative degree of h = x1 (= y1) along f0 = f + g1 phi, g2
import sympy as sp
def chained(r, which, expo):
    l=len(r); ys=[[sp.Symbol('y%d_%d'%(i+1,j),real=True) for j in range(r[i])] for i in range(l)]
    X=[v for ch in ys for v in ch]; n=len(X)
    last=ys[which][0]
    # positive symbol trick: replace by positive to allow fractional power
    pos=sp.Symbol('P',positive=True)
    phi=pos**sp.Rational(1,expo)
    f0={}; g2={}
    for i in range(l):
        for j in range(r[i]-1): f0[ys[i][j]]=ys[i][j+1]; g2[ys[i][j]]=0
        top=ys[i][-1]
        if i==0: f0[top]=phi; g2[top]=0
        elif i==1: f0[top]=0; g2[top]=1
        else: f0[top]=ys[i-1][0]*phi; g2[top]=0
    Xs=[pos if v==last else v for v in X]
    f0={ (pos if k==last else k): v.subs(last,pos) if hasattr(v,'subs') else v for k,v in f0.items()}
    g2={ (pos if k==last else k): v for k,v in g2.items()}
    L=lambda F,V: sp.simplify(sum(sp.diff(F,x)*V[x] for x in Xs))
    h=Xs[0]; rd=None
    for k in range(n+2):
        lg=L(h,g2)
        if lg!=0: rd=k+1; break
        h=L(h,f0)
    return n,rd,(sp.simplify(lg) if rd else None)
for r in [(1,1,1),(2,2,2),(3,3,3),(1,1,1,1),(2,2,2,2)]:
    n=sum(r); e=n if n%2 else n+1
    for which,name in [(0,'y1 (printed)'),(len(r)-1,'y_l')]:
        nn,rd,lg=chained(r,which,e)
        print("r=%s n=%d phi=%s^(1/%d): relative degree=%s  (n=%d)  L_g2 L^{rd-1}h=%s"%(r,nn,name,e,rd,nn,lg))
