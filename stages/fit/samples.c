/* Reading the samples: each input set's shapes, their points and occupancy. */
#include "fit.h"

#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"
#include "io/vdb.h"

/* ------------------------------------------------------------ samples in */

/* Loads the shapes of one sample set; with `only`, just the ids it lists
 * (a share of a sharded fit), the others skipped. */
int load_set(const char *dir, const tsv_table *only, shape **shapes, size_t *n, size_t *cap, rejects *rej, ts_err *err) {
    char path[PATH_MAX + 16];
    snprintf(path, sizeof path, "%s/index.tsv", dir);
    tsv_table t;
    int rc = tsv_read(&t, path, err);
    if (rc) return rc;
    const char *need[] = {"id", "domain", "split", "file", "points", "uniform"};
    if ((rc = tsv_require(&t, path, need, 6, err))) { tsv_free(&t); return rc; }
    int ci = tsv_col(&t, "id"), cd = tsv_col(&t, "domain"), cs = tsv_col(&t, "split"), cf = tsv_col(&t, "file"), cu = tsv_col(&t, "uniform");
    for (size_t r = 0; r < t.nrows && !rc; r++) {
        for (size_t k = 0; k < *n; k++)
            if (!strcmp((*shapes)[k].id, t.rows[r][ci])) {
                rc = ts_fail(err, TS_EINPUT, "%s: shape id '%s' appears in two sample sets", path, t.rows[r][ci]);
                break;
            }
        if (rc) break;
        if (rejects_earlier(rej, t.rows[r][ci])) continue;
        if (only && !tsv_find(only, t.rows[r][ci])) continue;
        if (*n == *cap) {
            *cap = *cap ? 2 * *cap : 64;
            shape *s = realloc(*shapes, *cap * sizeof *s);
            if (!s) { rc = ts_fail(err, TS_EINTERNAL, "out of memory"); break; }
            *shapes = s;
        }
        shape *s = &(*shapes)[*n];
        memset(s, 0, sizeof *s);
        snprintf(s->id, sizeof s->id, "%s", t.rows[r][ci]);
        snprintf(s->domain, sizeof s->domain, "%s", t.rows[r][cd]);
        snprintf(s->split, sizeof s->split, "%s", t.rows[r][cs]);
        snprintf(s->file, sizeof s->file, "%s/%s", dir, t.rows[r][cf]);
        char msg[512];
        if (vdb_read_samples(s->file, &s->pts, &s->occ, &s->n, msg, sizeof msg)) {
            rc = rejects_add(rej, s->id, s->file, msg, err);
            continue;
        }
        long long nu = atoll(t.rows[r][cu]);
        s->nu = nu < 0 || (size_t)nu > s->n ? s->n : (size_t)nu;
        if (s->n < 16) {
            free(s->pts), free(s->occ);
            rc = rejects_add(rej, s->id, s->file, "fewer than 16 points", err);
            continue;
        }
        (*n)++;
    }
    tsv_free(&t);
    return rc;
}
