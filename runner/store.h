/* store.h — the content-addressed artifact store (the runner, README):
 *   <root>/store/<key>/        published outputs + metrics.yaml, log.txt, MANIFEST
 *   <root>/work/<key>/         a step in flight or interrupted (out/, scratch/, log.txt)
 *   <root>/locks/<key>.lock    per-key flock, so two runners never build one key
 *   <root>/provenance.db
 * A key's folder appears in store/ by one rename, after its MANIFEST (sha256
 * and size of every file) is written, and is trusted only while it verifies. */
#ifndef TS_STORE_H
#define TS_STORE_H

#include <limits.h>
#include <stddef.h>

#include "core/err.h"

typedef struct {
    char root[PATH_MAX];
} store;

int store_open(store *s, const char *root, ts_err *err);
/* An existing store, for reading only: nothing is created. */
int store_open_read(store *s, const char *root, ts_err *err);
void store_path(const store *s, const char *key, char *out, size_t cap);      /* store/<key> */
void store_work(const store *s, const char *key, char *out, size_t cap);      /* work/<key> */
void store_db(const store *s, char *out, size_t cap);

/* Writes dir/MANIFEST over every file under dir. */
int store_write_manifest(const char *dir, ts_err *err);
/* TS_OK if dir/MANIFEST exists and every file matches; otherwise TS_EINPUT
 * with `why` saying what differs ("outputs/index.tsv: sha256 mismatch"). */
int store_verify(const char *dir, char *why, size_t cap);

/* Publishes a finished work/<key>/out as store/<key>: log (the attempt's
 * log) copied in as log.txt, the MANIFEST written, then one durable rename
 * (an existing entry, a --force'd rebuild's, moved aside first). */
int store_publish(const char *out, const char *log, const char *dir, ts_err *err);

/* 1 when another process holds the key's lock (a runner is building it) */
int store_is_locked(const store *s, const char *key);
/* Per-key lock: returns an fd (close to release), -1 if another process holds
 * it (non-blocking), or -2 on error. */
int store_lock(const store *s, const char *key, ts_err *err);

#endif
