/* UNet forward and training step (forward, MSE, backward, Adam) against the
 * same model in PyTorch CPU, in one run, at 1 and 2 threads: guided-diffusion
 * configurations A (32x32, mult 1,2,2) and B (64x64, mult 1,2,2,4) in the
 * concat layout, and the demo-size model in concat and cross-plane modes.
 * PyTorch runs twice: with glibc's default allocator and with the settings
 * that avoid its page-fault storm (its best case). Also reported: achieved
 * GFLOP/s (forward), the best sgemm rate of the same run (the ceiling),
 * minor page faults per step and peak resident memory. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include "core/progress.h"
#include "core/rng.h"
#include "core/waitpolicy.h"
#include "nn/ops.h"
#include "nn/optim.h"
#include "nn/unet.h"
#include "bench/benchhelp.h"


typedef struct {
    const char *name;
    int B, R, C, cross, mc, levels, mult[4], n_attn, attn[2];
    int reps;
} bench_cfg;

static const bench_cfg CFGS[] = {
    {"demo_concat", 16, 32, 4, 0, 32, 2, {1, 2}, 1, {4}, 3},
    {"demo_cross", 16, 32, 4, 1, 32, 2, {1, 2}, 1, {4}, 3},
    {"A", 4, 32, 32, 0, 64, 3, {1, 2, 2}, 2, {2, 4}, 3},
    {"B", 4, 64, 32, 0, 64, 4, {1, 2, 2, 4}, 2, {4, 8}, 2},
};


static long minflt(void) {
    struct rusage u;
    getrusage(RUSAGE_SELF, &u);
    return u.ru_minflt;
}

static double peak_mb(void) {
    struct rusage u;
    getrusage(RUSAGE_SELF, &u);
    return u.ru_maxrss / 1024.0;
}

static int peer_stat(const char *name, int threads, int tuned, const char *stat, double out[4]) {
    char cmd[512];
    snprintf(cmd, sizeof cmd, "%s OPENBLAS_NUM_THREADS=1 /usr/bin/python3 tests/bench/peer_unet.py %s %d %s",
             tuned ? "MALLOC_MMAP_THRESHOLD_=33554432 MALLOC_TRIM_THRESHOLD_=17179869184 MALLOC_TOP_PAD_=268435456" : "", name, threads, stat);
    FILE *p = popen(cmd, "r");
    if (!p) return -1;
    int n = fscanf(p, "%lf %lf %lf %lf", &out[0], &out[1], &out[2], &out[3]);
    pclose(p);
    return n == 4 ? 0 : -1;
}

static int peer(const char *name, int threads, int tuned, double out[4]) { return peer_stat(name, threads, tuned, "best", out); }

/* A neighbour on the machine: one process that only spins, as a single-threaded
 * stage or another job on a shared node does. */
static pid_t neighbour_start(void) {
    pid_t pid = fork();
    if (pid == 0) {
        volatile unsigned long spin = 0;
        for (;;) spin++;
    }
    return pid;
}

static void neighbour_stop(pid_t pid) {
    if (pid <= 0) return;
    kill(pid, SIGKILL);
    waitpid(pid, NULL, 0);
}

/* training steps (forward, MSE backward, Adam): the fastest and the mean of reps after one warm-up */
static void time_steps(unet *u, t4 x, const float *t, const float *target, float *dy, size_t len, int reps, double *best, double *mean, long *faults) {
    adam_config ac = adam_defaults(1e-4f);
    *best = 1e30, *mean = 0, *faults = 0;
    for (int rep = 0; rep <= reps; rep++) {
        long f0 = minflt();
        double t0 = ts_now();
        arena_zero_grad(&u->arena);
        t4 y = unet_forward(u, x, t, NULL);
        memset(dy, 0, len * sizeof(float));
        mse_backward(dy, y.d, target, len, 1.0f);
        t4 dyt = y;
        dyt.d = dy;
        unet_backward(u, dyt);
        adam_step(u->arena.params, u->arena.grads, u->arena.m, u->arena.v, u->arena.total, &ac, rep + 1);
        double dt = ts_now() - t0;
        if (rep) {
            *faults += minflt() - f0;
            *mean += dt / reps;
            if (dt < *best) *best = dt;
        }
    }
}

