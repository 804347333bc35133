/* The occupancy term of train (occupancy.h): the planes' decoder, the shapes' bands, one item's value and gradient. */
#include "occupancy.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "nn/h5.h"
#include "nn/ops.h"

enum { BAND_CHUNK = 8192 }; /* lattice points decoded at once while finding a band */

/* normalized -> raw features: normalize's inverse (planes raw already without statistics) */
static void to_raw(const occ_term *o, const float *y, float *raw) {
    memcpy(raw, y, o->per * sizeof *raw);
    if (o->lo) planes_denormalize(raw, 1, o->C, o->R, o->lo, o->hi);
}

static int inside(const occ_term *o, float v) { return o->bce ? v > 0 : v > 0.5f; }

static float cell_centre(int i, int grid) { return -0.5f + ((float)i + 0.5f) / (float)grid; }

/* the statistics of planes_path (none: raw planes) and its decoder's presence */
static int load_stats(occ_term *o, const char *planes_path, ts_err *err) {
    int had = 0, rc = planeset_read_bounds(planes_path, o->C, &o->lo, &o->hi, &had, err);
    if (rc) return rc;
    h5file f;
    if ((rc = h5_open_read(&f, planes_path, err))) return rc;
    int has_decoder = h5_exists(&f, "decoder/fc1.weight");
    h5_close(&f);
    if (!has_decoder)
        return ts_fail(err, TS_EINPUT, "%s: param occupancy_loss: the planes carry no decoder (/decoder) to decode the model's estimate with", planes_path);
    return TS_OK;
}

/* the band of one shape: occupied lattice cells and their six neighbours */
static int find_band(occ_term *o, const float *planes_norm, float **band, size_t *nband, ts_err *err) {
    int G = o->grid;
    size_t cells = (size_t)G * G * G;
    unsigned char *occ = calloc(cells, 1);
    float *p = malloc(3 * (size_t)BAND_CHUNK * sizeof *p);
    int rc = occ && p ? TS_OK : ts_fail(err, TS_EINTERNAL, "out of memory");
    if (!rc) to_raw(o, planes_norm, o->raw_x0);
    for (size_t c0 = 0; c0 < cells && !rc; c0 += BAND_CHUNK) {
        size_t n = cells - c0 < BAND_CHUNK ? cells - c0 : BAND_CHUNK;
        for (size_t k = 0; k < n; k++) {
            size_t c = c0 + k;
            p[3 * k] = cell_centre((int)(c / ((size_t)G * G)), G), p[3 * k + 1] = cell_centre((int)(c / G % G), G), p[3 * k + 2] = cell_centre((int)(c % G), G);
        }
        float *y = decoder_forward(&o->dec, o->raw_x0, p, n);
        if (!y) { rc = nn_out_of_memory(err, "the decoder (the occupancy term's band)"); break; }
        for (size_t k = 0; k < n; k++) occ[c0 + k] = (unsigned char)inside(o, y[k]);
    }
    size_t cnt = 0;
    for (int pass = 0; pass < 2 && !rc; pass++) {
        if (pass == 1 && !(*band = malloc((3 * cnt + 1) * sizeof **band))) { rc = ts_fail(err, TS_EINTERNAL, "out of memory"); break; }
        cnt = 0;
        for (int i = 0; i < G; i++)
            for (int j = 0; j < G; j++)
                for (int k = 0; k < G; k++) {
                    int near = occ[((size_t)i * G + j) * G + k];
                    const int d[6][3] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
                    for (int q = 0; q < 6 && !near; q++) {
                        int a = i + d[q][0], b = j + d[q][1], e = k + d[q][2];
                        near = a >= 0 && a < G && b >= 0 && b < G && e >= 0 && e < G && occ[((size_t)a * G + b) * G + e];
                    }
                    if (!near) continue;
                    if (pass == 1) (*band)[3 * cnt] = cell_centre(i, G), (*band)[3 * cnt + 1] = cell_centre(j, G), (*band)[3 * cnt + 2] = cell_centre(k, G);
                    cnt++;
                }
    }
    *nband = cnt;
    free(occ), free(p);
    return rc;
}

