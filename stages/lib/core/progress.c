#include "core/progress.h"

#include <stdio.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

double ts_now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int progress_parse_mode(const char *s, prog_mode *m) {
    static const char *names[] = {"auto", "bar", "lines", "none"};
    for (int i = 0; i < 4; i++)
        if (!strcmp(s, names[i])) { *m = (prog_mode)i; return 0; }
    return -1;
}

void progress_begin(ts_progress *p, prog_mode mode, const char *stage, const char *unit, long total) {
    memset(p, 0, sizeof *p);
    if (mode == PROG_AUTO) mode = isatty(STDERR_FILENO) ? PROG_BAR : PROG_LINES;
    p->mode = mode;
    snprintf(p->stage, sizeof p->stage, "%s", stage);
    snprintf(p->unit, sizeof p->unit, "%s", unit);
    p->total = total;
    p->t0 = ts_now();
    p->last_emit = -1e9;
}

double progress_rate(const ts_progress *p, double now) {
    return p->based && p->done > p->base && now > p->tbase ? (double)(p->done - p->base) / (now - p->tbase) : 0;
}

void progress_skip(ts_progress *p, long done) {
    p->done = p->base = done;
    p->tbase = ts_now();
    p->based = 1;
}

static void emit(ts_progress *p, const char *extra, int final) {
    double now = ts_now(), el = now - p->t0;
    double rate = progress_rate(p, now);
    double eta = (rate > 0 && p->total > p->done) ? (double)(p->total - p->done) / rate : 0;
    if (p->mode == PROG_LINES) {
        fprintf(stderr, "progress stage=%s %s=%ld/%ld rate=%.3g/s eta_s=%.0f%s%s\n", p->stage, p->unit, p->done,
                p->total, rate, eta, extra ? " " : "", extra ? extra : "");
    } else if (p->mode == PROG_BAR) {
        enum { W = 28 };
        int fill = p->total > 0 ? (int)((double)W * (double)p->done / (double)p->total) : 0;
        if (fill > W) fill = W;
        char bar[W + 1];
        for (int i = 0; i < W; i++) bar[i] = i < fill ? '#' : '.';
        bar[W] = 0;
        int es = (int)(final ? el : eta);
        fprintf(stderr, "\r%s [%s] %ld/%ld %s %.3g/s %s %d:%02d %s\033[K", p->stage, bar, p->done, p->total, p->unit,
                rate, final ? "took" : "ETA", es / 60, es % 60, extra ? extra : "");
        if (final) fputc('\n', stderr);
        p->bar_drawn = 1;
    }
    fflush(stderr);
}

void progress_update(ts_progress *p, long done, const char *extra) {
    /* the first update is the rate's base: what came before it (a resumed
     * run's earlier steps) is not this run's speed */
    if (!p->based) p->based = 1, p->base = done, p->tbase = ts_now();
    p->done = done;
    if (p->mode == PROG_NONE) return;
    double now = ts_now();
    double gap = p->mode == PROG_BAR ? 0.1 : 0.5;
    if (now - p->last_emit < gap && done != 0) return;
    p->last_emit = now;
    emit(p, extra, 0);
}

void progress_end(ts_progress *p, const char *extra) {
    if (p->mode == PROG_NONE) return;
    emit(p, extra, 1);
}
