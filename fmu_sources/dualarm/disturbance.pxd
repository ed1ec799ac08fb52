# Types for the compiled build of disturbance.py (as dynamics.pxd): the scenario-2 joint
# disturbance of one time on C doubles.
import cython
from .libm cimport isfinite, sin

@cython.locals(i=cython.int, x=cython.double, out=list)
cpdef tuple _joint_values(double t, tuple sines, tuple step_from)