int occ_term_init(occ_term *o, const char *planes_path, const planeset *ps, const size_t *data, size_t nd, size_t points, int grid, ts_err *err) {
    memset(o, 0, sizeof *o);
    arena_init(&o->arena);
    o->C = ps->C, o->R = ps->R, o->grid = grid, o->points = points, o->nshapes = ps->N;
    o->per = 3 * (size_t)ps->C * ps->R * ps->R;
    o->bce = ps->loss && !strcmp(ps->loss, "bce");
    int rc = load_stats(o, planes_path, err);
    decoder_register(&o->dec, &o->arena, ps->C, ps->R, (int)ps->M, (int)ps->H);
    o->dec.frozen = 1;
    if (!rc) rc = arena_alloc(&o->arena, err);
    if (!rc) rc = arena_load(&o->arena, planes_path, "decoder", NULL, err);
    o->band = calloc(ps->N + 1, sizeof *o->band), o->nband = calloc(ps->N + 1, sizeof *o->nband);
    o->raw_x0 = malloc(o->per * sizeof(float)), o->raw_hat = malloc(o->per * sizeof(float)), o->dplanes = malloc(o->per * sizeof(float));
    o->pts = malloc(3 * points * sizeof(float)), o->target = malloc(points * sizeof(float)), o->dout = malloc(points * sizeof(float));
    if (!rc && (!o->band || !o->nband || !o->raw_x0 || !o->raw_hat || !o->dplanes || !o->pts || !o->target || !o->dout))
        rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    for (size_t i = 0; i < nd && !rc; i++)
        if (!o->band[data[i]]) rc = find_band(o, ps->planes + data[i] * o->per, &o->band[data[i]], &o->nband[data[i]], err);
    return rc;
}

void occ_term_points(const occ_term *o, size_t shape, int mirrored, ts_rng *r, float *pts) {
    size_t half = o->points / 2, nb = o->nband[shape];
    float cell = 1.0f / (float)o->grid;
    for (size_t i = 0; i < o->points; i++) {
        float *p = pts + 3 * i;
        if (i < half || !nb) {
            for (int a = 0; a < 3; a++) p[a] = (float)rng_uniform(r) - 0.5f;
        } else {
            const float *c = o->band[shape] + 3 * (rng_u64(r) % nb);
            for (int a = 0; a < 3; a++) p[a] = c[a] + cell * ((float)rng_uniform(r) - 0.5f);
        }
        if (mirrored) p[0] = -p[0]; /* every point, so a mirrored item sees the mirror image of the unmirrored one's points */
    }
}

int occ_term_item(occ_term *o, size_t shape, int mirrored, const float *x0, const float *x0_hat, float *dx0_hat, float scale, ts_rng *r,
                  double *value) {
    size_t P = o->points;
    occ_term_points(o, shape, mirrored, r, o->pts);
    to_raw(o, x0, o->raw_x0);
    float *y = decoder_forward(&o->dec, o->raw_x0, o->pts, P);
    if (!y) return -1;
    for (size_t i = 0; i < P; i++) o->target[i] = o->bce ? 1.0f / (1.0f + expf(-y[i])) : y[i];
    to_raw(o, x0_hat, o->raw_hat);
    if (!(y = decoder_forward(&o->dec, o->raw_hat, o->pts, P))) return -1;
    memset(o->dout, 0, P * sizeof *o->dout);
    if (o->bce) {
        /* BCE against soft targets, less its value at y = the target's logit, so a perfect estimate scores 0 */
        double v = bce_logits_forward(y, o->target, P), floor = 0;
        for (size_t i = 0; i < P; i++) {
            double q = o->target[i];
            floor -= (q > 0 ? q * log(q) : 0) + (q < 1 ? (1 - q) * log(1 - q) : 0);
        }
        *value = v - floor / (double)P;
        bce_logits_backward(o->dout, y, o->target, P, 1.0f);
    } else {
        *value = mse_forward(y, o->target, P);
        mse_backward(o->dout, y, o->target, P, 1.0f);
    }
    memset(o->dplanes, 0, o->per * sizeof *o->dplanes);
    if (decoder_backward(&o->dec, o->dout, o->dplanes)) return -1;
    size_t RR = (size_t)o->R * o->R;
    for (int q = 0; q < 3 * o->C; q++) { /* d raw / d y = (hi - lo) / 2 per channel */
        float s = o->lo ? scale * 0.5f * (o->hi[q % o->C] - o->lo[q % o->C]) : scale;
        for (size_t i = 0; i < RR; i++) dx0_hat[q * RR + i] += s * o->dplanes[q * RR + i];
    }
    return 0;
}

void occ_term_free(occ_term *o) {
    for (size_t i = 0; o->band && i < o->nshapes; i++) free(o->band[i]);
    free(o->band), free(o->nband), free(o->lo), free(o->hi);
    free(o->raw_x0), free(o->raw_hat), free(o->pts), free(o->target), free(o->dout), free(o->dplanes);
    decoder_free(&o->dec);
    arena_free(&o->arena);
}
