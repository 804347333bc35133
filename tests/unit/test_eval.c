/* The evaluation metrics on cases with known answers: MMD, COV and 1-NNA on
 * hand-made distance matrices; the Fréchet distance of a set with itself,
 * of two sets with diagonal covariances (closed form), under a rotation, and
 * against scipy's sqrtm on a generic case; the bootstrap interval's width
 * and coverage of a known mean. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/rng.h"
#include "eval/bootstrap.h"
#include "eval/frechet.h"
#include "eval/setmetrics.h"
#include "testhelp.h"

static void test_set_metrics(void) {
    /* 3 samples x 4 references */
    const double D_sr[12] = {
        1.0, 5.0, 9.0, 9.0, /* s0: nearest r0 */
        2.0, 0.5, 9.0, 9.0, /* s1: nearest r1 */
        3.0, 0.7, 9.0, 4.0, /* s2: nearest r1 */
    };
    double per[4], cov[4];
    double mmd = set_mmd(D_sr, 3, 4, per);
    CHECK_NEAR("MMD: mean over references of the nearest sample", mmd, (1.0 + 0.5 + 9.0 + 4.0) / 4, 1e-12);
    CHECK("MMD: per-reference minima", per[0] == 1.0 && per[1] == 0.5 && per[2] == 9.0 && per[3] == 4.0, "%g %g %g %g", per[0], per[1], per[2], per[3]);
    double c = set_cov(D_sr, 3, 4, cov);
    CHECK_NEAR("COV: two of four references are some sample's nearest", c, 0.5, 1e-12);
    CHECK("COV: which ones", cov[0] == 1 && cov[1] == 1 && cov[2] == 0 && cov[3] == 0, "%g %g %g %g", cov[0], cov[1], cov[2], cov[3]);

    /* two well-separated clusters: 1-NNA = 1 (the sets are told apart);
     * interleaved sets where each item's nearest is of the other set: 0 */
    const double Ss[4] = {0, 1, 1, 0}, Rr[4] = {0, 1, 1, 0}, Sr_far[4] = {10, 10, 10, 10};
    double corr[4];
    CHECK_NEAR("1-NNA: separated sets are told apart (1.0)", set_1nna(Ss, Sr_far, Rr, 2, 2, corr), 1.0, 1e-12);
    const double Ss2[4] = {0, 5, 5, 0}, Rr2[4] = {0, 5, 5, 0}, Sr_near[4] = {0.1, 3, 3, 0.1};
    CHECK_NEAR("1-NNA: each item's nearest in the other set (0.0)", set_1nna(Ss2, Sr_near, Rr2, 2, 2, corr), 0.0, 1e-12);
    /* mixed: s0-r0 close pair, s1 and r1 far from all -> s1 nearest s0 (right), r1 nearest r0 (right), s0/r0 wrong */
    const double Ss3[4] = {0, 2, 2, 0}, Rr3[4] = {0, 2, 2, 0}, Sr3[4] = {0.1, 9, 9, 9};
    double m = set_1nna(Ss3, Sr3, Rr3, 2, 2, corr);
    CHECK("1-NNA: per-item correctness on a mixed case", m == 0.5 && corr[0] == 0 && corr[1] == 1 && corr[2] == 0 && corr[3] == 1,
          "%g: %g %g %g %g", m, corr[0], corr[1], corr[2], corr[3]);
}

/* 2d vectors mu +- c s_k e_k with c = sqrt((2d-1)/2): mean mu and unbiased covariance diag(s_k^2) exactly */
static void axis_set(float *x, int d, const double *mu, const double *s) {
    double c = sqrt((2.0 * d - 1) / 2);
    for (int k = 0; k < d; k++)
        for (int sign = 0; sign < 2; sign++) {
            float *row = x + (size_t)(2 * k + sign) * d;
            for (int j = 0; j < d; j++) row[j] = (float)mu[j];
            row[k] += (float)((sign ? -1 : 1) * c * s[k]);
        }
}

static void rotate(float *x, size_t n, int d, const double *Q) {
    float *t = malloc((size_t)d * sizeof *t);
    for (size_t i = 0; i < n; i++) {
        for (int j = 0; j < d; j++) {
            double v = 0;
            for (int k = 0; k < d; k++) v += Q[j * d + k] * x[i * d + k];
            t[j] = (float)v;
        }
        memcpy(x + i * d, t, (size_t)d * sizeof *t);
    }
    free(t);
}

