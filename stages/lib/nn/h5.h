/* h5.h — float32 and int32 tensors in HDF5 files by path ("conv/w"), with
 * their shapes: the fixture and checkpoint format of the NN core. Every
 * failure is a message naming the file and the dataset. */
#ifndef TS_NN_H5_H
#define TS_NN_H5_H

#include <stddef.h>

#include "core/err.h"
#include "core/ytree.h"

#define H5T_MAX_RANK 8

typedef struct {
    long long h;        /* hid_t of the open file */
    char path[4096];
} h5file;

int h5_open_read(h5file *f, const char *path, ts_err *err);
int h5_create(h5file *f, const char *path, ts_err *err); /* truncates */
void h5_close(h5file *f);
/* A new file at path, written by fill() under a temporary name, then
 * fsynced and renamed into place; on failure no file is left. */
int h5_write_atomic(const char *path, int (*fill)(h5file *f, const void *ctx, ts_err *err), const void *ctx, ts_err *err);
int h5_exists(const h5file *f, const char *name);
/* Reads a float dataset (converted from whatever float type it holds);
 * *data is malloc'd; dims[rank] if not NULL. */
int h5_read_f32(const h5file *f, const char *name, float **data, size_t *n, int *rank, size_t dims[H5T_MAX_RANK], ts_err *err);
int h5_read_i32(const h5file *f, const char *name, int **data, size_t *n, ts_err *err);
/* Writes a dataset, creating the groups on its path. */
int h5_write_f32(const h5file *f, const char *name, const float *data, int rank, const size_t *dims, ts_err *err);
int h5_write_i32(const h5file *f, const char *name, const int *data, int rank, const size_t *dims, ts_err *err);
int h5_write_i64(const h5file *f, const char *name, const long long *data, size_t n, ts_err *err);
int h5_read_i64(const h5file *f, const char *name, long long **data, size_t *n, ts_err *err);
/* A string attribute on the file's root group (replaced if present), and reading it (malloc'd). */
int h5_set_attr(const h5file *f, const char *name, const char *value, ts_err *err);
int h5_get_attr(const h5file *f, const char *name, char **value, ts_err *err);
/* Numeric attributes on the root group. */
int h5_set_attr_f64(const h5file *f, const char *name, double value, ts_err *err);
int h5_get_attr_f64(const h5file *f, const char *name, double *value, ts_err *err);
/* A float dataset written in pieces: created with its full shape (chunk:
 * NULL for contiguous), then rows along the first dimension. */
int h5_create_f32(const h5file *f, const char *name, int rank, const size_t *dims, const size_t *chunk, ts_err *err);
int h5_write_rows(const h5file *f, const char *name, size_t first, size_t count, const float *data, ts_err *err);
/* Lists of fixed-length strings (ids, domains); *out malloc'd, freed by h5_free_strings. */
int h5_write_strings(const h5file *f, const char *name, const char *const *s, size_t n, ts_err *err);
int h5_read_strings(const h5file *f, const char *name, char ***out, size_t *n, ts_err *err);
void h5_free_strings(char **s, size_t n);
/* Shape of a dataset without reading it. */
/* The file attribute "config" of a model file, parsed as YAML (models, classifiers, judges). */
int h5_config_doc(const char *path, ytdoc *doc, ts_err *err);
int h5_shape(const h5file *f, const char *name, int *rank, size_t dims[H5T_MAX_RANK], ts_err *err);

#endif
