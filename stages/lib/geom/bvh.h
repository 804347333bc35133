/* bvh.h — a bounding-volume hierarchy over a triangle mesh for exact
 * point queries: the closest surface point, and inside/outside of a closed
 * mesh by ray parity (three rays in fixed, generic directions; the majority
 * decides, so a ray that grazes an edge or vertex cannot flip the answer). */
#ifndef TS_BVH_H
#define TS_BVH_H

#include <stddef.h>
#include <stdint.h>

#include "core/err.h"
#include "geom/mesh.h"

typedef struct {
    float lo[3], hi[3];
    int32_t left, right; /* children, or -1 for a leaf */
    int32_t first, count; /* leaf: range in tri order */
} bvh_node;

typedef struct {
    const mesh *m;
    bvh_node *nodes;
    size_t nnodes;
    int32_t *tri;         /* triangle order */
} bvh;

int bvh_build(bvh *b, const mesh *m, ts_err *err);
void bvh_free(bvh *b);
/* Squared distance from p to the surface (closest point into c if not NULL). */
double bvh_distance2(const bvh *b, const float p[3], float c[3]);
/* Number of surface crossings of the ray p + t d, t > 0. */
size_t bvh_crossings(const bvh *b, const double p[3], const double d[3]);
/* The three generic ray directions bvh_inside casts, in its order. */
extern const double bvh_inside_rays[3][3];
/* 1 inside, 0 outside, for a closed mesh: the majority of the three rays' parities. */
int bvh_inside(const bvh *b, const float p[3]);

#endif
