/* occupancy.h — train's occupancy term (param occupancy_loss).
 *
 * The planes' own frozen decoder decodes the model's x0 estimate and the clean
 * planes at points of the shape, and the term is the mean squared difference
 * of the two occupancies (for a bce decoder: BCE of the estimate's logits
 * against the clean planes' probabilities). The plane MSE weighs every texel
 * alike; this term weighs an error by what it does to the shape, so a gap in a
 * chair's leg, one or two texels, costs what it costs the mesh.
 *
 * Points: half uniform in the canonical frame [-0.5, 0.5]^3, half from the
 * shape's band: the cells of a grid^3 lattice over the frame whose centre the
 * clean planes decode as inside, and their six neighbours, each point jittered
 * inside its cell. A mirrored item (train's mirror) draws them all mirrored. */
#ifndef TS_TRAIN_OCCUPANCY_H
#define TS_TRAIN_OCCUPANCY_H

#include <stddef.h>

#include "core/err.h"
#include "core/rng.h"
#include "nn/arena.h"
#include "nn/mlp.h"
#include "nn/planeset.h"

typedef struct {
    decoder dec;
    nn_arena arena;
    int bce, C, R, grid;
    size_t per, points;
    float *lo, *hi;         /* [C]: normalize's bounds, raw = lo + (y + 1) / 2 (hi - lo) (planes_denormalize); NULL: raw planes */
    float **band;           /* [shape] -> [nband][3] cell centres, for the shapes the model trains on (NULL for the others) */
    size_t *nband;
    size_t nshapes;
    float *raw_x0, *raw_hat, *pts, *target, *dout, *dplanes;
} occ_term;

/* The decoder and statistics of planes_path; the band of each of ps's shapes
 * listed in data[0..nd) (ps's planes normalized with those statistics). */
int occ_term_init(occ_term *o, const char *planes_path, const planeset *ps, const size_t *data, size_t nd, size_t points, int grid, ts_err *err);

/* One item: x0 and x0_hat [3][C][R][R] normalized, x0 shape `shape` of ps
 * (mirrored when `mirrored`). Returns the term; adds scale times its
 * gradient with respect to x0_hat to dx0_hat. The points come from r.
 * -1 (and *value untouched) when a buffer cannot grow. */
int occ_term_item(occ_term *o, size_t shape, int mirrored, const float *x0, const float *x0_hat, float *dx0_hat, float scale, ts_rng *r,
                  double *value);

/* The term's points for one item, as occ_term_item draws them (the test's view). */
void occ_term_points(const occ_term *o, size_t shape, int mirrored, ts_rng *r, float *pts);

void occ_term_free(occ_term *o);

#endif
