/*
 * rcmarm._core: the twist of eqs. 16-20 (twist.c; control/twist.py is the reference): log of a
 * rotation, the saturated zones, the feedforward, and reading the target and the feedforward.
 */
#ifndef RCM_TWIST_H
#define RCM_TWIST_H

#include "core.h"

/* kinematics/so3.log_so3: rotation vector of R (row-major 3 x 3). */
RCM_API void log_so3(const double *R, double *w);
/* |x| of a 3-vector without overflow or underflow in the squares (as math.hypot). */
RCM_API double norm3(const double *x);
/* control/twist.py _saturated: v (3) for the error e (3); 1 inside eps (the task is met). */
RCM_API int sat_zone(const double *e, double eps, double cycles, double limit, double dt,
                     double *v);
/* control/twist.py with_feedforward: t <- ff + t, saturated at limit along the sum. */
RCM_API void add_feedforward(double *t, const double *ff, double limit);
/* A feedforward twist (6) with a nonzero component. */
RCM_API int ff_moves(const double *ff);
/* An optional feedforward twist (6: [v; w]): 0 for None, 1 when read, -1 with ControlError. */
RCM_API int read_feedforward(PyObject *obj, double *ff);

#endif /* RCM_TWIST_H */
