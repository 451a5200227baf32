/*
 * rcmarm._core, shared by every unit: the Python and NumPy headers, the portability macros, the
 * exception classes and the small vector helpers. docs/architecture.md ("The compiled core")
 * lists the units and their headers.
 *
 * The NumPy C API is one table (PY_ARRAY_UNIQUE_SYMBOL) that module.c fills (import_array); the
 * other units see it through NO_IMPORT_ARRAY.
 */
#ifndef RCM_CORE_H
#define RCM_CORE_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_22_API_VERSION
#define PY_ARRAY_UNIQUE_SYMBOL rcm_ARRAY_API
#ifndef RCM_IMPORT_ARRAY
#define NO_IMPORT_ARRAY
#endif
#include <numpy/arrayobject.h>

#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#ifndef M_PI /* MSVC defines it only with _USE_MATH_DEFINES */
#define M_PI 3.14159265358979323846
#endif

/* ---------------------------------------------------------------- portability */

#if defined(__GNUC__) || defined(__clang__)
#define RCM_INLINE static inline __attribute__((always_inline))
#define RCM_NOINLINE static __attribute__((noinline, cold, unused))
#define RCM_RESTRICT __restrict__
#define RCM_UNLIKELY(x) __builtin_expect(!!(x), 0)
#elif defined(_MSC_VER)
#define RCM_INLINE static __forceinline
#define RCM_NOINLINE static __declspec(noinline)
#define RCM_RESTRICT __restrict
#define RCM_UNLIKELY(x) (x)
#else
#define RCM_INLINE static inline
#define RCM_NOINLINE static
#define RCM_RESTRICT
#define RCM_UNLIKELY(x) (x)
#endif

/* RCM_API marks what one unit defines for the others: hidden outside the extension (only
 * PyInit__core is exported), so calls between the units bind directly, without the PLT. */
#if (defined(__GNUC__) || defined(__clang__)) && !defined(_WIN32)
#define RCM_API __attribute__((visibility("hidden")))
#else
#define RCM_API
#endif

/* The batch kernels are compiled twice on x86 with GCC/clang: for the baseline ISA (SSE2, what a
 * portable wheel may assume) and for AVX2+FMA, chosen once at import from the running CPU. This
 * is not -march=native: both versions are in the binary. */
#if (defined(__GNUC__) || defined(__clang__)) && (defined(__x86_64__) || defined(__i386__))
#define RCM_AVX2_CLONE 1
#define RCM_TARGET_AVX2 __attribute__((target("avx2,fma")))
#include <immintrin.h>
#else
#define RCM_AVX2_CLONE 0
#endif

/* Exception classes handed over by rcmarm.kinematics.fast (set_errors, module.c): rcmarm's own
 * tree. */
RCM_API extern PyObject *ConfigurationError;
RCM_API extern PyObject *FrameNotFoundError;
RCM_API extern PyObject *ControlError;

/* The extension's types (module.c adds them to the module). */
RCM_API extern PyTypeObject ModelType;   /* model.c */
RCM_API extern PyTypeObject SSType;      /* stack.c */

/* ---------------------------------------------------------------- tolerances */

/* The tolerances of every decision at a bound, shared by both backends (exported as
 * _core.LIMIT_TOL and RATE_TOL; the numpy steps read them, priority/base.py's BOUND_TOL is
 * RATE_TOL). A joint within LIMIT_TOL [rad, m] of a position limit is at it. A rate within
 * RATE_TOL [rad/s, m/s] of a bound (or of 0) is at it: it blocks a joint, violates a bound or
 * activates a row only beyond it. RATE_TOL sits far above the rounding noise of the rates
 * (observed up to 4.4e-11 between backends and CPUs with plain pseudo-inverses near a
 * singularity: a rate that is exactly 0 or at a bound in exact arithmetic) and far below any
 * motion that matters (1e-12 rad in a 1 ms period), so no decision hinges on the last bits of a
 * float, whichever CPU, libm or SIMD build computed it. */
#define LIMIT_TOL 1e-12
#define RATE_TOL 1e-9
/* The thresholds that the numpy reference shares (exported in _core.CONSTANTS, read there):
 * log(R) by its series below SO3_SMALL, by its axis within SO3_NEAR_PI of pi; a denominator
 * that is no more than TINY is zero; cartesian5's axes are parallel when |z x z_ref| < PARALLEL. */
#define SO3_SMALL 1e-6
#define SO3_NEAR_PI 1e-3
#define TINY 1e-300
#define PARALLEL 1e-12
#define AXIS_SNAP 1e-15  /* |off-axis component| below which a unit axis counts as x, y or z */

/* ---------------------------------------------------------------- small vector helpers */

static inline double dot3(const double *a, const double *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
static inline void cross3(const double *a, const double *b, double *c)
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

static inline double clip(double x, double lo, double hi)
{
    const double y = x > lo ? x : lo; /* np.clip = minimum(maximum(x, lo), hi) */
    return y < hi ? y : hi;
}


#endif /* RCM_CORE_H */
