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

/* Append-only TSV logs that survive a kill: each line is flushed and fsynced
 * before the call returns (finished items of a resumable stage, rejects). */
int tsv_log_append(const char *path, const char *header, const char *line, ts_err *err);
/* Loads a log if it exists (an empty table otherwise). */
int tsv_log_load(const char *path, tsv_table *t, ts_err *err);
/* Row whose first column is key, or NULL. */
char **tsv_find(const tsv_table *t, const char *key);
#endif
