#include "validate.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/schema.h"

int valid_name(const char *s) {
    if (!*s || strlen(s) > 100) return 0;
    if (!((*s >= 'a' && *s <= 'z') || (*s >= 'A' && *s <= 'Z') || *s == '_')) return 0;
    for (; *s; s++)
        if (!((*s >= 'a' && *s <= 'z') || (*s >= 'A' && *s <= 'Z') || (*s >= '0' && *s <= '9') || *s == '_' || *s == '-'))
            return 0;
    return 1;
}

static int type_ok(const char *want, const ytnode *n) {
    if (!strcmp(want, "any")) return 1;
    if (!strcmp(want, "map")) return n->kind == YT_MAP;
    if (!strcmp(want, "list")) return n->kind == YT_SEQ;
    return n->kind == YT_SCALAR; /* string, scalar */
}

static const char *want_phrase(const char *want) {
    if (!strcmp(want, "map")) return "a mapping";
    if (!strcmp(want, "list")) return "a list";
    if (!strcmp(want, "string")) return "a string";
    return "a single value";
}

int validate_node(const ytnode *schema, const ytnode *node, const char *path, ts_err *err) {
    const ytnode *type = yt_get(schema, "type");
    const char *want = type ? type->str : "any";
    if (!type_ok(want, node))
        return ts_fail(err, TS_EINPUT, YT_POS_FMT ": %s must be %s, not a %s", YT_POS(node), *path ? path : "the pipeline", want_phrase(want), yt_kind_name(node->kind));
    const ytnode *en = yt_get(schema, "enum");
    if (en && en->kind == YT_SEQ && node->kind == YT_SCALAR) {
        int found = 0;
        const char *names[32];
        size_t k = 0;
        for (size_t i = 0; i < en->n; i++) {
            if (k < 32) names[k++] = en->items[i]->str;
            if (!strcmp(en->items[i]->str, node->str)) found = 1;
        }
        if (!found) {
            char list[512];
            schema_names(list, sizeof list, names, k);
            return ts_fail(err, TS_EINPUT, YT_POS_FMT ": %s: '%s' is not one of: %s", YT_POS(node), path, node->str, list);
        }
    }
    if (yt_get(schema, "names") && node->kind == YT_SCALAR && !valid_name(node->str))
        return ts_fail(err, TS_EINPUT, YT_POS_FMT ": %s: '%s' is not a valid name (letters, digits, '_' and '-', starting with a letter)", YT_POS(node), path, node->str);
    if (node->kind != YT_MAP) return TS_OK;

    const ytnode *props = yt_get(schema, "properties"), *vals = yt_get(schema, "values");
    const ytnode *req = yt_get(schema, "required"), *mi = yt_get(schema, "min_items");
    if (mi && (long)node->n < strtol(mi->str, NULL, 10))
        return ts_fail(err, TS_EINPUT, YT_POS_FMT ": %s needs at least %s entr%s", YT_POS(node), path, mi->str, strcmp(mi->str, "1") ? "ies" : "y");
    if (req && req->kind == YT_SEQ)
        for (size_t i = 0; i < req->n; i++)
            if (!yt_get(node, req->items[i]->str))
                return ts_fail(err, TS_EINPUT, YT_POS_FMT ": %s is missing the required key '%s'", YT_POS(node), *path ? path : "the pipeline",
                               req->items[i]->str);
    for (size_t i = 0; i < node->n; i++) {
        const ytnode *k = node->keys[i], *v = node->items[i];
        char sub[512];
        snprintf(sub, sizeof sub, "%s%s%s", path, *path ? "." : "", k->str);
        if (yt_get(schema, "names") && !valid_name(k->str))
            return ts_fail(err, TS_EINPUT, YT_POS_FMT ": '%s' is not a valid name (letters, digits, '_' and '-', starting with a letter)", YT_POS(k), k->str);
        const ytnode *child = NULL;
        if (props) {
            child = yt_get(props, k->str);
            if (!child) {
                const char *names[64];
                size_t m = 0;
                for (size_t j = 0; j < props->n && m < 64; j++) names[m++] = props->keys[j]->str;
                char list[512];
                schema_names(list, sizeof list, names, m);
                return ts_fail(err, TS_EINPUT, YT_POS_FMT ": unknown key '%s' in %s (expected: %s)", YT_POS(k), k->str, *path ? path : "the pipeline", list);
            }
        } else if (vals) {
            child = vals;
        }
        if (child) {
            int rc = validate_node(child, v, sub, err);
            if (rc) return rc;
        }
    }
    return TS_OK;
}
