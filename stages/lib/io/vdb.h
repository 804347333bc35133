/* vdb.h — the project's only C++: a thin extern "C" layer over OpenVDB for
 * the watertight stage (unsigned distance, exterior flood fill, iso-surface)
 * and the sample stage (a level set plus a point grid with occupancy in one
 * .vdb file). Every call catches OpenVDB's exceptions and reports them as a
 * message; nothing throws across this boundary. */
#ifndef TS_VDB_H
#define TS_VDB_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    float *v;        /* [nv][3], malloc'd */
    int32_t *f;      /* [nf][3], malloc'd */
    size_t nv, nf;
} vdb_mesh;

/* Closed, outward mesh at `offset` (world units) outside the input surface:
 * unsigned distance on a narrow band, shifted by the offset, every region it
 * encloses filled, then meshed at zero with the given adaptivity (0: none). */
int vdb_watertight(const float *v, size_t nv, const int32_t *f, size_t nf, double voxel, double offset, double adaptivity,
                   vdb_mesh *out, char *msg, size_t cap);

/* A signed level set of a closed mesh, queried by trilinear interpolation;
 * outside the narrow band its sign still tells inside from outside. */
typedef struct vdb_levelset vdb_levelset;
vdb_levelset *vdb_levelset_new(const float *v, size_t nv, const int32_t *f, size_t nf, double voxel, double band_voxels, char *msg,
                               size_t cap);
float vdb_levelset_value(const vdb_levelset *ls, const float p[3]);
double vdb_levelset_band(const vdb_levelset *ls); /* half width of the band, world units */
void vdb_levelset_free(vdb_levelset *ls);

/* samples file: FloatGrid "sdf" (the level set) and PointDataGrid "points"
 * with float attribute "occ" and int attribute "id" (the point's index); metadata as string key/value pairs. OpenVDB
 * stamps every file with a random UUID; `uuid` (36 characters, 8-4-4-4-12
 * hex) replaces it so that the same inputs give the same bytes. */
int vdb_write_samples(const char *path, const vdb_levelset *ls, const float *pts, const float *occ, size_t n, const char *const *meta_kv,
                      size_t nmeta, const char *uuid, char *msg, size_t cap);
/* Reads the points and occupancy in the order they were written (the
 * file keeps it in an int attribute "id"; files without it come in the
 * grid's voxel order). */
int vdb_read_samples(const char *path, float **pts, float **occ, size_t *n, char *msg, size_t cap);

void vdb_mesh_free(vdb_mesh *m);

#ifdef __cplusplus
}
#endif
#endif
