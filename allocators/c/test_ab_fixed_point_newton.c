/*
 * Unit tests of ab_fixed_point_newton.c in C (built and run by
 * tests/test_fixed_point_newton_c.py for double and float, at 2 x 4 and at other sizes).
 * Optimality is checked independently: against the active set's optimum (ab_active_set.c,
 * another algorithm, linked into the same program: the two headers share their types), with
 * the objective evaluated here in double, and by the KKT conditions of the box QP. Exit code
 * 0 when all pass.
 */
#include <math.h>
#include <stdio.h>

#include "ab_fixed_point_newton.h"
#include "ab_active_set.h" /* after the other header on purpose: both orders compile */

#ifdef AB_FLOAT
/* float build: 1e-7 is below float rounding of J; chosen 1e-5 (the stop rule then fires on
 * the problems below; the gap to the double optimum is checked against GAP_TOL) */
#define TOL 1e-5f
#define GAP_TOL 1e-3
#define KKT_TOL 3e-2
#else
#define TOL AB_FPN_TOL
#define GAP_TOL 1.001e-7 /* the stop rule proves (J - J*)/J* <= tol; J* from the active set */
#define KKT_TOL 3e-3     /* a 1e-7 gap allows a gradient of about sqrt(2 mu 1e-7 J) */
#endif

static int failures = 0;
#define CHECK(cond, ...)                                                 \
    do {                                                                 \
        if (!(cond)) {                                                   \
            failures++;                                                  \
            printf("FAIL %s:%d: ", __FILE__, __LINE__);                  \
            printf(__VA_ARGS__);                                         \
            printf("\n");                                                \
        }                                                                \
    } while (0)

static unsigned long long rng_state = 88172645463325252ULL;
static double urand(double lo, double hi) /* xorshift64: deterministic */
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return lo + (hi - lo) * (double)(rng_state >> 11) / 9007199254740992.0;
}

static void random_problem(ab_problem *p, int full_wv, int full_wu)
{
    int i, j;
    for (i = 0; i < AB_M * AB_N; i++)
        p->B[i] = (ab_real)urand(-1, 1);
    for (i = 0; i < AB_M; i++)
        p->v[i] = (ab_real)urand(-3, 3);
    for (i = 0; i < AB_M; i++)
        for (j = 0; j < AB_M; j++)
            p->Wv[i * AB_M + j] = (ab_real)(i == j ? urand(0.5, 2.0) : 0.0);
    if (full_wv) /* symmetric, diagonally dominant: positive definite */
        for (i = 0; i < AB_M; i++)
            for (j = i + 1; j < AB_M; j++) {
                ab_real w = (ab_real)urand(-0.2, 0.2);
                p->Wv[i * AB_M + j] = w;
                p->Wv[j * AB_M + i] = w;
            }
    for (i = 0; i < AB_N * AB_N; i++)
        p->Wu[i] = 0;
    for (i = 0; i < AB_N; i++) {
        double c = urand(-0.3, 0.3), w = urand(0.05, 1.0);
        p->Wu[i * AB_N + i] = (ab_real)urand(0.1, 0.2);
        p->ud[i] = (ab_real)urand(-0.1, 0.1);
        p->lb[i] = (ab_real)(c - w);
        p->ub[i] = (ab_real)(c + w);
    }
    if (full_wu) /* off-diagonal entries small enough for Gershgorin to stay positive */
        for (i = 0; i < AB_N; i++)
            for (j = i + 1; j < AB_N; j++) {
                ab_real w = (ab_real)(urand(-0.05, 0.05) / AB_N);
                p->Wu[i * AB_N + j] = w;
                p->Wu[j * AB_N + i] = w;
            }
}

