# Types for the compiled build of dynamics.py (Cython 3, pure-Python mode; compile_math.py).
# Only the plant's hot path is typed: its scalars are C doubles, the same IEEE doubles as
# Python floats, and every other function keeps Python's semantics exactly. The grasp solve is
# called as a C function (cimport); the .py imports the same name for the pure path.
import cython
from .libm cimport cos, sin
from .grasp cimport solve_grasp

@cython.locals(q1=cython.double, q2=cython.double, q3=cython.double, q4=cython.double,
               qd1=cython.double, qd2=cython.double, qd3=cython.double, qd4=cython.double,
               w1=cython.double, w2=cython.double, w3=cython.double, w4=cython.double,
               e1=cython.double, e2=cython.double, e3=cython.double, e4=cython.double,
               guessed=cython.bint)
cpdef tuple forward_dynamics_values(tuple k, q, qd, u, double m, bint grasped, guess)

@cython.locals(a1=cython.double, a2=cython.double, a3=cython.double, a4=cython.double,
               a5=cython.double, a6=cython.double, l1=cython.double, l2=cython.double,
               l3=cython.double, l4=cython.double, b1=cython.double, b2=cython.double,
               b3=cython.double, b4=cython.double, mu=cython.double, grav=cython.double,
               coupling=cython.double, cor=cython.double,
               s1=cython.double, c1=cython.double, s2=cython.double, c2=cython.double,
               s3=cython.double, c3=cython.double, s4=cython.double, c4=cython.double,
               s12=cython.double, c12=cython.double, s34=cython.double, c34=cython.double,
               f1=cython.double, fs=cython.double, f2=cython.double, n=cython.int)
cpdef (double, double, double, double, double, double, double, double, int) forward_scalars(
    tuple k, double q1, double q2, double q3, double q4, double qd1, double qd2, double qd3,
    double qd4, double w1, double w2, double w3, double w4, double m, bint grasped,
    bint guessed, double e1, double e2, double e3, double e4)
