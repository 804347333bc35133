#include "pipeline.h"

#include <dirent.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "core/contract.h"
#include "core/fsutil.h"
#include "core/sha256.h"
#include "shards.h"
#include "validate.h"

/* ---------------------------------------------------------------- substitution */

static const char *var_get(const pipeline *p, const char *name) {
    if (!strncmp(name, "matrix.", 7) && p->scope)
        for (size_t i = 0; i < p->scope->nmv; i++)
            if (!strcmp(p->scope->mkeys[i], name + 7)) return p->scope->mvals[i];
    for (size_t i = 0; i < p->nvars; i++)
        if (!strcmp(p->var_names[i], name)) return p->var_values[i];
    return NULL;
}

/* Replaces ${name} and ${env.NAME}; `$$` is a literal `$`. */
static int subst(const pipeline *p, const ytnode *at, const char *in, char *out, size_t cap, ts_err *err) {
    size_t j = 0;
    for (const char *s = in; *s;) {
        if (s[0] == '$' && s[1] == '$') { if (j + 1 < cap) out[j++] = '$'; s += 2; continue; }
        if (s[0] == '$' && s[1] == '{') {
            const char *e = strchr(s, '}');
            if (!e) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": unterminated ${ in '%s'", YT_POS(at), in);
            char name[256];
            size_t L = (size_t)(e - s - 2);
            if (L == 0 || L >= sizeof name) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": bad variable reference in '%s'", YT_POS(at), in);
            memcpy(name, s + 2, L);
            name[L] = 0;
            const char *val;
            if (!strncmp(name, "env.", 4)) {
                val = getenv(name + 4);
                if (!val) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": environment variable %s is not set (used as ${%s})", YT_POS(at), name + 4, name);
            } else {
                val = var_get(p, name);
                if (!val && !strncmp(name, "matrix.", 7)) {
                    char list[512] = "no matrix";
                    if (p->scope && p->scope->nmv) schema_names(list, sizeof list, (const char *const *)p->scope->mkeys, p->scope->nmv);
                    return ts_fail(err, TS_EINPUT, YT_POS_FMT ": undefined variable ${%s} (the step's matrix keys: %s)", YT_POS(at), name, list);
                }
                if (!val) {
                    char list[512];
                    schema_names(list, sizeof list, (const char *const *)p->var_names, p->nvars);
                    return ts_fail(err, TS_EINPUT, YT_POS_FMT ": undefined variable ${%s} (vars: %s)", YT_POS(at), name, list);
                }
            }
            size_t vl = strlen(val);
            if (j + vl >= cap) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": value too long after substitution", YT_POS(at));
            memcpy(out + j, val, vl);
            j += vl;
            s = e + 1;
            continue;
        }
        if (j + 1 >= cap) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": value too long", YT_POS(at));
        out[j++] = *s++;
    }
    out[j] = 0;
    return TS_OK;
}

/* ---------------------------------------------------------------- loading */

static int set_param(step_def *st, const param_spec *ps, const char *value, const char *where, ts_err *err) {
    char canon[4096], why[256];
    if (param_canon(ps, value, canon, sizeof canon, why, sizeof why))
        return ts_fail(err, TS_EINPUT, "%s: step %s: param %s: %s", where, st->name, ps->name, why);
    size_t idx = (size_t)(ps - st->schema->params);
    free(st->params[idx]);
    st->params[idx] = ts_strdup(canon);
    return TS_OK;
}

static int unknown_param(const step_def *st, const char *name, const char *where, ts_err *err) {
    const char *names[256];
    size_t n = 0;
    for (size_t i = 0; i < st->schema->nparams && n < 256; i++) names[n++] = st->schema->params[i].name;
    char list[1024];
    schema_names(list, sizeof list, names, n);
    return ts_fail(err, TS_EINPUT, "%s: step %s: stage %s has no param '%s' (params: %s)", where, st->name, st->stage, name, list);
}

static int load_params(pipeline *p, step_def *st, const ytnode *params, ts_err *err) {
    for (size_t i = 0; params && i < params->n; i++) {
        const ytnode *k = params->keys[i], *v = params->items[i];
        char where[PATH_MAX + 32];
        snprintf(where, sizeof where, YT_POS_FMT, YT_POS(k));
        const param_spec *ps = schema_param(st->schema, k->str);
        if (!ps) return unknown_param(st, k->str, where, err);
        snprintf(where, sizeof where, YT_POS_FMT, YT_POS(v));
        char text[4096] = "", one[4096];
        if (v->kind == YT_MAP)
            return ts_fail(err, TS_EINPUT, "%s: step %s: param %s must be a value, not a mapping", where, st->name, k->str);
        if (v->kind == YT_SEQ) {
            if (ps->type != PT_INT_LIST && ps->type != PT_FLOAT_LIST)
                return ts_fail(err, TS_EINPUT, "%s: step %s: param %s takes one %s value, not a list", where, st->name, k->str, param_type_name(ps->type));
            size_t used = 0;
            for (size_t j = 0; j < v->n; j++) {
                if (v->items[j]->kind != YT_SCALAR)
                    return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: param %s: list items must be values", YT_POS(v->items[j]), st->name, k->str);
                if (subst(p, v->items[j], v->items[j]->str, one, sizeof one, err)) return TS_EINPUT;
                used += (size_t)snprintf(text + used, sizeof text - used, "%s%s", j ? "," : "", one);
                if (used >= sizeof text) return ts_fail(err, TS_EINPUT, "%s: list too long", where);
            }
        } else if (subst(p, v, v->str, text, sizeof text, err)) {
            return TS_EINPUT;
        }
        int rc = set_param(st, ps, text, where, err);
        if (rc) return rc;
    }
    return TS_OK;
}

