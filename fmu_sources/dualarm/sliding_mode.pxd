# Types for the compiled build of sliding_mode.py (as dynamics.pxd): the sliding-mode law of
# both controllers on C doubles, joint by joint; its arguments stay Python sequences.
import cython
from .libm cimport isfinite, tanh

cpdef double _switch(double v, str kind, double boundary_layer) except? -2.0

@cython.locals(m11=cython.double, m12=cython.double, m22=cython.double, m33=cython.double,
               m34=cython.double, m44=cython.double,
               n11=cython.double, n12=cython.double, n22=cython.double, n33=cython.double,
               n34=cython.double, n44=cython.double,
               q1=cython.double, q2=cython.double, q3=cython.double, q4=cython.double,
               v1=cython.double, v2=cython.double, v3=cython.double, v4=cython.double,
               r1=cython.double, r2=cython.double, r3=cython.double, r4=cython.double,
               p1=cython.double, p2=cython.double, p3=cython.double, p4=cython.double,
               a1=cython.double, a2=cython.double, a3=cython.double, a4=cython.double,
               e1=cython.double, e2=cython.double, e3=cython.double, e4=cython.double,
               d1=cython.double, d2=cython.double, d3=cython.double, d4=cython.double,
               z1=cython.double, z2=cython.double, z3=cython.double, z4=cython.double,
               g1=cython.double, g2=cython.double, g3=cython.double, g4=cython.double,
               l1=cython.double, l2=cython.double, l3=cython.double, l4=cython.double,
               s1=cython.double, s2=cython.double, s3=cython.double, s4=cython.double,
               k1=cython.double, k2=cython.double, k3=cython.double, k4=cython.double,
               u1=cython.double, u2=cython.double, u3=cython.double, u4=cython.double,
               ratio=cython.double)
cpdef tuple sliding_mode_law(q, qd, q_ref, qd_ref, qdd_ref, K_hat, double c1, double c2, lam,
                             double sigma, M, Mdot, switching, double boundary_layer, t=*)
