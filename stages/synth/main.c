/* trishift-synth — procedural furniture as the embedded default data set.
 *
 * Shape i of domain D is built from the RNG stream (seed, D, i) alone, so a
 * larger count extends a set without changing its first shapes. Resumable:
 * finished shapes are recorded in the partial output, and --resume skips them. */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/rng.h"
#include "core/setloop.h"
#include "core/stage.h"
#include "core/tsv.h"
#include "furniture.h"
#include "geom/meshset.h"


typedef struct {
    furniture_domain dom;       /* native sub-domain */
    furniture_domain cp_dom;    /* counterpart's sub-domain */
    const char *label;          /* domain written to index.tsv */
    const char *cp_label;
    int index;
    char id[64], cp_id[128], split[8];
    furniture f, cp;
} item;

static const char *family_label(furniture_domain d) { return domain_is_chair(d) ? "chair" : "table"; }

/* Builds the item list: one or two sub-domains, count each. */
static item *plan(const char *kind, int count, double test_fraction, uint64_t seed, size_t *n, ts_err *err) {
    furniture_domain doms[2];
    int ndom = 1, union_kind = 0;
    if (!strcmp(kind, "armchair")) doms[0] = DOM_ARMCHAIR;
    else if (!strcmp(kind, "armless_chair")) doms[0] = DOM_ARMLESS;
    else if (!strcmp(kind, "table_tall")) doms[0] = DOM_TABLE_TALL;
    else if (!strcmp(kind, "table_short")) doms[0] = DOM_TABLE_SHORT;
    else if (!strcmp(kind, "chair")) { doms[0] = DOM_ARMCHAIR; doms[1] = DOM_ARMLESS; ndom = 2; union_kind = 1; }
    else { doms[0] = DOM_TABLE_TALL; doms[1] = DOM_TABLE_SHORT; ndom = 2; union_kind = 1; }
    item *items = ts_calloc((size_t)ndom * (size_t)count, sizeof *items, err);
    if (!items) return NULL;
    int ntest = (int)lround(count * test_fraction);
    size_t k = 0;
    for (int di = 0; di < ndom; di++)
        for (int i = 0; i < count; i++, k++) {
            item *it = &items[k];
            it->dom = doms[di];
            it->index = i;
            ts_rng r;
            rng_stream(&r, seed, hash64_str(domain_name(it->dom)) ^ (uint64_t)i * 0x9e3779b97f4a7c15ULL);
            furniture_draw(&it->f, it->dom, &r);
            snprintf(it->id, sizeof it->id, "%s-%04d", domain_name(it->dom), i);
            snprintf(it->split, sizeof it->split, "%s", i >= count - ntest ? "test" : "train");
            if (union_kind) {
                /* chair <-> table: the counterpart changes family */
                it->label = family_label(it->dom);
                it->cp_dom = domain_is_chair(it->dom) ? DOM_TABLE_TALL : DOM_ARMLESS;
                it->cp_label = domain_is_chair(it->dom) ? "table" : "chair";
            } else {
                it->label = domain_name(it->dom);
                it->cp_dom = domain_counterpart(it->dom);
                it->cp_label = domain_name(it->cp_dom);
            }
            snprintf(it->cp_id, sizeof it->cp_id, "%s-from-%s", it->cp_label, it->id);
            furniture_to_domain(&it->f, it->dom, it->cp_dom, &it->cp);
        }
    *n = k;
    return items;
}

/* How a shape was placed in the canonical frame: p' = (p - mid) * scale. */
typedef struct {
    double scale, mid[3];
} placement;

static int build_normalized(const furniture *f, furniture_domain d, int seg, mesh *m, placement *pl, ts_err *err) {
    mesh_init(m);
    furniture_build(f, d, seg, m);
    if (m->oom) { mesh_free(m); return ts_fail(err, TS_EINTERNAL, "out of memory building a mesh"); }
    float lo[3], hi[3];
    mesh_bbox(m, lo, hi);
    for (int k = 0; k < 3; k++) pl->mid[k] = 0.5 * ((double)lo[k] + hi[k]);
    pl->scale = mesh_normalize(m, 1.0);
    return TS_OK;
}

/* Builds, normalises and writes one mesh. */
static int make_mesh(const furniture *f, furniture_domain d, int seg, const char *dir, meshset_row *row, ts_err *err) {
    mesh m;
    placement pl;
    int rc = build_normalized(f, d, seg, &m, &pl, err);
    if (rc) return ts_wrap(err, "%s", row->id);
    rc = meshset_put_mesh(dir, row, &m, err);
    mesh_free(&m);
    return rc;
}

static void fill_row(meshset_row *r, const char *id, const char *domain, const char *split, const char *cp, const char *source) {
    memset(r, 0, sizeof *r);
    snprintf(r->id, sizeof r->id, "%s", id);
    snprintf(r->domain, sizeof r->domain, "%s", domain);
    snprintf(r->split, sizeof r->split, "%s", split);
    snprintf(r->counterpart, sizeof r->counterpart, "%s", cp);
    snprintf(r->source, sizeof r->source, "%s", source);
}

