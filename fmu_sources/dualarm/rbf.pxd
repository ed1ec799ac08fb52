# Types for the compiled build of rbf.py (as dynamics.pxd): the kernels of the controller's
# step as C loops over typed memoryviews of the array('d') buffers; numpy's Python API is
# not called on this path.
import cython
from .libm cimport exp

@cython.locals(n=cython.Py_ssize_t, i=cython.Py_ssize_t, j=cython.Py_ssize_t,
               row=cython.Py_ssize_t, width=cython.double, total=cython.double,
               d=cython.double)
cpdef void activations_into(double[::1] H, double[::1] z_bar, Z,
                            double[::1] centres, double[::1] z_c, double[::1] z_s,
                            double eta)

@cython.locals(j=cython.Py_ssize_t, row=cython.Py_ssize_t, h=cython.double,
               k0=cython.double, k1=cython.double, k2=cython.double, k3=cython.double)
cpdef list network_output(double[::1] H, double[::1] W)

cpdef double weight_rate(double gamma_h, double s, double gamma_delta, double w)

@cython.locals(j=cython.Py_ssize_t, row=cython.Py_ssize_t, s0=cython.double,
               s1=cython.double, s2=cython.double, s3=cython.double,
               gamma_delta=cython.double, gamma_h=cython.double)
cpdef void adapt_into(double[::1] W, double[::1] H, s, double gamma, double delta)
