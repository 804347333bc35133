/* Core library: sha256 against FIPS vectors, RNG determinism and moments,
 * YAML positions and refusals, param canonicalisation, the stage command
 * line, metrics and TSV files, atomic writes. */
#include <math.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "core/contract.h"
#include "core/fsutil.h"
#include "core/metrics.h"
#include "core/progress.h"
#include "core/rng.h"
#include "core/rejects.h"
#include "core/schema.h"
#include "core/setloop.h"
#include "core/sha256.h"
#include "core/stage.h"
#include "core/tsv.h"
#include "core/ytree.h"
#include "testhelp.h"

static void test_sha256(void) {
    char hex[65];
    sha256_hex("", 0, hex);
    CHECK("sha256 empty", !strcmp(hex, "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"), "got %s", hex);
    sha256_hex("abc", 3, hex);
    CHECK("sha256 abc", !strcmp(hex, "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"), "got %s", hex);
    const char *two = "abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq";
    sha256_hex(two, strlen(two), hex);
    CHECK("sha256 two blocks", !strcmp(hex, "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1"), "got %s", hex);
    /* a million 'a' fed in odd-sized pieces exercises the buffering */
    sha256_ctx c;
    sha256_init(&c);
    char buf[997];
    memset(buf, 'a', sizeof buf);
    size_t left = 1000000;
    while (left) { size_t n = left < sizeof buf ? left : sizeof buf; sha256_update(&c, buf, n); left -= n; }
    uint8_t d[32];
    sha256_final(&c, d);
    sha256_to_hex(d, hex);
    CHECK("sha256 million a", !strcmp(hex, "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0"), "got %s", hex);
    /* fields are length-prefixed: ("ab","c") != ("a","bc") */
    char h1[65], h2[65];
    uint8_t d1[32], d2[32];
    sha256_init(&c); sha256_field(&c, "ab"); sha256_field(&c, "c"); sha256_final(&c, d1); sha256_to_hex(d1, h1);
    sha256_init(&c); sha256_field(&c, "a"); sha256_field(&c, "bc"); sha256_final(&c, d2); sha256_to_hex(d2, h2);
    CHECK("sha256 fields are unambiguous", strcmp(h1, h2) != 0, "both %s", h1);
}

static void test_rng(void) {
    ts_rng a, b;
    rng_stream(&a, 42, 7);
    rng_stream(&b, 42, 7);
    int same = 1;
    for (int i = 0; i < 1000; i++) same &= rng_u64(&a) == rng_u64(&b);
    CHECK("rng same stream same numbers", same, "streams diverged");
    rng_stream(&b, 42, 8);
    CHECK("rng other stream differs", rng_u64(&a) != rng_u64(&b), "streams 7 and 8 agree");
    /* xoshiro256** reference: state {1,2,3,4} gives 11520, 0, 1509978240, 1215971899390074240 */
    ts_rng x = {{1, 2, 3, 4}, 0, 0};
    uint64_t r0 = rng_u64(&x), r1 = rng_u64(&x), r2 = rng_u64(&x), r3 = rng_u64(&x);
    CHECK("xoshiro256** reference sequence", r0 == 11520 && r1 == 0 && r2 == 1509978240ULL && r3 == 1215971899390074240ULL,
          "got %llu %llu %llu %llu", (unsigned long long)r0, (unsigned long long)r1, (unsigned long long)r2, (unsigned long long)r3);
    rng_seed(&a, 1);
    double s = 0, s2 = 0, u = 0;
    int n = 200000, lo = 0, hi = 0;
    for (int i = 0; i < n; i++) {
        double z = rng_normal(&a);
        s += z; s2 += z * z;
        u += rng_uniform(&a);
        int k = rng_int(&a, 3, 5);
        lo += k == 3; hi += k == 5;
        if (k < 3 || k > 5) { lo = -1000000; break; }
    }
    CHECK_NEAR("rng normal mean", s / n, 0.0, 0.01);
    CHECK_NEAR("rng normal variance", s2 / n, 1.0, 0.02);
    CHECK_NEAR("rng uniform mean", u / n, 0.5, 0.005);
    CHECK("rng_int stays in range and hits both ends", lo > n / 3 - 2000 && hi > n / 3 - 2000, "lo %d hi %d", lo, hi);
    /* the state is the struct: a copy continues identically */
    ts_rng c1 = a, c2 = a;
    CHECK("rng state copy continues identically", rng_normal(&c1) == rng_normal(&c2), "copies diverged");
}

