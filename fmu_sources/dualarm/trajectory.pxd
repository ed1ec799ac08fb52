# Types for the compiled build of trajectory.py (as dynamics.pxd): the hands' path and the joint
# reference on C doubles; the kinematics are called as C functions (cimport).
import cython
from .libm cimport cos, exp, sin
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

@cython.locals(x1=cython.double, y1=cython.double, x2=cython.double, y2=cython.double,
               vx1=cython.double, vy1=cython.double, vx2=cython.double, vy2=cython.double,
               ax1=cython.double, ay1=cython.double, ax2=cython.double, ay2=cython.double,
               half_d2=cython.double, l1=cython.double, l2=cython.double, l3=cython.double,
               l4=cython.double, elbow1=cython.double, elbow2=cython.double,
               st1=cython.double, st2=cython.double, st3=cython.double, st4=cython.double,
               qa1=cython.double, qb1=cython.double, qda1=cython.double, qdb1=cython.double,
               qdda1=cython.double, qddb1=cython.double,
               qa2=cython.double, qb2=cython.double, qda2=cython.double, qdb2=cython.double,
               qdda2=cython.double, qddb2=cython.double)
cpdef tuple _joint_values(tuple hands, tuple arms)

@cython.locals(hold_from=cython.double, quintic=cython.bint, phi=cython.double,
               t_grasp=cython.double, T=cython.double, tau=cython.double, s=cython.double,
               ds=cython.double, dds=cython.double)
cpdef (double, double, double) _carry_angle(double t, tuple path)

@cython.locals(a=cython.double, xi1=cython.double, yi1=cython.double, xi2=cython.double,
               yi2=cython.double, xf1=cython.double, yf1=cython.double, xf2=cython.double,
               yf2=cython.double, e=cython.double, fv=cython.double, fa=cython.double,
               d1=cython.double, d2=cython.double, d3=cython.double, d4=cython.double,
               th=cython.double, thd=cython.double, thdd=cython.double, c=cython.double,
               s=cython.double, r=cython.double, x0=cython.double, y0=cython.double,
               h=cython.double, xm=cython.double, ym=cython.double, vx=cython.double,
               vy=cython.double, ax=cython.double, ay=cython.double)
cpdef tuple _hand_values(double t, tuple path)
