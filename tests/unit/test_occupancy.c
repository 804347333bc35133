/* train's occupancy term (stages/train/occupancy.h), built into this test as
 * one unit with it: its value against the decoder applied to planes
 * denormalized by planeset's own inverse, its gradient against central
 * finite differences (l2 and bce decoders), zero at a perfect estimate, the
 * exact left-right mirror, and the band against a brute-force decode of the
 * lattice. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/rng.h"
#include "nn/h5.h"
#include "nn/mlp.h"
#include "nn/ops.h"
#include "nn/planeset.h"
#include "nn/triplane.h"
#include "testhelp.h"

#include "../../stages/train/occupancy.c"

enum { C = 2, R = 8, M = 8, H = 16, GRID = 12, POINTS = 256, NSHAPES = 2 };
#define PER ((size_t)3 * C * R * R)

static char D[64] = "/tmp/ts-occ-XXXXXX";
static const float LO[C] = {-0.7f, -0.2f}, HI[C] = {0.9f, 0.5f};

/* smooth normalized planes in [-0.8, 0.8]: sums of two waves per channel */
static void smooth_planes(float *x, uint64_t seed) {
    ts_rng r;
    rng_seed(&r, seed);
    for (int q = 0; q < 3 * C; q++) {
        double a = rng_range(&r, 0.2, 0.4), fu = rng_range(&r, 0.5, 2), fv = rng_range(&r, 0.5, 2), ph = rng_range(&r, 0, 6.28);
        for (int i = 0; i < R; i++)
            for (int j = 0; j < R; j++) x[((size_t)q * R + i) * R + j] = (float)(a * sin(fu * i * 6.28 / R + ph) + a * cos(fv * j * 6.28 / R - ph));
    }
}

/* a decoder of random weights whose output bias puts the level set through
 * the middle of shape 0's decoded values, so the shape has an inside and an
 * outside; written with the statistics to dir/planes.h5 */
static void write_planes_file(const char *path, decoder *d, const float *planes, int bce) {
    ts_err e = {0};
    decoder_build(d, C, R, M, H, 7, &e);
    float raw[PER], pts[3 * 512];
    memcpy(raw, planes, sizeof raw);
    planes_denormalize(raw, 1, C, R, LO, HI);
    ts_rng r;
    rng_seed(&r, 3);
    for (int i = 0; i < 3 * 512; i++) pts[i] = (float)rng_uniform(&r) - 0.5f;
    float *y = decoder_forward(d, raw, pts, 512), ys[512];
    memcpy(ys, y, sizeof ys);
    for (int i = 1; i < 512; i++) /* insertion sort: the median */
        for (int j = i; j > 0 && ys[j] < ys[j - 1]; j--) { float t = ys[j]; ys[j] = ys[j - 1], ys[j - 1] = t; }
    arena_p(d->a, d->l[3].b)[0] += (bce ? 0.0f : 0.5f) - ys[256];
    h5file f;
    h5_create(&f, path, &e);
    size_t dc = C;
    h5_write_f32(&f, "stats/lo", LO, 1, &dc, &e);
    h5_write_f32(&f, "stats/hi", HI, 1, &dc, &e);
    planeset_write_decoder(&f, d->a, d->a->total, &e);
    h5_close(&f);
    CHECK(bce ? "bce: the planes file with its decoder and statistics is written" : "l2: the planes file with its decoder and statistics is written", !e.code,
          "%s", e.msg);
}

/* cell (i, j, k) of the lattice is inside or one of its six neighbours is */
static int near_inside(unsigned char in[GRID][GRID][GRID], int i, int j, int k) {
    return in[i][j][k] || (i > 0 && in[i - 1][j][k]) || (i < GRID - 1 && in[i + 1][j][k]) || (j > 0 && in[i][j - 1][k]) ||
           (j < GRID - 1 && in[i][j + 1][k]) || (k > 0 && in[i][j][k - 1]) || (k < GRID - 1 && in[i][j][k + 1]);
}

static double term(occ_term *o, int mirrored, const float *x0, const float *hat, float *grad, float scale) {
    ts_rng r;
    rng_stream(&r, 11, 5);
    double v = NAN;
    if (grad) memset(grad, 0, PER * sizeof *grad);
    float scratch[PER];
    if (occ_term_item(o, 0, mirrored, x0, hat, grad ? grad : scratch, scale, &r, &v)) return NAN;
    return v;
}

