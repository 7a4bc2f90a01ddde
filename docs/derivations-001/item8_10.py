import sympy as sp
t=sp.symbols('t')
m1,m2,m3,I3,d3,l3=sp.symbols('m1 m2 m3 I3 d3 l3',positive=True)
q=[sp.Function('q%d'%i)(t) for i in (1,2,3)]
qd=[sp.diff(qi,t) for qi in q]
# link1 translates along y with q1; link2 at (q2, q1); link3 COM at (q2+d3 cos q3, q1+d3 sin q3)
T=sp.Rational(1,2)*m1*qd[0]**2+sp.Rational(1,2)*m2*(qd[0]**2+qd[1]**2)\
 +sp.Rational(1,2)*m3*(sp.diff(q[1]+d3*sp.cos(q[2]),t)**2+sp.diff(q[0]+d3*sp.sin(q[2]),t)**2)+sp.Rational(1,2)*I3*qd[2]**2
Q=sp.symbols('Q1:4'); Qd=sp.symbols('Qd1:4'); Qdd=sp.symbols('Qdd1:4')
rep={}
for i in range(3):
    rep[sp.diff(q[i],t,2)]=Qdd[i]
for i in range(3): rep[qd[i]]=Qd[i]
for i in range(3): rep[q[i]]=Q[i]
EL=[sp.expand(sp.simplify((sp.diff(sp.diff(T,qd[i]),t)-sp.diff(T,q[i])).subs(rep))) for i in range(3)]
M=sp.Matrix(3,3,lambda i,j: sp.diff(EL[i],Qdd[j]))
H=sp.Matrix([sp.simplify(EL[i]-sum(M[i,j]*Qdd[j] for j in range(3))) for i in range(3)])
a1,a2,a3,a4=sp.symbols('a1:5')
back={m1+m2+m3:a1}
sub={m3*d3:a4}
print("M derived =",sp.simplify(M)); print("H derived =",sp.simplify(H))
c,s_=sp.cos(Q[2]),sp.sin(Q[2])
Mp=sp.Matrix([[a1,0,a4*c],[0,a2,-a4*s_],[a4*c,-a4*s_,-a3]])
av={a1:m1+m2+m3,a2:m2+m3,a3:I3+m3*d3**2,a4:m3*d3}
print("M derived - M printed(subs a):",sp.simplify(M-Mp.subs(av)))
Hp=-a4*Qd[2]**2*sp.Matrix([s_,c,0])
print("H derived - H printed:",sp.simplify(H-Hp.subs(av)))
pe=sp.Matrix([Q[1]+l3*c,Q[0]+l3*s_])
J=pe.jacobian(Q); print("J derived =",J)
# ---- item 9: work in a-parameters with corrected M33=+a3
Mc=sp.Matrix([[a1,0,a4*c],[0,a2,-a4*s_],[a4*c,-a4*s_,a3]])
Fx,Fy=sp.symbols('Fx Fy'); F=sp.Matrix([Fx,Fy])
sol=Mc.LUsolve(J.T*F-Hp)
sol=[sp.simplify(x) for x in sol]
w=sp.Matrix([-l3*c,l3*s_,1]); print("J*w =",sp.simplify(J*w))
a5=(a4-a2*l3)/(a4-a1*l3); a6=(a4*l3-a3)/(a4-a1*l3)
print("q1'' - (a5 tan v1 + a6 sec v2) [M33=+a3]:",sp.simplify(sol[0]-(a5*sp.tan(Q[2])*sol[1]+a6/c*sol[2])))
solbad=Mp.LUsolve(J.T*F-Hp)
print("same with printed M33=-a3 :",sp.simplify(solbad[0]-(a5*sp.tan(Q[2])*solbad[1]+a6/c*solbad[2])).subs({a1:2,a2:1.5,a3:2,a4:1,l3:2,Q[2]:0.3,Qd[2]:0.7,Fx:1,Fy:-0.5}))
rho1=-a1*a2*a3+a1*a4**2-a1*a4**2*c**2+a4**2*a2*c**2
rho2=-a1*a2*a3+a1*a4**2*s_**2+a2*a4**2*c**2
q3d=Qd[2]
v1p=((a4**2-a1*a3)*a4*c*q3d**2+(a4*a1*l3*s_**2+a4**2*c**2-a1*a3)*Fx+(a4-a1*l3)*a4*s_*c*Fy)/rho1
v2p=((a2-a1)*a4**2*s_*c*q3d**2+(a2*l3-a4)*a1*s_*Fx+(a4-a1*l3)*a2*c*Fy)/rho2
print("rho1 - rho2 =",sp.simplify(rho1-rho2))
print("det(Mc) =",sp.factor(sp.simplify(Mc.det())))
def coeffs(e):
    e=sp.expand(sp.simplify(e*(-Mc.det())))
    return [sp.simplify(sp.expand(e).coeff(q3d,2)), sp.simplify(sp.expand(e).coeff(Fx)), sp.simplify(sp.expand(e).coeff(Fy))]
