#include "core/fsutil.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "core/sha256.h"

int fs_exists(const char *path) {
    struct stat st;
    return lstat(path, &st) == 0;
}

int fs_is_dir(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

int fs_join(char *out, size_t cap, const char *a, const char *b) {
    int n = (a && *a) ? snprintf(out, cap, "%s/%s", a, b) : snprintf(out, cap, "%s", b);
    return (n < 0 || (size_t)n >= cap) ? -1 : 0;
}

int fs_mkdir_p(const char *path, ts_err *err) {
    char buf[PATH_MAX];
    if (snprintf(buf, sizeof buf, "%s", path) >= (int)sizeof buf)
        return ts_fail(err, TS_EINPUT, "%s: path too long", path);
    for (char *p = buf + 1; *p; p++) {
        if (*p != '/') continue;
        *p = 0;
        if (mkdir(buf, 0777) != 0 && errno != EEXIST)
            return ts_fail(err, TS_EINTERNAL, "%s: cannot create folder: %s", buf, strerror(errno));
        *p = '/';
    }
    if (mkdir(buf, 0777) != 0 && errno != EEXIST)
        return ts_fail(err, TS_EINTERNAL, "%s: cannot create folder: %s", buf, strerror(errno));
    if (!fs_is_dir(buf)) return ts_fail(err, TS_EINPUT, "%s: exists and is not a folder", buf);
    return TS_OK;
}

int fs_rm_rf(const char *path, ts_err *err) {
    struct stat st;
    if (lstat(path, &st) != 0) return errno == ENOENT ? TS_OK : ts_fail(err, TS_EINTERNAL, "%s: %s", path, strerror(errno));
    if (S_ISDIR(st.st_mode)) {
        DIR *d = opendir(path);
        if (!d) return ts_fail(err, TS_EINTERNAL, "%s: cannot open folder: %s", path, strerror(errno));
        struct dirent *e;
        int rc = TS_OK;
        while (rc == TS_OK && (e = readdir(d))) {
            if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, "..")) continue;
            char sub[PATH_MAX];
            if (fs_join(sub, sizeof sub, path, e->d_name)) { rc = ts_fail(err, TS_EINTERNAL, "%s: path too long", path); break; }
            rc = fs_rm_rf(sub, err);
        }
        closedir(d);
        if (rc) return rc;
        if (rmdir(path) != 0) return ts_fail(err, TS_EINTERNAL, "%s: cannot remove: %s", path, strerror(errno));
        return TS_OK;
    }
    if (unlink(path) != 0) return ts_fail(err, TS_EINTERNAL, "%s: cannot remove: %s", path, strerror(errno));
    return TS_OK;
}

int fs_fsync_path(const char *path) {
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) return -1;
    int rc = fsync(fd);
    close(fd);
    return rc;
}

int fs_fsync_parent(const char *path) {
    char buf[PATH_MAX];
    snprintf(buf, sizeof buf, "%s", path);
    char *slash = strrchr(buf, '/');
    if (!slash) return fs_fsync_path(".");
    if (slash == buf) slash[1] = 0; else *slash = 0;
    return fs_fsync_path(buf);
}

int fs_rename_durable(const char *from, const char *to, ts_err *err) {
    if (rename(from, to) != 0) {
        if (errno == EXDEV)
            return ts_fail(err, TS_EINTERNAL, "cannot rename %s to %s: they are on different filesystems (cross-device); an output is published by "
                                              "rename, so the work and store folders (and a stage's --out and its .partial) must share one filesystem",
                           from, to);
        return ts_fail(err, TS_EINTERNAL, "cannot rename %s to %s: %s", from, to, strerror(errno));
    }
    fs_fsync_parent(to);
    return TS_OK;
}

int fs_copy_file(const char *from, const char *to, size_t max_bytes, ts_err *err) {
    char *data;
    size_t len;
    int rc = fs_read_all(from, max_bytes, &data, &len, err);
    if (rc) return rc;
    rc = fs_write_atomic(to, data, len, err);
    free(data);
    return rc;
}

