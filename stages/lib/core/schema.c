#include "core/schema.h"

#include "core/fsutil.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

const char *param_type_name(param_type t) {
    static const char *names[] = {"int", "float", "bool", "string", "int_list", "float_list"};
    return names[t];
}

static int parse_type(const char *s, param_type *t) {
    for (int i = 0; i <= PT_FLOAT_LIST; i++)
        if (!strcmp(s, param_type_name((param_type)i))) { *t = (param_type)i; return 0; }
    return -1;
}

void schema_names(char *out, size_t cap, const char *const *names, size_t n) {
    size_t used = 0;
    out[0] = 0;
    for (size_t i = 0; i < n && used + 1 < cap; i++) {
        int w = snprintf(out + used, cap - used, "%s%s", i ? ", " : "", names[i]);
        if (w < 0) break;
        used += (size_t)w;
    }
    if (!n) snprintf(out, cap, "(none)");
}

static int parse_ll(const char *s, long long *v) {
    if (!*s) return -1;
    char *end;
    errno = 0;
    long long x = strtoll(s, &end, 10);
    if (errno == ERANGE) return -2;
    if (*end) return -1;
    *v = x;
    return 0;
}

static int parse_dbl(const char *s, double *v) {
    if (!*s) return -1;
    char *end;
    errno = 0;
    double x = strtod(s, &end);
    if (*end) return -1;
    if (errno == ERANGE || !isfinite(x)) return -2;
    *v = x;
    return 0;
}

/* Shortest "%.Ng" that reads back as the same double: 0.2, not 0.20000000000000001. */
static void fmt_double(char *out, size_t cap, double x) {
    for (int prec = 6; prec <= 17; prec++) {
        snprintf(out, cap, "%.*g", prec, x);
        if (strtod(out, NULL) == x) return;
    }
}

static const char *trim(char *s) {
    while (*s == ' ' || *s == '\t') s++;
    char *e = s + strlen(s);
    while (e > s && (e[-1] == ' ' || e[-1] == '\t')) *--e = 0;
    return s;
}

static int check_bounds(const param_spec *p, double x, char *why, size_t whycap, const char *txt) {
    if (p->has_min && x < p->min) { snprintf(why, whycap, "%s is below the minimum %g", txt, p->min); return TS_EINPUT; }
    if (p->has_max && x > p->max) { snprintf(why, whycap, "%s is above the maximum %g", txt, p->max); return TS_EINPUT; }
    return TS_OK;
}

static int canon_scalar(const param_spec *p, param_type t, const char *v, char *out, size_t cap, char *why, size_t whycap) {
    switch (t) {
    case PT_INT: {
        long long x;
        int r = parse_ll(v, &x);
        if (r == -2) { snprintf(why, whycap, "%.60s is out of the 64-bit integer range", v); return TS_EINPUT; }
        if (r) { snprintf(why, whycap, "expected an integer, got '%.60s'", v); return TS_EINPUT; }
        if (check_bounds(p, (double)x, why, whycap, v)) return TS_EINPUT;
        snprintf(out, cap, "%lld", x);
        return TS_OK;
    }
    case PT_FLOAT: {
        double x;
        int r = parse_dbl(v, &x);
        if (r == -2) { snprintf(why, whycap, "%.60s is not a finite number", v); return TS_EINPUT; }
        if (r) { snprintf(why, whycap, "expected a number, got '%.60s'", v); return TS_EINPUT; }
        if (check_bounds(p, x, why, whycap, v)) return TS_EINPUT;
        fmt_double(out, cap, x);
        return TS_OK;
    }
    case PT_BOOL: {
        static const char *yes[] = {"true", "yes", "on", "1"}, *no[] = {"false", "no", "off", "0"};
        for (int i = 0; i < 4; i++) {
            if (!strcasecmp(v, yes[i])) { snprintf(out, cap, "true"); return TS_OK; }
            if (!strcasecmp(v, no[i])) { snprintf(out, cap, "false"); return TS_OK; }
        }
        snprintf(why, whycap, "expected true or false, got '%.60s'", v);
        return TS_EINPUT;
    }
    case PT_STRING:
        if (p->nchoices) {
            for (size_t i = 0; i < p->nchoices; i++)
                if (!strcmp(v, p->choices[i])) { snprintf(out, cap, "%s", v); return TS_OK; }
            char names[512];
            schema_names(names, sizeof names, (const char *const *)p->choices, p->nchoices);
            snprintf(why, whycap, "'%.60s' is not one of: %s", v, names);
            return TS_EINPUT;
        }
        if (strlen(v) >= cap) { snprintf(why, whycap, "value longer than %zu characters", cap - 1); return TS_EINPUT; }
        snprintf(out, cap, "%s", v);
        return TS_OK;
    default:
        snprintf(why, whycap, "internal: not a scalar type");
        return TS_EINTERNAL;
    }
}