/* Eq 91 (generalised) in double */
static double objective(const ab_problem *p, const ab_real *u)
{
    double r[AB_M], e[AB_N], s = 0;
    int i, j;
    for (i = 0; i < AB_M; i++) {
        r[i] = -(double)p->v[i];
        for (j = 0; j < AB_N; j++)
            r[i] += (double)p->B[i * AB_N + j] * u[j];
    }
    for (i = 0; i < AB_N; i++)
        e[i] = (double)u[i] - p->ud[i];
    for (i = 0; i < AB_M; i++)
        for (j = 0; j < AB_M; j++)
            s += r[i] * p->Wv[i * AB_M + j] * r[j];
    for (i = 0; i < AB_N; i++)
        for (j = 0; j < AB_N; j++)
            s += e[i] * p->Wu[i * AB_N + j] * e[j];
    return 0.5 * s;
}

/* relative gap to the active set's optimum (INFINITY when u leaves the box) */
static double gap(const ab_problem *p, const ab_real *u)
{
    ab_state as;
    double js, j;
    int i;
    for (i = 0; i < AB_N; i++)
        if (!(u[i] >= p->lb[i] && u[i] <= p->ub[i]))
            return INFINITY;
    ab_init(&as, p);
    if (ab_solve(p, &as, 100, NULL) != AB_OPTIMAL)
        return INFINITY;
    js = objective(p, as.u);
    j = objective(p, u);
    return (j - js) / (js > 1e-300 ? js : 1e-300);
}

/* max KKT violation of u (free: gradient zero; at lb: >= 0; at ub: <= 0) over max(1, |f|) */
static double kkt_violation(const ab_problem *p, const ab_real *u)
{
    double H[AB_N][AB_N], f[AB_N], scale = 1.0, worst = 0.0;
    int i, j, k, q;
    for (i = 0; i < AB_N; i++) {
        for (j = 0; j < AB_N; j++) {
            double s = p->Wu[i * AB_N + j];
            for (k = 0; k < AB_M; k++)
                for (q = 0; q < AB_M; q++)
                    s += (double)p->B[k * AB_N + i] * p->Wv[k * AB_M + q] * p->B[q * AB_N + j];
            H[i][j] = s;
        }
        f[i] = 0;
        for (j = 0; j < AB_N; j++)
            f[i] += (double)p->Wu[i * AB_N + j] * p->ud[j];
        for (k = 0; k < AB_M; k++)
            for (q = 0; q < AB_M; q++)
                f[i] += (double)p->B[k * AB_N + i] * p->Wv[k * AB_M + q] * p->v[q];
        if (fabs(f[i]) > scale)
            scale = fabs(f[i]);
    }
    for (i = 0; i < AB_N; i++) {
        double g = -f[i], viol;
        for (j = 0; j < AB_N; j++)
            g += H[i][j] * u[j];
        if (u[i] == p->lb[i])
            viol = g < 0 ? -g : 0;
        else if (u[i] == p->ub[i])
            viol = g > 0 ? g : 0;
        else
            viol = fabs(g);
        if (viol / scale > worst)
            worst = viol / scale;
    }
    return worst;
}

static void test_random_cold_and_warm(void)
{
    ab_problem p;
    ab_fpn_state cold, warm;
    ab_fpn_info info;
    int t, i, st, active = 0, newton_steps = 0;
    random_problem(&p, 0, 0);
    ab_fpn_init(&warm, &p);
    for (t = 0; t < 2000; t++) {
        random_problem(&p, t % 2, t % 3 == 0);
        ab_fpn_init(&cold, &p);
        st = ab_fpn_solve(&p, &cold, -1, TOL, AB_FPN_MAX_ITERATIONS, &info);
        CHECK(st == AB_FPN_OPTIMAL, "problem %d: cold status %d", t, st);
        CHECK(gap(&p, cold.u) <= GAP_TOL, "problem %d: cold gap %g", t, gap(&p, cold.u));
        CHECK(kkt_violation(&p, cold.u) <= KKT_TOL, "problem %d: cold KKT violation %g", t,
              kkt_violation(&p, cold.u));
        CHECK(info.flops > 0 && info.iterations >= 0, "problem %d: info %d %lld", t,
              info.iterations, info.flops);
        newton_steps += info.iterations;
        for (i = 0; i < AB_N; i++)
            active += cold.u[i] == p.lb[i] || cold.u[i] == p.ub[i];
        st = ab_fpn_solve(&p, &warm, -1, TOL, AB_FPN_MAX_ITERATIONS, &info); /* warm from another */
        CHECK(st == AB_FPN_OPTIMAL, "problem %d: warm status %d", t, st);
        CHECK(gap(&p, warm.u) <= GAP_TOL, "problem %d: warm gap %g", t, gap(&p, warm.u));
        st = ab_fpn_solve(&p, &warm, -1, TOL, AB_FPN_MAX_ITERATIONS, &info); /* the same again */
        CHECK(st == AB_FPN_OPTIMAL && info.iterations <= 1, "problem %d: re-solve took %d", t,
              info.iterations);
    }
    CHECK(active > 200, "only %d active bounds in 2000 problems: the test is too easy", active);
    CHECK(newton_steps > 2000, "only %d steps in 2000 cold solves: the test is too easy",
          newton_steps);
}

