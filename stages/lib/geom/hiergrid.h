/* hiergrid.h — a scalar field sampled on a (res+1)^3 grid coarse-to-fine,
 * as Occupancy Networks' MISE does: every point at stride res/res0 first;
 * then at each halving of the stride only the points of cells whose corners
 * straddle the iso level (dilated by one cell, so a thin part that slips
 * between coarse samples next to a crossing is still found) are evaluated,
 * and every other new point takes the trilinear value of its cell's
 * corners, which all lie on one side of the level. The result is a dense
 * grid usable by marching cubes; `dense` evaluates every point instead. */
#ifndef TS_HIERGRID_H
#define TS_HIERGRID_H

#include <stddef.h>
#include <stdint.h>

#include "core/err.h"

/* out[i] = the field at pts[i][3] for i < n */
typedef int (*hg_field_fn)(void *ctx, const float *pts, size_t n, float *out, ts_err *err);

typedef struct {
    int res, res0;        /* cells per side: res = res0 * 2^k */
    double lo, hi;        /* the grid spans [lo, hi]^3 */
    double iso;
    int dense;            /* evaluate every point */
    size_t batch;         /* points per field call */
    hg_field_fn field;
    void *ctx;
} hg_config;

typedef struct {
    float *values;        /* [(res+1)^3], x fastest: index (k (res+1) + j) (res+1) + i */
    size_t evaluations;   /* field values computed */
} hg_grid;

int hg_sample(const hg_config *c, hg_grid *g, ts_err *err);
void hg_free(hg_grid *g);

/* The cells of the finest level whose corners straddle iso, as bricks of
 * `brick` cells for the sparse marching cubes: coords[nbricks][3] (brick
 * indices) and their (brick+1)^3 samples each (malloc'd). */
int hg_bricks(const hg_config *c, const hg_grid *g, int brick, int32_t **coords, float **values, size_t *nbricks, ts_err *err);

#endif
