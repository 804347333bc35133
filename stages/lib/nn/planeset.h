/* planeset.h — a set of triplanes as fit and normalize write them
 * (triplanes.h5 / planes.h5, DESIGN §4): the planes, ids, domains, splits
 * and the decoder's size. */
#ifndef TS_NN_PLANESET_H
#define TS_NN_PLANESET_H

#include <stddef.h>

#include "core/err.h"

typedef struct {
    size_t N;
    int C, R;
    float *planes; /* [N][3][C][R][R] */
    char **ids, **domains, **splits;
    size_t nids;
    double M, H, bound;
    char *loss, *order;
} planeset;

/* Reads the whole file; a shape or count that does not fit is named. */
int planeset_read(const char *path, planeset *p, ts_err *err);
void planeset_free(planeset *p);

#endif