static void run(int bce) {
    const char *tag = bce ? "bce" : "l2";
    char path[128], what[200];
    snprintf(path, sizeof path, "%s/planes-%s.h5", D, tag);
    static float planes[NSHAPES * PER];
    smooth_planes(planes, 1), smooth_planes(planes + PER, 2);
    decoder ref;
    write_planes_file(path, &ref, planes, bce);
    planeset ps = {.N = NSHAPES, .C = C, .R = R, .planes = planes, .M = M, .H = H, .loss = bce ? "bce" : "l2"};
    size_t data[1] = {0};
    occ_term o;
    ts_err e = {0};
    int rc = occ_term_init(&o, path, &ps, data, 1, POINTS, GRID, &e);
    snprintf(what, sizeof what, "%s: the term loads the decoder and finds shape 0's band (only the training shapes')", tag);
    CHECK(what, !rc && o.nband[0] > 0 && o.nband[0] < (size_t)GRID * GRID * GRID && !o.band[1], "rc %d (%s), band %zu", rc, e.msg, o.nband[0]);
    if (rc) { decoder_free(&ref); return; }

    /* the band against a brute-force decode of every lattice cell centre */
    float raw[PER];
    memcpy(raw, planes, sizeof raw);
    planes_denormalize(raw, 1, C, R, LO, HI);
    static unsigned char in[GRID][GRID][GRID];
    for (int i = 0; i < GRID; i++)
        for (int j = 0; j < GRID; j++)
            for (int k = 0; k < GRID; k++) {
                float p[3] = {-0.5f + (i + 0.5f) / GRID, -0.5f + (j + 0.5f) / GRID, -0.5f + (k + 0.5f) / GRID};
                float y = decoder_forward(&ref, raw, p, 1)[0];
                in[i][j][k] = bce ? y > 0 : y > 0.5f;
            }
    size_t want = 0, bad = 0;
    for (int i = 0; i < GRID; i++)
        for (int j = 0; j < GRID; j++)
            for (int k = 0; k < GRID; k++) {
                want += near_inside(in, i, j, k);
            }
    for (size_t b = 0; b < o.nband[0]; b++) {
        int i = (int)floorf((o.band[0][3 * b] + 0.5f) * GRID), j = (int)floorf((o.band[0][3 * b + 1] + 0.5f) * GRID), k = (int)floorf((o.band[0][3 * b + 2] + 0.5f) * GRID);
        bad += !near_inside(in, i, j, k);
    }
    snprintf(what, sizeof what, "%s: the band is the inside cells and their six neighbours (brute-force decode of the %d^3 lattice)", tag, GRID);
    CHECK(what, o.nband[0] == want && bad == 0, "band %zu cells, brute force %zu, %zu not inside or next to it", o.nband[0], want, bad);

    /* the points: half uniform in the frame, half within half a cell of a band cell */
    static float pts[3 * POINTS];
    ts_rng r;
    rng_stream(&r, 11, 5);
    occ_term_points(&o, 0, 0, &r, pts);
    size_t out_frame = 0, off_band = 0;
    for (int i = 0; i < POINTS; i++) {
        for (int a = 0; a < 3; a++) out_frame += fabsf(pts[3 * i + a]) > 0.5f;
        if (i < POINTS / 2) continue;
        int hit = 0;
        for (size_t b = 0; b < o.nband[0] && !hit; b++) {
            int ok = 1;
            for (int a = 0; a < 3; a++) ok &= fabsf(pts[3 * i + a] - o.band[0][3 * b + a]) <= 0.5f / GRID + 1e-6f;
            hit = ok;
        }
        off_band += !hit;
    }
    snprintf(what, sizeof what, "%s: half the points uniform in [-0.5, 0.5]^3, half inside a band cell", tag);
    CHECK(what, out_frame == 0 && off_band == 0, "%zu coordinates outside the frame, %zu band points in no band cell", out_frame, off_band);

    /* the value against the decoder on planeset's own denormalization at the same points */
    float hat[PER], rawhat[PER];
    smooth_planes(hat, 9);
    for (size_t i = 0; i < PER; i++) hat[i] = 0.7f * hat[i] + 0.3f * planes[i];
    memcpy(rawhat, hat, sizeof rawhat);
    planes_denormalize(rawhat, 1, C, R, LO, HI);
    float ya[POINTS], yb[POINTS];
    memcpy(ya, decoder_forward(&ref, raw, pts, POINTS), sizeof ya);
    memcpy(yb, decoder_forward(&ref, rawhat, pts, POINTS), sizeof yb);
    double want_v = 0;
    for (int i = 0; i < POINTS; i++) {
        if (bce) { /* KL(q || sigmoid(y)) of Bernoulli variables: BCE less the target's entropy */
            double q = 1 / (1 + exp(-(double)ya[i])), p = 1 / (1 + exp(-(double)yb[i]));
            want_v += q * log(q / p) + (1 - q) * log((1 - q) / (1 - p));
        } else want_v += ((double)yb[i] - ya[i]) * ((double)yb[i] - ya[i]);
    }
    want_v /= POINTS;
    static float grad[PER], fd[PER];
    double v = term(&o, 0, planes, hat, grad, 1.0f);
    snprintf(what, sizeof what, "%s: the value is the decoded occupancies' %s over the points (%.5g)", tag, bce ? "KL divergence" : "mean squared difference", want_v);
    CHECK(what, fabs(v - want_v) <= 1e-5 * fabs(want_v) + 1e-9 && want_v > 1e-5, "got %.9g, want %.9g", v, want_v);

    /* the gradient against central differences in every coordinate */
    const float h = 2.5e-4f;
    for (size_t i = 0; i < PER; i++) {
        float keep = hat[i];
        hat[i] = keep + h;
        double vp = term(&o, 0, planes, hat, NULL, 1.0f);
        hat[i] = keep - h;
        double vm = term(&o, 0, planes, hat, NULL, 1.0f);
        hat[i] = keep;
        fd[i] = (float)((vp - vm) / (2.0 * h));
    }
    /* A ReLU whose input crosses 0 within h of one point makes the difference one-sided at that point's
     * twelve bilinear taps, so the bound is on the coordinates: 98% within 1% of the largest gradient */
    double ge = th_normalized_error(grad, fd, PER), gmax_fd = 0;
    for (size_t i = 0; i < PER; i++) gmax_fd = fmax(gmax_fd, fabs(fd[i]));
    size_t off = 0;
    for (size_t i = 0; i < PER; i++) off += !(fabs((double)fd[i] - grad[i]) <= 1e-2 * gmax_fd);
    snprintf(what, sizeof what, "%s: the gradient matches central differences (%zu of %zu coordinates off by 1%%, normalized error %.2g)", tag, off, PER, ge);
    CHECK(what, gmax_fd > 0 && off <= PER / 50 && ge < 0.1, "%zu coordinates off, normalized error %.3g", off, ge);
    static float half[PER];
    term(&o, 0, planes, hat, half, 0.5f);
    for (size_t i = 0; i < PER; i++) half[i] *= 2;
    snprintf(what, sizeof what, "%s: the gradient is scaled by its scale", tag);
    CHECK(what, th_normalized_error(half, grad, PER) < 1e-6, "error %.3g", th_normalized_error(half, grad, PER));

    /* a perfect estimate: the term and its gradient are zero */
    static float g0[PER];
    double v0 = term(&o, 0, planes, planes, g0, 1.0f);
    double gmax = 0;
    for (size_t i = 0; i < PER; i++) gmax = fmax(gmax, fabs(g0[i]));
    snprintf(what, sizeof what, "%s: at x0_hat = x0 the term and its gradient are 0", tag);
    CHECK(what, fabs(v0) < 1e-6 && gmax < 1e-6, "value %.3g, largest gradient %.3g", v0, gmax);

    /* the mirror: a mirrored item is the mirror image of the unmirrored one */
    static float mx0[PER], mhat[PER], mgrad[PER], back[PER];
    triplane_mirror_x(mx0, planes, C, R), triplane_mirror_x(mhat, hat, C, R);
    double vm = term(&o, 1, mx0, mhat, mgrad, 1.0f);
    triplane_mirror_x(back, mgrad, C, R);
    snprintf(what, sizeof what, "%s: a mirrored item gives the same value and the mirrored gradient", tag);
    CHECK(what, fabs(vm - v) <= 1e-5 * fabs(v) && th_normalized_error(back, grad, PER) < 1e-4, "value %.9g against %.9g, gradient error %.3g", vm, v,
          th_normalized_error(back, grad, PER));
    occ_term_free(&o);
    decoder_free(&ref);
}