static int load_sources(pipeline *p, const ytnode *srcs, ts_err *err) {
    if (!srcs) return TS_OK;
    p->sources = ts_calloc(srcs->n + 1, sizeof *p->sources, err);
    if (!p->sources) return TS_EINTERNAL;
    for (size_t i = 0; i < srcs->n; i++) {
        source_def *s = &p->sources[p->nsources++];
        const ytnode *def = srcs->items[i], *pn = yt_get(def, "path"), *hn = yt_get(def, "hash"), *kn = yt_get(def, "kind");
        s->name = ts_strdup(srcs->keys[i]->str);
        char path[PATH_MAX], abs[PATH_MAX];
        if (subst(p, pn, pn->str, path, sizeof path, err)) return TS_EINPUT;
        if (path[0] != '/') {
            /* relative source paths are relative to the pipeline file's folder */
            char base[PATH_MAX];
            snprintf(base, sizeof base, "%s", p->file);
            char *sl = strrchr(base, '/');
            if (sl) *sl = 0; else snprintf(base, sizeof base, ".");
            if (snprintf(abs, sizeof abs, "%s/%s", base, path) >= (int)sizeof abs) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": path too long", YT_POS(pn));
        } else {
            snprintf(abs, sizeof abs, "%s", path);
        }
        char real[PATH_MAX];
        if (!realpath(abs, real))
            return ts_fail(err, TS_EINPUT, YT_POS_FMT ": source %s: path '%s' does not exist", YT_POS(pn), s->name, path);
        s->path = ts_strdup(real);
        s->by_stat = hn && !strcmp(hn->str, "stat");
        s->kind = ts_strdup(kn ? kn->str : fs_is_dir(real) ? "folder" : "file");
        int rc = s->by_stat ? fs_tree_stat_sha256(real, s->digest, err) : fs_tree_sha256(real, s->digest, err);
        if (rc) return ts_wrap(err, YT_POS_FMT ": source %s", YT_POS(pn), s->name);
    }
    return TS_OK;
}

static int kind_accepts(const char *want, const char *have) {
    if (!strcmp(want, have)) return 1;
    return 0;
}

static int no_step_error(const pipeline *p, const step_def *st, const char *input, const ytnode *v, const char *ref, ts_err *err) {
    const char *names[256];
    size_t n = 0;
    for (size_t j = 0; j < p->nsteps && n < 256; j++) names[n++] = p->steps[j].name;
    char list[2048];
    schema_names(list, sizeof list, names, n);
    return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: input %s: no step named '%s' (steps: %s)", YT_POS(v), st->name, input, ref, list);
}

static input_ref *add_ref(step_def *st, size_t *cap, const char *name, const char *ref, int index, ts_err *err) {
    if (st->nin == *cap) {
        size_t nc = *cap ? 2 * *cap : 8;
        input_ref *g = realloc(st->inputs, nc * sizeof *g);
        if (!g) return ts_fail(err, TS_EINTERNAL, "out of memory"), NULL;
        st->inputs = g;
        *cap = nc;
    }
    input_ref *r = &st->inputs[st->nin++];
    memset(r, 0, sizeof *r);
    r->name = ts_strdup(name);
    r->ref = ts_strdup(ref);
    r->step = r->source = -1;
    r->index = index;
    char slot[300];
    if (index >= 0) snprintf(slot, sizeof slot, "%s[%d]", name, index);
    else snprintf(slot, sizeof slot, "%s", name);
    r->slot = ts_strdup(slot);
    return r;
}

/* One "STEP.OUTPUT" or "sources.NAME" into st's inputs; "STEP@*.OUTPUT" (in a
 * list) stands for that output of every instance of the matrix step STEP. */
