# Types for the compiled build of kinematics.py (as dynamics.pxd): one arm's closed-form
# inverse kinematics and Jacobian entries on C doubles, for the trajectory's hot path.
import cython
from .libm cimport atan2, cos, isfinite, sin, sqrt

@cython.locals(dx=cython.double, dy=cython.double, cb=cython.double, sb=cython.double,
               qa=cython.double, qb=cython.double)
cpdef (double, double) arm_inverse_kinematics(double x, double y, double base_x, double la,
                                              double lb, double elbow, int arm)

@cython.locals(sab=cython.double, cab=cython.double)
cpdef (double, double, double, double) arm_jacobian_entries(double qa, double qb, double la,
                                                            double lb)

@cython.locals(sa=cython.double, ca=cython.double, sab=cython.double, cab=cython.double,
               wab=cython.double)
cpdef (double, double, double, double) arm_jacobian_derivative_entries(
    double qa, double qb, double qda, double qdb, double la, double lb)