static void test_separable_closed_form(void)
{
    /* B = 0: u = clip(ud), whatever the weights */
    ab_problem p;
    ab_fpn_state s;
    int i, st;
    random_problem(&p, 0, 0);
    for (i = 0; i < AB_M * AB_N; i++)
        p.B[i] = 0;
    for (i = 0; i < AB_N; i++) {
        p.ud[i] = (ab_real)(i % 3 == 0 ? 5.0 : (i % 3 == 1 ? -5.0 : 0.01));
        p.lb[i] = -1;
        p.ub[i] = 1;
    }
    ab_fpn_init(&s, &p);
    st = ab_fpn_solve(&p, &s, -1, TOL, AB_FPN_MAX_ITERATIONS, NULL);
    CHECK(st == AB_FPN_OPTIMAL, "separable: status %d", st);
    for (i = 0; i < AB_N; i++) {
        ab_real want = i % 3 == 0 ? (ab_real)1 : (i % 3 == 1 ? (ab_real)-1 : (ab_real)0.01);
        CHECK(i % 3 == 2 ? fabs((double)(s.u[i] - want)) <= 1e-6 : s.u[i] == want,
              "separable: u[%d] = %g, want %g", i, (double)s.u[i], (double)want);
    }
}

static void test_iteration_cap(void)
{
    /* a problem needing two steps or more, stopped after one: status MAX_ITER, u in the box */
    ab_problem p;
    ab_fpn_state s;
    ab_fpn_info info;
    int t, i, seen = 0;
    for (t = 0; t < 200 && !seen; t++) {
        random_problem(&p, 0, 0);
        for (i = 0; i < AB_M; i++)
            p.v[i] = (ab_real)(50.0 * (i + 1)); /* far outside what the box reaches */
        ab_fpn_init(&s, &p);
        if (ab_fpn_solve(&p, &s, -1, TOL, AB_FPN_MAX_ITERATIONS, &info) == AB_FPN_OPTIMAL &&
            info.iterations >= 2) {
            int st;
            ab_fpn_init(&s, &p);
            st = ab_fpn_solve(&p, &s, -1, TOL, 1, &info);
            CHECK(st == AB_FPN_MAX_ITER && info.iterations == 1, "cap: status %d after %d", st,
                  info.iterations);
            for (i = 0; i < AB_N; i++)
                CHECK(s.u[i] >= p.lb[i] && s.u[i] <= p.ub[i], "cap: u[%d] outside the box", i);
            seen = 1;
        }
    }
    CHECK(seen, "cap: no problem needed 2 steps");
}

