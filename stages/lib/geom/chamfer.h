/* chamfer.h — Chamfer distance between point clouds as the mean of squared
 * nearest-neighbour distances (the LOGAN / UNIST / latent-3d-points
 * convention), one-sided and symmetric (the sum of both directions), and the
 * minimum matching distance of a set of clouds against a reference set. */
#ifndef TS_CHAMFER_H
#define TS_CHAMFER_H

#include <stddef.h>

#include "core/err.h"
#include "geom/kdtree.h"

/* mean over a of min over b |a-b|^2 */
double chamfer_one_sided(const float *a, size_t na, const float *b, size_t nb, ts_err *err);
double chamfer_one_sided_tree(const float *a, size_t na, const kdtree *b);
/* The plain O(na*nb) loop, vectorised; exact, and the fastest for small clouds. */
double chamfer_one_sided_brute(const float *a, size_t na, const float *b, size_t nb);
/* one-sided(a, b) + one-sided(b, a) */
double chamfer(const float *a, size_t na, const float *b, size_t nb, ts_err *err);

/* MMD-CD: mean over the query clouds of the Chamfer distance to their
 * nearest reference cloud; every cloud has npts points. Candidates are
 * visited in the order of a cheap lower bound (distances to bounding boxes)
 * and skipped once the bound exceeds the best found. match[i] gets the
 * index of query i's nearest reference if match is not NULL. */
int mmd_chamfer(const float *const *queries, size_t nq, const float *const *refs, size_t nr, size_t npts, double *mmd,
                size_t *match, ts_err *err);

/* The same, also giving each query's distance to its nearest reference in per[nq] (if not NULL). */
int mmd_chamfer_each(const float *const *queries, size_t nq, const float *const *refs, size_t nr, size_t npts, double *mmd, double *per,
                     size_t *match, ts_err *err);

#endif
