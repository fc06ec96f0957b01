/*
 * ab_active_set.h -- the alloc-bench `active_set` allocator as dependency-free C99.
 *
 * Solves the box-constrained weighted least squares (seed Eq 91, generalised)
 *
 *     min_u  1/2 |Wv^(1/2) (B u - v)|^2 + 1/2 |Wu^(1/2) (u - ud)|^2   s.t.  lb <= u <= ub
 *
 * by Haerkegaard's primal active-set method: the port of allocators/active_set.py and the
 * kernels it calls (allocators/linalg.py), line for line, so that in double it agrees with
 * the numba kernel to rounding (same working-set rules, warm start, iteration cap, stop
 * tolerances, flop count).
 *
 * Sizes are fixed at compile time: AB_M virtual controls, AB_N actuators (default 2 x 4, the
 * seed's problem). Define AB_FLOAT for a single-precision build (ab_real = float).
 * No allocation, no recursion, no global state, no library but <math.h> (sqrt).
 */
#ifndef AB_ACTIVE_SET_H
#define AB_ACTIVE_SET_H

#ifndef AB_M
#define AB_M 2
#endif
#ifndef AB_N
#define AB_N 4
#endif
#if (AB_M) < 1 || (AB_N) < 1 || (AB_M) > 64 || (AB_N) > 64
#error "ab_active_set: AB_M and AB_N must be between 1 and 64"
#endif

/* status codes (the numba kernel's; AB_BAD_SIZE only from ab_solve_packed) */
#define AB_OPTIMAL 0    /* every multiplier of the working set has the right sign */
#define AB_MAX_ITER 1   /* iteration cap reached: u is feasible, not proven optimal */
#define AB_PIVOT 2      /* non-positive Cholesky pivot (H not positive definite) */
#define AB_NONFINITE 3  /* the answer is not finite */
#define AB_BAD_SIZE (-1) /* packed problem of another size than AB_M x AB_N */

/* the types shared with ab_fixed_point_newton.h (either header may come first) */
#ifndef AB_TYPES_DEFINED
#define AB_TYPES_DEFINED
#ifdef AB_FLOAT
typedef float ab_real;
#else
typedef double ab_real;
#endif

/* One problem. Matrices row-major: B[i*AB_N + j] is row i (virtual control), column j. */
typedef struct {
    ab_real B[AB_M * AB_N];
    ab_real v[AB_M];
    ab_real Wv[AB_M * AB_M]; /* symmetric positive semidefinite */
    ab_real Wu[AB_N * AB_N]; /* symmetric positive definite */
    ab_real ud[AB_N];
    ab_real lb[AB_N];
    ab_real ub[AB_N];        /* lb <= ub */
} ab_problem;
#endif /* AB_TYPES_DEFINED */

/* Warm-start state kept between calls: u and the working set (0 free, -1 at lb, +1 at ub). */
typedef struct {
    ab_real u[AB_N];
    int W[AB_N];
} ab_state;

typedef struct {
    int iterations;  /* equality-constrained subproblems solved */
    long long flops; /* counted operation by operation (allocators/flops.py) */
} ab_info;

/* Cold start: empty working set, u = ud (clipped into the box by the solver). */
void ab_init(ab_state *s, const ab_problem *p);

/* Solve p from the warm start in s (updated in place: the next call's warm start).
 * max_iter >= 1 (the Python default is 100). info may be NULL. Returns a status code.
 * After AB_PIVOT or AB_NONFINITE call ab_init before the next solve. */
int ab_solve(const ab_problem *p, ab_state *s, int max_iter, ab_info *info);

/* The same on alloc-bench's packed float64 buffer (allocators/layout.py: m, n, Wv diagonal
 * flag, Wu diagonal flag, B, v, Wv, Wu, ud, lb, ub). u (n doubles) and W (n ints) are the warm
 * start, in/out. info2[0] = iterations, info2[1] = flops. Used by the Python backend. */
int ab_solve_packed(const double *data, double *u, int *W, int max_iter, long long *info2);

/* Compiled sizes and precision: writes AB_M, AB_N; returns sizeof(ab_real). */
int ab_config(int *m, int *n);

#endif /* AB_ACTIVE_SET_H */
