#include "core/ytree.h"

#include <stdlib.h>
#include <string.h>
#include <yaml.h>

#include "core/fsutil.h"

enum { YT_MAX_DEPTH = 64, YT_MAX_NODES = 1000000, YT_MAX_FILE = 16 << 20 };

typedef struct {
    yaml_parser_t p;
    const char *file;
    size_t nodes;
    ts_err *err;
} loader;

static void node_free(ytnode *n) {
    if (!n) return;
    for (size_t i = 0; i < n->n; i++) {
        if (n->keys) node_free(n->keys[i]);
        node_free(n->items[i]);
    }
    free(n->keys);
    free(n->items);
    free(n->str);
    free(n);
}

static ytnode *new_node(loader *L, yt_kind k, yaml_mark_t m) {
    if (++L->nodes > YT_MAX_NODES) {
        ts_fail(L->err, TS_EINPUT, "%s:%zu:%zu: more than %d YAML nodes", L->file, m.line + 1, m.column + 1, YT_MAX_NODES);
        return NULL;
    }
    ytnode *n = ts_calloc(1, sizeof *n, L->err);
    if (!n) return NULL;
    n->kind = k;
    n->line = (int)m.line + 1;
    n->col = (int)m.column + 1;
    n->file = L->file;
    return n;
}

static int next_event(loader *L, yaml_event_t *ev) {
    if (!yaml_parser_parse(&L->p, ev)) {
        yaml_mark_t m = L->p.problem_mark;
        if (L->p.error == YAML_READER_ERROR)
            return ts_fail(L->err, TS_EINPUT, "%s: byte offset %zu: not a text file: %s", L->file,
                           L->p.problem_offset, L->p.problem ? L->p.problem : "invalid character");
        return ts_fail(L->err, TS_EINPUT, "%s:%zu:%zu: invalid YAML: %s%s%s", L->file, m.line + 1, m.column + 1,
                       L->p.problem ? L->p.problem : "parse error", L->p.context ? " " : "",
                       L->p.context ? L->p.context : "");
    }
    return TS_OK;
}

static int push(ytnode *parent, ytnode *key, ytnode *val, ts_err *err) {
    size_t n = parent->n + 1;
    ytnode **items = ts_realloc(parent->items, n * sizeof *items, err);
    if (!items) return TS_EINTERNAL;
    parent->items = items;
    if (parent->kind == YT_MAP) {
        ytnode **keys = ts_realloc(parent->keys, n * sizeof *keys, err);
        if (!keys) return TS_EINTERNAL;
        parent->keys = keys;
        parent->keys[parent->n] = key;
    }
    parent->items[parent->n] = val;
    parent->n = n;
    return TS_OK;
}

/* Parses the node whose first event is ev (consumed). */
static int parse_node(loader *L, yaml_event_t *ev, int depth, ytnode **out) {
    *out = NULL;
    yaml_mark_t m = ev->start_mark;
    if (depth > YT_MAX_DEPTH)
        return ts_fail(L->err, TS_EINPUT, "%s:%zu:%zu: nested deeper than %d levels", L->file, m.line + 1, m.column + 1, YT_MAX_DEPTH);
    switch (ev->type) {
    case YAML_ALIAS_EVENT:
        return ts_fail(L->err, TS_EINPUT, "%s:%zu:%zu: YAML aliases (*%s) are not supported", L->file, m.line + 1,
                       m.column + 1, (char *)ev->data.alias.anchor);
    case YAML_SCALAR_EVENT: {
        ytnode *n = new_node(L, YT_SCALAR, m);
        if (!n) return TS_EINTERNAL;
        n->str = ts_malloc(ev->data.scalar.length + 1, L->err);
        if (!n->str) { free(n); return TS_EINTERNAL; }
        if (memchr(ev->data.scalar.value, 0, ev->data.scalar.length)) {
            free(n->str); free(n);
            return ts_fail(L->err, TS_EINPUT, "%s:%zu:%zu: scalar contains a NUL character", L->file, m.line + 1, m.column + 1);
        }
        memcpy(n->str, ev->data.scalar.value, ev->data.scalar.length);
        n->str[ev->data.scalar.length] = 0;
        n->plain = ev->data.scalar.style == YAML_PLAIN_SCALAR_STYLE;
        *out = n;
        return TS_OK;
    }
    case YAML_SEQUENCE_START_EVENT:
    case YAML_MAPPING_START_EVENT: {
        int is_map = ev->type == YAML_MAPPING_START_EVENT;
        ytnode *n = new_node(L, is_map ? YT_MAP : YT_SEQ, m);
        if (!n) return TS_EINTERNAL;
        for (;;) {
            yaml_event_t e;
            if (next_event(L, &e)) { node_free(n); return TS_EINPUT; }
            if (e.type == YAML_SEQUENCE_END_EVENT || e.type == YAML_MAPPING_END_EVENT) {
                yaml_event_delete(&e);
                break;
            }
            ytnode *key = NULL, *val = NULL;
            int rc = parse_node(L, &e, depth + 1, is_map ? &key : &val);
            yaml_event_delete(&e);
            if (rc) { node_free(n); return rc; }
            if (is_map) {
                if (key->kind != YT_SCALAR) {
                    rc = ts_fail(L->err, TS_EINPUT, YT_POS_FMT ": a mapping key must be a plain value, not a %s", YT_POS(key), yt_kind_name(key->kind));
                    node_free(key); node_free(n);
                    return rc;
                }
                for (size_t i = 0; i < n->n; i++)
                    if (!strcmp(n->keys[i]->str, key->str)) {
                        rc = ts_fail(L->err, TS_EINPUT, YT_POS_FMT ": duplicate key '%s' (first at line %d)", YT_POS(key), key->str, n->keys[i]->line);
                        node_free(key); node_free(n);
                        return rc;
                    }
                if (next_event(L, &e)) { node_free(key); node_free(n); return TS_EINPUT; }
                rc = parse_node(L, &e, depth + 1, &val);
                yaml_event_delete(&e);
                if (rc) { node_free(key); node_free(n); return rc; }
            }
            if (push(n, key, val, L->err)) { node_free(key); node_free(val); node_free(n); return TS_EINTERNAL; }
        }
        *out = n;
        return TS_OK;
    }
    default:
        return ts_fail(L->err, TS_EINPUT, "%s:%zu:%zu: unexpected YAML event", L->file, m.line + 1, m.column + 1);
    }
}

