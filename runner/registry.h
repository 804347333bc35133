/* registry.h — the stages a pipeline may name: each one's schema
 * (schemas/stages/<stage>.yaml) and executable (bin/trishift-<stage>) with its
 * digest, loaded once, and the artifact kinds outputs are checked against. */
#ifndef TS_REGISTRY_H
#define TS_REGISTRY_H

#include <limits.h>
#include <stddef.h>

#include "core/err.h"
#include "core/schema.h"

typedef struct {
    char *name;
    stage_schema schema;
    char exe[PATH_MAX];
    char exe_sha[65];
} stage_entry;

typedef struct {
    char **dirs;         /* where to look for schemas/ and executables */
    size_t ndirs;
    char schemas[PATH_MAX];
    char bindir[PATH_MAX];
    stage_entry **stages; /* each entry allocated once: steps keep pointers into it */
    size_t nstages;
} registry;

int registry_init(registry *r, ts_err *err);
void registry_free(registry *r);
/* The stage's schema and executable, loaded once; NULL with err set if unknown. */
const stage_entry *registry_get(registry *r, const char *stage, ts_err *err);
/* Required files of an artifact kind (schemas/artifacts/<kind>.yaml). */
int registry_kind_check(const registry *r, const char *kind, const char *path, ts_err *err);

#endif
