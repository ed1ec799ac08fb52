# Types for the compiled build of fuzzy.py (as dynamics.pxd): the rule firing and the
# centroid sums on C doubles and C ints.
import cython

@cython.locals(n=cython.int)
cpdef int _ceil(double x)

@cython.locals(u=cython.double, i=cython.int)
cpdef tuple _locate(double x, double x_range)

@cython.locals(i=cython.int, j=cython.int, r=cython.int, fi=cython.double, fj=cython.double,
               gi=cython.double, gj=cython.double, levels1=list, levels2=list)
cpdef tuple _fire(double e, double ed, double e_range, double ed_range, tuple sets1,
                  tuple sets2)

cpdef void _aggregate(list levels1, list levels2, int k1, int k2, double w)

@cython.locals(s0=cython.double, s1=cython.double, a=cython.double, b=cython.double,
               t=cython.double, k=cython.int, n_left=cython.int, n_right=cython.int,
               n_rise=cython.int, n_fall=cython.int, p0=list, p1=list)
cpdef double _centroid(list levels, double m, int n, list q0, list q1, list qk0, list qk1)