print("q2'' derived * (-detM): [q3d^2, Fx, Fy] coeffs =",coeffs(sol[1]))
print("v1 printed  * (-detM):",coeffs(v1p))
print("q3'' derived * (-detM):",coeffs(sol[2]))
print("v2 printed  * (-detM):",coeffs(v2p))
num={a1:2,a2:sp.Rational(3,2),a3:sp.Rational(5,4),a4:sp.Rational(1,2),l3:2,Q[2]:sp.Rational(3,10),Qd[2]:sp.Rational(7,10),Fx:1,Fy:sp.Rational(-1,2)}
print("numeric check (a1=2,a2=1.5,a3=1.25,a4=.5,l3=2,q3=.3,q3d=.7,F=(1,-.5)): q2''=%s v1p=%s ; q3''=%s v2p=%s"%tuple(sp.N(e.subs(num),8) for e in [sol[1],v1p,sol[2],v2p]))
import pickle
pickle.dump({'sol':sol},open('robot_sol.pkl','wb'))
# ---- item 10: (32)-(33)
A5,A6=sp.symbols('a5 a6')
qq=[sp.Function('p%d'%i)(t) for i in (1,2,3)]
V1,V2=sp.symbols('v1 v2')
y1=qq[1]-A6/A5*(sp.cos(qq[2])-1); y2=A5*sp.tan(qq[2]); y3=qq[0]-A6*sp.sin(qq[2])
dd={sp.diff(qq[1],t,2):V1, sp.diff(qq[2],t,2):V2, sp.diff(qq[0],t,2):A5*sp.tan(qq[2])*V1+A6/sp.cos(qq[2])*V2}
u1=V1+A6/A5*sp.sin(qq[2])*V2+A6/A5*sp.cos(qq[2])*sp.diff(qq[2],t)**2
u2=A5/sp.cos(qq[2])**2*V2+2*A5/sp.cos(qq[2])**2*sp.tan(qq[2])*sp.diff(qq[2],t)**2
print("y1''-u1:",sp.simplify(sp.diff(y1,t,2).subs(dd)-u1))
print("y2''-u2:",sp.simplify(sp.diff(y2,t,2).subs(dd)-u2))
print("y3''-y2 u1:",sp.simplify(sp.diff(y3,t,2).subs(dd)-y2*u1))
# ---- summary input transformation
u1_true=sol[1]+a6/a5*s_*sol[2]+a6/a5*c*q3d**2
u2_true=a5/c**2*sol[2]+2*a5/c**2*sp.tan(Q[2])*q3d**2
a7=a2*a6+a4*a5; a8=(a2*l3-a4)/c**2; a9=a2*a6*l3+a4*a5*l3-a4*a6
u1p=((a4**2-a1*a3)*a7*c*q3d**2+((a4**2*c**2-a1*a3)*a5+a1*a9*s_**2)*Fx+(s_*c*a7*a4-a1*l3)*Fy)/(a5*rho2)
u2p=(a5*a4**2*c*s_*(a2-a1)*q3d**2)/(c**2*rho2)+2*a5/c**2*sp.tan(Q[2])*q3d**2+a1*a5*a8*s_/rho2*Fx+a2*c/rho2*Fy
for nm,tr,pr in [('u1',u1_true,u1p),('u2',u2_true,u2p)]:
    D=-Mc.det()
    et=sp.expand(sp.simplify(tr*D*a5*c**2)); ep=sp.expand(sp.simplify(pr*D*a5*c**2))
    for key in [q3d**2,Fx,Fy]:
        ct=sp.simplify(sp.expand(sp.simplify(tr*D)).coeff(key)); cp=sp.simplify(sp.expand(sp.simplify(pr*D)).coeff(key))
        print(nm,key,": correct*(-detM) =",sp.factor(ct)," | printed*(-detM) =",sp.factor(cp), " | equal:",sp.simplify(ct-cp)==0)
    print(nm," numeric (a-values of Table1 with d3=.5): correct=",sp.N(tr.subs(num),8)," printed=",sp.N(pr.subs(num),8))
