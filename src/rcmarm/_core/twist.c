/*
 * rcmarm._core: the twist of eqs. 16-20 (control/twist.py).
 *
 * The rotation log, the saturated zones of eqs. 17 and 19, the feedforward; shared by the
 * stack's tasks (tasks_motion.c, tasks_rates.c: resolved rates) and the step (stack.c).
 */
#include "twist.h"

/* kinematics/so3.log_so3: rotation vector theta u, theta from atan2, a series near 0 and the
 * axis from the symmetric part near pi (eq. 18 made robust). R row-major 3x3. */
void log_so3(const double *R, double *w)
{
    const double v[3] = {0.5 * (R[7] - R[5]), 0.5 * (R[2] - R[6]), 0.5 * (R[3] - R[1])};
    const double s = sqrt(dot3(v, v));
    const double c = 0.5 * (R[0] + R[4] + R[8] - 1.0);
    const double theta = atan2(s, c);
    if (theta < SO3_SMALL) {
        const double f = 1.0 + theta * theta / 6.0;
        for (int i = 0; i < 3; ++i)
            w[i] = v[i] * f;
        return;
    }
    if (theta < M_PI - SO3_NEAR_PI) {
        const double f = theta / s;
        for (int i = 0; i < 3; ++i)
            w[i] = v[i] * f;
        return;
    }
    /* Near pi: (R + R^T)/2 - cos(theta) I = (1 - cos theta) u u^T; the largest diagonal entry's
     * column is the best-conditioned multiple of u; the sign comes from v. */
    double B[9];
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            B[3 * i + j] = 0.5 * (R[3 * i + j] + R[3 * j + i]) - (i == j ? c : 0.0);
    int k = 0;
    if (B[4] > B[0])
        k = 1;
    if (B[8] > B[4 * k])
        k = 2;
    const double d = sqrt(B[4 * k] > TINY ? B[4 * k] : TINY);
    double u[3] = {B[k] / d, B[3 + k] / d, B[6 + k] / d};
    const double nu = sqrt(dot3(u, u));
    for (int i = 0; i < 3; ++i)
        u[i] /= nu;
    const double sg = dot3(u, v) < 0.0 ? -1.0 : 1.0;
    for (int i = 0; i < 3; ++i)
        w[i] = sg * u[i] * theta;
}

/* |x| of a 3-vector without overflow or underflow in the squares (as math.hypot). */
double norm3(const double *x)
{
    const double s = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
    if (s > DBL_MIN && s < DBL_MAX)
        return sqrt(s);
    if (isnan(s))
        return s;
    double m = fabs(x[0]);
    if (fabs(x[1]) > m)
        m = fabs(x[1]);
    if (fabs(x[2]) > m)
        m = fabs(x[2]);
    if (m == 0.0 || isinf(m))
        return m;
    const double a = x[0] / m, b = x[1] / m, c = x[2] / m;
    return m * sqrt(a * a + b * b + c * c);
}

/* control/twist.py _saturated, the zones of eqs. 17 and 19 for an error e (3): zero inside eps,
 * e / cycles / dt while that is slower than limit, else limit along e; no intermediate overflows.
 * Returns 1 inside eps (the task is met there), else 0. */
int sat_zone(const double *e, double eps, double cycles, double limit, double dt,
                    double *v)
{
    const double d = norm3(e);
    if (d < eps) {
        v[0] = v[1] = v[2] = 0.0;
        return 1;
    }
    if (isnan(d)) {
        v[0] = v[1] = v[2] = NAN;
        return 0;
    }
    if (isinf(d)) { /* |e| beyond the float range: its infinite components set the way */
        double u[3];
        for (int i = 0; i < 3; ++i)
            u[i] = isinf(e[i]) ? copysign(1.0, e[i]) : 0.0;
        const double f = limit / norm3(u);
        for (int i = 0; i < 3; ++i)
            v[i] = u[i] * f;
        return 0;
    }
    if (d / cycles / dt < limit) {
        for (int i = 0; i < 3; ++i)
            v[i] = e[i] / cycles / dt;
        return 0;
    }
    for (int i = 0; i < 3; ++i)
        v[i] = (e[i] / d) * limit;
    return 0;
}
/* control/twist.py with_feedforward: the reference's velocity ff (3) added to the proportional
 * term t (3), then saturated at limit along the sum (v_max or w_max): t <- ff + t, scaled to
 * |t| <= limit with its direction kept. */
void add_feedforward(double *t, const double *ff, double limit)
{
    for (int i = 0; i < 3; ++i)
        t[i] = t[i] + ff[i];
    const double d = norm3(t);
    if (d > limit) {
        const double f = limit / d;
        for (int i = 0; i < 3; ++i)
            t[i] = t[i] * f;
    }
}

/* Does a feedforward twist move the reference (a nonzero component)? */
int ff_moves(const double *ff)
{
    for (int i = 0; i < 6; ++i)
        if (ff[i] != 0.0)
            return 1;
    return 0;
}

/* An optional feedforward twist (6: [v; w], base frame): 0 for None (ff untouched), 1 when read
 * (any value, zeros included), -1 with ControlError (not 6 finite numbers). */
int read_feedforward(PyObject *obj, double *ff)
{
    if (obj == Py_None)
        return 0;
    PyArrayObject *a = (PyArrayObject *)PyArray_FROMANY(obj, NPY_DOUBLE, 0, 0,
                                                        NPY_ARRAY_ALIGNED | NPY_ARRAY_FORCECAST);
    if (!a) {
        if (PyErr_ExceptionMatches(PyExc_TypeError) ||
            PyErr_ExceptionMatches(PyExc_ValueError)) {
            PyErr_Clear();
            PyErr_Format(ControlError, "feedforward must be a twist of 6 numbers [v; w], got %R",
                         obj);
        }
        return -1;
    }
    if (PyArray_NDIM(a) != 1 || PyArray_DIM(a, 0) != 6) {
        Py_DECREF(a);
        PyErr_SetString(ControlError, "feedforward must be a twist of 6 numbers [v; w]");
        return -1;
    }
    int bad = 0;
    for (int i = 0; i < 6; ++i) {
        ff[i] = *(double *)PyArray_GETPTR1(a, i);
        bad |= !isfinite(ff[i]);
    }
    Py_DECREF(a);
    if (bad) {
        PyErr_SetString(ControlError, "feedforward twist holds NaN or inf");
        return -1;
    }
    return 1;
}