int param_canon(const param_spec *p, const char *value, char *out, size_t cap, char *why, size_t whycap) {
    if (p->type != PT_INT_LIST && p->type != PT_FLOAT_LIST) {
        char buf[4096];
        snprintf(buf, sizeof buf, "%s", value);
        return canon_scalar(p, p->type, p->type == PT_STRING ? value : trim(buf), out, cap, why, whycap);
    }
    /* Lists: "1,2,2", "[1, 2, 2]" or "(1,2,2)"; canonical "1,2,2". */
    char buf[4096];
    if (strlen(value) >= sizeof buf) { snprintf(why, whycap, "list too long"); return TS_EINPUT; }
    snprintf(buf, sizeof buf, "%s", value);
    char *s = (char *)trim(buf);
    size_t L = strlen(s);
    if (L >= 2 && ((s[0] == '[' && s[L - 1] == ']') || (s[0] == '(' && s[L - 1] == ')'))) { s[L - 1] = 0; s++; }
    param_type et = p->type == PT_INT_LIST ? PT_INT : PT_FLOAT;
    size_t used = 0;
    out[0] = 0;
    int count = 0;
    char *save = NULL;
    for (char *tok = strtok_r(s, ",", &save); tok; tok = strtok_r(NULL, ",", &save)) {
        char one[128];
        if (canon_scalar(p, et, trim(tok), one, sizeof one, why, whycap)) return TS_EINPUT;
        int w = snprintf(out + used, cap - used, "%s%s", count ? "," : "", one);
        if (w < 0 || (size_t)w >= cap - used) { snprintf(why, whycap, "list too long"); return TS_EINPUT; }
        used += (size_t)w;
        count++;
    }
    if (!count) { snprintf(why, whycap, "expected a non-empty list of %s", et == PT_INT ? "integers" : "numbers"); return TS_EINPUT; }
    return TS_OK;
}

/* --- loading ---------------------------------------------------------- */

static char *dup_or_null(const ytnode *n) { return (n && n->kind == YT_SCALAR) ? ts_strdup(n->str) : NULL; }

static int want_scalar(const ytnode *n, const char *what, ts_err *err) {
    if (!n || n->kind != YT_SCALAR)
        return n ? ts_fail(err, TS_EINPUT, YT_POS_FMT ": %s must be a value, not a %s", YT_POS(n), what, yt_kind_name(n->kind))
                 : TS_EINPUT;
    return TS_OK;
}

static int parse_ports(const ytnode *map, port_spec **out, size_t *nout, const char *what, ts_err *err) {
    *out = NULL;
    *nout = 0;
    if (!map) return TS_OK;
    if (map->kind != YT_MAP) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": %s must be a mapping", YT_POS(map), what);
    *out = ts_calloc(map->n ? map->n : 1, sizeof **out, err);
    if (!*out) return TS_EINTERNAL;
    for (size_t i = 0; i < map->n; i++) {
        port_spec *p = &(*out)[i];
        const ytnode *v = map->items[i];
        p->name = ts_strdup(map->keys[i]->str);
        (*nout)++;
        if (v->kind == YT_SCALAR) { p->kind = ts_strdup(v->str); continue; }
        if (v->kind != YT_MAP) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": %s '%s' must be a kind or a mapping", YT_POS(v), what, p->name);
        const ytnode *k = yt_get(v, "kind");
        if (!k || want_scalar(k, "kind", err)) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": %s '%s' needs a kind", YT_POS(v), what, p->name);
        p->kind = ts_strdup(k->str);
        p->doc = dup_or_null(yt_get(v, "doc"));
        const ytnode *o = yt_get(v, "optional");
        p->optional = o && o->kind == YT_SCALAR && !strcmp(o->str, "true");
        const ytnode *l = yt_get(v, "list");
        p->list = l && l->kind == YT_SCALAR && !strcmp(l->str, "true");
    }
    return TS_OK;
}

