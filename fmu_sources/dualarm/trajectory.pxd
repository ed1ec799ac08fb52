# Types for the compiled build of trajectory.py (as dynamics.pxd): one arm's joint reference
# on C doubles; the kinematics are called as C functions (cimport).
import cython
from .kinematics cimport (arm_inverse_kinematics, arm_jacobian_derivative_entries,
                                 arm_jacobian_entries)

cpdef double _nearest_turn(double angle, double anchor)

@cython.locals(qa=cython.double, qb=cython.double)
cpdef (double, double) _arm_angles(double x, double y, double base_x, double la, double lb,
                                   double elbow, int arm, double anchor_a, double anchor_b)

@cython.locals(qa=cython.double, qb=cython.double, j11=cython.double, j12=cython.double,
               j21=cython.double, j22=cython.double, d11=cython.double, d12=cython.double,
               d21=cython.double, d22=cython.double, inv_det=cython.double)
cpdef (double, double, double, double, double, double) _arm_reference(
    double x, double y, double vx, double vy, double ax, double ay, double base_x, double la,
    double lb, double elbow, int arm, double anchor_a, double anchor_b)