static void test_degenerate(void)
{
    ab_problem p;
    ab_fpn_state s;
    ab_fpn_info info;
    int i, j, st;
    random_problem(&p, 0, 0);
    for (i = 0; i < AB_M * AB_N; i++)
        p.B[i] = 0;
    for (i = 0; i < AB_N * AB_N; i++)
        p.Wu[i] = 0; /* H = 0: L = 0, where numba raises ZeroDivisionError */
    ab_fpn_init(&s, &p);
    st = ab_fpn_solve(&p, &s, -1, TOL, AB_FPN_MAX_ITERATIONS, &info);
    CHECK(st == AB_FPN_ZERO_DIVISOR && info.iterations == 0, "H = 0: status %d after %d, want %d",
          st, info.iterations, AB_FPN_ZERO_DIVISOR);
    /* indefinite H with a positive diagonal (Wu = I + 2 (11' - I), mu_wu claimed 0.5): the
     * Cholesky of the free set meets a negative pivot */
    for (i = 0; i < AB_N; i++)
        for (j = 0; j < AB_N; j++)
            p.Wu[i * AB_N + j] = i == j ? 1 : 2;
    for (i = 0; i < AB_N; i++) {
        p.ud[i] = (ab_real)0.5;
        p.lb[i] = -1;
        p.ub[i] = 1;
        s.u[i] = 0; /* warm start away from ud: a nonzero gradient */
    }
    st = ab_fpn_solve(&p, &s, (ab_real)0.5, TOL, AB_FPN_MAX_ITERATIONS, &info);
    CHECK(st == AB_FPN_FAILED && info.iterations == 1, "indefinite H: status %d after %d, want %d",
          st, info.iterations, AB_FPN_FAILED);
}

static void test_packed_matches_struct(void)
{
    /* the packed entry (the Python backend's) gives the struct entry's answer */
    double data[4 + AB_M * AB_N + AB_M + AB_M * AB_M + AB_N * AB_N + 3 * AB_N];
    double u[AB_N];
    int i, k, st, st2, t;
    long long info2[2];
    ab_problem p;
    ab_fpn_state s;
    ab_fpn_info info;
    for (t = 0; t < 200; t++) {
        random_problem(&p, t % 2, 0);
        k = 0;
        data[k++] = AB_M;
        data[k++] = AB_N;
        data[k++] = t % 2 == 0 || AB_M == 1; /* Wv diagonal flag */
        data[k++] = 1;                       /* Wu diagonal */
        for (i = 0; i < AB_M * AB_N; i++) data[k++] = p.B[i];
        for (i = 0; i < AB_M; i++) data[k++] = p.v[i];
        for (i = 0; i < AB_M * AB_M; i++) data[k++] = p.Wv[i];
        for (i = 0; i < AB_N * AB_N; i++) data[k++] = p.Wu[i];
        for (i = 0; i < AB_N; i++) data[k++] = p.ud[i];
        for (i = 0; i < AB_N; i++) data[k++] = p.lb[i];
        for (i = 0; i < AB_N; i++) data[k++] = p.ub[i];
        for (i = 0; i < AB_N; i++)
            u[i] = p.ud[i];
        ab_fpn_init(&s, &p);
        st = ab_fpn_solve(&p, &s, -1, TOL, AB_FPN_MAX_ITERATIONS, &info);
        st2 = ab_fpn_solve_packed(data, u, -1, TOL, AB_FPN_MAX_ITERATIONS, info2);
        CHECK(st == st2 && info2[0] == info.iterations && info2[1] == info.flops,
              "packed %d: status %d/%d, iterations %lld/%d", t, st2, st, info2[0], info.iterations);
        for (i = 0; i < AB_N; i++)
            CHECK(u[i] == (double)s.u[i], "packed %d: u[%d] %g vs %g", t, i, u[i], (double)s.u[i]);
    }
    data[1] = AB_N + 1;
    CHECK(ab_fpn_solve_packed(data, u, -1, TOL, 200, info2) == AB_FPN_BAD_SIZE,
          "packed: wrong size accepted");
}

int main(void)
{
    int m, n, bytes = ab_fpn_config(&m, &n);
    CHECK(m == AB_M && n == AB_N && bytes == (int)sizeof(ab_real), "config %d %d %d", m, n, bytes);
    test_random_cold_and_warm();
    test_separable_closed_form();
    test_iteration_cap();
    test_degenerate();
    test_packed_matches_struct();
    printf("ab_fixed_point_newton %dx%d %s: %s (%d failures)\n", AB_M, AB_N,
           bytes == 4 ? "float" : "double", failures ? "FAIL" : "ok", failures);
    return failures ? 1 : 0;
}
