/* Stage B: every other shape's planes fitted to the frozen decoder, shapes in parallel, each recorded when done. */
#include "fit.h"

#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"
#include "core/parallel.h"
#include "nn/gemm.h"
#include "nn/optim.h"

/* ------------------------------------------------------------ stage B */

typedef struct {
    const fit_cfg *c;
    shape *sh;
    const size_t *todo;
    decoder *views;
    const char *part;
    pthread_mutex_t mu;
    ts_progress *pr;
    long done;
    int rc;
    ts_err err;
} stage_b_job;

static void stage_b_range(void *ctx, size_t begin, size_t end, int thread) {
    stage_b_job *J = ctx;
    const fit_cfg *c = J->c;
    decoder *d = &J->views[thread];
    nn_set_threads(1); /* the shapes are the parallelism */
    float *p = malloc(c->plane_len * sizeof *p), *g = malloc(c->plane_len * sizeof *g), *m = calloc(c->plane_len, sizeof *m),
          *v = calloc(c->plane_len, sizeof *v);
    batch_buf b = {0};
    ts_err e = {0};
    int rc = p && g && m && v ? batch_reserve(&b, (size_t)c->P, &e) : ts_fail(&e, TS_EINTERNAL, "out of memory (a shape's planes)");
    adam_config ap = adam_defaults((float)c->lr_planes);
    for (size_t i = begin; i < end && !rc; i++) {
        pthread_mutex_lock(&J->mu);
        int stop = J->rc != 0;
        pthread_mutex_unlock(&J->mu);
        if (stop || stage_interrupted()) break;
        const shape *s = &J->sh[J->todo[i]];
        init_planes(p, s, c);
        memset(m, 0, c->plane_len * sizeof *m), memset(v, 0, c->plane_len * sizeof *v);
        ts_rng r;
        rng_stream(&r, c->seed, hash64_str(s->id));
        int cut = 0;
        for (long step = 1; step <= c->steps_b; step++) {
            if (stage_interrupted()) { cut = 1; break; }
            memset(g, 0, c->plane_len * sizeof *g);
            draw_batch(s, (size_t)c->P, &r, &b);
            double data;
            if ((rc = data_term(d, p, g, &b, (size_t)c->P, c, 1.0f, &data, &r, &e))) break;
            plane_regs(p, g, c, 1.0f);
            adam_config sp = ap;
            sp.lr = scheduled_lr(c, ap.lr, step - 1, c->steps_b);
            adam_step(p, g, m, v, c->plane_len, &sp, step);
        }
        if (cut || rc) break;
        double loss, iou;
        rc = score(d, p, s, c, &b, &loss, &iou, &e);
        if (!rc) rc = record_shape(J->part, s, p, c, "B", loss, iou, &J->mu, &e);
        if (rc) break;
        pthread_mutex_lock(&J->mu);
        J->done++;
        char extra[200];
        snprintf(extra, sizeof extra, "stage=B id=%s iou=%.3f", s->id, iou);
        progress_update(J->pr, J->done, extra);
        ts_kill_point("fit.stage_b.shape"); /* the resume test: killed with a shape recorded, others in flight */
        pthread_mutex_unlock(&J->mu);
    }
    if (rc) {
        pthread_mutex_lock(&J->mu);
        if (!J->rc) J->rc = rc, J->err = e;
        pthread_mutex_unlock(&J->mu);
    }
    free(p), free(g), free(m), free(v);
    batch_free(&b);
}


int stage_b_phase(stage_ctx *S, const fit_cfg *c, shape *sh, size_t n, const tsv_table *done, decoder *dec, const char *part, ts_err *err) {
    dec->frozen = 1;
    size_t *todo = malloc((n + 1) * sizeof *todo), ntodo = 0;
    for (size_t k = 0; k < n && todo; k++)
        if (!tsv_find(done, sh[k].id)) todo[ntodo++] = k;
    int threads = S->threads < 1 ? 1 : S->threads, rc = TS_OK;
    decoder *views = calloc((size_t)threads, sizeof *views);
    if (!todo || !views) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    if (!rc && ntodo) {
        for (int t = 0; t < threads; t++) decoder_view(&views[t], dec);
        ts_progress pr;
        progress_begin(&pr, S->progress, "fit", "shape", (long)ntodo);
        stage_b_job J = {c, sh, todo, views, part, PTHREAD_MUTEX_INITIALIZER, &pr, 0, 0, {0}};
        ts_parallel_for(ntodo, threads, stage_b_range, &J);
        if (J.rc) rc = J.rc, *err = J.err;
        else if (stage_interrupted()) rc = ts_fail(err, TS_EINTR, "interrupted in stage B after %ld of %zu shapes", J.done, ntodo);
        else progress_end(&pr, "stage=B");
        nn_set_threads(S->threads); /* share 0 ran on this thread, at one thread */
        for (int t = 0; t < threads; t++) decoder_free(&views[t]);
    }
    free(views);
    free(todo);
    return rc;
}