static int yaml_error_n(const char *text, size_t len, const char *want, int line, int col) {
    ytdoc d;
    ts_err e = {0};
    int rc = yt_load_string(&d, "t.yaml", text, len, &e);
    yt_free(&d);
    char pos[64];
    snprintf(pos, sizeof pos, "t.yaml:%d:%d", line, col);
    int ok = rc == TS_EINPUT && strstr(e.msg, want) && (line == 0 || strstr(e.msg, pos));
    if (!ok) printf("  message was: %s\n", e.msg);
    return ok;
}

static int yaml_error(const char *text, const char *want, int line, int col) { return yaml_error_n(text, strlen(text), want, line, col); }

static void test_yaml(void) {
    ytdoc d;
    ts_err e = {0};
    const char *t = "a: 1\nb:\n  c: [x, y]\n  d: 'q'\n";
    int rc = yt_load_string(&d, "t.yaml", t, strlen(t), &e);
    CHECK("yaml parses", rc == 0 && d.root && d.root->kind == YT_MAP, "%s", e.msg);
    const ytnode *b = yt_get(d.root, "b"), *c = yt_get(b, "c"), *dd = yt_get(b, "d");
    CHECK("yaml positions", c && c->line == 3 && c->col == 6 && c->kind == YT_SEQ && c->n == 2, "c at %d:%d", c ? c->line : -1, c ? c->col : -1);
    CHECK("yaml quoted scalar is not plain", dd && !dd->plain && !strcmp(dd->str, "q"), "plain=%d", dd ? dd->plain : -1);
    yt_free(&d);
    CHECK("yaml duplicate key refused", yaml_error("a: 1\na: 2\n", "duplicate key 'a'", 2, 1), "-");
    CHECK("yaml alias refused", yaml_error("a: &x [1]\nb: *x\n", "aliases", 2, 4), "-");
    CHECK("yaml syntax error has position", yaml_error("a: [1, 2\nb: 3\n", "invalid YAML", 0, 0), "-");
    CHECK("yaml two documents refused", yaml_error("a: 1\n---\nb: 2\n", "more than one YAML document", 0, 0), "-");
    CHECK("yaml binary garbage refused", yaml_error_n("\x7f\x45LF\x02\x01\x01\x00\x00\x00\x9c\xfe", 12, "not a text file", 0, 0), "-");
    char deep[400];
    size_t k = 0;
    for (int i = 0; i < 100; i++) deep[k++] = '[';
    deep[k] = 0;
    CHECK("yaml nesting bound", yaml_error(deep, "", 0, 0), "-");
    rc = yt_load_string(&d, "t.yaml", "", 0, &e);
    CHECK("yaml empty document is NULL root", rc == 0 && d.root == NULL, "rc %d", rc);
    yt_free(&d);
}

static const char *SCHEMA =
    "stage: demo\nversion: 3\nsummary: a test stage\nresumable: true\n"
    "inputs:\n  meshes: {kind: meshset, doc: shapes}\n  decoder: {kind: model, optional: true}\n"
    "outputs:\n  planes: {kind: planes}\n"
    "params:\n"
    "  count: {type: int, default: 4, min: 1, max: 100}\n"
    "  lr: {type: float, default: 0.001, min: 0}\n"
    "  on: {type: bool, default: false}\n"
    "  mode: {type: string, default: a, choices: [a, b]}\n"
    "  mult: {type: int_list, default: [1, 2, 2], min: 1}\n"
    "  name: {type: string}\n";

static int canon_is(const stage_schema *s, const char *param, const char *in, const char *want) {
    char out[256], why[256];
    int rc = param_canon(schema_param(s, param), in, out, sizeof out, why, sizeof why);
    if (want == NULL) return rc == TS_EINPUT;
    if (rc || strcmp(out, want)) { printf("  %s=%s gave rc %d '%s' (%s)\n", param, in, rc, out, why); return 0; }
    return 1;
}

