#include "store.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/sha256.h"

int store_open(store *s, const char *root, ts_err *err) {
    if (fs_abspath(root, s->root, sizeof s->root)) return ts_fail(err, TS_EINPUT, "%s: bad store path", root);
    const char *subs[] = {"store", "work", "locks"};
    for (int i = 0; i < 3; i++) {
        char d[PATH_MAX + 16];
        snprintf(d, sizeof d, "%s/%s", s->root, subs[i]);
        int rc = fs_mkdir_p(d, err);
        if (rc) return rc;
    }
    return TS_OK;
}

int store_open_read(store *s, const char *root, ts_err *err) {
    if (fs_abspath(root, s->root, sizeof s->root)) return ts_fail(err, TS_EINPUT, "%s: bad store path", root);
    if (!fs_is_dir(s->root)) return ts_fail(err, TS_EINPUT, "%s: no store there", root);
    return TS_OK;
}

void store_path(const store *s, const char *key, char *out, size_t cap) { snprintf(out, cap, "%s/store/%s", s->root, key); }
void store_work(const store *s, const char *key, char *out, size_t cap) { snprintf(out, cap, "%s/work/%s", s->root, key); }
void store_db(const store *s, char *out, size_t cap) { snprintf(out, cap, "%s/provenance.db", s->root); }

int store_write_manifest(const char *dir, ts_err *err) {
    fs_list l;
    int rc = fs_walk(dir, &l, err);
    if (rc) return rc;
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%s/MANIFEST", dir);
    fs_atomic a;
    if ((rc = fs_atomic_open(&a, path, err))) { fs_list_free(&l); return rc; }
    fprintf(a.f, "# sha256  size  path — every file of this artifact; checked before reuse\n");
    for (size_t i = 0; i < l.n && !rc; i++) {
        if (!strcmp(l.paths[i], "MANIFEST") || !strncmp(l.paths[i], "MANIFEST.tmp.", 13)) continue;
        char full[PATH_MAX], h[65];
        fs_join(full, sizeof full, dir, l.paths[i]);
        struct stat st;
        if ((rc = sha256_file(full, h, err))) break;
        if (stat(full, &st) != 0) { rc = ts_fail(err, TS_EINTERNAL, "%s: %s", full, strerror(errno)); break; }
        fs_fsync_path(full);
        fprintf(a.f, "%s  %lld  %s\n", h, (long long)st.st_size, l.paths[i]);
    }
    fs_list_free(&l);
    if (rc) { fs_atomic_abort(&a); return rc; }
    return fs_atomic_commit(&a, err);
}

static int cmp_str(const void *a, const void *b) { return strcmp(*(char *const *)a, *(char *const *)b); }

int store_verify(const char *dir, char *why, size_t cap) {
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%s/MANIFEST", dir);
    ts_err err = {0};
    char *text;
    if (!fs_is_dir(dir)) { snprintf(why, cap, "not in the store"); return TS_EINPUT; }
    if (fs_read_all(path, 256 << 20, &text, NULL, &err)) { snprintf(why, cap, "no MANIFEST (incomplete entry)"); return TS_EINPUT; }
    int rc = TS_OK;
    size_t listed = 0, cap_names = 0;
    char **names = NULL;
    char *save = NULL;
    for (char *line = strtok_r(text, "\n", &save); line && rc == TS_OK; line = strtok_r(NULL, "\n", &save)) {
        if (line[0] == '#') continue;
        char hash[65], rel[PATH_MAX];
        long long size;
        if (sscanf(line, "%64s %lld %4095[^\n]", hash, &size, rel) != 3) { snprintf(why, cap, "MANIFEST is damaged"); rc = TS_EINPUT; break; }
        char full[PATH_MAX], h[65];
        if (fs_join(full, sizeof full, dir, rel)) { snprintf(why, cap, "MANIFEST path too long"); rc = TS_EINPUT; break; }
        struct stat st;
        if (stat(full, &st) != 0) { snprintf(why, cap, "%s is missing", rel); rc = TS_EINPUT; break; }
        if (st.st_size != size) { snprintf(why, cap, "%s changed size (%lld, expected %lld)", rel, (long long)st.st_size, size); rc = TS_EINPUT; break; }
        if (sha256_file(full, h, &err) || strcmp(h, hash)) { snprintf(why, cap, "%s: sha256 mismatch (modified or corrupted)", rel); rc = TS_EINPUT; break; }
        if (listed == cap_names) {
            cap_names = cap_names ? 2 * cap_names : 64;
            char **g = realloc(names, cap_names * sizeof *g);
            if (!g) { snprintf(why, cap, "out of memory"); rc = TS_EINPUT; break; }
            names = g;
        }
        names[listed++] = ts_strdup(rel);
    }
    free(text);
    if (rc == TS_OK && listed == 0) { snprintf(why, cap, "MANIFEST lists no files"); rc = TS_EINPUT; }
    /* and nothing else: a file added to an entry is not part of what was built */
    fs_list l;
    if (rc == TS_OK && fs_walk(dir, &l, &err) == TS_OK) {
        qsort(names, listed, sizeof *names, cmp_str);
        for (size_t i = 0; i < l.n && rc == TS_OK; i++) {
            const char *p = l.paths[i];
            if (!strcmp(p, "MANIFEST")) continue;
            if (!bsearch(&p, names, listed, sizeof *names, cmp_str)) { snprintf(why, cap, "%s is not in its MANIFEST (an added file)", p); rc = TS_EINPUT; }
        }
        fs_list_free(&l);
    }
    for (size_t i = 0; i < listed; i++) free(names[i]);
    free(names);
    return rc;
}

int store_lock(const store *s, const char *key, ts_err *err) {
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%s/locks/%s.lock", s->root, key);
    int fd = open(path, O_RDWR | O_CREAT | O_CLOEXEC, 0666);
    if (fd < 0) { ts_fail(err, TS_EINTERNAL, "%s: cannot open lock: %s", path, strerror(errno)); return -2; }
    if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
        int e = errno;
        close(fd);
        if (e == EWOULDBLOCK) return -1;
        ts_fail(err, TS_EINTERNAL, "%s: cannot lock: %s", path, strerror(e));
        return -2;
    }
    return fd;
}

int store_is_locked(const store *s, const char *key) {
    char path[PATH_MAX + 96];
    snprintf(path, sizeof path, "%s/locks/%s.lock", s->root, key);
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) return 0;
    int held = flock(fd, LOCK_SH | LOCK_NB) != 0 && errno == EWOULDBLOCK;
    close(fd);
    return held;
}

int store_publish(const char *out, const char *log, const char *dir, ts_err *err) {
    char stored_log[PATH_MAX + 16], *text;
    size_t len;
    snprintf(stored_log, sizeof stored_log, "%s/log.txt", out);
    if (fs_read_all(log, 256 << 20, &text, &len, err) == TS_OK) { fs_write_atomic(stored_log, text, len, err); free(text); }
    int rc = store_write_manifest(out, err);
    if (rc) return rc;
    if (fs_is_dir(dir)) {
        char old[PATH_MAX + 32];
        snprintf(old, sizeof old, "%s.old.%ld", dir, (long)getpid());
        rename(dir, old);
        fs_rm_rf(old, err);
    }
    return fs_rename_durable(out, dir, err);
}
