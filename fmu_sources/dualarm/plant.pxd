# Types for the compiled build of plant.py (as dynamics.pxd): the RK4 stages on C doubles,
# calling the forward dynamics as a C function (cimport).
import cython
from .dynamics cimport forward_scalars

@cython.locals(half=cython.double, sixth=cython.double, grasped=cython.bint,
               guessed=cython.bint, branches=cython.int,
               q1=cython.double, q2=cython.double, q3=cython.double, q4=cython.double,
               w1=cython.double, w2=cython.double, w3=cython.double, w4=cython.double,
               u1=cython.double, u2=cython.double, u3=cython.double, u4=cython.double,
               g1=cython.double, g2=cython.double, g3=cython.double, g4=cython.double,
               x1=cython.double, x2=cython.double, x3=cython.double, x4=cython.double,
               y1=cython.double, y2=cython.double, y3=cython.double, y4=cython.double,
               z1=cython.double, z2=cython.double, z3=cython.double, z4=cython.double,
               f1=cython.double, fs1=cython.double, f2=cython.double, fs2=cython.double,
               a11=cython.double, a12=cython.double, a13=cython.double, a14=cython.double,
               a21=cython.double, a22=cython.double, a23=cython.double, a24=cython.double,
               a31=cython.double, a32=cython.double, a33=cython.double, a34=cython.double,
               a41=cython.double, a42=cython.double, a43=cython.double, a44=cython.double)
cpdef tuple rk4_values(tuple k, q, qd, u, double m, double t, double hs, n, double t_switch,
                       guess)