static int resolve_ref(pipeline *p, step_def *st, size_t *cap, const port_spec *port, const ytnode *v, int *index, ts_err *err) {
    const char *input = port->name;
    if (v->kind != YT_SCALAR)
        return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: input %s: list items must be STEP.OUTPUT references", YT_POS(v), st->name, input);
    char ref[512];
    if (subst(p, v, v->str, ref, sizeof ref, err)) return TS_EINPUT;
    /* output and source names hold no '.', step names may (a matrix value like 0.5) */
    char *dot = strrchr(ref, '.');
    if (!dot || dot == ref || !dot[1])
        return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: input %s: '%s' is not STEP.OUTPUT or sources.NAME", YT_POS(v), st->name, input, ref);
    *dot = 0;
    const char *what = dot + 1;
    size_t L = strlen(ref);
    int all = L > 2 && !strcmp(ref + L - 2, "@*");
    if (all && *index < 0)
        return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: input %s takes one %s; '%s.%s' names every instance of a matrix (use a list input)",
                       YT_POS(v), st->name, input, port->kind, ref, what);
    size_t ups[4096], nup = 0;
    int source = -1;
    if (!strcmp(ref, "sources")) {
        for (size_t j = 0; j < p->nsources; j++)
            if (!strcmp(p->sources[j].name, what)) source = (int)j;
        if (source < 0) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: input %s: no source named '%s'", YT_POS(v), st->name, input, what);
    } else if (all) {
        ref[L - 2] = 0;
        nup = pipeline_match(p, ref, ups, 4096);
        int is_matrix = nup > 0 && p->steps[ups[0]].base;
        ref[L - 2] = '@';
        if (!is_matrix) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: input %s: '%s' is not a matrix step", YT_POS(v), st->name, input, ref);
        if (nup > 4096) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: input %s: more than 4096 instances", YT_POS(v), st->name, input);
    } else {
        int up = pipeline_step(p, ref);
        if (up < 0) return no_step_error(p, st, input, v, ref, err);
        ups[nup++] = (size_t)up;
    }
    for (size_t u = 0; u < (source >= 0 ? 1 : nup); u++) {
        char full[700];
        const char *kind;
        if (source >= 0) {
            snprintf(full, sizeof full, "sources.%s", what);
            kind = p->sources[source].kind;
        } else {
            const step_def *us = &p->steps[ups[u]];
            const port_spec *out = schema_output(us->schema, what);
            if (!out) {
                const char *names[64];
                size_t n = 0;
                for (size_t j = 0; j < us->schema->nout && n < 64; j++) names[n++] = us->schema->outputs[j].name;
                char list[512];
                schema_names(list, sizeof list, names, n);
                return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: input %s: step %s (%s) has no output '%s' (outputs: %s)", YT_POS(v),
                               st->name, input, us->name, us->stage, what, list);
            }
            snprintf(full, sizeof full, "%s.%s", us->name, what);
            kind = out->kind;
        }
        if (!kind_accepts(port->kind, kind))
            return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: input %s expects a %s, but %s is a %s", YT_POS(v), st->name, input, port->kind,
                           full, kind);
        input_ref *r = add_ref(st, cap, input, full, *index, err);
        if (!r) return TS_EINTERNAL;
        if (*index >= 0) (*index)++;
        r->source = source;
        if (source < 0) {
            r->step = (int)ups[u];
            r->output = ts_strdup(what);
        }
    }
    return TS_OK;
}

static int resolve_inputs(pipeline *p, size_t si, const ytnode *in, ts_err *err) {
    step_def *st = &p->steps[si];
    const stage_schema *sc = st->schema;
    size_t cap = 0;
    for (size_t i = 0; in && i < in->n; i++) {
        const ytnode *k = in->keys[i], *v = in->items[i];
        const port_spec *port = schema_input(sc, k->str);
        if (!port) {
            const char *names[64];
            size_t n = 0;
            for (size_t j = 0; j < sc->nin && n < 64; j++) names[n++] = sc->inputs[j].name;
            char list[512];
            schema_names(list, sizeof list, names, n);
            return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: stage %s has no input '%s' (inputs: %s)", YT_POS(k), st->name, st->stage, k->str, list);
        }
        int index = port->list ? 0 : -1, rc;
        if (v->kind == YT_SEQ) {
            if (!port->list)
                return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: input %s takes one %s, not a list", YT_POS(v), st->name, k->str, port->kind);
            if (v->n == 0) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: input %s: empty list", YT_POS(v), st->name, k->str);
            for (size_t j = 0; j < v->n; j++)
                if ((rc = resolve_ref(p, st, &cap, port, v->items[j], &index, err))) return rc;
        } else if (v->kind == YT_SCALAR) {
            if ((rc = resolve_ref(p, st, &cap, port, v, &index, err))) return rc;
        } else {
            return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: input %s must be STEP.OUTPUT or a list of them", YT_POS(v), st->name, k->str);
        }
    }
    for (size_t j = 0; j < sc->nin; j++) {
        if (sc->inputs[j].optional) continue;
        int found = 0;
        for (size_t i = 0; i < st->nin; i++) found |= !strcmp(st->inputs[i].name, sc->inputs[j].name);
        if (!found)
            return ts_fail(err, TS_EINPUT, "%s:%d:%d: step %s: stage %s needs input '%s' (a %s)", p->file, st->line, st->col, st->name, st->stage,
                           sc->inputs[j].name, sc->inputs[j].kind);
    }
    return TS_OK;
}

/* Depth-first topological sort; a back edge is a cycle, reported by name. */
static int topo_visit(pipeline *p, size_t i, int *mark, size_t *stack, size_t depth, size_t *n, ts_err *err) {
    if (mark[i] == 2) return TS_OK;
    stack[depth] = i;
    if (mark[i] == 1) {
        char path[2048] = "";
        size_t used = 0, start = 0;
        for (size_t d = 0; d < depth; d++) if (stack[d] == i) { start = d; break; }
        for (size_t d = start; d <= depth && used < sizeof path; d++)
            used += (size_t)snprintf(path + used, sizeof path - used, "%s%s", d > start ? " -> " : "", p->steps[stack[d]].name);
        return ts_fail(err, TS_EINPUT, "%s:%d:%d: cycle between steps: %s", p->file, p->steps[i].line, p->steps[i].col, path);
    }
    mark[i] = 1;
    step_def *st = &p->steps[i];
    for (size_t k = 0; k < st->nin; k++)
        if (st->inputs[k].step >= 0) {
            int rc = topo_visit(p, (size_t)st->inputs[k].step, mark, stack, depth + 1, n, err);
            if (rc) return rc;
        }
    mark[i] = 2;
    p->order[(*n)++] = i;
    return TS_OK;
}

