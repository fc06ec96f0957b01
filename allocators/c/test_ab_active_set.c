/*
 * Unit tests of ab_active_set.c in C (built and run by tests/test_active_set_c.py for
 * double and float, at 2 x 4 and at another size). Optimality is checked independently:
 * H and f are formed here in double and the KKT conditions of the box QP tested
 * (free: gradient zero; at lb: gradient >= 0; at ub: <= 0). Exit code 0 when all pass.
 */
#include <math.h>
#include <stdio.h>

#include "ab_active_set.h"

#ifdef AB_FLOAT
#define KKT_TOL 2e-4 /* float build: relative to the gradient's scale */
#else
#define KKT_TOL 1e-10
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

static void random_problem(ab_problem *p, int full_wv)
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
        p->Wu[i * AB_N + i] = (ab_real)urand(0.01, 0.2);
        p->ud[i] = (ab_real)urand(-0.1, 0.1);
        p->lb[i] = (ab_real)(c - w);
        p->ub[i] = (ab_real)(c + w);
    }
}

/* max KKT violation of u, relative to max(1, |f|_inf) */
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
        if (u[i] < p->lb[i] || u[i] > p->ub[i])
            return INFINITY; /* out of the box */
        if (p->lb[i] == p->ub[i])
            viol = 0;
        else if (u[i] == p->lb[i])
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
    ab_state cold, warm;
    ab_info info;
    int t, st, active = 0, warm_iters = 0;
    random_problem(&p, 0);
    ab_init(&warm, &p);
    for (t = 0; t < 2000; t++) {
        int i;
        random_problem(&p, t % 2);
        ab_init(&cold, &p);
        st = ab_solve(&p, &cold, 100, &info);
        CHECK(st == AB_OPTIMAL, "problem %d: cold status %d", t, st);
        CHECK(kkt_violation(&p, cold.u) <= KKT_TOL, "problem %d: cold KKT violation %g", t,
              kkt_violation(&p, cold.u));
        CHECK(info.flops > 0 && info.iterations >= 1, "problem %d: info %d %lld", t,
              info.iterations, info.flops);
        for (i = 0; i < AB_N; i++)
            active += cold.W[i] != 0;
        st = ab_solve(&p, &warm, 100, &info); /* warm from the previous, different problem */
        CHECK(st == AB_OPTIMAL, "problem %d: warm status %d", t, st);
        CHECK(kkt_violation(&p, warm.u) <= KKT_TOL, "problem %d: warm KKT violation %g", t,
              kkt_violation(&p, warm.u));
        st = ab_solve(&p, &warm, 100, &info); /* the same problem again: one iteration */
        warm_iters += info.iterations;
        CHECK(st == AB_OPTIMAL && info.iterations == 1, "problem %d: re-solve took %d", t,
              info.iterations);
    }
    CHECK(active > 200, "only %d active bounds in 2000 problems: the test is too easy", active);
    (void)warm_iters;
}

static void test_separable_closed_form(void)
{
    /* B = 0: u = clip(ud) exactly, whatever the weights */
    ab_problem p;
    ab_state s;
    ab_info info;
    int i, st;
    random_problem(&p, 0);
    for (i = 0; i < AB_M * AB_N; i++)
        p.B[i] = 0;
    for (i = 0; i < AB_N; i++) {
        p.ud[i] = (ab_real)(i % 3 == 0 ? 5.0 : (i % 3 == 1 ? -5.0 : 0.01));
        p.lb[i] = -1;
        p.ub[i] = 1;
    }
    ab_init(&s, &p);
    st = ab_solve(&p, &s, 100, &info);
    CHECK(st == AB_OPTIMAL, "separable: status %d", st);
    for (i = 0; i < AB_N; i++) {
        ab_real want = i % 3 == 0 ? (ab_real)1 : (i % 3 == 1 ? (ab_real)-1 : (ab_real)0.01);
        CHECK(i % 3 == 2 ? fabs((double)(s.u[i] - want)) <= 1e-6 : s.u[i] == want,
              "separable: u[%d] = %g, want %g", i, (double)s.u[i], (double)want);
        CHECK(s.W[i] == (i % 3 == 0 ? 1 : (i % 3 == 1 ? -1 : 0)), "separable: W[%d] = %d", i, s.W[i]);
    }
}