static void test_schema(void) {
    stage_schema s;
    ts_err e = {0};
    int rc = schema_load_string(&s, "demo.yaml", SCHEMA, &e);
    CHECK("schema loads", rc == 0 && s.version == 3 && s.resumable && s.nin == 2 && s.nparams == 6, "%s", e.msg);
    if (rc) return;
    CHECK("schema list default canonical", !strcmp(schema_param(&s, "mult")->def, "1,2,2"), "got %s", schema_param(&s, "mult")->def);
    CHECK("schema float default shortest", !strcmp(schema_param(&s, "lr")->def, "0.001"), "got %s", schema_param(&s, "lr")->def);
    CHECK("schema required param has no default", schema_param(&s, "name")->def == NULL, "-");
    CHECK("canon int", canon_is(&s, "count", " 7 ", "7") && canon_is(&s, "count", "+7", "7"), "-");
    CHECK("canon int rejects text", canon_is(&s, "count", "seven", NULL) && canon_is(&s, "count", "7.5", NULL), "-");
    CHECK("canon int range", canon_is(&s, "count", "0", NULL) && canon_is(&s, "count", "101", NULL) && canon_is(&s, "count", "100", "100"), "-");
    CHECK("canon int overflow", canon_is(&s, "count", "99999999999999999999999", NULL), "-");
    CHECK("canon float", canon_is(&s, "lr", "1e-3", "0.001") && canon_is(&s, "lr", "0.10", "0.1"), "-");
    CHECK("canon float rejects nan, inf, negative", canon_is(&s, "lr", "nan", NULL) && canon_is(&s, "lr", "inf", NULL) && canon_is(&s, "lr", "-1", NULL), "-");
    CHECK("canon float huge", canon_is(&s, "lr", "1e999", NULL), "-");
    CHECK("canon bool", canon_is(&s, "on", "yes", "true") && canon_is(&s, "on", "False", "false") && canon_is(&s, "on", "maybe", NULL), "-");
    CHECK("canon choices", canon_is(&s, "mode", "b", "b") && canon_is(&s, "mode", "c", NULL), "-");
    CHECK("canon list forms", canon_is(&s, "mult", "[1, 2,4]", "1,2,4") && canon_is(&s, "mult", "(1,2)", "1,2") && canon_is(&s, "mult", "1", "1"), "-");
    CHECK("canon list rejects bad items", canon_is(&s, "mult", "1,x", NULL) && canon_is(&s, "mult", "0,1", NULL) && canon_is(&s, "mult", "[]", NULL), "-");
    schema_free(&s);
    rc = schema_load_string(&s, "bad.yaml", "stage: x\nversion: 1\nparams:\n  n: {type: integer}\n", &e);
    CHECK("schema rejects unknown type with position", rc == TS_EINPUT && strstr(e.msg, "bad.yaml:4:6") && strstr(e.msg, "needs a type"), "%s", e.msg);
    ts_err_clear(&e);
    rc = schema_load_string(&s, "bad.yaml", "stage: x\nversion: 1\nparams:\n  n: {type: int, default: 5, max: 3}\n", &e);
    CHECK("schema rejects default out of range", rc == TS_EINPUT && strstr(e.msg, "default of param 'n'"), "%s", e.msg);
}

static int run_args(stage_ctx *s, ts_err *e, const char *const *args, int n) {
    char *argv[32];
    argv[0] = "trishift-demo";
    for (int i = 0; i < n; i++) argv[i + 1] = (char *)args[i];
    ts_err_clear(e);
    int rc = stage_begin(s, n + 1, argv, "trishift-demo", SCHEMA, e);
    return rc;
}

/* Every flag the runner builds (through the contract's builder) parses back,
 * through the stages' parser, to the values it was built from. */
static const char *SCHEMA_SHARDED =
    "stage: shardy\nversion: 1\nresumable: true\nranks: true\nshards: head\n"
    "inputs:\n  meshes: {kind: meshset}\n  extra: {kind: meshset, optional: true}\n"
    "outputs:\n  planes: {kind: planes}\n"
    "params:\n  count: {type: int, default: 4, min: 1}\n  name: {type: string}\n";

