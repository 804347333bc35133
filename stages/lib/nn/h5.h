/* h5.h — float32 and int32 tensors in HDF5 files by path ("conv/w"), with
 * their shapes: the fixture and checkpoint format of the NN core. Every
 * failure is a message naming the file and the dataset. */
#ifndef TS_NN_H5_H
#define TS_NN_H5_H

#include <stddef.h>

#include "core/err.h"

#define H5T_MAX_RANK 8

typedef struct {
    long long h;        /* hid_t of the open file */
    char path[4096];
} h5file;

int h5_open_read(h5file *f, const char *path, ts_err *err);
int h5_create(h5file *f, const char *path, ts_err *err); /* truncates */
void h5_close(h5file *f);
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
/* Shape of a dataset without reading it. */
int h5_shape(const h5file *f, const char *name, int *rank, size_t dims[H5T_MAX_RANK], ts_err *err);

#endif
