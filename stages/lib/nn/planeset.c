#include "nn/planeset.h"

#include <stdlib.h>
#include <string.h>

#include "nn/h5.h"

void planeset_free(planeset *p) {
    free(p->planes);
    h5_free_strings(p->ids, p->nids), h5_free_strings(p->domains, p->nids), h5_free_strings(p->splits, p->nids);
    free(p->loss), free(p->order);
}

int planeset_read(const char *path, planeset *p, ts_err *err) {
    memset(p, 0, sizeof *p);
    h5file f;
    int rc = h5_open_read(&f, path, err);
    if (rc) return rc;
    size_t n, dims[H5T_MAX_RANK], nd = 0, ns = 0;
    int rank = 0;
    rc = h5_read_f32(&f, "planes", &p->planes, &n, &rank, dims, err);
    if (!rc && (rank != 5 || dims[1] != 3 || dims[3] != dims[4]))
        rc = ts_fail(err, TS_EINPUT, "%s: /planes has rank %d, expected [N, 3, C, R, R]", path, rank);
    if (!rc) p->N = dims[0], p->C = (int)dims[2], p->R = (int)dims[3];
    if (!rc) rc = h5_read_strings(&f, "ids", &p->ids, &p->nids, err);
    if (!rc) rc = h5_read_strings(&f, "domains", &p->domains, &nd, err);
    if (!rc) rc = h5_read_strings(&f, "splits", &p->splits, &ns, err);
    if (!rc && (p->nids != p->N || nd != p->N || ns != p->N))
        rc = ts_fail(err, TS_EINPUT, "%s: %zu planes but %zu ids, %zu domains, %zu splits", path, p->N, p->nids, nd, ns);
    if (!rc) rc = h5_get_attr_f64(&f, "fourier_features", &p->M, err);
    if (!rc) rc = h5_get_attr_f64(&f, "hidden", &p->H, err);
    if (!rc) rc = h5_get_attr_f64(&f, "bound", &p->bound, err);
    if (!rc) rc = h5_get_attr(&f, "loss", &p->loss, err);
    if (!rc) rc = h5_get_attr(&f, "plane_order", &p->order, err);
    h5_close(&f);
    return rc;
}

