#include "fit.h"

#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"
#include "nn/planeset.h"

/* ------------------------------------------------------------ shards
 *
 * A sharded fit (--shard): the head job loads every shape, draws the subset,
 * runs stage A and writes the decoder with the subset's planes, plus
 * shapes.tsv, the order of every shape kept; share I of N fits the shapes
 * at positions k = I mod N of that order that stage A did not fit; the
 * merge writes the planes and records of the head and the shares in the
 * unsharded run's order, through the same code, so its triplanes.h5 and
 * fits.tsv equal the unsharded run's byte for byte. */

#define SHAPES_HEADER "id\tdomain\tsplit"

int write_shape_order(const char *part, const shape *sh, size_t n, ts_err *err) {
    char p[PATH_MAX + 16];
    snprintf(p, sizeof p, "%s/shapes.tsv", part);
    fs_atomic fa;
    int rc = fs_atomic_open(&fa, p, err);
    if (rc) return rc;
    fprintf(fa.f, "%s\n", SHAPES_HEADER);
    for (size_t k = 0; k < n; k++) fprintf(fa.f, "%s\t%s\t%s\n", sh[k].id, sh[k].domain, sh[k].split);
    return fs_atomic_commit(&fa, err);
}

/* the head's shape order and (fits not NULL) its stage-A records */
int read_head(const char *head, tsv_table *order, tsv_table *fits, ts_err *err) {
    char p[PATH_MAX + 16];
    memset(order, 0, sizeof *order);
    if (fits) memset(fits, 0, sizeof *fits);
    snprintf(p, sizeof p, "%s/shapes.tsv", head);
    int rc = tsv_read(order, p, err);
    const char *need[] = {"id", "domain", "split"};
    if (!rc) rc = tsv_require(order, p, need, 3, err);
    snprintf(p, sizeof p, "%s/fits.tsv", head);
    if (!rc && fits) rc = tsv_read(fits, p, err);
    return rc;
}

/* this share's ids: positions I mod N of the head's order, less stage A's */
int share_ids(const stage_ctx *S, const tsv_table *order, const tsv_table *fits, tsv_table *mine, ts_err *err) {
    memset(mine, 0, sizeof *mine);
    size_t cap = 0;
    for (size_t k = 0; k < order->nrows; k++) {
        if (!stage_shard_takes(S, k) || tsv_find(fits, order->rows[k][0])) continue;
        if (mine->nrows == cap) {
            cap = cap ? 2 * cap : 64;
            char ***rows = realloc(mine->rows, cap * sizeof *rows);
            if (!rows) return ts_fail(err, TS_EINTERNAL, "out of memory");
            mine->rows = rows;
        }
        mine->rows[mine->nrows++] = order->rows[k];
    }
    mine->ncols = order->ncols;
    return TS_OK;
}

/* the merge: every record and plane of the head and the shares into the partial output */
static int gather_shares(const stage_ctx *S, const char *part, const fit_cfg *c, ts_err *err) {
    char *const *parts;
    size_t np = stage_shard_parts(S, "triplanes", &parts);
    char donep[PATH_MAX + 32];
    snprintf(donep, sizeof donep, "%s/.done.tsv", part);
    remove(donep);
    int rc = TS_OK;
    for (size_t k = 0; k <= np && !rc; k++) {
        const char *dir = k == 0 ? stage_shard_head(S, "triplanes") : parts[k - 1];
        char p[PATH_MAX + 32];
        snprintf(p, sizeof p, "%s/triplanes.h5", dir);
        planeset ps;
        if ((rc = planeset_read(p, &ps, err))) break;
        if (ps.C != c->C || ps.R != c->R) rc = ts_fail(err, TS_EINPUT, "%s: R=%d C=%d planes, this fit writes R=%d C=%d", p, ps.R, ps.C, c->R, c->C);
        tsv_table fits = {0};
        snprintf(p, sizeof p, "%s/fits.tsv", dir);
        if (!rc) rc = tsv_read(&fits, p, err);
        for (size_t r = 0; r < ps.N && !rc; r++) {
            char **row = tsv_find(&fits, ps.ids[r]);
            if (!row) { rc = ts_fail(err, TS_EINPUT, "%s: no record of shape %s", p, ps.ids[r]); break; }
            char pp[PATH_MAX + 300], line[1024];
            planes_path(pp, sizeof pp, part, ps.ids[r]);
            rc = fs_write_atomic(pp, ps.planes + r * c->plane_len, c->plane_len * sizeof(float), err);
            snprintf(line, sizeof line, "%s\t%s\t%s\t%s\t%s\t%s", row[0], row[1], row[2], row[3], row[4], row[5]);
            if (!rc) rc = tsv_log_append(donep, FITS_HEADER, line, err);
        }
        tsv_free(&fits);
        planeset_free(&ps);
    }
    return rc;
}

/* --shard merge/N: no samples are read; the shapes come from the head's order */
int run_merge(stage_ctx *S, const fit_cfg *c0, const char *out, const char *part, ts_err *err) {
    fit_cfg c = *c0;
    const char *head = stage_shard_head(S, "triplanes");
    tsv_table order;
    int rc = read_head(head, &order, NULL, err); /* the records come with the planes, in gather_shares */
    shape *sh = rc ? NULL : calloc(order.nrows + 1, sizeof *sh);
    if (!rc && !sh) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    for (size_t k = 0; !rc && k < order.nrows; k++) {
        snprintf(sh[k].id, sizeof sh[k].id, "%s", order.rows[k][0]);
        snprintf(sh[k].domain, sizeof sh[k].domain, "%s", order.rows[k][1]);
        snprintf(sh[k].split, sizeof sh[k].split, "%s", order.rows[k][2]);
    }
    char from[PATH_MAX + 16], to[PATH_MAX + 16];
    snprintf(from, sizeof from, "%s/rejects.tsv", head);
    snprintf(to, sizeof to, "%s/rejects.tsv", part);
    tsv_table rj = {0};
    if (!rc) rc = tsv_read(&rj, from, err);
    if (!rc) rc = fs_copy_file(from, to, (size_t)1 << 30, err);
    nn_arena arena;
    arena_init(&arena);
    decoder dec;
    memset(&dec, 0, sizeof dec);
    if (!rc) rc = load_decoder(head, &c, &dec, &arena, err);
    if (!rc) rc = gather_shares(S, part, &c, err);
    if (!rc) rc = publish(S, &c, part, out, sh, order.nrows, &dec, arena.total, rj.nrows, err);
    decoder_free(&dec);
    arena_free(&arena);
    free(sh);
    tsv_free(&rj);
    tsv_free(&order);
    return rc;
}