int yt_load_string(ytdoc *doc, const char *name, const char *text, size_t len, ts_err *err) {
    memset(doc, 0, sizeof *doc);
    doc->file = ts_strdup(name);
    if (!doc->file) return ts_fail(err, TS_EINTERNAL, "out of memory");
    loader L = {.file = doc->file, .err = err};
    if (!yaml_parser_initialize(&L.p)) return ts_fail(err, TS_EINTERNAL, "cannot initialise the YAML parser");
    yaml_parser_set_input_string(&L.p, (const unsigned char *)text, len);
    int rc = TS_OK, docs = 0;
    for (;;) {
        yaml_event_t e;
        if ((rc = next_event(&L, &e))) break;
        yaml_event_type_t t = e.type;
        yaml_mark_t m = e.start_mark;
        if (t == YAML_STREAM_END_EVENT) { yaml_event_delete(&e); break; }
        if (t == YAML_DOCUMENT_START_EVENT) {
            yaml_event_delete(&e);
            if (++docs > 1) { rc = ts_fail(err, TS_EINPUT, "%s:%zu:%zu: more than one YAML document", name, m.line + 1, m.column + 1); break; }
            continue;
        }
        if (t == YAML_STREAM_START_EVENT || t == YAML_DOCUMENT_END_EVENT) { yaml_event_delete(&e); continue; }
        if (doc->root) { yaml_event_delete(&e); rc = ts_fail(err, TS_EINPUT, "%s:%zu:%zu: unexpected content", name, m.line + 1, m.column + 1); break; }
        rc = parse_node(&L, &e, 0, &doc->root);
        yaml_event_delete(&e);
        if (rc) break;
    }
    yaml_parser_delete(&L.p);
    if (rc) { /* the message holds the file name; the caller owns nothing */
        node_free(doc->root);
        free(doc->file);
        memset(doc, 0, sizeof *doc);
        return rc;
    }
    /* An empty document or one holding only "~" counts as empty. */
    if (!rc && doc->root && doc->root->kind == YT_SCALAR && doc->root->plain &&
        (!doc->root->str[0] || !strcmp(doc->root->str, "~") || !strcmp(doc->root->str, "null"))) {
        node_free(doc->root);
        doc->root = NULL;
    }
    return rc;
}

int yt_load_file(ytdoc *doc, const char *path, ts_err *err) {
    memset(doc, 0, sizeof *doc);
    char *text;
    size_t len;
    int rc = fs_read_all(path, YT_MAX_FILE, &text, &len, err);
    if (rc) return rc;
    rc = yt_load_string(doc, path, text, len, err);
    free(text);
    return rc;
}

void yt_free(ytdoc *doc) {
    node_free(doc->root);
    free(doc->file);
    memset(doc, 0, sizeof *doc);
}

ytnode *yt_get(const ytnode *map, const char *key) {
    if (!map || map->kind != YT_MAP) return NULL;
    for (size_t i = 0; i < map->n; i++)
        if (!strcmp(map->keys[i]->str, key)) return map->items[i];
    return NULL;
}

const char *yt_kind_name(yt_kind k) {
    return k == YT_SCALAR ? "value" : k == YT_MAP ? "mapping" : "list";
}