static int parse_param(param_spec *p, const char *name, const ytnode *v, ts_err *err) {
    p->name = ts_strdup(name);
    if (v->kind != YT_MAP) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": param '%s' must be a mapping with a type", YT_POS(v), name);
    const ytnode *t = yt_get(v, "type");
    if (!t || t->kind != YT_SCALAR || parse_type(t->str, &p->type))
        return ts_fail(err, TS_EINPUT, YT_POS_FMT ": param '%s' needs a type: int, float, bool, string, int_list or float_list", YT_POS(v), name);
    p->doc = dup_or_null(yt_get(v, "doc"));
    const ytnode *mn = yt_get(v, "min"), *mx = yt_get(v, "max");
    if (mn) { if (want_scalar(mn, "min", err) || parse_dbl(mn->str, &p->min)) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": bad min", YT_POS(mn)); p->has_min = 1; }
    if (mx) { if (want_scalar(mx, "max", err) || parse_dbl(mx->str, &p->max)) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": bad max", YT_POS(mx)); p->has_max = 1; }
    const ytnode *ch = yt_get(v, "choices");
    if (ch) {
        if (ch->kind != YT_SEQ || p->type != PT_STRING) return ts_fail(err, TS_EINPUT, YT_POS_FMT ": choices must be a list, on a string param", YT_POS(ch));
        p->choices = ts_calloc(ch->n ? ch->n : 1, sizeof *p->choices, err);
        if (!p->choices) return TS_EINTERNAL;
        for (size_t i = 0; i < ch->n; i++) {
            if (want_scalar(ch->items[i], "a choice", err)) return TS_EINPUT;
            p->choices[i] = ts_strdup(ch->items[i]->str);
            p->nchoices++;
        }
    }
    const ytnode *d = yt_get(v, "default");
    if (d) {
        char canon[4096], why[256];
        const char *text = d->kind == YT_SCALAR ? d->str : NULL;
        char joined[4096] = "";
        if (d->kind == YT_SEQ) {
            size_t used = 0;
            for (size_t i = 0; i < d->n && d->items[i]->kind == YT_SCALAR; i++)
                used += (size_t)snprintf(joined + used, sizeof joined - used, "%s%s", i ? "," : "", d->items[i]->str);
            text = joined;
        }
        if (!text || param_canon(p, text, canon, sizeof canon, why, sizeof why))
            return ts_fail(err, TS_EINPUT, YT_POS_FMT ": default of param '%s': %s", YT_POS(d), name, text ? why : "not a value");
        p->def = ts_strdup(canon);
    }
    return TS_OK;
}

