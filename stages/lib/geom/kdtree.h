/* kdtree.h — a 3-D k-d tree over float points for nearest-neighbour
 * queries (Chamfer distance, MMD, evaluation). Built once, queried often;
 * the points are copied in tree order, so queries touch contiguous memory. */
#ifndef TS_KDTREE_H
#define TS_KDTREE_H

#include <stddef.h>
#include <stdint.h>

#include "core/err.h"

typedef struct {
    float *pts;        /* [n][3] in tree order */
    int32_t *index;    /* tree order -> original index */
    size_t n;
    /* implicit balanced tree over ranges: node k covers [lo, hi) with split
     * dimension dim[k] at the median; leaves hold <= KD_LEAF points */
    unsigned char *dim;
    size_t nnodes;
} kdtree;

int kd_build(kdtree *t, const float *pts, size_t n, ts_err *err);
void kd_free(kdtree *t);
/* Nearest point to q: squared distance, and its original index in *idx if not NULL. */
float kd_nearest(const kdtree *t, const float q[3], int32_t *idx);

#endif