static void test_contract_round_trip(void) {
    char shard[3][32];
    contract_shard_value(shard[0], sizeof shard[0], CONTRACT_SHARD_HEAD, 0, 4);
    contract_shard_value(shard[1], sizeof shard[1], CONTRACT_SHARD_PART, 2, 4);
    contract_shard_value(shard[2], sizeof shard[2], CONTRACT_SHARD_MERGE, 0, 4);
    CHECK("contract: the --shard values of a head, share 2 and merge of 4", !strcmp(shard[0], "head/4") && !strcmp(shard[1], "2/4") && !strcmp(shard[2], "merge/4"),
          "%s %s %s", shard[0], shard[1], shard[2]);
    for (int role = 0; role < 3; role++) {
        strvec av = {0};
        strvec_push(&av, "trishift-shardy");
        const char *made = "0123456789abcdef0123456789abcdef0123456789abcdef0123456789abcdef/evaluate@full";
        contract_push_kv(&av, CF_IN, "meshes", "/in/a");
        contract_push_kv(&av, CF_IN_STEP, "meshes", made);
        contract_push_kv(&av, CF_IN, "extra", "/in/b");
        if (role != 0) contract_push_kv(&av, CF_SHARD_HEAD, "planes", "/head/planes");
        if (role == 2)
            for (int k = 0; k < 4; k++) {
                char p[32];
                snprintf(p, sizeof p, "/share%d/planes", k);
                contract_push_kv(&av, CF_SHARD_PART, "planes", p);
            }
        contract_push(&av, CF_SHARD, shard[role]);
        contract_push_kv(&av, CF_OUT, "planes", "/out/planes");
        contract_push_kv(&av, CF_PARAM, "count", "7");
        contract_push_kv(&av, CF_PARAM, "name", "a=b c");
        contract_push(&av, CF_WORK, "/tmp/ts-contract-work");
        contract_push(&av, CF_METRICS, "/tmp/ts-contract-work/metrics.yaml");
        contract_push(&av, CF_PROGRESS, "lines");
        contract_push_int(&av, CF_THREADS, 3);
        contract_push_flag(&av, CF_RESUME);
        contract_push_int(&av, CF_RANKS, 2);
        stage_ctx s;
        ts_err e = {0};
        int rc = strvec_ok(&av) ? stage_begin(&s, (int)av.n, av.v, "trishift-shardy", SCHEMA_SHARDED, &e) : -1;
        int want_role = role == 0 ? SHARD_HEAD : role == 1 ? SHARD_PART : SHARD_MERGE;
        int same = rc == 0 && !strcmp(stage_in(&s, "meshes"), "/in/a") && !strcmp(stage_in(&s, "extra"), "/in/b") && !strcmp(stage_out(&s, "planes"), "/out/planes") &&
                   stage_int(&s, "count") == 7 && !strcmp(stage_str(&s, "name"), "a=b c") && s.work && !strcmp(s.work, "/tmp/ts-contract-work") &&
                   s.metrics_path && !strcmp(s.metrics_path, "/tmp/ts-contract-work/metrics.yaml") && s.progress == PROG_LINES && s.threads == 3 && s.resume && s.ranks == 2 &&
                   s.shard_role == want_role && s.shard_n == 4 && (role != 1 || s.shard_i == 2) &&
                   (role == 0 || (s.shard_head[0] && !strcmp(s.shard_head[0], "/head/planes"))) && (role != 2 || s.shard_nparts[0] == 4);
        char key[65], step[64];
        same = same && stage_in_step(&s, "meshes", 0, key, step, sizeof step) && !strncmp(key, made, 64) && strlen(key) == 64 &&
               !strcmp(step, "evaluate@full") && !stage_in_step(&s, "meshes", 1, key, step, sizeof step) && !stage_in_step(&s, "extra", 0, key, step, sizeof step);
        char what[160];
        snprintf(what, sizeof what, "contract: a %s's argv from the builder (%zu arguments, every flag) parses back to its values",
                 role == 0 ? "head" : role == 1 ? "share" : "merge", av.n);
        CHECK(what, same, "rc %d: %s", rc, e.msg);
        if (rc == 0) stage_finish(&s, TS_OK, &e);
        strvec_clear(&av);
    }
    {
        stage_ctx s;
        ts_err e = {0};
        const char *bad[] = {"--in", "meshes=/m", "--in-step", "meshes=abc/evaluate", "--out", "planes=/p"};
        int rc = run_args(&s, &e, bad, 6);
        CHECK("contract: --in-step without a 64-digit key is bad input naming the flag", rc == TS_EINPUT && strstr(e.msg, "--in-step meshes=abc/evaluate") &&
              strstr(e.msg, "64-digit key"), "rc %d: %s", rc, e.msg);
    }
    int every = 1;
    for (int f = 0; f < CF_COUNT; f++) every = every && contract_find(contract_name((contract_flag)f)) && (int)contract_find(contract_name((contract_flag)f))->flag == f;
    CHECK("contract: every flag's name finds that flag (one table for the builder and the parser)", every && contract_find("-h")->flag == CF_HELP && !contract_find("--thread"),
          "-");
}