int schema_load_string(stage_schema *s, const char *name, const char *text, ts_err *err) {
    memset(s, 0, sizeof *s);
    ytdoc doc;
    int rc = yt_load_string(&doc, name, text, strlen(text), err);
    if (rc) return rc;
    const ytnode *r = doc.root;
    if (!r || r->kind != YT_MAP) { yt_free(&doc); return ts_fail(err, TS_EINPUT, "%s: a stage schema must be a mapping", name); }
    const ytnode *st = yt_get(r, "stage"), *ver = yt_get(r, "version");
    if (!st || st->kind != YT_SCALAR) { rc = ts_fail(err, TS_EINPUT, "%s: missing 'stage'", name); goto out; }
    long long v;
    if (!ver || ver->kind != YT_SCALAR || parse_ll(ver->str, &v) || v < 1) { rc = ts_fail(err, TS_EINPUT, "%s: 'version' must be a positive integer", name); goto out; }
    s->stage = ts_strdup(st->str);
    s->version = (int)v;
    s->summary = dup_or_null(yt_get(r, "summary"));
    const ytnode *res = yt_get(r, "resumable");
    s->resumable = res && res->kind == YT_SCALAR && !strcmp(res->str, "true");
    const ytnode *rk = yt_get(r, "ranks");
    s->ranks = rk && rk->kind == YT_SCALAR && !strcmp(rk->str, "true");
    const ytnode *td = yt_get(r, "thread_dependent");
    s->thread_dependent = td && td->kind == YT_SCALAR && !strcmp(td->str, "true");
    const ytnode *is = yt_get(r, "input_steps");
    s->input_steps = is && is->kind == YT_SCALAR && !strcmp(is->str, "true");
    const ytnode *sh = yt_get(r, "shards");
    if (sh && (sh->kind != YT_SCALAR || (strcmp(sh->str, "items") && strcmp(sh->str, "head")))) {
        rc = ts_fail(err, TS_EINPUT, YT_POS_FMT ": 'shards' must be items or head", YT_POS(sh));
        goto out;
    }
    s->shards = !sh ? SCHEMA_SHARDS_NONE : !strcmp(sh->str, "head") ? SCHEMA_SHARDS_HEAD : SCHEMA_SHARDS_ITEMS;
    const ytnode *hints = yt_get(r, "resources"), *h;
    if (hints && hints->kind == YT_MAP) {
        if ((h = yt_get(hints, "cpus")) && h->kind == YT_SCALAR) s->res_cpus = atoi(h->str);
        if ((h = yt_get(hints, "gpus")) && h->kind == YT_SCALAR) s->res_gpus = atoi(h->str);
        s->res_mem = dup_or_null(yt_get(hints, "mem"));
        s->res_time = dup_or_null(yt_get(hints, "time"));
    }
    if ((rc = parse_ports(yt_get(r, "inputs"), &s->inputs, &s->nin, "input", err))) goto out;
    if ((rc = parse_ports(yt_get(r, "outputs"), &s->outputs, &s->nout, "output", err))) goto out;
    for (size_t i = 0; i < s->nout; i++) {
        const char *o = s->outputs[i].name;
        if (!strcmp(o, "metrics.yaml") || !strcmp(o, "log.txt") || !strcmp(o, "MANIFEST") || o[0] == '.') {
            rc = ts_fail(err, TS_EINPUT, "%s: output name '%s' is reserved", name, o);
            goto out;
        }
    }
    const ytnode *ps = yt_get(r, "params");
    if (ps) {
        if (ps->kind != YT_MAP) { rc = ts_fail(err, TS_EINPUT, YT_POS_FMT ": params must be a mapping", YT_POS(ps)); goto out; }
        s->params = ts_calloc(ps->n ? ps->n : 1, sizeof *s->params, err);
        if (!s->params) { rc = TS_EINTERNAL; goto out; }
        for (size_t i = 0; i < ps->n; i++) {
            s->nparams++;
            if ((rc = parse_param(&s->params[i], ps->keys[i]->str, ps->items[i], err))) goto out;
        }
    }
out:
    yt_free(&doc);
    if (rc) schema_free(s);
    return rc;
}

int schema_load_file(stage_schema *s, const char *path, ts_err *err) {
    char *text;
    int rc = fs_read_all(path, 1 << 20, &text, NULL, err);
    if (rc) return rc;
    rc = schema_load_string(s, path, text, err);
    free(text);
    return rc;
}

static void free_ports(port_spec *p, size_t n) {
    for (size_t i = 0; i < n; i++) { free(p[i].name); free(p[i].kind); free(p[i].doc); }
    free(p);
}

void schema_free(stage_schema *s) {
    free(s->stage);
    free(s->summary);
    free(s->res_mem), free(s->res_time);
    free_ports(s->inputs, s->nin);
    free_ports(s->outputs, s->nout);
    for (size_t i = 0; i < s->nparams; i++) {
        param_spec *p = &s->params[i];
        free(p->name); free(p->def); free(p->doc);
        for (size_t j = 0; j < p->nchoices; j++) free(p->choices[j]);
        free(p->choices);
    }
    free(s->params);
    memset(s, 0, sizeof *s);
}

const param_spec *schema_param(const stage_schema *s, const char *name) {
    for (size_t i = 0; i < s->nparams; i++)
        if (!strcmp(s->params[i].name, name)) return &s->params[i];
    return NULL;
}

const port_spec *schema_input(const stage_schema *s, const char *name) {
    for (size_t i = 0; i < s->nin; i++)
        if (!strcmp(s->inputs[i].name, name)) return &s->inputs[i];
    return NULL;
}

const port_spec *schema_output(const stage_schema *s, const char *name) {
    for (size_t i = 0; i < s->nout; i++)
        if (!strcmp(s->outputs[i].name, name)) return &s->outputs[i];
    return NULL;
}
