# The C twins of libm.py's names for the typed modules (cimported by their .pxd files): the C
# library's sin, cos, tanh, exp, sqrt, atan2 and isfinite, with the errors of Python's math module where it raises one
# (math.sin(inf), math.cos(inf), math.sqrt(-1.0): ValueError "math domain error"; math.exp(1e3):
# OverflowError "math range error"; an underflow gives 0.0 in both). NaN passes through, as in
# math.
from libc.math cimport (sin as c_sin, cos as c_cos, tanh as c_tanh, exp as c_exp, sqrt as c_sqrt,
                        atan2 as c_atan2, isinf, isfinite as c_isfinite)

cdef inline double sin(double x) except? -2.0:
    if isinf(x):
        raise ValueError("math domain error")
    return c_sin(x)

cdef inline double cos(double x) except? -2.0:
    if isinf(x):
        raise ValueError("math domain error")
    return c_cos(x)

cdef inline double sqrt(double x) except? -1.0:
    if x < 0.0:
        raise ValueError("math domain error")
    return c_sqrt(x)

cdef inline double exp(double x) except? -1.0:
    cdef double y = c_exp(x)
    if isinf(y) and not isinf(x):
        raise OverflowError("math range error")
    return y

# math.tanh, math.atan2 and math.isfinite raise nothing for a float.
cdef inline double tanh(double x):
    return c_tanh(x)

cdef inline double atan2(double y, double x):
    return c_atan2(y, x)

cdef inline bint isfinite(double x):
    return c_isfinite(x)