static const char *names_at(const void *set, size_t i) { return ((const char *const *)set)[i]; }

/* the classifier's and the judge's class list, one function for both */
static void test_class_names(void) {
    const char *doms[] = {"table", "chair", "table", "sofa", "chair"};
    char out[4][64];
    int n = ts_class_names("", names_at, doms, 5, out, 4);
    CHECK("ts_class_names: every distinct domain in order of first appearance", n == 3 && !strcmp(out[0], "table") && !strcmp(out[1], "chair") && !strcmp(out[2], "sofa"),
          "%d", n);
    n = ts_class_names(" sofa, chair ", names_at, doms, 5, out, 4);
    CHECK("ts_class_names: the param's names, trimmed, when it is given", n == 2 && !strcmp(out[0], "sofa") && !strcmp(out[1], "chair"), "%d", n);
    CHECK("ts_class_names: more domains than the cap is -1 (an error, not a silent cut)", ts_class_names("", names_at, doms, 5, out, 2) == -1, "-");
}

static void test_stage_args(void) {
    stage_ctx s;
    ts_err e = {0};
    const char *ok[] = {"--in", "meshes=/m", "--out", "planes=/p", "--param", "count=9", "--param", "name=x", "--threads", "2", "--progress", "none"};
    int rc = run_args(&s, &e, ok, 12);
    CHECK("stage args parse", rc == 0 && !strcmp(stage_in(&s, "meshes"), "/m") && stage_in(&s, "decoder") == NULL && stage_int(&s, "count") == 9 &&
          fabs(stage_float(&s, "lr") - 0.001) < 1e-12 && s.threads == 2 && s.progress == PROG_NONE && !stage_bool(&s, "on"),
          "%s", e.msg);
    CHECK("stage list param", !strcmp(stage_str(&s, "mult"), "1,2,2"), "got %s", stage_str(&s, "mult"));
    stage_finish(&s, TS_OK, &e);
    struct { const char *args[8]; int n; const char *want; } bad[] = {
        {{"--in", "meshes=/m", "--out", "planes=/p"}, 4, "param name is required"},
        {{"--in", "meshes=/m", "--param", "name=x"}, 4, "output planes is required"},
        {{"--out", "planes=/p", "--param", "name=x"}, 4, "input meshes (meshset) is required"},
        {{"--in", "mesh=/m", "--out", "planes=/p", "--param", "name=x"}, 6, "has no input named 'mesh' (it has: meshes, decoder)"},
        {{"--in", "meshes=/m", "--out", "planes=/p", "--param", "cnt=3"}, 6, "unknown param 'cnt'"},
        {{"--in", "meshes=/m", "--out", "planes=/p", "--param", "count=0"}, 6, "param count: 0 is below the minimum 1"},
        {{"--in", "meshes=/m", "--out", "planes=/p", "--frobnicate"}, 5, "unknown argument '--frobnicate'"},
        {{"--in", "meshes"}, 2, "--in expects NAME=VALUE"},
        {{"--threads", "0"}, 2, "--threads: expected 1..1024"},
        {{"--param"}, 1, "--param needs a value"},
    };
    for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
        rc = run_args(&s, &e, bad[i].args, bad[i].n);
        char name[128];
        snprintf(name, sizeof name, "stage args refuse: %s", bad[i].want);
        CHECK(name, rc == TS_EINPUT && strstr(e.msg, bad[i].want), "rc %d msg '%s'", rc, e.msg);
        stage_finish(&s, TS_OK, &e);
    }
    /* --params file, overridden by --param; errors name file:line:col */
    char dir[] = "/tmp/ts-core-XXXXXX";
    if (!mkdtemp(dir)) { CHECK("a temporary folder", 0, "mkdtemp failed for %s", dir); return; }
    char pf[256];
    snprintf(pf, sizeof pf, "%s/p.yaml", dir);
    ts_err fe = {0};
    fs_write_atomic(pf, "count: 5\nname: fromfile\nmult: [3, 4]\n", strlen("count: 5\nname: fromfile\nmult: [3, 4]\n"), &fe);
    const char *withfile[] = {"--in", "meshes=/m", "--out", "planes=/p", "--params", pf, "--param", "count=6"};
    rc = run_args(&s, &e, withfile, 8);
    CHECK("params file then --param override", rc == 0 && stage_int(&s, "count") == 6 && !strcmp(stage_str(&s, "name"), "fromfile") &&
          !strcmp(stage_str(&s, "mult"), "3,4"), "%s", e.msg);
    stage_finish(&s, TS_OK, &e);
    fs_write_atomic(pf, "name: a\ncount: lots\n", strlen("name: a\ncount: lots\n"), &fe);
    const char *badfile[] = {"--in", "meshes=/m", "--out", "planes=/p", "--params", pf};
    rc = run_args(&s, &e, badfile, 6);
    char want[300];
    snprintf(want, sizeof want, "%s:2:1", pf);
    CHECK("params file error names file:line:col", rc == TS_EINPUT && strstr(e.msg, want) && strstr(e.msg, "expected an integer"), "%s", e.msg);
    stage_finish(&s, TS_OK, &e);
    fs_rm_rf(dir, &fe);
}

