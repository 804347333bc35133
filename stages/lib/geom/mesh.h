/* mesh.h — an indexed triangle mesh (float xyz, int32 triangles) and the
 * closed primitives that procedural shapes are built from. Every primitive
 * is a closed, outward-oriented surface on its own; shapes made of several
 * overlap on purpose (the watertight stage makes them one surface). */
#ifndef TS_MESH_H
#define TS_MESH_H

#include <stddef.h>
#include <stdint.h>

#include "core/err.h"

typedef struct {
    float *v;      /* [nv][3] */
    int32_t *f;    /* [nf][3], counter-clockwise seen from outside */
    size_t nv, nf, capv, capf;
    int oom;       /* an append failed; checked once by the caller */
    size_t skipped_faces; /* read but left out: OBJ faces of two vertices (edges, not surface) */
} mesh;

void mesh_init(mesh *m);
void mesh_free(mesh *m);
int32_t mesh_vertex(mesh *m, double x, double y, double z);
void mesh_tri(mesh *m, int32_t a, int32_t b, int32_t c);
void mesh_quad(mesh *m, int32_t a, int32_t b, int32_t c, int32_t d);

/* A frame for oriented primitives: centre c and orthonormal-ish axes
 * (columns ax, ay, az scaled by the half extents). */
typedef struct {
    double c[3], ax[3], ay[3], az[3];
} frame3;

/* Box with the given centre and half extents, axis aligned. */
void mesh_box(mesh *m, double cx, double cy, double cz, double hx, double hy, double hz);
/* Box spanned by a frame: corners c ± ax ± ay ± az. */
void mesh_box_frame(mesh *m, const frame3 *fr);
/* Box whose long axis runs from p0 to p1, cross-section w (across, in the
 * horizontal plane where possible) by h. */
void mesh_beam(mesh *m, const double p0[3], const double p1[3], double w, double h);
/* Cylinder from p0 to p1 of radius r with `seg` sides, capped. */
void mesh_cylinder(mesh *m, const double p0[3], const double p1[3], double r, int seg);
/* Vertical prism with a rounded-rectangle (superellipse-like) outline:
 * half extents hx, hz, corner radius rc, from y0 to y1. */
void mesh_rounded_slab(mesh *m, double cx, double cz, double hx, double hz, double rc, double y0, double y1, int seg);

void mesh_bbox(const mesh *m, float lo[3], float hi[3]);
/* Centre on the bounding-box centre and scale the longest side to `size`
 * (1 for the canonical frame). Returns the scale applied. */
double mesh_normalize(mesh *m, double size);
double mesh_signed_volume(const mesh *m);
double mesh_area(const mesh *m);

/* Binary little-endian PLY: vertex x,y,z float; face list uchar int. */
int mesh_write_ply(const mesh *m, const char *path, ts_err *err);
/* Reads any PLY file (meshio.c holds the readers of every format). */
int mesh_read_ply(mesh *m, const char *path, ts_err *err);

#endif