/* The step rate at 2 threads beside one busy neighbour against alone, ours and
 * the peer's in the same run: how much of its rate each keeps when a core is
 * shared. The contended side runs in a fresh process started beside the
 * neighbour, which chooses its OpenMP wait policy as a stage does at its start
 * (waitpolicy.h); the peer keeps PyTorch's own. */
static void contended_line(const char *self, const char *name, unet *u, t4 x, const float *t, const float *target, float *dy, size_t len, int reps) {
    double best, alone, busy = 0;
    long faults;
    nn_set_threads(2);
    time_steps(u, x, t, target, dy, len, 3 * reps, &best, &alone, &faults);
    double pa[4] = {0}, pb[4] = {0};
    int oka = !peer_stat(name, 2, 1, "mean", pa);
    pid_t nb = neighbour_start();
    char cmd[1024];
    snprintf(cmd, sizeof cmd, "'%s' contended_%s", self, name);
    FILE *p = popen(cmd, "r");
    int okc = p && fscanf(p, "%lf", &busy) == 1;
    if (p) pclose(p);
    int okb = !peer_stat(name, 2, 1, "mean", pb);
    neighbour_stop(nb);
    printf("bench unet_%s_contended_t2 ours=%.1fms ours_alone=%.1fms ours_kept=%.2f peer=torch-tuned-malloc peer_value=%.1fms peer_alone=%.1fms "
           "peer_kept=%.2f speedup=%.2f\n",
           name, busy * 1e3, alone * 1e3, okc ? alone / busy : 0, okb ? pb[1] * 1e3 : 0, oka ? pa[1] * 1e3 : 0, oka && okb ? pa[1] / pb[1] : 0,
           okb && okc ? pb[1] / busy : 0);
    fflush(stdout);
}