static int cmp_in(const void *a, const void *b) {
    const input_ref *x = a, *y = b;
    int c = (x->shard > y->shard) - (x->shard < y->shard);
    if (!c) c = strcmp(x->name, y->name);
    return c ? c : (x->index > y->index) - (x->index < y->index);
}

static int compute_key(pipeline *p, step_def *st, ts_err *err) {
    sha256_ctx c;
    sha256_init(&c);
    char ver[32];
    snprintf(ver, sizeof ver, "%d", st->schema->version);
    sha256_field(&c, "trishift-cache-key/1");
    sha256_field(&c, st->stage);
    sha256_field(&c, ver);
    sha256_field(&c, st->exe_sha);
    /* schema order is fixed, but sort anyway so the key never depends on it */
    size_t np = st->schema->nparams, *idx = ts_calloc(np + 1, sizeof *idx, err);
    if (!idx) return TS_EINTERNAL;
    for (size_t i = 0; i < np; i++) idx[i] = i;
    for (size_t i = 1; i < np; i++)
        for (size_t j = i; j > 0 && strcmp(st->schema->params[idx[j - 1]].name, st->schema->params[idx[j]].name) > 0; j--) {
            size_t t = idx[j]; idx[j] = idx[j - 1]; idx[j - 1] = t;
        }
    for (size_t i = 0; i < np; i++) {
        sha256_field(&c, "param");
        sha256_field(&c, st->schema->params[idx[i]].name);
        sha256_field(&c, st->params[idx[i]]);
    }
    free(idx);
    if (st->shard_role == STEP_SHARD_HEAD || st->shard_role == STEP_SHARD_PART) {
        char sh[64];
        step_shard_value(st, sh, sizeof sh);
        sha256_field(&c, "shard");
        sha256_field(&c, sh);
    }
    qsort(st->inputs, st->nin, sizeof *st->inputs, cmp_in);
    for (size_t i = 0; i < st->nin; i++) {
        const input_ref *r = &st->inputs[i];
        if (st->shard_role == STEP_SHARD_MERGE && r->shard) continue; /* the merge's key is the unsharded one */
        char v[200];
        pipeline_input_key(p, r, v, sizeof v);
        sha256_field(&c, "input");
        sha256_field(&c, r->slot);
        sha256_field(&c, v);
        if (st->schema->input_steps && r->step >= 0) { /* the stage shows the name: a renamed step is another output */
            sha256_field(&c, "input_step");
            sha256_field(&c, p->steps[r->step].name);
        }
    }
    uint8_t d[32];
    sha256_final(&c, d);
    sha256_to_hex(d, st->key);
    return TS_OK;
}

int step_shard_value(const step_def *st, char *out, size_t cap) {
    contract_shard role = st->shard_role == STEP_SHARD_HEAD ? CONTRACT_SHARD_HEAD : st->shard_role == STEP_SHARD_MERGE ? CONTRACT_SHARD_MERGE : CONTRACT_SHARD_PART;
    return contract_shard_value(out, cap, role, st->shard_i, st->shard_n);
}

int pipeline_input_key(const pipeline *p, const input_ref *r, char *out, size_t cap) {
    if (r->source >= 0) return snprintf(out, cap, "source:%s", p->sources[r->source].digest);
    return snprintf(out, cap, "%s/%s", p->steps[r->step].key, r->output);
}

static int apply_sets(pipeline *p, char **sets, size_t nsets, int vars_only, ts_err *err) {
    for (size_t i = 0; i < nsets; i++) {
        const char *eq = strchr(sets[i], '=');
        if (!eq) return ts_fail(err, TS_EINPUT, "--set %s: expected STEP.PARAM=VALUE or VAR=VALUE", sets[i]);
        char lhs[256];
        size_t L = (size_t)(eq - sets[i]);
        if (L == 0 || L >= sizeof lhs) return ts_fail(err, TS_EINPUT, "--set %s: bad name", sets[i]);
        memcpy(lhs, sets[i], L);
        lhs[L] = 0;
        char *dot = strchr(lhs, '.');
        if (!dot) {
            if (!vars_only) continue;
            size_t v;
            for (v = 0; v < p->nvars; v++) if (!strcmp(p->var_names[v], lhs)) break;
            if (v == p->nvars) {
                char list[512];
                schema_names(list, sizeof list, (const char *const *)p->var_names, p->nvars);
                return ts_fail(err, TS_EINPUT, "--set %s: the pipeline has no var '%s' (vars: %s)", sets[i], lhs, list);
            }
            free(p->var_values[v]);
            p->var_values[v] = ts_strdup(eq + 1);
            continue;
        }
        if (vars_only) continue;
        dot = strrchr(lhs, '.'); /* a matrix instance's name may hold a '.' */
        *dot = 0;
        size_t idx[4096], n = pipeline_match(p, lhs, idx, 4096);
        if (n == 0) return ts_fail(err, TS_EINPUT, "--set %s: the pipeline has no step '%s'", sets[i], lhs);
        for (size_t m = 0; m < n && m < 4096; m++) {
            step_def *st = &p->steps[idx[m]];
            const param_spec *ps = schema_param(st->schema, dot + 1);
            char where[300];
            snprintf(where, sizeof where, "--set %s", sets[i]);
            if (!ps) return unknown_param(st, dot + 1, where, err);
            int rc = set_param(st, ps, eq + 1, where, err);
            if (rc) return rc;
        }
    }
    return TS_OK;
}

