/* planeset.h — a set of triplanes as fit and normalize write them
 * (triplanes.h5 / planes.h5, docs/conventions.md §2): the planes, ids, domains, splits
 * and the decoder's size. */
#ifndef TS_NN_PLANESET_H
#define TS_NN_PLANESET_H

#include <stddef.h>

#include "core/err.h"
#include "nn/arena.h"
#include "nn/h5.h"

typedef struct {
    size_t N;
    int C, R;
    float *planes; /* [N][3][C][R][R] */
    char **ids, **domains, **splits;
    size_t nids;
    double M, H, bound;
    char *loss, *order;
} planeset;

/* Reads the whole file; a shape or count that does not fit is named. On
 * failure nothing is left to free. */
int planeset_read(const char *path, planeset *p, ts_err *err);
/* src's shapes after dst's (ids, domains, splits copied), for a stage that
 * takes more shapes from a second file; C and R must agree (named with both
 * paths). On failure dst still holds exactly its own shapes. */
int planeset_append(planeset *dst, const planeset *src, const char *dst_path, const char *src_path, ts_err *err);
/* What the set holds, for messages: "armchair (12 train, 4 test), table (16 train)". */
void planeset_describe(const planeset *p, char *out, size_t cap);
void planeset_free(planeset *p);
/* normalize's inverse, per channel: x = lo + (y + 1) / 2 (hi - lo) over
 * count triplanes [3][C][R][R] in place. */
void planes_denormalize(float *x, size_t count, int C, int R, const float *lo, const float *hi);
/* /stats/lo and /stats/hi of a plane file, C values each (malloc'd; the
 * caller frees both): *had = 1, or *had = 0 and both NULL when the file
 * carries neither. Another count than C is an input error naming the file. */
int planeset_read_bounds(const char *path, int C, float **lo, float **hi, int *had, ts_err *err);
/* When the file carries /stats/lo and /stats/hi (normalized planes:
 * normalize's, train's samples), p's planes go back to raw features with
 * them and *had = 1; else *had = 0 and nothing changes. */
int planeset_denormalize_file(const char *path, planeset *p, int *had, ts_err *err);

/* What every plane file carries besides /planes: /ids, /domains, /splits
 * (p->N of each) and the attributes R, C, fourier_features, hidden, bound,
 * loss, plane_order (NULL loss or order: "l2", "xy,xz,yz"). */
int planeset_write_meta(const h5file *f, const planeset *p, ts_err *err);
/* /planes [N, 3, C, R, R], one shape per chunk, created empty. */
int planeset_create_planes(const h5file *f, size_t N, int C, int R, ts_err *err);
/* The decoder's weights as /decoder/<name>: those of an arena below offset
 * `limit` (the arena may hold more, like stage A's planes). */
int planeset_write_decoder(const h5file *f, const nn_arena *a, size_t limit, ts_err *err);
/* The decoder of a plane file (its size from p) into a fresh arena a. */
int planeset_load_decoder(nn_arena *a, const char *path, const planeset *p, ts_err *err);

#endif
