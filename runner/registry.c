/* The stage registry: where stage schemas and executables are found
 * (TRISHIFT_PATH, TRISHIFT_SCHEMAS, the build's bin/ and schemas/), each
 * loaded once, and the artifact kinds' required files. */
#include "registry.h"

#include <dirent.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/sha256.h"
#include "validate.h"

static int add_dir(registry *r, const char *d) {
    char **nd = realloc(r->dirs, (r->ndirs + 1) * sizeof *nd);
    if (!nd) return -1;
    r->dirs = nd;
    r->dirs[r->ndirs++] = ts_strdup(d);
    return 0;
}

static void add_path_list(registry *r, const char *list) {
    if (!list) return;
    char buf[8192];
    snprintf(buf, sizeof buf, "%s", list);
    char *save = NULL;
    for (char *t = strtok_r(buf, ":", &save); t; t = strtok_r(NULL, ":", &save))
        if (*t) add_dir(r, t);
}

int registry_init(registry *r, ts_err *err) {
    memset(r, 0, sizeof *r);
    char exe[PATH_MAX];
    ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 1);
    if (n <= 0) return ts_fail(err, TS_EINTERNAL, "cannot find the runner's own path");
    exe[n] = 0;
    char *slash = strrchr(exe, '/');
    if (slash) *slash = 0;
    snprintf(r->bindir, sizeof r->bindir, "%s", exe);
    /* TRISHIFT_SCHEMAS and TRISHIFT_PATH add schema roots and stage folders
     * ahead of the built-in ones (tests register their own stages so). */
    add_path_list(r, getenv("TRISHIFT_SCHEMAS"));
    add_path_list(r, getenv("TRISHIFT_PATH"));
    const char *env = getenv("TRISHIFT_SCHEMA_DIR");
    if (env && *env) snprintf(r->schemas, sizeof r->schemas, "%s", env);
    else {
        char dir[PATH_MAX];
        snprintf(dir, sizeof dir, "%s", r->bindir);
        for (int up = 0; up < 5; up++) {
            char probe[PATH_MAX + 64];
            snprintf(probe, sizeof probe, "%s/schemas/pipeline.schema.yaml", dir);
            if (fs_exists(probe)) { snprintf(r->schemas, sizeof r->schemas, "%.*s/schemas", PATH_MAX - 16, dir); break; }
            char *s = strrchr(dir, '/');
            if (!s || s == dir) break;
            *s = 0;
        }
    }
    if (!r->schemas[0]) return ts_fail(err, TS_EINTERNAL, "cannot find the schemas folder near %s (set TRISHIFT_SCHEMA_DIR)", r->bindir);
    return TS_OK;
}

void registry_free(registry *r) {
    for (size_t i = 0; i < r->ndirs; i++) free(r->dirs[i]);
    free(r->dirs);
    for (size_t i = 0; i < r->nstages; i++) { free(r->stages[i]->name); schema_free(&r->stages[i]->schema); free(r->stages[i]); }
    free(r->stages);
    memset(r, 0, sizeof *r);
}

/* Looks for rel in every added root, then in base. */
static int find_file(const registry *r, const char *base, const char *rel, char *out, size_t cap) {
    for (size_t i = 0; i < r->ndirs; i++) {
        snprintf(out, cap, "%s/%s", r->dirs[i], rel);
        if (fs_exists(out)) return 0;
    }
    snprintf(out, cap, "%s/%s", base, rel);
    return fs_exists(out) ? 0 : -1;
}

static void known_stages(const registry *r, char *out, size_t cap) {
    const char *names[128];
    char *own[128];
    size_t n = 0;
    for (size_t d = 0; d <= r->ndirs; d++) {
        char dir[PATH_MAX];
        snprintf(dir, sizeof dir, "%s/stages", d < r->ndirs ? r->dirs[d] : r->schemas);
        DIR *dp = opendir(dir);
        if (!dp) continue;
        struct dirent *e;
        while ((e = readdir(dp)) && n < 128) {
            size_t L = strlen(e->d_name);
            if (L < 6 || strcmp(e->d_name + L - 5, ".yaml")) continue;
            own[n] = ts_strdup(e->d_name);
            own[n][L - 5] = 0;
            names[n] = own[n];
            n++;
        }
        closedir(dp);
    }
    for (size_t i = 1; i < n; i++) /* sort for a stable message */
        for (size_t j = i; j > 0 && strcmp(names[j - 1], names[j]) > 0; j--) {
            const char *t = names[j]; names[j] = names[j - 1]; names[j - 1] = t;
        }
    schema_names(out, cap, names, n);
    for (size_t i = 0; i < n; i++) free(own[i]);
}

