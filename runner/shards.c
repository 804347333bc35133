/* Sharded steps (`shards: N`): a step becomes its head (for `shards: head`
 * stages), N shares and the merge, which keeps the step's name and its
 * unsharded key; the wiring gives the shares and the merge their inputs. */
#include "shards.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"

static int step_shards(const step_def *st, int *n, ts_err *err) {
    const ytnode *v = yt_get(st->def, "shards");
    *n = 1;
    if (!v) return TS_OK;
    char *end;
    long k = v->kind == YT_SCALAR ? strtol(v->str, &end, 10) : 0;
    if (v->kind != YT_SCALAR || *end || k < 1 || k > 1024)
        return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: shards: expected an integer from 1 to 1024, got '%s'", YT_POS(v), st->name,
                       v->kind == YT_SCALAR ? v->str : yt_kind_name(v->kind));
    if (k > 1 && !st->schema->shards)
        return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: shards: stage %s cannot be sharded (stages whose schema says shards: watertight, sample, fit, extract)",
                       YT_POS(v), st->name, st->stage);
    *n = (int)k;
    return TS_OK;
}

static char **dup_strings(char **v, size_t n) {
    if (!v) return NULL;
    char **d = calloc(n + 1, sizeof *d);
    for (size_t i = 0; d && i < n; i++) d[i] = v[i] ? ts_strdup(v[i]) : NULL;
    return d;
}

/* A share or head of step m: the same stage, params, resources and
 * definition (so the same inputs), under the name NAME#i or NAME#head. */
static void add_shard_step(pipeline *p, size_t m, int role, int i, int n) {
    step_def *src = &p->steps[m], *st = &p->steps[p->nsteps++];
    *st = *src;
    char name[1100];
    if (role == STEP_SHARD_HEAD) snprintf(name, sizeof name, "%s#head", src->name);
    else snprintf(name, sizeof name, "%s#%d", src->name, i);
    st->name = ts_strdup(name);
    st->stage = ts_strdup(src->stage);
    st->params = dup_strings(src->params, src->schema->nparams);
    st->mkeys = dup_strings(src->mkeys, src->nmv);
    st->mvals = dup_strings(src->mvals, src->nmv);
    st->base = NULL;
    st->mem = src->mem ? ts_strdup(src->mem) : NULL;
    st->time = src->time ? ts_strdup(src->time) : NULL;
    st->inputs = NULL;
    st->nin = 0;
    st->shard_role = role, st->shard_i = i, st->shard_n = n;
    st->merge = (int)m;
}

int pipeline_expand_shards(pipeline *p, ts_err *err) {
    size_t whole = p->nsteps;
    for (size_t m = 0; m < whole; m++) {
        int n, rc = step_shards(&p->steps[m], &n, err);
        if (rc) return rc;
        if (n < 2) continue;
        p->steps[m].shard_role = STEP_SHARD_MERGE;
        p->steps[m].shard_n = n;
        if (p->steps[m].schema->shards == SCHEMA_SHARDS_HEAD) add_shard_step(p, m, STEP_SHARD_HEAD, -1, n);
        for (int i = 0; i < n; i++) add_shard_step(p, m, STEP_SHARD_PART, i, n);
    }
    return TS_OK;
}

static int add_shard_ref(step_def *st, size_t up, const step_def *ups, const char *output, int kind, int index, ts_err *err) {
    input_ref *g = realloc(st->inputs, (st->nin + 1) * sizeof *g);
    if (!g) return ts_fail(err, TS_EINTERNAL, "out of memory");
    st->inputs = g;
    input_ref *r = &st->inputs[st->nin++];
    memset(r, 0, sizeof *r);
    char ref[1200], slot[300];
    snprintf(ref, sizeof ref, "%s.%s", ups->name, output);
    if (kind == INPUT_SHARD_HEAD) snprintf(slot, sizeof slot, "shard-head:%s", output);
    else snprintf(slot, sizeof slot, "shard-part:%s[%d]", output, index);
    r->name = ts_strdup(output);
    r->ref = ts_strdup(ref);
    r->step = (int)up;
    r->source = -1;
    r->output = ts_strdup(output);
    r->index = index;
    r->slot = ts_strdup(slot);
    r->shard = kind;
    return TS_OK;
}

/* the head's outputs into every share and the merge, every share's into the merge */
int pipeline_wire_shards(pipeline *p, ts_err *err) {
    int rc = TS_OK;
    for (size_t s = 0; s < p->nsteps && !rc; s++) {
        step_def *st = &p->steps[s];
        if (st->merge < 0) continue;
        step_def *m = &p->steps[st->merge];
        for (size_t o = 0; o < st->schema->nout && !rc; o++) {
            const char *out = st->schema->outputs[o].name;
            if (st->shard_role == STEP_SHARD_PART) rc = add_shard_ref(m, s, st, out, INPUT_SHARD_PART, st->shard_i, err);
            if (st->shard_role != STEP_SHARD_HEAD) continue;
            for (size_t t = 0; t < p->nsteps && !rc; t++)
                if ((p->steps[t].merge == st->merge && p->steps[t].shard_role == STEP_SHARD_PART) || t == (size_t)st->merge)
                    rc = add_shard_ref(&p->steps[t], s, st, out, INPUT_SHARD_HEAD, -1, err);
        }
    }
    return rc;
}

