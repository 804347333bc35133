/* Benchmarks of the core's hot paths, as ratios against a peer measured in
 * the same run. The store hashes every output of a step when it publishes
 * and again before every reuse, so sha256 throughput bounds how cheap a
 * cached run is. Peer: coreutils sha256sum over the same file. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/progress.h"
#include "core/rng.h"
#include "core/sha256.h"

static double best_of(int n, double (*fn)(const char *), const char *arg) {
    double best = 1e30;
    for (int i = 0; i < n; i++) {
        double t = fn(arg);
        if (t < best) best = t;
    }
    return best;
}

static double ours(const char *path) {
    char h[65];
    ts_err e = {0};
    double t0 = ts_now();
    sha256_file(path, h, &e);
    return ts_now() - t0;
}

static double peer(const char *path) {
    char cmd[512];
    snprintf(cmd, sizeof cmd, "sha256sum '%s' >/dev/null", path);
    double t0 = ts_now();
    if (system(cmd) != 0) return 1e30;
    return ts_now() - t0;
}

int main(int argc, char **argv) {
    const char *filter = argc > 1 ? argv[1] : "";
    if (strncmp("sha256", filter, strlen(filter))) return 0;
    char path[] = "/tmp/ts-bench-XXXXXX";
    int fd = mkstemp(path);
    if (fd < 0) return 1;
    size_t mb = 256, n = mb << 20;
    char *buf = malloc(n);
    ts_rng r;
    rng_seed(&r, 1);
    for (size_t i = 0; i + 8 <= n; i += 8) { uint64_t x = rng_u64(&r); memcpy(buf + i, &x, 8); }
    if (write(fd, buf, n) != (ssize_t)n) return 1;
    close(fd);
    free(buf);
    double to = best_of(3, ours, path), tp = best_of(3, peer, path);
    printf("bench sha256_file ours=%.0fMB/s peer=sha256sum peer_value=%.0fMB/s speedup=%.2f\n", mb / to, mb / tp, tp / to);
    unlink(path);
    return 0;
}
