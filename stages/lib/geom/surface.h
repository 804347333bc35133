/* surface.h — area-weighted uniform sampling of a mesh surface. */
#ifndef TS_SURFACE_H
#define TS_SURFACE_H

#include <stddef.h>

#include "core/err.h"
#include "core/rng.h"
#include "geom/mesh.h"

/* n points, uniform over the surface area, into out[n][3]; with normals
 * (unnormalised face normals made unit) into nrm[n][3] if not NULL. The
 * same rng state gives the same points. */
int surface_sample(const mesh *m, size_t n, ts_rng *r, float *out, float *nrm, ts_err *err);

/* The evaluation cloud of a mesh: n area-weighted points from the stream
 * (seed, hash of id), so a mesh gets the same points in every stage that
 * scores it (pointnet's held-out accuracy, evaluate's metrics). */
int surface_cloud(const mesh *m, const char *id, uint64_t seed, size_t n, float *out, ts_err *err);

#endif
