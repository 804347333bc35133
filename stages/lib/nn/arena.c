#include "nn/arena.h"

#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/sha256.h"
#include "nn/h5.h"

void arena_init(nn_arena *a) { memset(a, 0, sizeof *a); }

void arena_free(nn_arena *a) {
    free(a->p);
    free(a->mem);
    memset(a, 0, sizeof *a);
}

size_t arena_add(nn_arena *a, const char *name, int rank, const size_t *dims) {
    if (a->np == a->cap) {
        size_t cap = a->cap ? 2 * a->cap : 64;
        nn_param *p = realloc(a->p, cap * sizeof *p);
        if (!p) { a->oom = 1; return 0; }
        a->p = p;
        a->cap = cap;
    }
    nn_param *q = &a->p[a->np++];
    memset(q, 0, sizeof *q);
    snprintf(q->name, sizeof q->name, "%s", name);
    q->rank = rank;
    q->n = 1;
    for (int i = 0; i < rank; i++) q->dims[i] = dims[i], q->n *= dims[i];
    /* 16-float alignment keeps every tensor on a cache line and vector boundary */
    q->off = a->total;
    a->total += (q->n + 15) / 16 * 16;
    return q->off;
}

int arena_alloc(nn_arena *a, ts_err *err) {
    if (a->oom) return ts_fail(err, TS_EINTERNAL, "out of memory registering parameters");
    size_t t = a->total ? a->total : 16;
    a->mem = aligned_alloc(64, 5 * t * sizeof(float));
    if (!a->mem) return ts_fail(err, TS_EINTERNAL, "out of memory: %zu parameters", a->total);
    memset(a->mem, 0, 5 * t * sizeof(float));
    a->params = a->mem, a->grads = a->mem + t, a->m = a->mem + 2 * t, a->v = a->mem + 3 * t, a->ema = a->mem + 4 * t;
    return TS_OK;
}

void arena_zero_grad(nn_arena *a) { memset(a->grads, 0, a->total * sizeof(float)); }

void arena_init_uniform(nn_arena *a, size_t off, size_t n, double bound, ts_rng *r) {
    for (size_t i = 0; i < n; i++) a->params[off + i] = (float)rng_range(r, -bound, bound);
}

static void shape_str(char *out, size_t cap, int rank, const size_t *dims) {
    size_t u = (size_t)snprintf(out, cap, "[");
    for (int i = 0; i < rank && u < cap; i++) u += (size_t)snprintf(out + u, cap - u, "%s%zu", i ? ", " : "", dims[i]);
    if (u < cap) snprintf(out + u, cap - u, "]");
}

static int write_block(const nn_arena *a, h5file *f, const char *group, const float *block, ts_err *err) {
    for (size_t i = 0; i < a->np; i++) {
        char name[160];
        snprintf(name, sizeof name, "%s/%s", group, a->p[i].name);
        int rc = h5_write_f32(f, name, block + a->p[i].off, a->p[i].rank, a->p[i].dims, err);
        if (rc) return rc;
    }
    return TS_OK;
}

typedef struct {
    const nn_arena *a;
    int with_ema;
    const nn_train_state *s;
    const char *config;
} save_ctx;

static int fill_weights(h5file *f, const void *vctx, ts_err *err) {
    const save_ctx *c = vctx;
    int rc = write_block(c->a, f, "weights", c->a->params, err);
    if (!rc && c->with_ema) rc = write_block(c->a, f, "ema", c->a->ema, err);
    if (!rc && c->config) rc = h5_set_attr(f, "config", c->config, err);
    return rc;
}

int arena_save(const nn_arena *a, const char *path, int with_ema, const char *config, ts_err *err) {
    save_ctx c = {a, with_ema, NULL, config};
    return h5_write_atomic(path, fill_weights, &c, err);
}

/* The checksum a checkpoint carries: sha256 over the four blocks, step, RNG
 * state, data cursor and loss history, as they are in memory. */