/* params.tsv: the generating parameters, plus where the seat top and the
 * backrest's front face land in the canonical frame (for checks). One row
 * per shape of the set, or per counterpart when `cp` is set (a chair's
 * table counterpart has subdomain "table": its height comes from the seat). */
static int write_params(const char *dir, const item *items, size_t n, int cp, int seg, ts_err *err) {
    char path[PATH_MAX];
    if (fs_join(path, sizeof path, dir, "params.tsv")) return ts_fail(err, TS_EINPUT, "%s: path too long", dir);
    fs_atomic a;
    int rc = fs_atomic_open(&a, path, err);
    if (rc) return rc;
    fprintf(a.f, "id\tdomain\tsubdomain\tsplit\tcounterpart\tscale\tseat_top_y\tback_front_z\ttop_style\twidth\tdepth\t"
                 "thickness\theight\tleg_style\tleg_round\tback_style\tslats\tback_height\tback_tilt_deg\tarm_style\tarm_height\n");
    static const char *legs[] = {"four", "pedestal", "sled"}, *tlegs[] = {"four", "pedestal", "trestle"};
    static const char *backs[] = {"solid", "slats", "frame"}, *arms[] = {"none", "post", "panel", "floating"};
    for (size_t i = 0; i < n && !rc; i++) {
        const item *it = &items[i];
        const furniture *f = cp ? &it->cp : &it->f;
        furniture_domain dom = cp ? it->cp_dom : it->dom;
        int chair = domain_is_chair(dom);
        placement pl;
        mesh m;
        if ((rc = build_normalized(f, dom, seg, &m, &pl, err))) break;
        mesh_free(&m);
        double s = pl.scale, top_y = (f->h - pl.mid[1]) * s;
        char bf[32] = "-", bs[16] = "-", sl[8] = "-", bh[32] = "-", bt[32] = "-", ah[32] = "-";
        if (chair) {
            snprintf(bf, sizeof bf, "%.6f", (-0.5 * f->d + f->back_t - pl.mid[2]) * s);
            snprintf(bs, sizeof bs, "%s", backs[f->back_style]);
            if (f->back_style == BACK_SLATS) snprintf(sl, sizeof sl, "%d", f->slats);
            snprintf(bh, sizeof bh, "%.4f", f->back_h);
            snprintf(bt, sizeof bt, "%.2f", f->back_tilt * 180 / M_PI);
            if (f->arm_style != ARMS_NONE) snprintf(ah, sizeof ah, "%.4f", f->arm_h);
        }
        const char *top = chair ? (f->top_style == SEAT_ROUNDED ? "rounded" : "box") : (f->top_style == TOP_ROUND ? "round" : "rect");
        fprintf(a.f, "%s\t%s\t%s\t%s\t%s\t%.6f\t%.6f\t%s\t%s\t%.4f\t%.4f\t%.4f\t%.4f\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n",
                cp ? it->cp_id : it->id, cp ? it->cp_label : it->label, cp ? it->cp_label : domain_name(dom), it->split, cp ? it->id : it->cp_id, s,
                top_y, bf, top, f->w, f->d, f->t, f->h, (chair ? legs : tlegs)[f->leg_style], f->leg_round ? "round" : "square", bs,
                sl, bh, bt, arms[f->arm_style], ah);
    }
    if (rc) { fs_atomic_abort(&a); return rc; }
    return fs_atomic_commit(&a, err);
}

/* ---- the run: every shape (and its counterpart) through the set loop */

typedef struct {
    const item *items;
    int want_cp, seg;
    const char *part, *cp_part;
    char source[128];
    tsv_table done, cp_done; /* an earlier run's records */
    meshset_row *rows, *cp_rows;
    size_t built;
} synth_ctx;

static const char *synth_id(void *vc, size_t i) { return ((synth_ctx *)vc)->items[i].id; }

static const char *synth_source(void *vc, size_t i) {
    (void)i;
    return ((synth_ctx *)vc)->source;
}

/* a shape counts as done when it and (if wanted) its counterpart are recorded */
static int synth_earlier(void *vc, size_t i) {
    synth_ctx *c = vc;
    const item *it = &c->items[i];
    return meshset_done_get(&c->done, it->id, &c->rows[i]) && (!c->want_cp || meshset_done_get(&c->cp_done, it->cp_id, &c->cp_rows[i]));
}

