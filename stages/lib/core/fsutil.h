/* fsutil.h — file-system helpers: paths, atomic writes, trees. */
#ifndef TS_FSUTIL_H
#define TS_FSUTIL_H

#include <stddef.h>
#include <stdio.h>
#include <sys/types.h>

#include "core/err.h"

int fs_exists(const char *path);
int fs_is_dir(const char *path);
int fs_mkdir_p(const char *path, ts_err *err);
/* Removes a file or a whole tree; a missing path is not an error. */
int fs_rm_rf(const char *path, ts_err *err);
int fs_fsync_path(const char *path);      /* file or directory; 0 on success */
int fs_fsync_parent(const char *path);
/* rename() then fsync of the destination's folder: the publish step. */
int fs_rename_durable(const char *from, const char *to, ts_err *err);

/* Reads a whole file (NUL-terminated); refuses files over max_bytes. */
int fs_read_all(const char *path, size_t max_bytes, char **data, size_t *len, ts_err *err);
/* Writes to "<path>.tmp.<pid>", fsyncs, renames over path. */
int fs_write_atomic(const char *path, const void *data, size_t len, ts_err *err);
/* A copy of a whole file of at most max_bytes, written as fs_write_atomic writes. */
int fs_copy_file(const char *from, const char *to, size_t max_bytes, ts_err *err);

/* Atomic writes through stdio: fs_atomic_open gives a FILE on a temp name,
 * fs_atomic_commit flushes, fsyncs and renames it; fs_atomic_abort drops it. */
typedef struct {
    FILE *f;
    char path[4096];
    char tmp[4200];
} fs_atomic;
int fs_atomic_open(fs_atomic *a, const char *path, ts_err *err);
int fs_atomic_commit(fs_atomic *a, ts_err *err);
void fs_atomic_abort(fs_atomic *a);

/* Every regular file under root, as paths relative to root, sorted bytewise
 * (so digests of a tree do not depend on readdir order). Symlinks are
 * followed for files, not for folders. */
typedef struct {
    char **paths;
    size_t n, cap;
} fs_list;
int fs_walk(const char *root, fs_list *out, ts_err *err);
void fs_list_free(fs_list *l);

/* Content digest of a file or a tree: sha256 over (relative path, file sha256) pairs. */
int fs_tree_sha256(const char *root, char out[65], ts_err *err);
/* Stat digest: sha256 over (relative path, size, mtime ns) — cheap, for big sources. */
int fs_tree_stat_sha256(const char *root, char out[65], ts_err *err);

/* snprintf into a PATH_MAX buffer; fails instead of truncating. */
int fs_join(char *out, size_t cap, const char *a, const char *b);
/* Absolute form of an existing or not-yet-existing path. */
int fs_abspath(const char *path, char *out, size_t cap);

#endif