static void test_frechet(void) {
    ts_err e = {0};
    enum { D = 6 };
    double mu_a[D], mu_b[D], s_a[D], s_b[D], want = 0;
    for (int k = 0; k < D; k++) {
        mu_a[k] = 0.1 * k, mu_b[k] = 0.3 - 0.05 * k, s_a[k] = 0.5 + 0.2 * k, s_b[k] = 1.5 - 0.1 * k;
        want += (mu_a[k] - mu_b[k]) * (mu_a[k] - mu_b[k]) + (s_a[k] - s_b[k]) * (s_a[k] - s_b[k]);
    }
    float a[2 * D * D], b[2 * D * D];
    axis_set(a, D, mu_a, s_a);
    axis_set(b, D, mu_b, s_b);
    double fd = -1, self = -1;
    int rc = frechet_distance(a, 2 * D, b, 2 * D, D, &fd, &e);
    CHECK("Fréchet: diagonal covariances give |mu_a - mu_b|^2 + sum (s_a - s_b)^2", rc == 0 && fabs(fd - want) < 1e-5 * want, "%.9g vs %.9g (%s)", fd, want,
          e.msg);
    rc = frechet_distance(a, 2 * D, a, 2 * D, D, &self, &e);
    CHECK("Fréchet: a set against itself is 0", rc == 0 && fabs(self) < 1e-9, "%.3g", self);
    /* the same orthogonal rotation of both sets keeps the distance (Gram-Schmidt of a seeded matrix) */
    double Q[D * D];
    ts_rng r;
    rng_seed(&r, 5);
    for (int i = 0; i < D * D; i++) Q[i] = rng_normal(&r);
    for (int i = 0; i < D; i++) {
        for (int j = 0; j < i; j++) {
            double dot = 0;
            for (int k = 0; k < D; k++) dot += Q[i * D + k] * Q[j * D + k];
            for (int k = 0; k < D; k++) Q[i * D + k] -= dot * Q[j * D + k];
        }
        double nrm = 0;
        for (int k = 0; k < D; k++) nrm += Q[i * D + k] * Q[i * D + k];
        for (int k = 0; k < D; k++) Q[i * D + k] /= sqrt(nrm);
    }
    rotate(a, 2 * D, D, Q);
    rotate(b, 2 * D, D, Q);
    double fr = -1;
    rc = frechet_distance(a, 2 * D, b, 2 * D, D, &fr, &e);
    CHECK("Fréchet: a common rotation changes nothing (covariances no longer diagonal)", rc == 0 && fabs(fr - want) < 1e-4 * want, "%.9g vs %.9g", fr,
          want);

    /* generic sets against scipy.linalg.sqrtm (tests/reference/make_eval_fixture.py) */
    FILE *f = fopen("tests/data/eval/frechet.txt", "r");
    int d = 0, na = 0, nb = 0;
    char line[256];
    int ok = f && fgets(line, sizeof line, f) && fscanf(f, "%d %d %d", &d, &na, &nb) == 3 && d > 0 && d < 100;
    float *x = ok ? malloc((size_t)(na + nb) * d * sizeof *x) : NULL;
    double ref = 0;
    for (int i = 0; ok && i < (na + nb) * d; i++) ok = fscanf(f, "%f", &x[i]) == 1;
    ok = ok && fscanf(f, "%lf", &ref) == 1;
    if (f) fclose(f);
    double got = -1;
    rc = ok ? frechet_distance(x, (size_t)na, x + (size_t)na * d, (size_t)nb, d, &got, &e) : -1;
    CHECK("Fréchet: a generic pair of sets matches numpy + scipy.linalg.sqrtm", rc == 0 && fabs(got - ref) < 1e-6 * ref, "%.12g vs %.12g", got, ref);
    free(x);
    /* fewer vectors than dimensions (the demo's 16 shapes in 1024 features): singular covariances, whose
     * zero eigenvalues come out as rounding; a set against itself must still be 0, never below */
    enum { NS = 16, DS = 1024 };
    float *sing = malloc((size_t)NS * DS * sizeof *sing);
    ts_rng rs;
    rng_seed(&rs, 9);
    for (size_t i = 0; sing && i < (size_t)NS * DS; i++) sing[i] = (float)(0.1 * rng_normal(&rs) + (i % DS) * 1e-3);
    double sself = -1;
    rc = sing ? frechet_distance(sing, NS, sing, NS, DS, &sself, &e) : -1;
    CHECK("Fréchet: 16 vectors in 1024 dimensions against themselves give 0 (not a rounding below it)", rc == 0 && sself == 0, "%.3g", sself);
    free(sing);
    rc = frechet_distance(a, 1, b, 2 * D, D, &got, &e);
    CHECK("Fréchet: one vector in a set is refused", rc == TS_EINPUT && strstr(e.msg, "at least 2"), "%d %s", rc, e.msg);
}

static void test_bootstrap(void) {
    ts_err e = {0};
    enum { N = 200, REPS = 200 };
    double v[N];
    int covered = 0;
    double width = 0;
    for (int rep = 0; rep < REPS; rep++) {
        ts_rng r;
        rng_stream(&r, 11, (uint64_t)rep);
        for (int i = 0; i < N; i++) v[i] = 3.0 + rng_normal(&r);
        ci_mean ci;
        if (bootstrap_mean(v, N, 500, 0.95, (uint64_t)rep, &ci, &e)) break;
        covered += ci.lo <= 3.0 && 3.0 <= ci.hi;
        width += (ci.hi - ci.lo) / REPS;
    }
    double want_w = 2 * 1.959964 / sqrt((double)N);
    printf("  bootstrap: %d of %d intervals cover the mean; mean width %.4f (normal theory %.4f)\n", covered, REPS, width, want_w);
    CHECK("bootstrap: about 95% of the intervals cover the known mean (88-99%)", covered >= 0.88 * REPS && covered <= 0.99 * REPS, "%d of %d", covered,
          REPS);
    CHECK("bootstrap: the width is the normal-theory 2 x 1.96 sigma / sqrt(n) within 10%", fabs(width / want_w - 1) < 0.1, "%.4f vs %.4f", width, want_w);
    v[7] = NAN;
    ci_mean ci;
    int rc = bootstrap_mean(v, N, 100, 0.95, 1, &ci, &e);
    CHECK("bootstrap: a NaN value is refused, naming it", rc == TS_EINPUT && strstr(e.msg, "value 7"), "%d %s", rc, e.msg);
    rc = bootstrap_mean(v, 0, 100, 0.95, 1, &ci, &e);
    CHECK("bootstrap: no values give NaN and n 0", rc == 0 && ci.n == 0 && isnan(ci.mean), "%d", rc);
}

int main(void) {
    TEST_BEGIN();
    test_set_metrics();
    test_frechet();
    test_bootstrap();
    return TEST_END();
}
