/* mcubes.h — marching cubes over a dense grid of samples, with one shared
 * vertex per crossed grid edge (so the mesh is indexed and crack-free).
 *
 * The case table is derived, not typed in: on each cube face the contour
 * pairs every outside->inside crossing with the next inside->outside one,
 * walking the face counter-clockwise, which separates diagonal inside
 * corners. Both cells that share a face make the same choice, so the surface
 * is closed and 2-manifold wherever the field's level set is closed inside
 * the grid. Triangles face the outside (normals towards larger values for
 * an SDF, where inside is below the iso value). */
#ifndef TS_MCUBES_H
#define TS_MCUBES_H

#include <stddef.h>

#include "core/err.h"
#include "geom/mesh.h"

typedef struct {
    const float *values;   /* [nz][ny][nx], x fastest */
    size_t nx, ny, nz;
    double origin[3];      /* world position of sample (0,0,0) */
    double spacing[3];     /* distance between samples per axis */
    double iso;
    int inside_above;      /* 0: inside where value < iso (SDF); 1: where value > iso (occupancy) */
} mc_grid;

/* Appends the iso-surface to m. */
int mc_extract(const mc_grid *g, mesh *m, ts_err *err);

/* A sparse grid: only the bricks of `brick`^3 cells that the surface
 * passes through, each with its (brick+1)^3 samples (neighbouring bricks
 * repeat the samples of their shared face, with the same values). The
 * surface must not cross a brick that is left out. */
typedef struct {
    size_t brick;            /* cells per brick side */
    size_t nbricks;
    const int32_t *coords;   /* [nbricks][3] brick indices: brick (i,j,k) starts at sample (i,j,k)*brick */
    const float *values;     /* [nbricks][brick+1][brick+1][brick+1], x fastest */
    double origin[3], spacing[3], iso;
    int inside_above;
} mc_sparse;
/* The same surface as mc_extract on the dense grid: every cell lies in one
 * brick, and the vertices on brick faces are merged afterwards. */
int mc_extract_sparse(const mc_sparse *g, mesh *m, ts_err *err);

#endif