static void bad_file(void) {
    char path[128];
    snprintf(path, sizeof path, "%s/no-decoder.h5", D);
    ts_err e = {0};
    h5file f;
    h5_create(&f, path, &e);
    size_t dc = C;
    h5_write_f32(&f, "stats/lo", LO, 1, &dc, &e);
    h5_write_f32(&f, "stats/hi", HI, 1, &dc, &e);
    h5_close(&f);
    static float planes[PER];
    smooth_planes(planes, 1);
    planeset ps = {.N = 1, .C = C, .R = R, .planes = planes, .M = M, .H = H, .loss = "l2"};
    size_t data[1] = {0};
    occ_term o;
    int rc = occ_term_init(&o, path, &ps, data, 1, POINTS, GRID, &e);
    CHECK("planes without a decoder: an input error naming the file and the param", rc == TS_EINPUT && strstr(e.msg, path) && strstr(e.msg, "occupancy_loss"),
          "rc %d: %s", rc, e.msg);
    occ_term_free(&o);
}

int main(void) {
    TEST_BEGIN();
    if (!mkdtemp(D)) { printf("FAIL mkdtemp: cannot make %s\n", D); return 1; }
    run(0);
    run(1);
    bad_file();
    char cmd[128];
    snprintf(cmd, sizeof cmd, "rm -rf %s", D);
    if (th_failed == 0 && system(cmd)) return 1;
    return TEST_END();
}