static void state_digest(const nn_arena *a, float *const blocks[4], long long step, const long long rng[4], const long long *extra, size_t nextra,
                         const float *history, size_t nhistory, char out[65]) {
    sha256_ctx c;
    sha256_init(&c);
    for (int g = 0; g < 4; g++) /* each tensor's values: the arena's alignment padding is no content */
        for (size_t i = 0; i < a->np; i++) sha256_update(&c, blocks[g] + a->p[i].off, a->p[i].n * sizeof(float));
    sha256_update(&c, &step, sizeof step);
    sha256_update(&c, rng, 4 * sizeof *rng);
    if (nextra) sha256_update(&c, extra, nextra * sizeof *extra);
    if (nhistory) sha256_update(&c, history, nhistory * sizeof *history);
    uint8_t d[32];
    sha256_final(&c, d);
    sha256_to_hex(d, out);
}

static int fill_state(h5file *f, const void *vctx, ts_err *err) {
    const save_ctx *c = vctx;
    int rc = fill_weights(f, vctx, err);
    if (!rc) rc = write_block(c->a, f, "adam/m", c->a->m, err);
    if (!rc) rc = write_block(c->a, f, "adam/v", c->a->v, err);
    long long st[4], step = c->s->step;
    for (int i = 0; i < 4; i++) memcpy(&st[i], &c->s->rng.s[i], sizeof(long long));
    if (!rc) rc = h5_write_i64(f, "step", &step, 1, err);
    if (!rc) rc = h5_write_i64(f, "rng", st, 4, err);
    if (!rc) rc = h5_write_i64(f, "data_cursor", c->s->extra ? c->s->extra : st, c->s->extra ? c->s->nextra : 0, err);
    size_t nh[1] = {c->s->nhistory};
    float none = 0;
    if (!rc) rc = h5_write_f32(f, "loss_history", c->s->history ? c->s->history : &none, 1, nh, err);
    char sum[65];
    float *const blocks[4] = {c->a->params, c->a->ema, c->a->m, c->a->v};
    state_digest(c->a, blocks, step, st, c->s->extra, c->s->extra ? c->s->nextra : 0, c->s->history, c->s->history ? c->s->nhistory : 0, sum);
    if (!rc) rc = h5_set_attr(f, "state_sha256", sum, err);
    return rc;
}

int arena_save_state(const nn_arena *a, const char *path, const nn_train_state *s, const char *config, ts_err *err) {
    save_ctx c = {a, 1, s, config};
    return h5_write_atomic(path, fill_state, &c, err);
}

/* checks every parameter's name and shape in group before anything is read */
static int check_group(const nn_arena *a, const h5file *f, const char *group, ts_err *err) {
    for (size_t i = 0; i < a->np; i++) {
        char name[160], want[80], got[80];
        snprintf(name, sizeof name, "%s/%s", group, a->p[i].name);
        int rank;
        size_t dims[H5T_MAX_RANK];
        if (!h5_exists(f, name)) return ts_fail(err, TS_EINPUT, "%s: no tensor '%s' (the model has it, shape %s)", f->path, name,
                                                 (shape_str(want, sizeof want, a->p[i].rank, a->p[i].dims), want));
        int rc = h5_shape(f, name, &rank, dims, err);
        if (rc) return rc;
        int same = rank == a->p[i].rank;
        for (int k = 0; same && k < rank; k++) same = dims[k] == a->p[i].dims[k];
        if (!same) {
            shape_str(want, sizeof want, a->p[i].rank, a->p[i].dims);
            shape_str(got, sizeof got, rank, dims);
            return ts_fail(err, TS_EINPUT, "%s: tensor '%s' has shape %s, the model needs %s", f->path, name, got, want);
        }
    }
    return TS_OK;
}

