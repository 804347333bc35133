#include "nn/h5.h"

#include <hdf5.h>
#include <stdlib.h>
#include <string.h>

/* HDF5 prints its own error stack by default; ours carry the message. */
static void quiet(void) { H5Eset_auto2(H5E_DEFAULT, NULL, NULL); }

int h5_open_read(h5file *f, const char *path, ts_err *err) {
    quiet();
    snprintf(f->path, sizeof f->path, "%s", path);
    hid_t h = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
    if (h < 0) return ts_fail(err, TS_EINPUT, "%s: not a readable HDF5 file", path);
    f->h = h;
    return TS_OK;
}

int h5_create(h5file *f, const char *path, ts_err *err) {
    quiet();
    snprintf(f->path, sizeof f->path, "%s", path);
    hid_t h = H5Fcreate(path, H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    if (h < 0) return ts_fail(err, TS_EINTERNAL, "%s: cannot create HDF5 file", path);
    f->h = h;
    return TS_OK;
}

void h5_close(h5file *f) {
    if (f->h > 0) H5Fclose((hid_t)f->h);
    f->h = 0;
}

int h5_exists(const h5file *f, const char *name) {
    /* each prefix must exist before the next is asked for */
    char buf[1024];
    snprintf(buf, sizeof buf, "%s", name);
    for (char *p = buf; (p = strchr(p + 1, '/'));) {
        *p = 0;
        if (H5Lexists((hid_t)f->h, buf, H5P_DEFAULT) <= 0) return 0;
        *p = '/';
    }
    return H5Lexists((hid_t)f->h, buf, H5P_DEFAULT) > 0;
}

static int read_any(const h5file *f, const char *name, hid_t memtype, size_t elem, void **data, size_t *n, int *rank, size_t *dims,
                    ts_err *err) {
    if (!h5_exists(f, name)) return ts_fail(err, TS_EINPUT, "%s: no dataset '%s'", f->path, name);
    hid_t d = H5Dopen2((hid_t)f->h, name, H5P_DEFAULT);
    if (d < 0) return ts_fail(err, TS_EINPUT, "%s: '%s' is not a dataset", f->path, name);
    hid_t s = H5Dget_space(d);
    int r = H5Sget_simple_extent_ndims(s);
    hsize_t hd[H5T_MAX_RANK];
    if (r < 0 || r > H5T_MAX_RANK) { H5Sclose(s); H5Dclose(d); return ts_fail(err, TS_EINPUT, "%s: '%s' has rank %d", f->path, name, r); }
    H5Sget_simple_extent_dims(s, hd, NULL);
    size_t count = 1;
    for (int i = 0; i < r; i++) {
        count *= (size_t)hd[i];
        if (dims) dims[i] = (size_t)hd[i];
    }
    void *buf = malloc((count ? count : 1) * elem);
    int rc = TS_OK;
    if (!buf) rc = ts_fail(err, TS_EINTERNAL, "out of memory reading %s:%s", f->path, name);
    else if (H5Dread(d, memtype, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf) < 0) {
        free(buf);
        rc = ts_fail(err, TS_EINPUT, "%s: cannot read '%s' as numbers", f->path, name);
    }
    H5Sclose(s);
    H5Dclose(d);
    if (rc) return rc;
    *data = buf;
    if (n) *n = count;
    if (rank) *rank = r;
    return TS_OK;
}

int h5_read_f32(const h5file *f, const char *name, float **data, size_t *n, int *rank, size_t dims[H5T_MAX_RANK], ts_err *err) {
    return read_any(f, name, H5T_NATIVE_FLOAT, sizeof(float), (void **)data, n, rank, dims, err);
}

int h5_read_i32(const h5file *f, const char *name, int **data, size_t *n, ts_err *err) {
    return read_any(f, name, H5T_NATIVE_INT, sizeof(int), (void **)data, n, NULL, NULL, err);
}

static int write_any(const h5file *f, const char *name, hid_t filetype, hid_t memtype, const void *data, int rank, const size_t *dims,
                     ts_err *err) {
    hid_t lcpl = H5Pcreate(H5P_LINK_CREATE);
    H5Pset_create_intermediate_group(lcpl, 1);
    hsize_t hd[H5T_MAX_RANK];
    for (int i = 0; i < rank; i++) hd[i] = dims[i];
    hid_t s = H5Screate_simple(rank, hd, NULL);
    hid_t d = H5Dcreate2((hid_t)f->h, name, filetype, s, lcpl, H5P_DEFAULT, H5P_DEFAULT);
    int rc = TS_OK;
    if (d < 0 || H5Dwrite(d, memtype, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0)
        rc = ts_fail(err, TS_EINTERNAL, "%s: cannot write dataset '%s'", f->path, name);
    if (d >= 0) H5Dclose(d);
    H5Sclose(s);
    H5Pclose(lcpl);
    return rc;
}

int h5_write_f32(const h5file *f, const char *name, const float *data, int rank, const size_t *dims, ts_err *err) {
    return write_any(f, name, H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, data, rank, dims, err);
}

int h5_write_i32(const h5file *f, const char *name, const int *data, int rank, const size_t *dims, ts_err *err) {
    return write_any(f, name, H5T_STD_I32LE, H5T_NATIVE_INT, data, rank, dims, err);
}

int h5_write_i64(const h5file *f, const char *name, const long long *data, size_t n, ts_err *err) {
    size_t dims[1] = {n};
    return write_any(f, name, H5T_STD_I64LE, H5T_NATIVE_LLONG, data, 1, dims, err);
}

int h5_read_i64(const h5file *f, const char *name, long long **data, size_t *n, ts_err *err) {
    return read_any(f, name, H5T_NATIVE_LLONG, sizeof(long long), (void **)data, n, NULL, NULL, err);
}

int h5_shape(const h5file *f, const char *name, int *rank, size_t dims[H5T_MAX_RANK], ts_err *err) {
    if (!h5_exists(f, name)) return ts_fail(err, TS_EINPUT, "%s: no dataset '%s'", f->path, name);
    hid_t d = H5Dopen2((hid_t)f->h, name, H5P_DEFAULT);
    if (d < 0) return ts_fail(err, TS_EINPUT, "%s: '%s' is not a dataset", f->path, name);
    hid_t s = H5Dget_space(d);
    int r = H5Sget_simple_extent_ndims(s);
    hsize_t hd[H5T_MAX_RANK];
    int rc = TS_OK;
    if (r < 0 || r > H5T_MAX_RANK) rc = ts_fail(err, TS_EINPUT, "%s: '%s' has rank %d", f->path, name, r);
    else {
        H5Sget_simple_extent_dims(s, hd, NULL);
        for (int i = 0; i < r; i++) dims[i] = (size_t)hd[i];
        *rank = r;
    }
    H5Sclose(s);
    H5Dclose(d);
    return rc;
}

int h5_set_attr(const h5file *f, const char *name, const char *value, ts_err *err) {
    if (H5Aexists((hid_t)f->h, name) > 0) H5Adelete((hid_t)f->h, name);
    hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, strlen(value) + 1);
    hid_t s = H5Screate(H5S_SCALAR);
    hid_t a = H5Acreate2((hid_t)f->h, name, t, s, H5P_DEFAULT, H5P_DEFAULT);
    int rc = TS_OK;
    if (a < 0 || H5Awrite(a, t, value) < 0) rc = ts_fail(err, TS_EINTERNAL, "%s: cannot write attribute '%s'", f->path, name);
    if (a >= 0) H5Aclose(a);
    H5Sclose(s);
    H5Tclose(t);
    return rc;
}

int h5_get_attr(const h5file *f, const char *name, char **value, ts_err *err) {
    if (H5Aexists((hid_t)f->h, name) <= 0) return ts_fail(err, TS_EINPUT, "%s: no attribute '%s'", f->path, name);
    hid_t a = H5Aopen((hid_t)f->h, name, H5P_DEFAULT);
    hid_t t = H5Aget_type(a);
    int rc = TS_OK;
    if (H5Tget_class(t) != H5T_STRING || H5Tis_variable_str(t) > 0) rc = ts_fail(err, TS_EINPUT, "%s: attribute '%s' is not a fixed-length string", f->path, name);
    else {
        size_t n = H5Tget_size(t);
        char *v = calloc(n + 1, 1);
        if (!v || H5Aread(a, t, v) < 0) { free(v); rc = ts_fail(err, TS_EINPUT, "%s: cannot read attribute '%s'", f->path, name); }
        else *value = v;
    }
    H5Tclose(t);
    H5Aclose(a);
    return rc;
}
