/* metrics.h — a stage's metrics.yaml: flat `name: value` lines, then
 * per-item tables under `tables:` (columns + rows). Written atomically. */
#ifndef TS_METRICS_H
#define TS_METRICS_H

#include <stddef.h>

#include "core/err.h"

typedef struct {
    char *flat;          /* accumulated "name: value\n" lines */
    size_t nflat, capflat;
    char *tables;        /* accumulated table text */
    size_t ntab, captab;
    int failed;          /* an allocation failed: write reports it */
} ts_metrics;

void metrics_init(ts_metrics *m);
void metrics_free(ts_metrics *m);
void metrics_num(ts_metrics *m, const char *name, double v);
void metrics_int(ts_metrics *m, const char *name, long long v);
void metrics_str(ts_metrics *m, const char *name, const char *v);
/* A table: begin with its column names, add rows of already formatted cells. */
void metrics_table(ts_metrics *m, const char *name, const char *const *cols, size_t ncols);
void metrics_row(ts_metrics *m, const char *const *cells, size_t ncells);
int metrics_write(const ts_metrics *m, const char *path, ts_err *err);
/* Appends s to out quoted as a YAML double-quoted scalar. */
void yaml_quote(char *out, size_t cap, const char *s);

#endif