static void test_fixed_variable(void)
{
    ab_problem p;
    ab_state s;
    int st;
    random_problem(&p, 0);
    p.lb[0] = p.ub[0] = (ab_real)0.125;
    ab_init(&s, &p);
    st = ab_solve(&p, &s, 100, NULL);
    CHECK(st == AB_OPTIMAL, "lb == ub: status %d", st);
    CHECK(s.u[0] == (ab_real)0.125 && s.W[0] == -1, "lb == ub: u[0] = %g, W[0] = %d",
          (double)s.u[0], s.W[0]);
    CHECK(kkt_violation(&p, s.u) <= KKT_TOL, "lb == ub: KKT violation %g", kkt_violation(&p, s.u));
}

static void test_iteration_cap(void)
{
    /* a problem needing several iterations, stopped after one: status MAX_ITER, u in the box */
    ab_problem p;
    ab_state s;
    ab_info info;
    int t, i, seen = 0;
    for (t = 0; t < 200 && !seen; t++) {
        random_problem(&p, 0);
        for (i = 0; i < AB_M; i++)
            p.v[i] = (ab_real)(50.0 * (i + 1)); /* far outside what the box reaches */
        ab_init(&s, &p);
        if (ab_solve(&p, &s, 100, &info) == AB_OPTIMAL && info.iterations >= 3) {
            int st;
            ab_init(&s, &p);
            st = ab_solve(&p, &s, 1, &info);
            CHECK(st == AB_MAX_ITER && info.iterations == 1, "cap: status %d after %d", st,
                  info.iterations);
            for (i = 0; i < AB_N; i++)
                CHECK(s.u[i] >= p.lb[i] && s.u[i] <= p.ub[i], "cap: u[%d] outside the box", i);
            seen = 1;
        }
    }
    CHECK(seen, "cap: no problem needed 3 iterations");
}

static void test_not_positive_definite(void)
{
    ab_problem p;
    ab_state s;
    int i, st;
    random_problem(&p, 0);
    for (i = 0; i < AB_M * AB_N; i++)
        p.B[i] = 0;
    for (i = 0; i < AB_N * AB_N; i++)
        p.Wu[i] = 0; /* H = 0 */
    ab_init(&s, &p);
    st = ab_solve(&p, &s, 100, NULL);
    CHECK(st == AB_PIVOT, "H = 0: status %d, want %d", st, AB_PIVOT);
}

static void test_packed_matches_struct(void)
{
    /* the packed entry (the Python backend's) gives the struct entry's answer */
    double data[4 + AB_M * AB_N + AB_M + AB_M * AB_M + AB_N * AB_N + 3 * AB_N];
    double u[AB_N];
    int W[AB_N], i, k, st, st2, t;
    long long info2[2];
    ab_problem p;
    ab_state s;
    ab_info info;
    for (t = 0; t < 200; t++) {
        random_problem(&p, t % 2);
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
        for (i = 0; i < AB_N; i++) {
            u[i] = p.ud[i];
            W[i] = 0;
        }
        ab_init(&s, &p);
        st = ab_solve(&p, &s, 100, &info);
        st2 = ab_solve_packed(data, u, W, 100, info2);
        CHECK(st == st2 && info2[0] == info.iterations && info2[1] == info.flops,
              "packed %d: status %d/%d, iterations %lld/%d", t, st2, st, info2[0], info.iterations);
        for (i = 0; i < AB_N; i++)
            CHECK(u[i] == (double)s.u[i] || (s.W[i] != 0), "packed %d: u[%d] %g vs %g", t, i,
                  u[i], (double)s.u[i]);
        CHECK(ab_solve_packed(data, u, W, 100, info2) == AB_OPTIMAL && info2[0] == 1,
              "packed %d: warm re-solve", t);
    }
    data[1] = AB_N + 1;
    CHECK(ab_solve_packed(data, u, W, 100, info2) == AB_BAD_SIZE, "packed: wrong size accepted");
}

int main(void)
{
    int m, n, bytes = ab_config(&m, &n);
    CHECK(m == AB_M && n == AB_N && bytes == (int)sizeof(ab_real), "config %d %d %d", m, n, bytes);
    test_random_cold_and_warm();
    test_separable_closed_form();
    test_fixed_variable();
    test_iteration_cap();
    test_not_positive_definite();
    test_packed_matches_struct();
    printf("ab_active_set %dx%d %s: %s (%d failures)\n", AB_M, AB_N,
           bytes == 4 ? "float" : "double", failures ? "FAIL" : "ok", failures);
    return failures ? 1 : 0;
}