int fs_read_all(const char *path, size_t max_bytes, char **data, size_t *len, ts_err *err) {
    *data = NULL;
    if (len) *len = 0;
    FILE *f = fopen(path, "rb");
    if (!f) return ts_fail(err, TS_EINPUT, "%s: cannot open: %s", path, strerror(errno));
    struct stat st;
    if (fstat(fileno(f), &st) == 0 && S_ISDIR(st.st_mode)) {
        fclose(f);
        return ts_fail(err, TS_EINPUT, "%s: is a folder, expected a file", path);
    }
    size_t cap = 4096, n = 0;
    char *buf = ts_malloc(cap, err);
    if (!buf) { fclose(f); return TS_EINTERNAL; }
    for (;;) {
        if (n + 1 >= cap) {
            if (cap > max_bytes) {
                free(buf); fclose(f);
                return ts_fail(err, TS_EINPUT, "%s: larger than the %zu-byte limit", path, max_bytes);
            }
            char *nb = ts_realloc(buf, cap * 2, err);
            if (!nb) { free(buf); fclose(f); return TS_EINTERNAL; }
            buf = nb; cap *= 2;
        }
        size_t got = fread(buf + n, 1, cap - n - 1, f);
        n += got;
        if (got == 0) break;
    }
    int bad = ferror(f);
    fclose(f);
    if (bad) { free(buf); return ts_fail(err, TS_EINTERNAL, "%s: read error", path); }
    if (n > max_bytes) { free(buf); return ts_fail(err, TS_EINPUT, "%s: larger than the %zu-byte limit", path, max_bytes); }
    buf[n] = 0;
    *data = buf;
    if (len) *len = n;
    return TS_OK;
}

int fs_atomic_open(fs_atomic *a, const char *path, ts_err *err) {
    memset(a, 0, sizeof *a);
    if (snprintf(a->path, sizeof a->path, "%s", path) >= (int)sizeof a->path)
        return ts_fail(err, TS_EINPUT, "%s: path too long", path);
    snprintf(a->tmp, sizeof a->tmp, "%s.tmp.%ld", path, (long)getpid());
    a->f = fopen(a->tmp, "wb");
    if (!a->f) return ts_fail(err, TS_EINTERNAL, "%s: cannot create: %s", a->tmp, strerror(errno));
    return TS_OK;
}

int fs_atomic_commit(fs_atomic *a, ts_err *err) {
    if (!a->f) return ts_fail(err, TS_EINTERNAL, "%s: not open", a->path);
    int bad = fflush(a->f) != 0 || ferror(a->f) || fsync(fileno(a->f)) != 0;
    int e = errno;
    bad |= fclose(a->f) != 0;
    a->f = NULL;
    if (bad) {
        unlink(a->tmp);
        return ts_fail(err, TS_EINTERNAL, "%s: write failed: %s", a->path, strerror(e));
    }
    return fs_rename_durable(a->tmp, a->path, err);
}

void fs_atomic_abort(fs_atomic *a) {
    if (a->f) fclose(a->f);
    a->f = NULL;
    if (a->tmp[0]) unlink(a->tmp);
}

int fs_write_atomic(const char *path, const void *data, size_t len, ts_err *err) {
    fs_atomic a;
    int rc = fs_atomic_open(&a, path, err);
    if (rc) return rc;
    if (len && fwrite(data, 1, len, a.f) != len) {
        fs_atomic_abort(&a);
        return ts_fail(err, TS_EINTERNAL, "%s: write failed: %s", path, strerror(errno));
    }
    return fs_atomic_commit(&a, err);
}

static int list_push(fs_list *l, const char *s, ts_err *err) {
    if (l->n == l->cap) {
        size_t nc = l->cap ? l->cap * 2 : 64;
        char **np = ts_realloc(l->paths, nc * sizeof *np, err);
        if (!np) return TS_EINTERNAL;
        l->paths = np; l->cap = nc;
    }
    if (!(l->paths[l->n] = ts_strdup(s))) return ts_fail(err, TS_EINTERNAL, "out of memory");
    l->n++;
    return TS_OK;
}

