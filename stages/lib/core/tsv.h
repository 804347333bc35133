/* tsv.h — tab-separated tables with a header line (index.tsv, params.tsv,
 * rejects.tsv). Cells may not hold tabs or newlines; writers replace them. */
#ifndef TS_TSV_H
#define TS_TSV_H

#include <stddef.h>

#include "core/err.h"

typedef struct {
    char *text;     /* file contents, cells point into it */
    char **header;
    size_t ncols;
    char ***rows;   /* rows[i][j] */
    size_t nrows;
} tsv_table;

int tsv_read(tsv_table *t, const char *path, ts_err *err);
void tsv_free(tsv_table *t);
int tsv_col(const tsv_table *t, const char *name); /* -1 if absent */
/* Fails naming the first missing column. */
int tsv_require(const tsv_table *t, const char *path, const char *const *cols, size_t n, ts_err *err);
/* Copies s into out with tabs and newlines replaced by spaces. */
void tsv_clean(char *out, size_t cap, const char *s);

#endif