const stage_entry *registry_get(registry *r, const char *stage, ts_err *err) {
    for (size_t i = 0; i < r->nstages; i++)
        if (!strcmp(r->stages[i]->name, stage)) return r->stages[i];
    char rel[PATH_MAX], path[PATH_MAX];
    if (!valid_name(stage)) return ts_fail(err, TS_EINPUT, "'%s' is not a stage name", stage), NULL;
    snprintf(rel, sizeof rel, "stages/%s.yaml", stage);
    if (find_file(r, r->schemas, rel, path, sizeof path)) {
        char list[1024];
        known_stages(r, list, sizeof list);
        ts_fail(err, TS_EINPUT, "unknown stage '%s' (known: %s)", stage, list);
        return NULL;
    }
    stage_entry **ns = realloc(r->stages, (r->nstages + 1) * sizeof *ns), *e = calloc(1, sizeof *e);
    if (ns) r->stages = ns;
    if (!ns || !e) { free(e); return ts_fail(err, TS_EINTERNAL, "out of memory"), NULL; }
    if (schema_load_file(&e->schema, path, err)) { free(e); return NULL; }
    if (strcmp(e->schema.stage, stage)) {
        ts_fail(err, TS_EINPUT, "%s: declares stage '%s', expected '%s'", path, e->schema.stage, stage);
        schema_free(&e->schema);
        free(e);
        return NULL;
    }
    snprintf(rel, sizeof rel, "trishift-%s", stage);
    if (find_file(r, r->bindir, rel, e->exe, sizeof e->exe) || access(e->exe, X_OK) != 0) {
        ts_fail(err, TS_EINPUT, "stage '%s' has a schema but no executable %s (run make)", stage, rel);
        schema_free(&e->schema);
        free(e);
        return NULL;
    }
    if (sha256_file(e->exe, e->exe_sha, err)) { schema_free(&e->schema); free(e); return NULL; }
    e->name = ts_strdup(stage);
    r->stages[r->nstages++] = e;
    return e;
}

int registry_kind_check(const registry *r, const char *kind, const char *path, ts_err *err) {
    char rel[PATH_MAX], lay[PATH_MAX];
    snprintf(rel, sizeof rel, "artifacts/%s.yaml", kind);
    if (!fs_exists(path)) return ts_fail(err, TS_EINPUT, "%s: missing", path);
    if (find_file(r, r->schemas, rel, lay, sizeof lay)) return TS_OK; /* no layout: existence is all we know */
    ytdoc doc;
    int rc = yt_load_file(&doc, lay, err);
    if (rc) return rc;
    const ytnode *form = yt_get(doc.root, "form"), *req = yt_get(doc.root, "required");
    if (form && form->kind == YT_SCALAR) {
        int dir = fs_is_dir(path);
        if (!strcmp(form->str, "folder") && !dir) rc = ts_fail(err, TS_EINPUT, "%s: a %s must be a folder", path, kind);
        if (!strcmp(form->str, "file") && dir) rc = ts_fail(err, TS_EINPUT, "%s: a %s must be a file", path, kind);
    }
    for (size_t i = 0; !rc && req && req->kind == YT_SEQ && i < req->n; i++) {
        char f[PATH_MAX];
        if (fs_join(f, sizeof f, path, req->items[i]->str) || !fs_exists(f))
            rc = ts_fail(err, TS_EINPUT, "%s: a %s must contain %s", path, kind, req->items[i]->str);
    }
    yt_free(&doc);
    return rc;
}

