/* meshio.h — reading OBJ, OFF, PLY (ASCII and binary, both endians) and STL
 * (ASCII and binary) into a triangle mesh; writing PLY and OBJ.
 *
 * Readers never trust a count in a header: every count is checked against
 * what the file's size can hold before anything is allocated, every index
 * against the vertex count, every coordinate for NaN/Inf. Errors name the
 * file and the line (text) or byte offset (binary). Polygons are fanned into
 * triangles; normals, texture coordinates, colours and materials are ignored. */
#ifndef TS_MESHIO_H
#define TS_MESHIO_H

#include <stddef.h>

#include "core/err.h"
#include "geom/mesh.h"

typedef enum { MESH_FMT_UNKNOWN, MESH_FMT_OBJ, MESH_FMT_OFF, MESH_FMT_PLY, MESH_FMT_STL } mesh_format;

/* By extension (case-insensitive): .obj .off .ply .stl. */
mesh_format mesh_format_of(const char *path);
int mesh_read(mesh *m, const char *path, ts_err *err);
/* From memory; `name` is used in messages. The fuzz targets call this. */
int mesh_read_mem(mesh *m, mesh_format fmt, const char *name, const char *data, size_t len, ts_err *err);
/* OBJ with "%.9g" coordinates, so a round trip keeps every float. */
int mesh_write_obj(const mesh *m, const char *path, ts_err *err);

#endif
