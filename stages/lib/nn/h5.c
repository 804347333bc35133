#include "nn/h5.h"

#include <hdf5.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/fsutil.h"

/* HDF5 prints its own error stack by default; ours carry the message. */
static void quiet(void) { H5Eset_auto2(H5E_DEFAULT, NULL, NULL); }

int h5_open_read(h5file *f, const char *path, ts_err *err) {
    quiet();
    snprintf(f->path, sizeof f->path, "%s", path);
    hid_t h = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
    if (h < 0) return ts_fail(err, TS_EINPUT, "%s: not a readable HDF5 file (empty, truncated or damaged?)", path);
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

int h5_write_atomic(const char *path, int (*fill)(h5file *f, const void *ctx, ts_err *err), const void *ctx, ts_err *err) {
    char tmp[PATH_MAX + 32];
    snprintf(tmp, sizeof tmp, "%s.tmp.%ld", path, (long)getpid());
    h5file f;
    int rc = h5_create(&f, tmp, err);
    if (rc) return rc;
    rc = fill(&f, ctx, err);
    h5_close(&f);
    if (!rc && fs_fsync_path(tmp)) rc = ts_fail(err, TS_EINTERNAL, "%s: fsync failed", tmp);
    if (!rc) rc = fs_rename_durable(tmp, path, err);
    if (rc) unlink(tmp);
    return rc;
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
    int r;
    size_t shape[H5T_MAX_RANK];
    int rc = h5_shape(f, name, &r, shape, err);
    if (rc) return rc;
    size_t count = 1;
    for (int i = 0; i < r; i++) {
        count *= shape[i];
        if (dims) dims[i] = shape[i];
    }
    hid_t d = H5Dopen2((hid_t)f->h, name, H5P_DEFAULT);
    void *buf = malloc((count ? count : 1) * elem);
    if (!buf) rc = ts_fail(err, TS_EINTERNAL, "out of memory reading %s:%s", f->path, name);
    else if (H5Dread(d, memtype, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf) < 0) {
        free(buf);
        rc = ts_fail(err, TS_EINPUT, "%s: cannot read '%s' as numbers", f->path, name);
    }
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

/* Creates the groups on name's path that are missing, without timestamps
 * (HDF5 records creation times by default, which would make equal content
 * give different bytes). */
static int make_parents(const h5file *f, const char *name, ts_err *err) {
    char buf[1024];
    snprintf(buf, sizeof buf, "%s", name);
    for (char *p = buf; (p = strchr(p + 1, '/'));) {
        *p = 0;
        if (H5Lexists((hid_t)f->h, buf, H5P_DEFAULT) <= 0) {
            hid_t gcpl = H5Pcreate(H5P_GROUP_CREATE);
            H5Pset_obj_track_times(gcpl, 0);
            hid_t g = H5Gcreate2((hid_t)f->h, buf, H5P_DEFAULT, gcpl, H5P_DEFAULT);
            H5Pclose(gcpl);
            if (g < 0) return ts_fail(err, TS_EINTERNAL, "%s: cannot create group '%s'", f->path, buf);
            H5Gclose(g);
        }
        *p = '/';
    }
    return TS_OK;
}

/* A new dataset (chunk: NULL for contiguous); returns its id or < 0. */
static hid_t create_dataset(const h5file *f, const char *name, hid_t filetype, int rank, const size_t *dims, const size_t *chunk, ts_err *err) {
    if (make_parents(f, name, err)) return -1;
    hsize_t hd[H5T_MAX_RANK] = {0}, hc[H5T_MAX_RANK] = {0};
    for (int i = 0; i < rank; i++) hd[i] = dims[i], hc[i] = chunk ? chunk[i] : 0;
    hid_t s = H5Screate_simple(rank, hd, NULL);
    hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
    H5Pset_obj_track_times(dcpl, 0);
    if (chunk) H5Pset_chunk(dcpl, rank, hc);
    hid_t d = H5Dcreate2((hid_t)f->h, name, filetype, s, H5P_DEFAULT, dcpl, H5P_DEFAULT);
    H5Pclose(dcpl);
    H5Sclose(s);
    if (d < 0) ts_fail(err, TS_EINTERNAL, "%s: cannot create dataset '%s'", f->path, name);
    return d;
}

static int write_any(const h5file *f, const char *name, hid_t filetype, hid_t memtype, const void *data, int rank, const size_t *dims,
                     ts_err *err) {
    hid_t d = create_dataset(f, name, filetype, rank, dims, NULL, err);
    if (d < 0) return TS_EINTERNAL;
    int rc = TS_OK;
    if (H5Dwrite(d, memtype, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0) rc = ts_fail(err, TS_EINTERNAL, "%s: cannot write dataset '%s'", f->path, name);
    H5Dclose(d);
    return rc;
}

int h5_create_f32(const h5file *f, const char *name, int rank, const size_t *dims, const size_t *chunk, ts_err *err) {
    hid_t d = create_dataset(f, name, H5T_IEEE_F32LE, rank, dims, chunk, err);
    if (d < 0) return TS_EINTERNAL;
    H5Dclose(d);
    return TS_OK;
}

/* rows [first, first + count) along the first dimension */
static int slab(const h5file *f, const char *name, size_t first, size_t count, float *data, int write, ts_err *err) {
    hid_t d = H5Dopen2((hid_t)f->h, name, H5P_DEFAULT);
    if (d < 0) return ts_fail(err, TS_EINPUT, "%s: no dataset '%s'", f->path, name);
    hid_t fs = H5Dget_space(d);
    int r = H5Sget_simple_extent_ndims(fs);
    hsize_t dims[H5T_MAX_RANK], start[H5T_MAX_RANK] = {0}, cnt[H5T_MAX_RANK];
    H5Sget_simple_extent_dims(fs, dims, NULL);
    int rc = TS_OK;
    if (r < 1 || first + count > dims[0]) rc = ts_fail(err, TS_EINPUT, "%s: '%s' has %llu rows, asked for %zu..%zu", f->path, name,
                                                       (unsigned long long)(r < 1 ? 0 : dims[0]), first, first + count);
    else {
        for (int i = 0; i < r; i++) cnt[i] = dims[i];
        start[0] = first, cnt[0] = count;
        H5Sselect_hyperslab(fs, H5S_SELECT_SET, start, NULL, cnt, NULL);
        hid_t ms = H5Screate_simple(r, cnt, NULL);
        herr_t e = write ? H5Dwrite(d, H5T_NATIVE_FLOAT, ms, fs, H5P_DEFAULT, data) : H5Dread(d, H5T_NATIVE_FLOAT, ms, fs, H5P_DEFAULT, data);
        if (e < 0) rc = ts_fail(err, write ? TS_EINTERNAL : TS_EINPUT, "%s: cannot %s rows of '%s'", f->path, write ? "write" : "read", name);
        H5Sclose(ms);
    }
    H5Sclose(fs);
    H5Dclose(d);
    return rc;
}

int h5_write_rows(const h5file *f, const char *name, size_t first, size_t count, const float *data, ts_err *err) {
    return slab(f, name, first, count, (float *)data, 1, err);
}

int h5_write_strings(const h5file *f, const char *name, const char *const *s, size_t n, ts_err *err) {
    size_t w = 1;
    for (size_t i = 0; i < n; i++) w = strlen(s[i]) + 1 > w ? strlen(s[i]) + 1 : w;
    char *buf = calloc(n ? n : 1, w);
    if (!buf) return ts_fail(err, TS_EINTERNAL, "out of memory");
    for (size_t i = 0; i < n; i++) memcpy(buf + i * w, s[i], strlen(s[i]));
    hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, w);
    size_t dims[1] = {n};
    hid_t d = create_dataset(f, name, t, 1, dims, NULL, err);
    int rc = d < 0 ? TS_EINTERNAL : TS_OK;
    if (d >= 0 && n && H5Dwrite(d, t, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf) < 0) rc = ts_fail(err, TS_EINTERNAL, "%s: cannot write '%s'", f->path, name);
    if (d >= 0) H5Dclose(d);
    H5Tclose(t);
    free(buf);
    return rc;
}

int h5_read_strings(const h5file *f, const char *name, char ***out, size_t *n, ts_err *err) {
    if (!h5_exists(f, name)) return ts_fail(err, TS_EINPUT, "%s: no dataset '%s'", f->path, name);
    hid_t d = H5Dopen2((hid_t)f->h, name, H5P_DEFAULT);
    hid_t t = H5Dget_type(d), s = H5Dget_space(d);
    int rc = TS_OK;
    if (H5Tget_class(t) != H5T_STRING || H5Tis_variable_str(t) > 0 || H5Sget_simple_extent_ndims(s) != 1)
        rc = ts_fail(err, TS_EINPUT, "%s: '%s' is not a list of fixed-length strings", f->path, name);
    else {
        hsize_t cnt;
        H5Sget_simple_extent_dims(s, &cnt, NULL);
        size_t w = H5Tget_size(t);
        char *buf = calloc(cnt ? cnt : 1, w), **v = calloc(cnt + 1, sizeof *v);
        hid_t mt = H5Tcopy(H5T_C_S1);
        H5Tset_size(mt, w);
        if (!buf || !v || (cnt && H5Dread(d, mt, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf) < 0)) rc = ts_fail(err, TS_EINPUT, "%s: cannot read '%s'", f->path, name);
        for (hsize_t i = 0; !rc && i < cnt; i++) {
            v[i] = calloc(w + 1, 1);
            if (v[i]) memcpy(v[i], buf + i * w, w);
        }
        H5Tclose(mt);
        free(buf);
        if (rc) free(v);
        else *out = v, *n = (size_t)cnt;
    }
    H5Tclose(t);
    H5Sclose(s);
    H5Dclose(d);
    return rc;
}

void h5_free_strings(char **s, size_t n) {
    for (size_t i = 0; s && i < n; i++) free(s[i]);
    free(s);
}

int h5_set_attr_f64(const h5file *f, const char *name, double value, ts_err *err) {
    if (H5Aexists((hid_t)f->h, name) > 0) H5Adelete((hid_t)f->h, name);
    hid_t s = H5Screate(H5S_SCALAR);
    hid_t a = H5Acreate2((hid_t)f->h, name, H5T_IEEE_F64LE, s, H5P_DEFAULT, H5P_DEFAULT);
    int rc = a < 0 || H5Awrite(a, H5T_NATIVE_DOUBLE, &value) < 0 ? ts_fail(err, TS_EINTERNAL, "%s: cannot write attribute '%s'", f->path, name) : TS_OK;
    if (a >= 0) H5Aclose(a);
    H5Sclose(s);
    return rc;
}

int h5_get_attr_f64(const h5file *f, const char *name, double *value, ts_err *err) {
    if (H5Aexists((hid_t)f->h, name) <= 0) return ts_fail(err, TS_EINPUT, "%s: no attribute '%s'", f->path, name);
    hid_t a = H5Aopen((hid_t)f->h, name, H5P_DEFAULT);
    int rc = H5Aread(a, H5T_NATIVE_DOUBLE, value) < 0 ? ts_fail(err, TS_EINPUT, "%s: attribute '%s' is not a number", f->path, name) : TS_OK;
    H5Aclose(a);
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

int h5_config_doc(const char *path, ytdoc *doc, ts_err *err) {
    memset(doc, 0, sizeof *doc);
    h5file f;
    char *cfg = NULL;
    int rc = h5_open_read(&f, path, err);
    if (rc) return rc;
    rc = h5_get_attr(&f, "config", &cfg, err);
    h5_close(&f);
    if (rc) return rc;
    rc = yt_load_string(doc, path, cfg, strlen(cfg), err);
    free(cfg);
    return rc;
}