static void test_files(void) {
    char dir[] = "/tmp/ts-core-XXXXXX";
    if (!mkdtemp(dir)) { CHECK("a temporary folder", 0, "mkdtemp failed for %s", dir); return; }
    ts_err e = {0};
    char p[256];
    snprintf(p, sizeof p, "%s/m.yaml", dir);
    ts_metrics m;
    metrics_init(&m);
    metrics_int(&m, "shapes", 3);
    metrics_num(&m, "iou", 0.5);
    metrics_str(&m, "worst", "a\"b");
    const char *cols[] = {"id", "v"};
    metrics_table(&m, "items", cols, 2);
    const char *row[] = {"x", "1"};
    metrics_row(&m, row, 2);
    int rc = metrics_write(&m, p, &e);
    metrics_free(&m);
    ytdoc d;
    rc |= yt_load_file(&d, p, &e);
    const ytnode *rows = yt_get(yt_get(yt_get(d.root, "tables"), "items"), "rows");
    CHECK("metrics.yaml reads back as YAML", rc == 0 && !strcmp(yt_get(d.root, "shapes")->str, "3") && !strcmp(yt_get(d.root, "worst")->str, "a\"b") &&
          rows && rows->n == 1 && !strcmp(rows->items[0]->items[0]->str, "x"), "%s", e.msg);
    yt_free(&d);
    snprintf(p, sizeof p, "%s/t.tsv", dir);
    fs_write_atomic(p, "id\tn\na\t1\nb\t2\n", strlen("id\tn\na\t1\nb\t2\n"), &e);
    tsv_table t;
    rc = tsv_read(&t, p, &e);
    CHECK("tsv reads", rc == 0 && t.nrows == 2 && tsv_col(&t, "n") == 1 && !strcmp(t.rows[1][1], "2"), "%s", e.msg);
    tsv_free(&t);
    fs_write_atomic(p, "id\tn\na\t1\tx\n", strlen("id\tn\na\t1\tx\n"), &e);
    rc = tsv_read(&t, p, &e);
    CHECK("tsv ragged row refused with line", rc == TS_EINPUT && strstr(e.msg, "line 2 has 3 fields"), "%s", e.msg);
    /* tree digests change with content, not with readdir order */
    char sub[300], h1[65], h2[65], h3[65];
    snprintf(sub, sizeof sub, "%s/tree", dir);
    fs_mkdir_p(sub, &e);
    snprintf(p, sizeof p, "%s/tree/b", dir); fs_write_atomic(p, "2", strlen("2"), &e);
    snprintf(p, sizeof p, "%s/tree/a", dir); fs_write_atomic(p, "1", strlen("1"), &e);
    fs_tree_sha256(sub, h1, &e);
    fs_tree_sha256(sub, h2, &e);
    fs_write_atomic(p, "3", strlen("3"), &e);
    fs_tree_sha256(sub, h3, &e);
    CHECK("tree digest stable and content-sensitive", !strcmp(h1, h2) && strcmp(h1, h3), "%s %s %s", h1, h2, h3);
    /* an aborted atomic write leaves nothing behind */
    fs_atomic a;
    snprintf(p, sizeof p, "%s/never", dir);
    fs_atomic_open(&a, p, &e);
    fputs("partial", a.f);
    fs_atomic_abort(&a);
    fs_list l;
    fs_walk(dir, &l, &e);
    int leftovers = 0;
    for (size_t i = 0; i < l.n; i++) leftovers += strstr(l.paths[i], "never") != NULL;
    fs_list_free(&l);
    CHECK("aborted atomic write leaves no file", leftovers == 0 && !fs_exists(p), "%d leftovers", leftovers);
    fs_rm_rf(dir, &e);
    CHECK("rm -rf removes the tree", !fs_exists(dir), "still there");
}