static int synth_shape(void *vc, size_t i, char *why, size_t cap, ts_err *err) {
    (void)why, (void)cap; /* a procedural shape is never rejected */
    synth_ctx *c = vc;
    const item *it = &c->items[i];
    int rc = TS_OK;
    if (c->want_cp) {
        char cp_source[256];
        snprintf(cp_source, sizeof cp_source, "counterpart-of:%s", it->id);
        fill_row(&c->cp_rows[i], it->cp_id, it->cp_label, it->split, it->id, cp_source);
        if ((rc = make_mesh(&it->cp, it->cp_dom, c->seg, c->cp_part, &c->cp_rows[i], err)) || (rc = meshset_done_append(c->cp_part, &c->cp_rows[i], err)))
            return rc;
    }
    fill_row(&c->rows[i], it->id, it->label, it->split, it->cp_id, c->source);
    if ((rc = make_mesh(&it->f, it->dom, c->seg, c->part, &c->rows[i], err)) || (rc = meshset_done_append(c->part, &c->rows[i], err))) return rc;
    c->built++;
    return TS_OK;
}

static void synth_metrics(stage_ctx *S, const synth_ctx *c, size_t n, size_t ncp) {
    size_t faces = 0;
    for (size_t i = 0; i < n; i++) faces += c->rows[i].faces;
    metrics_int(&S->metrics, "shapes", (long long)n);
    metrics_int(&S->metrics, "counterparts", (long long)ncp);
    metrics_int(&S->metrics, "built_this_run", (long long)c->built);
    metrics_num(&S->metrics, "faces_mean", n ? (double)faces / (double)n : 0);
    static const char *cols[] = {"id", "domain", "split", "faces"};
    metrics_table(&S->metrics, "shapes", cols, 4);
    for (size_t i = 0; i < n; i++) {
        char fc[32];
        snprintf(fc, sizeof fc, "%zu", c->rows[i].faces);
        const char *cells[] = {c->rows[i].id, c->rows[i].domain, c->rows[i].split, fc};
        metrics_row(&S->metrics, cells, 4);
    }
}

static int run(stage_ctx *S, ts_err *err) {
    const char *kind = stage_str(S, "kind");
    int count = (int)stage_int(S, "count");
    uint64_t seed = (uint64_t)stage_int(S, "seed");
    const char *out = stage_out(S, "meshes"), *cp_out = stage_out(S, "counterparts");
    size_t n = 0;
    item *items = plan(kind, count, stage_float(S, "test_fraction"), seed, &n, err);
    if (!items) return TS_EINTERNAL;

    char part[PATH_MAX], cp_part[PATH_MAX];
    int resumed = 0, cp_resumed = 0, rc;
    if ((rc = stage_out_dir_begin(out, S->resume, part, sizeof part, &resumed, err)) ||
        (rc = stage_out_dir_begin(cp_out, S->resume && resumed, cp_part, sizeof cp_part, &cp_resumed, err))) {
        free(items);
        return rc;
    }
    synth_ctx c = {.items = items, .want_cp = stage_bool(S, "counterparts"), .seg = (int)stage_int(S, "segments"), .part = part, .cp_part = cp_part};
    snprintf(c.source, sizeof c.source, "synth:seed=%llu", (unsigned long long)seed);
    size_t ncp = c.want_cp ? n : 0;
    if (resumed && ((rc = meshset_done_load(part, &c.done, err)) || (rc = meshset_done_load(cp_part, &c.cp_done, err)))) {
        rc = ts_wrap(err, "resuming");
        goto out;
    }
    if (resumed) fprintf(stderr, "trishift-synth: resuming: %zu of %zu shapes already done\n", c.done.nrows, n);
    c.rows = ts_calloc(n, sizeof *c.rows, err), c.cp_rows = ts_calloc(n, sizeof *c.cp_rows, err);
    if (!c.rows || !c.cp_rows) { rc = TS_EINTERNAL; goto out; }
    set_loop L = {.S = S, .name = "synth", .unit = "shape", .n = n, .ctx = &c, .id = synth_id, .source = synth_source,
                  .earlier = synth_earlier, .process = synth_shape};
    if ((rc = set_loop_run(&L, err))) goto out;
    if ((rc = write_params(part, items, n, 0, c.seg, err)) || (c.want_cp && (rc = write_params(cp_part, items, n, 1, c.seg, err))) ||
        (rc = meshset_write_index(part, c.rows, n, err)) || (rc = meshset_write_index(cp_part, c.cp_rows, ncp, err)))
        goto out;
    meshset_done_remove(part);
    meshset_done_remove(cp_part);
    if ((rc = stage_out_dir_commit(out, part, err)) || (rc = stage_out_dir_commit(cp_out, cp_part, err))) goto out;
    synth_metrics(S, &c, n, ncp);
    printf("synth: %zu %s shapes (%zu counterparts) in %s\n", n, kind, ncp, out);
out:
    tsv_free(&c.done);
    tsv_free(&c.cp_done);
    free(c.rows);
    free(c.cp_rows);
    free(items);
    return rc;
}

STAGE_MAIN("trishift-synth", run)