static int read_group(nn_arena *a, const h5file *f, const char *group, float *dst, ts_err *err) {
    for (size_t i = 0; i < a->np; i++) {
        char name[160];
        snprintf(name, sizeof name, "%s/%s", group, a->p[i].name);
        float *d;
        size_t n;
        int rc = h5_read_f32(f, name, &d, &n, NULL, NULL, err);
        if (rc) return rc;
        memcpy(dst + a->p[i].off, d, n * sizeof *d);
        free(d);
    }
    return TS_OK;
}

int arena_load(nn_arena *a, const char *path, const char *group, float *dst_block, ts_err *err) {
    h5file f;
    int rc = h5_open_read(&f, path, err);
    if (rc) return rc;
    rc = check_group(a, &f, group, err);
    if (!rc) rc = read_group(a, &f, group, dst_block ? dst_block : a->params, err);
    h5_close(&f);
    return rc;
}

int arena_load_state(nn_arena *a, const char *path, long long *step, ts_rng *rng, long long **extra, size_t *nextra, ts_err *err) {
    h5file f;
    int rc = h5_open_read(&f, path, err);
    if (rc) return rc;
    const char *groups[] = {"weights", "ema", "adam/m", "adam/v"};
    float *blocks[] = {a->params, a->ema, a->m, a->v}, *tmp[4] = {0};
    for (int g = 0; g < 4 && !rc; g++) rc = check_group(a, &f, groups[g], err);
    long long *st = NULL, *ex = NULL, *sp = NULL;
    float *hist = NULL;
    size_t n = 0, ne = 0, ns = 0, nh = 0;
    char *want = NULL;
    if (!rc) rc = h5_read_i64(&f, "step", &sp, &ns, err);
    if (!rc) rc = h5_read_i64(&f, "rng", &st, &n, err);
    if (!rc && (n != 4 || ns != 1)) rc = ts_fail(err, TS_EINPUT, "%s: step or rng state has the wrong size", path);
    if (!rc) rc = h5_read_i64(&f, "data_cursor", &ex, &ne, err);
    /* read into scratch first: a damaged checkpoint leaves the arena as it was */
    for (int g = 0; g < 4 && !rc; g++) {
        tmp[g] = ts_calloc(a->total + 1, sizeof(float), err);
        rc = tmp[g] ? read_group(a, &f, groups[g], tmp[g], err) : TS_EINTERNAL;
    }
    if (!rc && h5_exists(&f, "loss_history")) rc = h5_read_f32(&f, "loss_history", &hist, &nh, NULL, NULL, err);
    if (!rc && h5_get_attr(&f, "state_sha256", &want, NULL) == TS_OK && want) {
        char got[65];
        state_digest(a, tmp, sp[0], st, ex, ne, hist, nh, got);
        if (strcmp(got, want)) rc = ts_fail(err, TS_EINPUT, "%s: " ARENA_DAMAGED ": its checksum does not match its contents", path);
    }
    h5_close(&f);
    if (!rc) {
        for (int g = 0; g < 4; g++)
            for (size_t i = 0; i < a->np; i++) memcpy(blocks[g] + a->p[i].off, tmp[g] + a->p[i].off, a->p[i].n * sizeof(float));
        *step = sp[0];
        for (int i = 0; i < 4; i++) memcpy(&rng->s[i], &st[i], sizeof(long long));
        if (extra) { *extra = ne ? ex : NULL; *nextra = ne; ex = ne ? NULL : ex; }
    }
    for (int g = 0; g < 4; g++) free(tmp[g]);
    free(st), free(sp), free(ex), free(hist), free(want);
    return rc;
}

int arena_load_history(const char *path, float **h, size_t *n, ts_err *err) {
    h5file f;
    int rc = h5_open_read(&f, path, err);
    if (rc) return rc;
    *h = NULL, *n = 0;
    if (h5_exists(&f, "loss_history")) rc = h5_read_f32(&f, "loss_history", h, n, NULL, NULL, err);
    h5_close(&f);
    return rc;
}
