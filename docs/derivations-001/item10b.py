import sympy as sp
a1,a2,a3,a4,l3,q3,Fx,Fy,qd=sp.symbols('a1 a2 a3 a4 l3 q3 Fx Fy qd')
c,s=sp.cos(q3),sp.sin(q3)
M=sp.Matrix([[a1,0,a4*c],[0,a2,-a4*s],[a4*c,-a4*s,a3]]); J=sp.Matrix([[0,1,-l3*s],[1,0,l3*c]])
H=-a4*qd**2*sp.Matrix([s,c,0])
sol=M.LUsolve(J.T*sp.Matrix([Fx,Fy])-H)
a5=(a4-a2*l3)/(a4-a1*l3); a6=(a4*l3-a3)/(a4-a1*l3); a7=a2*a6+a4*a5; a8=(a2*l3-a4)/c**2
rho=-a1*a2*a3+a1*a4**2*s**2+a2*a4**2*c**2
u1=sol[1]+a6/a5*s*sol[2]+a6/a5*c*qd**2; u2=a5/c**2*sol[2]+2*a5/c**2*sp.tan(q3)*qd**2
print("u1 Fy coeff - s c a7 (a4-a1 l3)/(a5 rho):",sp.simplify(sp.diff(u1,Fy)-s*c*a7*(a4-a1*l3)/(a5*rho)))
print("u2 Fy coeff - (-a2 a8 c/rho):",sp.simplify(sp.diff(u2,Fy)-(-a2*a8*c/rho)))