/* a resumed run's rate is its own: items finished before the resume do not count */
static void test_progress_rate(void) {
    ts_progress p;
    progress_begin(&p, PROG_NONE, "t", "item", 100);
    progress_skip(&p, 50); /* an earlier run did 50 */
    p.tbase = 10.0;        /* the skip at t = 10 s; then 10 items in 20 s */
    p.done = 60;
    double r = progress_rate(&p, 30.0);
    CHECK("progress: after a resume at 50 of 100, 10 items in 20 s is 0.5/s (not 60 over the run's time)", fabs(r - 0.5) < 1e-12, "%.6g", r);
    ts_progress q;
    progress_begin(&q, PROG_NONE, "t", "step", 1000);
    progress_update(&q, 700, NULL); /* a resumed training loop's first update: its base */
    q.tbase = 5.0;
    q.done = 710;
    r = progress_rate(&q, 7.0);
    CHECK("progress: the first update is the base (a loop resumed at step 700 runs 10 steps in 2 s: 5/s)", fabs(r - 5.0) < 1e-12, "%.6g", r);
    CHECK("progress: no rate before there is one", progress_rate(&q, 5.0) == 0, "%.6g", progress_rate(&q, 5.0));
}

/* a rename across filesystems (/dev/shm is tmpfs, /tmp is not, on the
 * machines this runs on) says cross-device and what it needs */
static void test_cross_device(void) {
    struct stat a, b;
    if (stat("/dev/shm", &a) || stat("/tmp", &b) || a.st_dev == b.st_dev) {
        CHECK("cross-device rename: /dev/shm and /tmp are on different filesystems here", 0, "cannot test the cross-device message");
        return;
    }
    char src[64] = "/dev/shm/ts-xdev-XXXXXX", dst[64];
    int fd = mkstemp(src);
    if (fd >= 0) close(fd);
    snprintf(dst, sizeof dst, "/tmp/ts-xdev-%ld", (long)getpid());
    ts_err e = {0};
    int rc = fs_rename_durable(src, dst, &e);
    CHECK("a rename across filesystems fails saying cross-device, and that work and store need one filesystem", rc != 0 && strstr(e.msg, "cross-device") &&
          strstr(e.msg, "one filesystem"), "rc %d: %s", rc, e.msg);
    unlink(src), unlink(dst);
}

/* The set loop with items worked on several at once (set_loop.work) must
 * record what the serial loop records, in the same order: ten items, item 2
 * finished by an earlier run, item 5 rejected, every work call 20 ms long so
 * that the slots overlap; and after a failure, the items before it recorded
 * and none after. */
typedef struct {
    int fail_at;              /* the item whose work fails; -1: none */
    int order[16], n;         /* the items recorded, in the order recorded */
    int slot_item[4];         /* the item each slot holds until recorded */
    atomic_int running, most; /* work calls running now, and the most at once */
} loop_probe;

