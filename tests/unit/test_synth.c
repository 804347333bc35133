/* trishift-synth as a user runs it: determinism, counts and splits, the
 * canonical frame, closed parts, armrests exactly in armchairs, table
 * heights per domain, counterparts, resume after SIGTERM and SIGKILL,
 * bad params and allocation failure. Needs $BIN (default bin). */
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/sha256.h"
#include "core/tsv.h"
#include "geom/mesh.h"
#include "geom/meshset.h"
#include "testhelp.h"

static char g_dir[64] = "/tmp/ts-synth-XXXXXX";
static const char *g_bin = "bin";

/* Runs trishift-synth in environment ENV ("VAR=value ...", or "") with output
 * folder OUT (meshes in OUT/m, counterparts in OUT/c) and extra args; returns
 * its exit status, stderr in OUT.err. */
static int vsynth(const char *env, const char *out, const char *fmt, va_list ap) {
    char args[2048], cmd[4096];
    vsnprintf(args, sizeof args, fmt, ap);
    snprintf(cmd, sizeof cmd, "%s %s/trishift-synth --out meshes=%s/%s/m --out counterparts=%s/%s/c --progress none %s >/dev/null 2>%s/%s.err",
             env, g_bin, g_dir, out, g_dir, out, args, g_dir, out);
    int st = system(cmd);
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

static int synth(const char *out, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    int rc = vsynth("", out, fmt, ap);
    va_end(ap);
    return rc;
}

static int synth_env(const char *env, const char *out, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    int rc = vsynth(env, out, fmt, ap);
    va_end(ap);
    return rc;
}

static void path(char *p, size_t cap, const char *a, const char *b) { snprintf(p, cap, "%s/%s/%s", g_dir, a, b); }

static int err_contains(const char *out, const char *s, int want) {
    char p[256], *text;
    snprintf(p, sizeof p, "%s/%s.err", g_dir, out);
    ts_err e = {0};
    if (fs_read_all(p, 1 << 20, &text, NULL, &e)) return 0;
    int ok = (strstr(text, s) != NULL) == want;
    if (!ok) printf("  stderr was: %s\n", text);
    free(text);
    return ok;
}
static int err_has(const char *out, const char *s) { return err_contains(out, s, 1); }

static void digest(const char *out, const char *sub, char h[65]) {
    char p[256];
    path(p, sizeof p, out, sub);
    ts_err e = {0};
    if (fs_tree_sha256(p, h, &e)) snprintf(h, 65, "error");
}

/* Closed, oriented parts: every directed edge once, its reverse once. */
static int closed(const mesh *m) {
    size_t ne = 3 * m->nf;
    uint64_t *e = malloc(ne * sizeof *e);
    for (size_t t = 0; t < m->nf; t++)
        for (int k = 0; k < 3; k++) e[3 * t + k] = (uint64_t)(uint32_t)m->f[3 * t + k] << 32 | (uint32_t)m->f[3 * t + (k + 1) % 3];
    int ok = 1;
    for (size_t i = 0; i < ne && ok; i++) {
        uint64_t rev = (e[i] & 0xffffffffu) << 32 | e[i] >> 32;
        int fwd = 0, back = 0;
        for (size_t j = 0; j < ne; j++) { fwd += e[j] == e[i]; back += e[j] == rev; }
        ok = fwd == 1 && back == 1;
    }
    free(e);
    return ok;
}

typedef struct {
    double seat_y, back_z;
    int has_back;
} chair_info;

static int load_params(const char *out, const char *sub, tsv_table *t) {
    char p[256];
    snprintf(p, sizeof p, "%s/%s/%s/params.tsv", g_dir, out, sub);
    ts_err e = {0};
    return tsv_read(t, p, &e);
}

/* True if the mesh has geometry above the seat in front of the backrest:
 * an armrest (a backrest only leans back, towards -z). */
static int has_armrest(const mesh *m, double seat_y, double back_z) {
    for (size_t i = 0; i < m->nv; i++)
        if (m->v[3 * i + 1] > seat_y + 1e-3 && m->v[3 * i + 2] > back_z + 1e-3) return 1;
    return 0;
}

static void check_set(const char *out, const char *sub, const char *label) {
    char p[256], name[160];
    path(p, sizeof p, out, sub);
    meshset s;
    ts_err e = {0};
    tsv_table pt;
    if (meshset_open(&s, p, &e) || load_params(out, sub, &pt)) { CHECK(label, 0, "cannot open %s: %s", p, e.msg); return; }
    int c_seat = tsv_col(&pt, "seat_top_y"), c_back = tsv_col(&pt, "back_front_z"), c_sub = tsv_col(&pt, "subdomain");
    int frame_ok = 1, closed_ok = 1, arms_ok = 1, height_ok = 1, nonempty = 1;
    size_t n = meshset_count(&s);
    for (size_t i = 0; i < n; i++) {
        mesh m;
        if (meshset_load(&s, i, &m, &e)) { frame_ok = 0; printf("  %s\n", e.msg); continue; }
        float lo[3], hi[3];
        mesh_bbox(&m, lo, hi);
        double longest = 0;
        for (int k = 0; k < 3; k++) {
            longest = fmax(longest, (double)hi[k] - lo[k]);
            if (lo[k] < -0.5 - 1e-6 || hi[k] > 0.5 + 1e-6 || fabs(0.5 * ((double)lo[k] + hi[k])) > 1e-5) frame_ok = 0;
        }
        if (fabs(longest - 1) > 1e-5) frame_ok = 0;
        if (m.nf < 12 || mesh_signed_volume(&m) <= 0) nonempty = 0;
        if (i < 6 && !closed(&m)) closed_ok = 0;
        const char *subd = pt.rows[i][c_sub];
        if (strstr(subd, "chair") && strcmp(subd, "chair")) {
            double seat = atof(pt.rows[i][c_seat]), back = atof(pt.rows[i][c_back]);
            int want = !strcmp(subd, "armchair");
            if (has_armrest(&m, seat, back) != want) { arms_ok = 0; printf("  %s: armrest %d, expected %d\n", meshset_id(&s, i), !want, want); }
        }
        double yext = (double)hi[1] - lo[1];
        if (!strcmp(subd, "table_tall") && yext < 0.8) { height_ok = 0; printf("  %s: height %.3f\n", meshset_id(&s, i), yext); }
        if (!strcmp(subd, "table_short") && yext > 0.55) { height_ok = 0; printf("  %s: height %.3f\n", meshset_id(&s, i), yext); }
        mesh_free(&m);
    }
    snprintf(name, sizeof name, "%s: every mesh in the canonical frame", label);
    CHECK(name, frame_ok, "a mesh is off-centre, outside [-0.5,0.5]^3 or not of longest side 1");
    snprintf(name, sizeof name, "%s: every mesh non-empty with positive volume", label);
    CHECK(name, nonempty, "an empty or inside-out mesh");
    snprintf(name, sizeof name, "%s: parts closed and outward", label);
    CHECK(name, closed_ok, "open or misoriented part");
    snprintf(name, sizeof name, "%s: armrests exactly in armchairs", label);
    CHECK(name, arms_ok, "see above");
    snprintf(name, sizeof name, "%s: table heights per domain", label);
    CHECK(name, height_ok, "see above");
    tsv_free(&pt);
    meshset_close(&s);
}

static size_t rows_of(const char *out, const char *sub, const char *col, const char *value) {
    char p[256];
    path(p, sizeof p, out, sub);
    meshset s;
    ts_err e = {0};
    if (meshset_open(&s, p, &e)) return (size_t)-1;
    size_t n = 0;
    int c = col ? tsv_col(&s.t, col) : -1;
    for (size_t i = 0; i < meshset_count(&s); i++) n += !value || (c >= 0 && !strcmp(s.t.rows[i][c], value));
    meshset_close(&s);
    return n;
}

/* Starts a run in the background, waits until it has finished `after`
 * shapes, sends sig, returns the exit status. */
static int interrupt_run(const char *out, int count, int after, int sig) {
    char m[256], c[256], done[300];
    path(m, sizeof m, out, "m");
    path(c, sizeof c, out, "c");
    snprintf(done, sizeof done, "%s.partial/.done.tsv", m);
    char exe[256], om[300], oc[300], cnt[64];
    snprintf(exe, sizeof exe, "%s/trishift-synth", g_bin);
    snprintf(om, sizeof om, "meshes=%s", m);
    snprintf(oc, sizeof oc, "counterparts=%s", c);
    snprintf(cnt, sizeof cnt, "count=%d", count);
    pid_t pid = fork();
    if (pid == 0) {
        freopen("/dev/null", "w", stdout);
        freopen("/dev/null", "w", stderr);
        execl(exe, exe, "--out", om, "--out", oc, "--param", "kind=chair", "--param", cnt, "--param", "counterparts=true",
              "--param", "segments=64", "--progress", "none", (char *)NULL);
        _exit(127);
    }
    for (int tries = 0; tries < 20000; tries++) {
        FILE *f = fopen(done, "r");
        int lines = 0;
        if (f) { for (int ch; (ch = fgetc(f)) != EOF;) lines += ch == '\n'; fclose(f); }
        if (lines > after) break;
        usleep(1000);
    }
    kill(pid, sig);
    int st;
    waitpid(pid, &st, 0);
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

int main(void) {
    TEST_BEGIN();
    if (getenv("BIN")) g_bin = getenv("BIN");
    if (!mkdtemp(g_dir)) { printf("FAIL mkdtemp: cannot make %s\n", g_dir); return 1; }
    char h1[65], h2[65], h3[65];

    /* determinism */
    int rc = synth("a", "--param kind=chair --param count=6 --param counterparts=true --metrics %s/a.metrics.yaml", g_dir);
    rc |= synth("b", "--param kind=chair --param count=6 --param counterparts=true");
    digest("a", "m", h1);
    digest("b", "m", h2);
    CHECK("synth runs", rc == 0, "exit %d", rc);
    CHECK("synth is deterministic", !strcmp(h1, h2) && strcmp(h1, "error"), "%s vs %s", h1, h2);
    rc = synth("s", "--param kind=chair --param count=6 --param seed=7");
    digest("s", "m", h3);
    CHECK("another seed gives other shapes", rc == 0 && strcmp(h1, h3), "same digest");

    /* the wait policy is OpenMP's: synth runs none, so even beside 3 runnable
     * processes it keeps what it has and does not restart (normalize's test has the rest) */
    rc = synth_env("TS_RUNNABLE_OTHERS=3", "w3", "--param kind=chair --param count=6 --threads 2");
    CHECK("a stage without OpenMP never restarts for the wait policy", rc == 0 && err_contains("w3", "OMP_WAIT_POLICY", 0), "exit %d", rc);

    /* counts and splits: chair = 6 armchairs + 6 armless, test = round(6*0.2) = 1 each */
    CHECK("count per domain", rows_of("a", "m", "domain", "chair") == 12, "%zu rows", rows_of("a", "m", "domain", "chair"));
    CHECK("test split", rows_of("a", "m", "split", "test") == 2, "%zu test rows", rows_of("a", "m", "split", "test"));
    CHECK("counterparts written", rows_of("a", "c", "domain", "table") == 12, "%zu", rows_of("a", "c", "domain", "table"));
    CHECK("no counterparts unless asked", rows_of("b", "c", NULL, NULL) == 12 && rows_of("s", "c", NULL, NULL) == 0, "%zu", rows_of("s", "c", NULL, NULL));

    /* prefix stability: shape i depends only on (seed, domain, i) */
    rc = synth("p", "--param kind=armchair --param count=3");
    rc |= synth("q", "--param kind=armchair --param count=5");
    char pa[256], pb[256];
    snprintf(pa, sizeof pa, "%s/p/m/meshes/armchair-0002.ply", g_dir);
    snprintf(pb, sizeof pb, "%s/q/m/meshes/armchair-0002.ply", g_dir);
    ts_err e = {0};
    sha256_file(pa, h1, &e);
    sha256_file(pb, h2, &e);
    CHECK("a larger count keeps the first shapes", rc == 0 && !strcmp(h1, h2), "%s vs %s", h1, h2);

    /* geometry of every domain and of the counterparts */
    rc = synth("arm", "--param kind=armchair --param count=24 --param counterparts=true");
    rc |= synth("less", "--param kind=armless_chair --param count=24 --param counterparts=true");
    rc |= synth("tab", "--param kind=table --param count=16 --param counterparts=true");
    CHECK("all domains generate", rc == 0, "exit %d", rc);
    check_set("arm", "m", "armchairs");
    check_set("arm", "c", "armchair counterparts (armless)");
    check_set("less", "m", "armless chairs");
    check_set("less", "c", "armless counterparts (armchairs)");
    check_set("tab", "m", "tables");
    check_set("tab", "c", "table counterparts (chairs)");
    check_set("a", "m", "chairs (union)");
    CHECK("tall and short tables both present", rows_of("tab", "m", "domain", "table") == 32, "%zu", rows_of("tab", "m", "domain", "table"));

    /* metrics */
    char mp[256], *mt = NULL;
    snprintf(mp, sizeof mp, "%s/a.metrics.yaml", g_dir);
    fs_read_all(mp, 1 << 20, &mt, NULL, &e);
    CHECK("metrics.yaml written", mt && strstr(mt, "shapes: 12\n") && strstr(mt, "counterparts: 12\n"), "%s", mt ? mt : "(none)");
    free(mt);

    /* resume after SIGTERM (exit 75) and after SIGKILL equals an uninterrupted run */
    rc = synth("full", "--param kind=chair --param count=150 --param counterparts=true --param segments=64");
    digest("full", "m", h1);
    digest("full", "c", h3);
    int st = interrupt_run("r", 150, 20, SIGTERM);
    char fin[256];
    path(fin, sizeof fin, "r", "m");
    CHECK("SIGTERM gives exit 75 and no published output", st == 75 && !fs_exists(fin), "exit %d, output exists %d", st, fs_exists(fin));
    rc = synth("r", "--param kind=chair --param count=150 --param counterparts=true --param segments=64 --resume");
    digest("r", "m", h2);
    CHECK("resume after SIGTERM continues, not restarts", rc == 0 && err_has("r", "resuming:"), "exit %d", rc);
    CHECK("resumed output equals uninterrupted", !strcmp(h1, h2), "%s vs %s", h1, h2);
    digest("r", "c", h2);
    CHECK("resumed counterparts equal uninterrupted", !strcmp(h3, h2), "%s vs %s", h3, h2);
    st = interrupt_run("k", 150, 40, SIGKILL);
    rc = synth("k", "--param kind=chair --param count=150 --param counterparts=true --param segments=64 --resume");
    digest("k", "m", h2);
    CHECK("resume after SIGKILL equals uninterrupted", st == 137 && rc == 0 && !strcmp(h1, h2), "kill exit %d, resume exit %d", st, rc);
    st = interrupt_run("w", 150, 20, SIGTERM);
    rc = synth("w", "--param kind=chair --param count=150 --param counterparts=true --param segments=64");
    digest("w", "m", h2);
    CHECK("without --resume a partial run starts clean", st == 75 && rc == 0 && err_contains("w", "resuming", 0) && !strcmp(h1, h2), "exit %d", rc);

    /* bad input: exit 2, a message naming the param, nothing written */
    rc = synth("bad1", "--param count=0");
    char bad[256];
    path(bad, sizeof bad, "bad1", "m");
    CHECK("count=0 refused", rc == 2 && err_has("bad1", "param count: 0 is below the minimum 1") && !fs_exists(bad), "exit %d", rc);
    rc = synth("bad2", "--param kind=sofa");
    CHECK("unknown kind refused with the choices", rc == 2 && err_has("bad2", "'sofa' is not one of: armchair"), "exit %d", rc);
    rc = synth("bad3", "--param count=1e3");
    CHECK("non-integer count refused", rc == 2 && err_has("bad3", "expected an integer"), "exit %d", rc);
    rc = synth("bad4", "--param count=99999999999999999999");
    CHECK("huge count refused", rc == 2 && err_has("bad4", "out of the 64-bit integer range"), "exit %d", rc);

    /* allocation failures anywhere: exit 3 with a message, never a crash,
     * never a published half-written output */
    int budgets[] = {5, 60, 200, 260, 300, 350, 400, 800, 1600}, fault_ok = 1, failed_some = 0;
    for (size_t bi = 0; bi < sizeof budgets / sizeof *budgets; bi++) {
        char b[32], o[32];
        snprintf(b, sizeof b, "%d", budgets[bi]);
        snprintf(o, sizeof o, "oom%zu", bi);
        setenv("TS_FAIL_ALLOC_AFTER", b, 1);
        rc = synth(o, "--param count=20 --param counterparts=true");
        unsetenv("TS_FAIL_ALLOC_AFTER");
        path(bad, sizeof bad, o, "m");
        if (rc == 3) {
            failed_some++;
            if (!err_has(o, "out of memory") || fs_exists(bad)) fault_ok = 0;
        } else if (rc != 0) {
            fault_ok = 0;
            printf("  budget %d: exit %d\n", budgets[bi], rc);
        }
    }
    CHECK("allocation failures give exit 3 and publish nothing", fault_ok && failed_some >= 3, "ok %d, %d runs failed", fault_ok, failed_some);

    char help[512];
    snprintf(help, sizeof help, "%s/trishift-synth --help > %s/help.txt", g_bin, g_dir);
    st = system(help);
    char hp[256], *ht = NULL;
    snprintf(hp, sizeof hp, "%s/help.txt", g_dir);
    fs_read_all(hp, 1 << 20, &ht, NULL, &e);
    CHECK("--help lists params from the schema", st == 0 && ht && strstr(ht, "count") && strstr(ht, "one of: armchair, armless_chair"), "exit %d", st);
    free(ht);

    fs_rm_rf(g_dir, &e);
    return TEST_END();
}