/* ---------------------------------------------------------------- matrices */

/* How many steps a definition expands to: the product of its matrix lists' lengths, or 1. */
/* A matrix key's values: its list, or the top-level `lists:` entry its name names. */
static const ytnode *matrix_values(const pipeline *p, const ytnode *l) {
    if (l->kind != YT_SCALAR) return l;
    const ytnode *named = yt_get(yt_get(p->doc.root, "lists"), l->str);
    return named ? named : l;
}

static int matrix_size(const pipeline *p, const ytnode *def, const char *name, size_t *n, ts_err *err) {
    const ytnode *m = yt_get(def, "matrix");
    *n = 1;
    if (!m) return TS_OK;
    if (m->n == 0) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: matrix needs at least one key", YT_POS(m), name);
    for (size_t k = 0; k < m->n; k++) {
        const ytnode *l = matrix_values(p, m->items[k]);
        if (l->kind == YT_SCALAR)
            return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: matrix %s: no list named '%s' under lists:", YT_POS(l), name, m->keys[k]->str, l->str);
        if (l->kind != YT_SEQ || l->n == 0)
            return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: matrix %s must be a non-empty list of values", YT_POS(l), name, m->keys[k]->str);
        for (size_t j = 0; j < l->n; j++) {
            const ytnode *it = l->items[j];
            if (it->kind == YT_SEQ || (it->kind == YT_MAP && it->n == 0))
                return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: matrix %s: items must be values or mappings of values", YT_POS(it), name,
                               m->keys[k]->str);
            for (size_t f = 0; it->kind == YT_MAP && f < it->n; f++)
                if (it->items[f]->kind != YT_SCALAR)
                    return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: matrix %s: field %s must be a value", YT_POS(it->items[f]), name, m->keys[k]->str,
                                   it->keys[f]->str);
        }
        if (*n > 4096 / l->n) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: matrix expands to more than 4096 steps", YT_POS(m), name);
        *n *= l->n;
    }
    return TS_OK;
}

/* A matrix value goes into a step name: letters, digits, '_', '-' and '.'. */
static int valid_matrix_value(const char *v) {
    if (!*v || strlen(v) > 64) return 0;
    for (; *v; v++)
        if (!((*v >= 'a' && *v <= 'z') || (*v >= 'A' && *v <= 'Z') || (*v >= '0' && *v <= '9') || *v == '_' || *v == '-' || *v == '.'))
            return 0;
    return 1;
}

/* "16G", "512M", "1024" (MB) */
static int valid_mem(const char *s) {
    if (!*s || strlen(s) > 16) return 0;
    const char *c = s;
    while (*c >= '0' && *c <= '9') c++;
    if (c == s) return 0;
    return !*c || (strchr("KMGT", *c) && !c[1]);
}

/* Slurm's time ("30", "MM:SS", "HH:MM:SS", "D-HH:MM:SS") or a shorthand "2h", "90m", "1d" written as Slurm's */
static int parse_time(const char *s, char *out, size_t cap) {
    size_t L = strlen(s);
    if (!L || L > 20) return -1;
    char u = s[L - 1];
    if (u == 'h' || u == 'm' || u == 'd' || u == 's') {
        char *end;
        long v = strtol(s, &end, 10);
        if (end != s + L - 1 || v < 1) return -1;
        long secs = u == 'd' ? v * 86400 : u == 'h' ? v * 3600 : u == 'm' ? v * 60 : v;
        snprintf(out, cap, "%ld-%02ld:%02ld:%02ld", secs / 86400, secs / 3600 % 24, secs / 60 % 60, secs % 60);
        return 0;
    }
    for (const char *c = s; *c; c++)
        if (!((*c >= '0' && *c <= '9') || *c == ':' || *c == '-')) return -1;
    snprintf(out, cap, "%s", s);
    return 0;
}