int main(int argc, char **argv) {
    const char *filter = argc > 1 ? argv[1] : "";
    int contended = !strncmp(filter, "contended_", 10);
    if (contended) {
        ts_choose_wait_policy("bench_unet", 2, argv);
        static char f[64];
        snprintf(f, sizeof f, "unet_%s", filter + 10);
        filter = f;
    }
    if (strncmp("unet", filter, strlen(filter) < 4 ? strlen(filter) : 4)) return 0;
    const char *only = strlen(filter) > 5 ? filter + 5 : ""; /* unet_A, unet_demo... */
    size_t nmatch = 0;
    for (size_t k = 0; k < sizeof CFGS / sizeof *CFGS; k++) nmatch += !strncmp(only, CFGS[k].name, strlen(only));
    if (nmatch > 1) {
        /* each configuration in a process of its own, so its peak memory is its own */
        int rc = 0;
        for (size_t k = 0; k < sizeof CFGS / sizeof *CFGS; k++) {
            if (strncmp(only, CFGS[k].name, strlen(only))) continue;
            char cmd[1024];
            snprintf(cmd, sizeof cmd, "'%s' unet_%s", argv[0], CFGS[k].name);
            fflush(stdout);
            rc |= system(cmd) != 0;
        }
        return rc;
    }
    for (size_t k = 0; k < sizeof CFGS / sizeof *CFGS; k++) {
        const bench_cfg *b = &CFGS[k];
        if (only[0] && strncmp(only, b->name, strlen(only))) continue;
        unet_config c = {0};
        c.in_channels = c.out_channels = b->cross ? b->C : 3 * b->C;
        c.model_channels = b->mc, c.num_res_blocks = b->cross || !strncmp(b->name, "demo", 4) ? 1 : 2, c.levels = b->levels;
        memcpy(c.channel_mult, b->mult, sizeof b->mult);
        c.n_attention = b->n_attn;
        memcpy(c.attention_ds, b->attn, sizeof b->attn);
        c.num_head_channels = 32, c.use_scale_shift_norm = 1, c.cross = b->cross;
        unet u;
        ts_err e = {0};
        if (unet_build(&u, &c, &e)) { fprintf(stderr, "bench: %s\n", e.msg); return 1; }
        int n = b->B * (b->cross ? 3 : 1);
        t4 x = {NULL, n, c.in_channels, b->R, b->R};
        size_t len = t4_len(x);
        x.d = malloc(len * sizeof(float));
        float *target = malloc(len * sizeof(float)), *dy = malloc(len * sizeof(float)), *t = malloc((size_t)b->B * sizeof(float));
        ts_rng r;
        rng_seed(&r, 1);
        for (size_t i = 0; i < len; i++) x.d[i] = (float)rng_normal(&r), target[i] = (float)rng_normal(&r);
        for (int i = 0; i < b->B; i++) t[i] = (float)rng_range(&r, 0, 1000);
        size_t nparams = 0;
        for (size_t i = 0; i < u.arena.np; i++) nparams += u.arena.p[i].n;
        if (contended) {
            /* the child of contended_line: the mean contended step, on stdout */
            double best, mean;
            long faults;
            nn_set_threads(2);
            time_steps(&u, x, t, target, dy, len, 3 * b->reps, &best, &mean, &faults);
            printf("%.9f\n", mean);
            return 0;
        }
        for (int threads = 1; threads <= 2; threads++) {
            nn_set_threads(threads);
            double cb = sgemm_gflops(1024, GEMM_OPENBLAS), cd = sgemm_gflops(1024, GEMM_DNNL), ceiling = cb > cd ? cb : cd;
            unet_forward(&u, x, t, NULL); /* warm-up: buffers reach their size */
            double tf = 1e30, flops = 0;
            for (int rep = 0; rep < b->reps; rep++) {
                double f0 = nn_forward_flops, t0 = ts_now();
                unet_forward(&u, x, t, NULL);
                double dt = ts_now() - t0;
                flops = nn_forward_flops - f0;
                if (dt < tf) tf = dt;
            }
            double tstep, tmean;
            long faults;
            time_steps(&u, x, t, target, dy, len, b->reps, &tstep, &tmean, &faults);
            double pt[4] = {0}, pd[4] = {0};
            int ok = !peer(b->name, threads, 1, pt), okd = !peer(b->name, threads, 0, pd);
            printf("bench unet_%s_forward_t%d ours=%.1fms peer=torch-tuned-malloc peer_value=%.1fms speedup=%.2f gflops=%.1f sgemm_gflops=%.0f "
                   "params=%.2fM gflop=%.2f\n",
                   b->name, threads, tf * 1e3, ok ? pt[0] * 1e3 : 0, ok ? pt[0] / tf : 0, flops / tf * 1e-9, ceiling, nparams * 1e-6, flops * 1e-9);
            printf("bench unet_%s_step_t%d ours=%.1fms peer=torch-tuned-malloc peer_value=%.1fms speedup=%.2f faults_per_step=%ld peer_faults=%.0f "
                   "peak_mb=%.0f peer_peak_mb=%.0f\n",
                   b->name, threads, tstep * 1e3, ok ? pt[1] * 1e3 : 0, ok ? pt[1] / tstep : 0, faults / b->reps, ok ? pt[2] : 0, peak_mb(),
                   ok ? pt[3] : 0);
            printf("bench unet_%s_step_t%d_vs_default_malloc ours=%.1fms peer=torch-default-malloc peer_value=%.1fms speedup=%.2f peer_faults=%.0f\n",
                   b->name, threads, tstep * 1e3, okd ? pd[1] * 1e3 : 0, okd ? pd[1] / tstep : 0, okd ? pd[2] : 0);
            fflush(stdout);
        }
        if (!strcmp(b->name, "demo_cross")) contended_line(argv[0], b->name, &u, x, t, target, dy, len, b->reps);
        unet_free(&u);
        free(x.d), free(target), free(dy), free(t);
    }
    return 0;
}