static const char *lp_id(void *ctx, size_t i) {
    static const char *ids[] = {"i0", "i1", "i2", "i3", "i4", "i5", "i6", "i7", "i8", "i9"};
    (void)ctx;
    return ids[i];
}
static int lp_earlier(void *ctx, size_t i) { (void)ctx; return i == 2; }
static int lp_do(loop_probe *P, size_t i, char *why, size_t cap, ts_err *err) {
    int now = atomic_fetch_add(&P->running, 1) + 1, m = atomic_load(&P->most);
    while (now > m && !atomic_compare_exchange_weak(&P->most, &m, now)) {}
    usleep(20000);
    atomic_fetch_sub(&P->running, 1);
    if ((int)i == P->fail_at) return ts_fail(err, TS_EINTERNAL, "item %zu failed", i);
    if (i == 5) snprintf(why, cap, "item 5 is bad");
    return TS_OK;
}
static int lp_work(void *ctx, size_t i, int slot, char *why, size_t cap, ts_err *err) {
    loop_probe *P = ctx;
    P->slot_item[slot] = (int)i;
    return lp_do(P, i, why, cap, err);
}
static int lp_record(void *ctx, size_t i, int slot, ts_err *err) {
    loop_probe *P = ctx;
    if (P->slot_item[slot] != (int)i) return ts_fail(err, TS_EINTERNAL, "slot %d holds item %d, not %zu", slot, P->slot_item[slot], i);
    P->order[P->n++] = (int)i;
    return TS_OK;
}
static int lp_process(void *ctx, size_t i, char *why, size_t cap, ts_err *err) {
    loop_probe *P = ctx;
    int rc = lp_do(P, i, why, cap, err);
    if (!rc && !why[0]) P->order[P->n++] = (int)i;
    return rc;
}

static int run_probe_loop(loop_probe *P, int slots, int fail_at, const char *dir, size_t *kept, size_t *rejected, ts_err *e) {
    memset(P, 0, sizeof *P);
    P->fail_at = fail_at;
    stage_ctx S;
    memset(&S, 0, sizeof S);
    S.progress = PROG_NONE;
    rejects rej;
    ts_err_clear(e);
    int rc = rejects_begin(&rej, "test", dir, 0, -1, e);
    if (rc) return rc;
    set_loop L = {&S, "test", "item", 10, &rej, P, lp_id, lp_id, lp_earlier, slots ? NULL : lp_process, NULL, 0, 0,
                  slots, slots ? lp_work : NULL, slots ? lp_record : NULL};
    rc = set_loop_run(&L, e);
    *kept = L.kept, *rejected = rej.n;
    rejects_free(&rej);
    return rc;
}

static void test_set_loop(void) {
    char dir[] = "/tmp/ts_setloop_XXXXXX";
    if (!mkdtemp(dir)) { CHECK("set loop: a scratch folder", 0, "mkdtemp failed"); return; }
    static const int want[] = {0, 1, 3, 4, 6, 7, 8, 9};
    ts_err e = {0};
    loop_probe serial, at_once;
    size_t kept_s, rej_s, kept_b, rej_b;
    int rc_s = run_probe_loop(&serial, 0, -1, dir, &kept_s, &rej_s, &e);
    int rc_b = run_probe_loop(&at_once, 3, -1, dir, &kept_b, &rej_b, &e);
    int same = rc_s == 0 && rc_b == 0 && serial.n == 8 && at_once.n == 8;
    for (int k = 0; same && k < 8; k++) same = serial.order[k] == want[k] && at_once.order[k] == want[k];
    CHECK("set loop, three items at once: the serial loop's records in input order (earlier item and reject left out)", same,
          "rc %d / %d (%s), %d / %d recorded", rc_s, rc_b, e.msg, serial.n, at_once.n);
    CHECK("... the same kept and rejected counts", kept_s == 9 && kept_b == 9 && rej_s == 1 && rej_b == 1, "kept %zu / %zu, rejected %zu / %zu", kept_s,
          kept_b, rej_s, rej_b);
    CHECK("... and the work ran three at once (the serial loop one at a time)", atomic_load(&at_once.most) == 3 && atomic_load(&serial.most) == 1,
          "at most %d at once (serial %d)", atomic_load(&at_once.most), atomic_load(&serial.most));
    int rc_f = run_probe_loop(&at_once, 3, 4, dir, &kept_b, &rej_b, &e);
    CHECK("set loop: a failing item's error ends the loop, the items before it recorded, none after", rc_f == TS_EINTERNAL &&
          strstr(e.msg, "item 4 failed") && at_once.n == 3 && at_once.order[2] == 3, "rc %d (%s), %d recorded", rc_f, e.msg, at_once.n);
    char cmd[128];
    snprintf(cmd, sizeof cmd, "rm -rf %s", dir);
    if (system(cmd)) printf("  could not remove %s\n", dir);
}

int main(void) {
    TEST_BEGIN();
    test_progress_rate();
    test_cross_device();
    test_sha256();
    test_rng();
    test_yaml();
    test_schema();
    test_stage_args();
    test_contract_round_trip();
    test_class_names();
    test_files();
    test_set_loop();
    return TEST_END();
}