static int load_resources(step_def *st, const ytnode *res, ts_err *err) {
    st->cpus = st->schema->res_cpus, st->gpus = st->schema->res_gpus, st->ranks = 1;
    if (st->schema->res_mem) st->mem = ts_strdup(st->schema->res_mem);
    if (st->schema->res_time) {
        char t[64];
        if (!parse_time(st->schema->res_time, t, sizeof t)) st->time = ts_strdup(t);
    }
    for (size_t i = 0; res && i < res->n; i++) {
        const char *k = res->keys[i]->str, *v = res->items[i]->str;
        char *end;
        if (!strcmp(k, "ranks")) {
            long n = strtol(v, &end, 10);
            if (*end || n < 1 || n > 1024)
                return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: resources.ranks: expected an integer from 1 to 1024, got '%s'", YT_POS(res->items[i]),
                               st->name, v);
            if (n > 1 && !st->schema->ranks)
                return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: resources.ranks: stage %s runs as one process (data-parallel: train, classify, pointnet)",
                               YT_POS(res->items[i]), st->name, st->stage);
            st->ranks = (int)n;
        } else if (!strcmp(k, "cpus") || !strcmp(k, "gpus")) {
            long n = strtol(v, &end, 10);
            int cpus = !strcmp(k, "cpus");
            if (*end || n < (cpus ? 1 : 0) || n > 4096)
                return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: resources.%s: expected an integer %s, got '%s'", YT_POS(res->items[i]), st->name, k,
                               cpus ? "from 1 to 4096" : "from 0 to 4096", v);
            if (cpus) st->cpus = (int)n;
            else st->gpus = (int)n;
        } else if (!strcmp(k, "mem")) {
            if (!valid_mem(v))
                return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: resources.mem: expected a size like 16G or 512M, got '%s'", YT_POS(res->items[i]),
                               st->name, v);
            free(st->mem);
            st->mem = ts_strdup(v);
        } else if (!strcmp(k, "time")) {
            char t[64];
            if (parse_time(v, t, sizeof t))
                return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: resources.time: expected 2h, 90m, 1d or Slurm's HH:MM:SS, got '%s'",
                               YT_POS(res->items[i]), st->name, v);
            free(st->time);
            st->time = ts_strdup(t);
        }
    }
    return TS_OK;
}

static int init_step(pipeline *p, registry *reg, step_def *st, const ytnode *key, const ytnode *def, ts_err *err) {
    const ytnode *sn = yt_get(def, "stage");
    st->def = def;
    st->line = key->line;
    st->col = key->col;
    st->stage = ts_strdup(sn->str);
    const stage_entry *se = registry_get(reg, sn->str, err);
    if (!se) return ts_wrap(err, YT_POS_FMT ": step %s", YT_POS(sn), st->name), TS_EINPUT;
    st->schema = &se->schema;
    st->exe = se->exe;
    st->exe_sha = se->exe_sha;
    st->params = ts_calloc(se->schema.nparams + 1, sizeof *st->params, err);
    if (!st->params) return TS_EINTERNAL;
    for (size_t k = 0; k < se->schema.nparams; k++)
        if (se->schema.params[k].def) st->params[k] = ts_strdup(se->schema.params[k].def);
    p->scope = st;
    int rc = load_params(p, st, yt_get(def, "params"), err);
    p->scope = NULL;
    if (!rc) rc = load_resources(st, yt_get(def, "resources"), err);
    return rc;
}

/* A matrix item's value (a scalar, or a mapping's `name` field or its
 * fields joined by '-'); a mapping's fields also become ${matrix.KEY.FIELD}. */
static int matrix_item(pipeline *p, step_def *st, const char *key, const ytnode *item, char *val, size_t cap, ts_err *err) {
    if (item->kind == YT_SCALAR) return subst(p, item, item->str, val, cap, err);
    const ytnode *nm = yt_get(item, "name");
    size_t used = 0;
    val[0] = 0;
    for (size_t f = 0; f < item->n; f++) {
        char fv[256], fk[300];
        int rc = subst(p, item->items[f], item->items[f]->str, fv, sizeof fv, err);
        if (rc) return rc;
        snprintf(fk, sizeof fk, "%s.%s", key, item->keys[f]->str);
        st->mkeys[st->nmv] = ts_strdup(fk);
        st->mvals[st->nmv++] = ts_strdup(fv);
        if (!nm && used < cap) used += (size_t)snprintf(val + used, cap - used, "%s%s", f ? "-" : "", fv);
    }
    if (nm) return subst(p, nm, nm->str, val, cap, err);
    return TS_OK;
}

/* One step, or one per combination of a matrix's values (first key
 * outermost), named STEP@v1-v2...; each instance sees ${matrix.KEY}. */
