# Types for the compiled build of grasp.py (as dynamics.pxd): the closed-form grasp solve.
import cython
from .libm cimport isfinite, sqrt

@cython.locals(positive=cython.bint, n=cython.int, wx=cython.double, wy=cython.double,
               ay=cython.double)
cpdef (double, double, double, int) solve_grasp(
    double a0x, double a0y, double gx, double gy, double wa11, double wa12, double wa22,
    double wb11, double wb12, double wb22, double m, double mu, double grav)

cpdef object grasp_root(double A, double B, double c, double g2, double near)
