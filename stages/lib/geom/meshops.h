/* meshops.h — clean-up and topology of triangle meshes: welding,
 * degenerate faces, edge manifoldness and orientation, components, Euler
 * characteristic and genus. */
#ifndef TS_MESHOPS_H
#define TS_MESHOPS_H

#include <stddef.h>
#include <stdint.h>

#include "geom/mesh.h"

/* Merges vertices within tol (0: bitwise-equal positions only), remaps the
 * faces and drops unused vertices. Returns how many vertices were merged. */
size_t mesh_weld(mesh *m, double tol);
/* Drops faces with a repeated vertex, of zero area, or repeating another
 * face's vertex set (either orientation). Returns how many were dropped. */
size_t mesh_drop_degenerate(mesh *m);
/* Drops only the faces with a repeated vertex index, which never opens a
 * closed surface (a zero-area face of three distinct vertices holds it
 * together and stays). Returns how many were dropped. */
size_t mesh_drop_collapsed(mesh *m);
/* Drops the vertices no face uses (keeping the others' order); returns how many. */
size_t mesh_drop_unused(mesh *m);
/* Labels faces by connected component (faces sharing a vertex); returns the count. */
size_t mesh_components(const mesh *m, int32_t *face_label);
/* The enclosed volume of each component (labels as mesh_components gives
 * them, into a malloc'd *vol of the returned count; face_label[nf] filled
 * when not NULL). Returns the component count; *vol NULL on out of memory. */
size_t mesh_component_volumes(const mesh *m, int32_t *face_label, double **vol);
/* A mesh's wholeness: its total enclosed volume, the share of it in the
 * largest component (1 for an empty mesh) and the component count. -1 on out of memory. */
int mesh_parts(const mesh *m, double *volume, double *largest_share, size_t *components);

typedef struct {
    size_t vertices, edges, faces;       /* vertices used by faces */
    size_t boundary_edges;               /* used by one face */
    size_t nonmanifold_edges;            /* used by three or more */
    size_t misoriented_edges;            /* two faces traversing it the same way */
    size_t components;
    long euler;                          /* V - E + F */
    long genus;                          /* sum over components, closed manifolds only; -1 otherwise */
    int closed, manifold, oriented;      /* closed: no boundary; manifold: no edge with >2 faces */
    double area, volume;
} mesh_topology;

void mesh_topology_of(const mesh *m, mesh_topology *t);

#endif