static int expand_step(pipeline *p, registry *reg, const ytnode *key, const ytnode *def, ts_err *err) {
    const ytnode *m = yt_get(def, "matrix");
    size_t count;
    int rc = matrix_size(p, def, key->str, &count, err);
    if (rc) return rc;
    for (size_t c = 0; c < count; c++) {
        step_def *st = &p->steps[p->nsteps++];
        if (!m) {
            st->name = ts_strdup(key->str);
            if ((rc = init_step(p, reg, st, key, def, err))) return rc;
            continue;
        }
        size_t cap = m->n;
        for (size_t k = 0; k < m->n; k++) {
            const ytnode *l = matrix_values(p, m->items[k]);
            size_t most = 0;
            for (size_t j = 0; j < l->n; j++)
                if (l->items[j]->kind == YT_MAP && l->items[j]->n > most) most = l->items[j]->n;
            cap += most;
        }
        st->nm = m->n;
        st->mkeys = ts_calloc(cap + 1, sizeof *st->mkeys, err);
        st->mvals = ts_calloc(cap + 1, sizeof *st->mvals, err);
        if (!st->mkeys || !st->mvals) return TS_EINTERNAL;
        st->nmv = m->n;
        char name[1024];
        size_t used = (size_t)snprintf(name, sizeof name, "%s@", key->str), rest = c, stride = count;
        for (size_t k = 0; k < m->n; k++) {
            const ytnode *l = matrix_values(p, m->items[k]);
            stride /= l->n;
            const ytnode *item = l->items[rest / stride];
            rest %= stride;
            char val[256];
            if ((rc = matrix_item(p, st, m->keys[k]->str, item, val, sizeof val, err))) return ts_wrap(err, "step %s", key->str);
            if (!valid_matrix_value(val))
                return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: matrix %s: '%s' cannot be part of a step name (letters, digits, '_', '-', '.')",
                               YT_POS(item), key->str, m->keys[k]->str, val);
            st->mkeys[k] = ts_strdup(m->keys[k]->str);
            st->mvals[k] = ts_strdup(val);
            used += (size_t)snprintf(name + used, sizeof name - (used < sizeof name ? used : sizeof name), "%s%s", k ? "-" : "", val);
        }
        if (used >= sizeof name) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: matrix instance name too long", YT_POS(m), key->str);
        for (size_t j = 0; j + 1 < p->nsteps; j++)
            if (!strcmp(p->steps[j].name, name))
                return ts_fail(err, TS_EINPUT, YT_POS_FMT ": step %s: matrix gives the step name %s twice", YT_POS(m), key->str, name);
        st->name = ts_strdup(name);
        st->base = ts_strdup(key->str);
        if ((rc = init_step(p, reg, st, key, def, err))) return rc;
    }
    return TS_OK;
}

int pipeline_load(pipeline *p, registry *reg, const char *file, char **sets, size_t nsets, ts_err *err) {
    memset(p, 0, sizeof *p);
    snprintf(p->file, sizeof p->file, "%s", file);
    char *text;
    size_t len;
    int rc = fs_read_all(file, 4 << 20, &text, &len, err);
    if (rc) return rc;
    sha256_hex(text, len, p->sha256);
    rc = yt_load_string(&p->doc, file, text, len, err);
    free(text);
    if (rc) return rc;
    const ytnode *root = p->doc.root;
    if (!root) return ts_fail(err, TS_EINPUT, "%s: empty pipeline file (expected pipeline: and steps:)", file);

    char schema_path[PATH_MAX + 32];
    snprintf(schema_path, sizeof schema_path, "%s/pipeline.schema.yaml", reg->schemas);
    ytdoc sdoc;
    if ((rc = yt_load_file(&sdoc, schema_path, err))) return rc;
    rc = validate_node(sdoc.root, root, "", err);
    yt_free(&sdoc);
    if (rc) return rc;

    p->name = ts_strdup(yt_get(root, "pipeline")->str);
    const ytnode *vars = yt_get(root, "vars");
    if (vars) {
        p->var_names = ts_calloc(vars->n + 1, sizeof *p->var_names, err);
        p->var_values = ts_calloc(vars->n + 1, sizeof *p->var_values, err);
        if (!p->var_names || !p->var_values) return TS_EINTERNAL;
        for (size_t i = 0; i < vars->n; i++) {
            char val[4096];
            /* a var may use ${env.X} and the vars defined above it */
            if ((rc = subst(p, vars->items[i], vars->items[i]->str, val, sizeof val, err))) return rc;
            p->var_names[p->nvars] = ts_strdup(vars->keys[i]->str);
            p->var_values[p->nvars++] = ts_strdup(val);
        }
    }
    if ((rc = apply_sets(p, sets, nsets, 1, err))) return rc;
    if ((rc = load_sources(p, yt_get(root, "sources"), err))) return rc;

    const ytnode *steps = yt_get(root, "steps");
    size_t total = 0;
    for (size_t i = 0; i < steps->n; i++) {
        size_t k;
        if ((rc = matrix_size(p, steps->items[i], steps->keys[i]->str, &k, err))) return rc;
        /* a sharded step adds its head and shares */
        const ytnode *sh = steps->items[i]->kind == YT_MAP ? yt_get(steps->items[i], "shards") : NULL;
        long extra = sh && sh->kind == YT_SCALAR ? atol(sh->str) : 0;
        total += k * (1 + (extra > 0 && extra <= 1024 ? (size_t)extra + 1 : 0));
    }
    p->steps = ts_calloc(total + 1, sizeof *p->steps, err);
    p->order = ts_calloc(total + 1, sizeof *p->order, err);
    if (!p->steps || !p->order) return TS_EINTERNAL;
    for (size_t i = 0; i < steps->n; i++) {
        if (!strcmp(steps->keys[i]->str, "sources"))
            return ts_fail(err, TS_EINPUT, YT_POS_FMT ": 'sources' is reserved and cannot name a step", YT_POS(steps->keys[i]));
        if ((rc = expand_step(p, reg, steps->keys[i], steps->items[i], err))) return rc;
    }
    if ((rc = apply_sets(p, sets, nsets, 0, err))) return rc;
    for (size_t i = 0; i < p->nsteps; i++) p->steps[i].merge = -1;
    if ((rc = pipeline_expand_shards(p, err))) return rc;
    for (size_t i = 0; i < p->nsteps; i++) {
        step_def *st = &p->steps[i];
        for (size_t k = 0; k < st->schema->nparams; k++)
            if (!st->params[k])
                return ts_fail(err, TS_EINPUT, "%s:%d:%d: step %s: param %s is required", file, st->line, st->col, st->name, st->schema->params[k].name);
        p->scope = st;
        rc = resolve_inputs(p, i, yt_get(st->def, "in"), err);
        p->scope = NULL;
        if (rc) return rc;
    }
    if ((rc = pipeline_wire_shards(p, err))) return rc;
    int *mark = ts_calloc(p->nsteps + 1, sizeof *mark, err);
    size_t *stack = ts_calloc(p->nsteps + 2, sizeof *stack, err);
    if (!mark || !stack) { free(mark); free(stack); return TS_EINTERNAL; }
    size_t n = 0;
    for (size_t i = 0; i < p->nsteps && !rc; i++) rc = topo_visit(p, i, mark, stack, 0, &n, err);
    free(mark);
    free(stack);
    if (rc) return rc;
    for (size_t i = 0; i < p->nsteps && !rc; i++) rc = compute_key(p, &p->steps[p->order[i]], err);
    return rc;
}

