/*
 * ab_fixed_point_newton.h -- the alloc-bench `fixed_point_newton` allocator as dependency-free C99.
 *
 * Solves the box-constrained weighted least squares (seed Eq 91, generalised)
 *
 *     min_u  1/2 |Wv^(1/2) (B u - v)|^2 + 1/2 |Wu^(1/2) (u - ud)|^2   s.t.  lb <= u <= ub
 *
 * by projected Newton on the free set (Bertsekas 1982) with Armijo backtracking along the
 * projection arc, stopping when the gradient mapping proves a relative objective gap of at
 * most tol: the port of allocators/fixed_point_variants.py (newton_full and the kernels it
 * calls: _setup, _stop, _grad, _cost_ws, _done; linalg.form_hf_ws, cost_packed,
 * chol_solve_subset, all_finite), line for line, so that in double it agrees with the numba
 * kernel bit for bit (same stop rule, iteration cap, warm start, flop count, status codes).
 *
 * Sizes are fixed at compile time: AB_M virtual controls, AB_N actuators (default 2 x 4, the
 * seed's problem). Define AB_FLOAT for a single-precision build (ab_real = float).
 * No allocation, no recursion, no global state, no library but <math.h> (sqrt).
 * May be included together with ab_active_set.h (they share ab_real and ab_problem).
 */
#ifndef AB_FIXED_POINT_NEWTON_H
#define AB_FIXED_POINT_NEWTON_H

#ifndef AB_M
#define AB_M 2
#endif
#ifndef AB_N
#define AB_N 4
#endif
#if (AB_M) < 1 || (AB_N) < 1 || (AB_M) > 64 || (AB_N) > 64
#error "ab_fixed_point_newton: AB_M and AB_N must be between 1 and 64"
#endif

/* the types shared with ab_active_set.h (either header may come first) */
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

/* status codes (the numba kernel's; AB_FPN_BAD_SIZE only from ab_fpn_solve_packed) */
#define AB_FPN_OPTIMAL 0     /* the stop rule proved (J(u) - J*)/J* <= tol */
#define AB_FPN_MAX_ITER 1    /* iteration cap reached: u is feasible, gap not proven */
#define AB_FPN_FAILED 2      /* non-positive Cholesky pivot or a non-finite iterate */
#define AB_FPN_ZERO_DIVISOR 3 /* L, mu or a diagonal entry of H is 0 (degenerate weights;
                                 the numba kernel raises ZeroDivisionError there) */
#define AB_FPN_BAD_SIZE (-1) /* packed problem of another size than AB_M x AB_N */

/* Python defaults (allocators/fixed_point_variants.py: _Variant) */
#define AB_FPN_TOL 1e-7
#define AB_FPN_MAX_ITERATIONS 200

/* Warm-start state kept between calls: the previous answer. */
typedef struct {
    ab_real u[AB_N];
} ab_fpn_state;

typedef struct {
    int iterations;  /* Newton (or projected gradient) steps taken */
    long long flops; /* counted operation by operation (allocators/flops.py) */
} ab_fpn_info;

/* Cold start: u = ud (clipped into the box by the solver). */
void ab_fpn_init(ab_fpn_state *s, const ab_problem *p);

/* Solve p from the warm start in s (updated in place: the next call's warm start).
 * mu_wu: a positive lower bound of lambda_min(Wu) (its least eigenvalue, as the Python
 * backend passes), or negative to take it from Wu: the least diagonal entry when Wu is
 * diagonal (as the numba kernel), else Gershgorin's bound (the stop rule then never proves
 * the gap when that bound and H's own are not positive: AB_FPN_MAX_ITER).
 * 0 < tol < 1 (default AB_FPN_TOL), max_iter >= 1 (default AB_FPN_MAX_ITERATIONS).
 * info may be NULL. Returns a status code. After AB_FPN_FAILED or AB_FPN_ZERO_DIVISOR call ab_fpn_init. */
int ab_fpn_solve(const ab_problem *p, ab_fpn_state *s, ab_real mu_wu, ab_real tol, int max_iter,
                 ab_fpn_info *info);

/* The same on alloc-bench's packed float64 buffer (allocators/layout.py: m, n, Wv diagonal
 * flag, Wu diagonal flag, B, v, Wv, Wu, ud, lb, ub); mu_wu exactly as the numba kernel's mu
 * (negative: Wu's least diagonal entry). u (n doubles) is the warm start, in/out.
 * info2[0] = iterations, info2[1] = flops. Used by the Python backend. */
int ab_fpn_solve_packed(const double *data, double *u, double mu_wu, double tol, int max_iter,
                        long long *info2);

/* Compiled sizes and precision: writes AB_M, AB_N; returns sizeof(ab_real). */
int ab_fpn_config(int *m, int *n);

#endif /* AB_FIXED_POINT_NEWTON_H */
