#include "geom/cloudset.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/parallel.h"
#include "geom/meshops.h"
#include "geom/meshset.h"
#include "geom/surface.h"

typedef struct {
    const meshset *ms;
    const size_t *rows;
    cloudset *cs;
    size_t first;
    const cloudset_opts *o;
    ts_err *errs;
    int *rcs;
    ts_progress *prog;
    volatile long done;
} load_ctx;

static void load_range(void *vc, size_t b, size_t e, int thread) {
    load_ctx *c = vc;
    for (size_t i = b; i < e; i++) {
        mesh m;
        mesh_init(&m);
        size_t dst = c->first + i;
        int rc = meshset_load(c->ms, c->rows[i], &m, &c->errs[i]);
        if (!rc && mesh_parts(&m, &c->cs->volume[dst], &c->cs->largest_share[dst], &c->cs->components[dst]))
            rc = ts_fail(&c->errs[i], TS_EINTERNAL, "out of memory for the mesh's components");
        for (int k = 0; !rc && k < c->o->draws; k++)
            rc = surface_cloud(&m, c->cs->id[dst], c->o->seed + (uint64_t)k, (size_t)c->o->points, c->cs->pts + (dst * c->o->draws + k) * c->o->points * 3,
                               &c->errs[i]);
        if (rc) ts_wrap(&c->errs[i], "%s: shape %s", c->ms->dir, c->cs->id[dst]);
        c->rcs[i] = rc;
        mesh_free(&m);
        __atomic_add_fetch(&c->done, 1, __ATOMIC_RELAXED);
        if (thread == 0 && c->prog) progress_update(c->prog, __atomic_load_n(&c->done, __ATOMIC_RELAXED), NULL);
    }
}

static int grow(cloudset *cs, size_t n, int points, int draws, ts_err *err) {
    size_t per = (size_t)points * draws * 3;
    float *p = realloc(cs->pts, (n ? n : 1) * per * sizeof *p);
    if (p) cs->pts = p;
#define GROW(f) do { void *q = realloc(cs->f, (n ? n : 1) * sizeof *cs->f); if (!q) return ts_fail(err, TS_EINTERNAL, "out of memory"); cs->f = q; } while (0)
    if (!p) return ts_fail(err, TS_EINTERNAL, "out of memory for %zu clouds", n);
    GROW(id);
    GROW(domain);
    GROW(split);
    GROW(counterpart);
    GROW(source);
    GROW(volume);
    GROW(largest_share);
    GROW(components);
#undef GROW
    return TS_OK;
}

int cloudset_add(cloudset *cs, const char *dir, const cloudset_opts *o, ts_err *err) {
    if (cs->n && (cs->points != o->points || cs->draws != o->draws)) return ts_fail(err, TS_EINTERNAL, "cloudset: mixed point counts");
    cs->points = o->points, cs->draws = o->draws;
    meshset ms;
    int rc = meshset_open(&ms, dir, err);
    if (rc) return rc;
    size_t total = meshset_count(&ms), *rows = malloc((total + 1) * sizeof *rows), k = 0;
    if (!rows) { meshset_close(&ms); return ts_fail(err, TS_EINTERNAL, "out of memory"); }
    int all = !o->split || !strcmp(o->split, "all");
    for (size_t i = 0; i < total; i++)
        if ((all || !strcmp(meshset_split(&ms, i), o->split)) && (!o->domain || !strcmp(meshset_domain(&ms, i), o->domain))) rows[k++] = i;
    size_t first = cs->n;
    rc = grow(cs, first + k, o->points, o->draws, err);
    int c_src = tsv_col(&ms.t, "source");
    for (size_t i = 0; !rc && i < k; i++) {
        size_t d = first + i;
        snprintf(cs->id[d], sizeof cs->id[d], "%s", meshset_id(&ms, rows[i]));
        snprintf(cs->domain[d], sizeof cs->domain[d], "%s", meshset_domain(&ms, rows[i]));
        snprintf(cs->split[d], sizeof cs->split[d], "%s", meshset_split(&ms, rows[i]));
        snprintf(cs->counterpart[d], sizeof cs->counterpart[d], "%s", ms.c_counterpart >= 0 ? ms.t.rows[rows[i]][ms.c_counterpart] : "-");
        snprintf(cs->source[d], sizeof cs->source[d], "%s", c_src >= 0 ? ms.t.rows[rows[i]][c_src] : "-");
    }
    ts_err *errs = calloc(k + 1, sizeof *errs);
    int *rcs = calloc(k + 1, sizeof *rcs);
    if (!rc && (!errs || !rcs)) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    if (!rc && k) {
        ts_progress prog;
        progress_begin(&prog, o->progress, o->stage ? o->stage : "clouds", "shapes", (long)k);
        load_ctx c = {.ms = &ms, .rows = rows, .cs = cs, .first = first, .o = o, .errs = errs, .rcs = rcs, .prog = &prog};
        ts_parallel_for(k, o->threads > 0 ? o->threads : 1, load_range, &c);
        progress_end(&prog, NULL);
        for (size_t i = 0; i < k && !rc; i++)
            if (rcs[i]) {
                *err = errs[i];
                rc = rcs[i];
            }
    }
    if (!rc) cs->n = first + k;
    free(errs), free(rcs), free(rows);
    meshset_close(&ms);
    return rc;
}

void cloudset_free(cloudset *cs) {
    free(cs->pts), free(cs->id), free(cs->domain), free(cs->split), free(cs->counterpart), free(cs->source), free(cs->volume), free(cs->largest_share), free(cs->components);
    memset(cs, 0, sizeof *cs);
}

long cloudset_find(const cloudset *cs, const char *id) {
    for (size_t i = 0; i < cs->n; i++)
        if (!strcmp(cs->id[i], id)) return (long)i;
    return -1;
}
