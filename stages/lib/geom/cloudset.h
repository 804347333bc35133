/* cloudset.h — the point clouds of one or more meshsets, as pointnet and
 * evaluate score them: per shape `draws` clouds of `points` area-weighted
 * surface points. Draw 0 is the shape's evaluation cloud (surface_cloud
 * with the seed), so every stage sees the same points for the same mesh;
 * draws 1.. use seed + k. Meshes load and sample in parallel. */
#ifndef TS_CLOUDSET_H
#define TS_CLOUDSET_H

#include <stddef.h>
#include <stdint.h>

#include "core/err.h"
#include "core/progress.h"

typedef struct {
    size_t n;
    int points, draws;
    float *pts;                 /* [n][draws][points][3] */
    char (*id)[128], (*domain)[64], (*split)[32], (*counterpart)[160], (*source)[512];
    double *volume, *largest_share; /* [n]: the mesh's enclosed volume and the share of it in its largest component */
    size_t *components;             /* [n] */
} cloudset;

typedef struct {
    const char *split;          /* keep only this split (NULL or "all": every row) */
    const char *domain;         /* keep only this domain (NULL: every one) */
    int points, draws, threads;
    uint64_t seed;
    prog_mode progress;
    const char *stage;          /* for progress lines */
} cloudset_opts;

/* Appends the selected rows of the meshset in dir. A mesh that cannot be
 * read or has no area fails naming its file. */
int cloudset_add(cloudset *cs, const char *dir, const cloudset_opts *o, ts_err *err);
void cloudset_free(cloudset *cs);
static inline const float *cloudset_cloud(const cloudset *cs, size_t i, int draw) {
    return cs->pts + ((size_t)i * cs->draws + draw) * cs->points * 3;
}
/* index of the shape with this id, or -1 */
long cloudset_find(const cloudset *cs, const char *id);

#endif