static int walk_rec(const char *root, const char *rel, fs_list *out, int depth, ts_err *err) {
    if (depth > 64) return ts_fail(err, TS_EINPUT, "%s/%s: folders nested too deep", root, rel);
    char dir[PATH_MAX];
    if (fs_join(dir, sizeof dir, root, rel)) return ts_fail(err, TS_EINPUT, "%s: path too long", root);
    DIR *d = opendir(dir);
    if (!d) return ts_fail(err, TS_EINPUT, "%s: cannot open folder: %s", dir, strerror(errno));
    struct dirent *e;
    int rc = TS_OK;
    while (rc == TS_OK && (e = readdir(d))) {
        if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, "..")) continue;
        char sub[PATH_MAX], full[PATH_MAX];
        if (fs_join(sub, sizeof sub, rel, e->d_name) || fs_join(full, sizeof full, root, sub)) {
            rc = ts_fail(err, TS_EINPUT, "%s: path too long", dir);
            break;
        }
        struct stat st;
        if (lstat(full, &st) != 0) continue; /* vanished meanwhile */
        if (S_ISDIR(st.st_mode)) rc = walk_rec(root, sub, out, depth + 1, err);
        else if (S_ISREG(st.st_mode) || (S_ISLNK(st.st_mode) && stat(full, &st) == 0 && S_ISREG(st.st_mode)))
            rc = list_push(out, sub, err);
    }
    closedir(d);
    return rc;
}

static int cmp_str(const void *a, const void *b) { return strcmp(*(char *const *)a, *(char *const *)b); }

int fs_walk(const char *root, fs_list *out, ts_err *err) {
    memset(out, 0, sizeof *out);
    int rc = walk_rec(root, "", out, 0, err);
    if (rc) { fs_list_free(out); return rc; }
    qsort(out->paths, out->n, sizeof *out->paths, cmp_str);
    return TS_OK;
}

void fs_list_free(fs_list *l) {
    for (size_t i = 0; i < l->n; i++) free(l->paths[i]);
    free(l->paths);
    memset(l, 0, sizeof *l);
}

static int tree_digest(const char *root, int by_stat, char out[65], ts_err *err) {
    struct stat st;
    if (stat(root, &st) != 0) return ts_fail(err, TS_EINPUT, "%s: %s", root, strerror(errno));
    sha256_ctx c;
    sha256_init(&c);
    if (!S_ISDIR(st.st_mode)) {
        char h[65];
        if (by_stat) {
            snprintf(h, sizeof h, "%lld:%lld.%09ld", (long long)st.st_size, (long long)st.st_mtim.tv_sec, st.st_mtim.tv_nsec);
        } else {
            int rc = sha256_file(root, h, err);
            if (rc) return rc;
        }
        sha256_field(&c, "file");
        sha256_field(&c, h);
    } else {
        fs_list l;
        int rc = fs_walk(root, &l, err);
        if (rc) return rc;
        sha256_field(&c, "tree");
        for (size_t i = 0; i < l.n && rc == TS_OK; i++) {
            char full[PATH_MAX], h[65];
            fs_join(full, sizeof full, root, l.paths[i]);
            if (by_stat) {
                struct stat fst;
                if (stat(full, &fst) != 0) { rc = ts_fail(err, TS_EINPUT, "%s: %s", full, strerror(errno)); break; }
                snprintf(h, sizeof h, "%lld:%lld.%09ld", (long long)fst.st_size, (long long)fst.st_mtim.tv_sec, fst.st_mtim.tv_nsec);
            } else {
                rc = sha256_file(full, h, err);
            }
            sha256_field(&c, l.paths[i]);
            sha256_field(&c, h);
        }
        fs_list_free(&l);
        if (rc) return rc;
    }
    uint8_t d[32];
    sha256_final(&c, d);
    sha256_to_hex(d, out);
    return TS_OK;
}

int fs_tree_sha256(const char *root, char out[65], ts_err *err) { return tree_digest(root, 0, out, err); }
int fs_tree_stat_sha256(const char *root, char out[65], ts_err *err) { return tree_digest(root, 1, out, err); }

int fs_abspath(const char *path, char *out, size_t cap) {
    if (path[0] == '/') return snprintf(out, cap, "%s", path) >= (int)cap ? -1 : 0;
    char cwd[PATH_MAX];
    if (!getcwd(cwd, sizeof cwd)) return -1;
    return snprintf(out, cap, "%s/%s", cwd, path) >= (int)cap ? -1 : 0;
}