void pipeline_free(pipeline *p) {
    for (size_t i = 0; i < p->nvars; i++) { free(p->var_names[i]); free(p->var_values[i]); }
    free(p->var_names);
    free(p->var_values);
    for (size_t i = 0; i < p->nsources; i++) { free(p->sources[i].name); free(p->sources[i].path); free(p->sources[i].kind); }
    free(p->sources);
    for (size_t i = 0; i < p->nsteps; i++) {
        step_def *st = &p->steps[i];
        if (st->params && st->schema)
            for (size_t k = 0; k < st->schema->nparams; k++) free(st->params[k]);
        free(st->params);
        for (size_t k = 0; k < st->nin; k++) {
            free(st->inputs[k].name);
            free(st->inputs[k].ref);
            free(st->inputs[k].output);
            free(st->inputs[k].slot);
        }
        free(st->inputs);
        for (size_t k = 0; k < st->nmv; k++) { if (st->mkeys) free(st->mkeys[k]); if (st->mvals) free(st->mvals[k]); }
        free(st->mkeys);
        free(st->mvals);
        free(st->base);
        free(st->mem);
        free(st->time);
        free(st->name);
        free(st->stage);
    }
    free(p->steps);
    free(p->order);
    free(p->name);
    yt_free(&p->doc);
    memset(p, 0, sizeof *p);
}

int pipeline_step(const pipeline *p, const char *name) {
    for (size_t i = 0; i < p->nsteps; i++)
        if (!strcmp(p->steps[i].name, name)) return (int)i;
    return -1;
}

size_t pipeline_match(const pipeline *p, const char *name, size_t *idx, size_t cap) {
    int one = pipeline_step(p, name);
    if (one >= 0) {
        if (cap) idx[0] = (size_t)one;
        return 1;
    }
    size_t n = 0;
    for (size_t i = 0; i < p->nsteps; i++)
        if (p->steps[i].base && !strcmp(p->steps[i].base, name)) {
            if (n < cap) idx[n] = i;
            n++;
        }
    return n;
}

void pipeline_print(const pipeline *p, const registry *reg) {
    (void)reg;
    printf("pipeline %s (%s, sha256 %.12s)\n", p->name, p->file, p->sha256);
    for (size_t i = 0; i < p->nsources; i++)
        printf("  source %-14s %s (%s, %s %.12s)\n", p->sources[i].name, p->sources[i].path, p->sources[i].kind,
               p->sources[i].by_stat ? "stat" : "content", p->sources[i].digest);
    for (size_t i = 0; i < p->nsteps; i++) {
        const step_def *st = &p->steps[i];
        if (!st->base || (i && p->steps[i - 1].base && !strcmp(p->steps[i - 1].base, st->base))) continue;
        size_t n = pipeline_match(p, st->base, NULL, 0);
        printf("  matrix %s over", st->base);
        for (size_t k = 0; k < st->nm; k++) printf(" %s%s", k ? "x " : "", st->mkeys[k]);
        printf(": %zu steps", n);
        for (size_t j = i; j < i + n; j++) printf("%s %s", j > i ? "," : "", p->steps[j].name);
        printf("\n");
    }
    for (size_t o = 0; o < p->nsteps; o++) {
        const step_def *st = &p->steps[p->order[o]];
        printf("  step %-16s stage %-12s key %s\n", st->name, st->stage, st->key);
        for (size_t k = 0; k < st->nin; k++) printf("      in  %-12s <- %s\n", st->inputs[k].shard ? st->inputs[k].slot : st->inputs[k].name, st->inputs[k].ref);
        if (st->shard_role == STEP_SHARD_MERGE) printf("      shards %d, merged here (the unsharded key)\n", st->shard_n);
        for (size_t k = 0; k < st->schema->nout; k++)
            printf("      out %-12s (%s)\n", st->schema->outputs[k].name, st->schema->outputs[k].kind);
        for (size_t k = 0; k < st->schema->nparams; k++) printf("      param %s=%s\n", st->schema->params[k].name, st->params[k]);
        if (st->cpus || st->gpus || st->mem || st->time || st->ranks > 1)
            printf("      resources cpus=%d mem=%s time=%s gpus=%d ranks=%d\n", st->cpus, st->mem ? st->mem : "-", st->time ? st->time : "-", st->gpus,
                   st->ranks);
    }
}
