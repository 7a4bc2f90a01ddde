import numpy as np, itertools
from chained_num import *
def params(m1,m2,m3,I3,d3,l3,I_about_joint=False):
    a1=m1+m2+m3; a2=m2+m3; a3=I3 if I_about_joint else I3+m3*d3**2; a4=m3*d3
    a5=(a4-a2*l3)/(a4-a1*l3); a6=(a4*l3-a3)/(a4-a1*l3); return a1,a2,a3,a4,a5,a6
def chain(q,dq,a5,a6):
    q1,q2,q3=q; d1,d2,d3=dq
    return np.array([q2-a6/a5*(np.cos(q3)-1), d2+a6/a5*np.sin(q3)*d3, a5*np.tan(q3), a5*d3/np.cos(q3)**2, q1-a6*np.sin(q3), d1-a6*np.cos(q3)*d3])
P=params(0.5,0.5,1.0,1.0,1.0,2.0); print("Table 1: a1..a6 =",P)
cases=[((0.93,5.43,-0.4*np.pi),(0,2.5,0),np.array([5.50,-2.50,-2.20,0,1.00,0])),((5,0,np.pi/4),(0,0,0),np.array([0.029,0,0.714,0,4.949,0]))]
for q,dq,xp in cases:
    print("q0=",q," -> x0(Table1) =",np.round(chain(q,dq,P[4],P[5]),4)," printed",xp)
# fit a5,a6 from second printed x0
print("from case2: a5=y2=0.714; a6 from y3: ",(5-4.949)/np.sin(np.pi/4)," a6/a5 from y1:",0.029/(1-np.cos(np.pi/4)))
for a5,a6 in [(5/7,1/14)]:
    for q,dq,xp in cases: print(" a5=5/7,a6=1/14: q0=",q," x0=",np.round(chain(q,dq,a5,a6),4))
# search over plausible parameter misreadings
vals=[0.25,0.5,1.0,1.5,2.0]
hits=[]
for m1,m2,m3,I3,d3,l3 in itertools.product([0.5,1.0],[0.5,1.0],[0.5,1.0],vals,vals,vals):
  for ij in (False,True):
    try: a=params(m1,m2,m3,I3,d3,l3,ij)
    except ZeroDivisionError: continue
    if abs(a[4]-0.714)<0.0015 and abs(a[5]-0.0718)<0.0012: hits.append((m1,m2,m3,I3,d3,l3,ij,np.round(a,4)))
print("parameter sets (grid) reproducing a5~0.714,a6~0.072:"); [print("  m=(%g,%g,%g) I3=%g d3=%g l3=%g I_about_joint=%s a=%s"%h) for h in hits]
# specific misreadings
for lab,args in [("swap d3/l3",(0.5,0.5,1,1,2,1)),("I3 about joint",(0.5,0.5,1,1,1,2,True)),("d3=l3/2 ... d3=0.5",(0.5,0.5,1,1,0.5,2)),("d3=l3=2",(0.5,0.5,1,1,2,2)),("I3=m3 l3^2/12",(0.5,0.5,1,1/3,1,2))]:
    try: print(" ",lab,np.round(params(*args),4))
    except ZeroDivisionError: print(" ",lab,"a4-a1 l3 = 0 (singular)")
# item 12
print("\n== item12, lambda=1")
X=[("printed x0 #1",cases[0][2]),("printed x0 #1 with x2=+2.5",np.array([5.5,2.5,-2.2,0,1,0])),("printed x0 #2",cases[1][2]),
   ("Table1-mapped #1",chain(*cases[0][:2],P[4],P[5])),("Table1-mapped #2",chain(*cases[1][:2],P[4],P[5])),
   ("a5=5/7,a6=1/14 mapped #1",chain(*cases[0][:2],5/7,1/14)),("a5=5/7,a6=1/14 mapped #2",chain(*cases[1][:2],5/7,1/14))]
for nm,x in X:
    z=T(x); a=acoef(z,1.0)
    print("%-28s z0=%s sign(z3*a_i)=%s inD=%s printedD=%s z3 first zero t=%s"%(nm,np.round(z,4),np.sign(z[2]*a).astype(int),inD(x,1.0),inD_printed(x,1.0),z3_first_zero(x,1.0)))
