/* trishift-train — a DDPM on one domain's normalized triplanes.
 *
 * Each step: a batch in a seeded per-epoch order, t uniform in [0, T),
 * x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) eps, the UNet predicts eps, MSE,
 * backward, gradient clipping, Adam, EMA. The checkpoint holds everything
 * the next step depends on (weights, EMA, moments, step, RNG state, epoch
 * order and cursor, loss history), so a resumed run is the uninterrupted
 * one, bit for bit, at the same thread count. */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/rng.h"
#include "core/stage.h"
#include "io/plot.h"
#include "nn/arena.h"
#include "nn/diffusion.h"
#include "nn/gemm.h"
#include "nn/h5.h"
#include "nn/ops.h"
#include "nn/optim.h"
#include "nn/planeset.h"
#include "nn/unet.h"


static int parse_ints(const char *s, int *out, int cap) {
    int n = 0;
    while (*s && n < cap) {
        char *end;
        long v = strtol(s, &end, 10);
        if (end == s) break;
        out[n++] = (int)v;
        s = *end == ',' ? end + 1 : end;
    }
    return n;
}

/* the model flags as YAML, stored with the weights */
static void config_yaml(char *out, size_t cap, const stage_ctx *S, int C, int R, const char *domain) {
    snprintf(out, cap,
             "plane_mode: %s\nchannels: %d\nresolution: %d\ndomain: %s\ndiffusion_steps: %lld\nbeta_schedule: linear\nmodel_channels: %lld\n"
             "channel_mult: [%s]\nnum_res_blocks: %lld\nattention_resolutions: [%s]\nnum_head_channels: %lld\ndropout: %g\n"
             "use_scale_shift_norm: %s\nresblock_updown: %s\nsteps: %lld\n",
             stage_str(S, "plane_mode"), C, R, domain, stage_int(S, "diffusion_steps"), stage_int(S, "model_channels"), stage_str(S, "channel_mult"),
             stage_int(S, "num_res_blocks"), stage_str(S, "attention_resolutions"), stage_int(S, "num_head_channels"), stage_float(S, "dropout"),
             stage_bool(S, "use_scale_shift_norm") ? "true" : "false", stage_bool(S, "resblock_updown") ? "true" : "false", stage_int(S, "steps"));
}

/* epoch order: a seeded shuffle of the n training shapes */
static void shuffle(long long *order, size_t n, ts_rng *r) {
    for (size_t i = 0; i < n; i++) order[i] = (long long)i;
    for (size_t i = n; i > 1; i--) {
        size_t j = (size_t)(rng_u64(r) % i);
        long long t = order[i - 1];
        order[i - 1] = order[j], order[j] = t;
    }
}

static int write_samples(const char *path, const char *planes_path, const planeset *ps, const char *domain, unet *u, const ddpm *dd, int count,
                         int batch, int cross, uint64_t seed, prog_mode pm, ts_err *err) {
    nn_arena *a = &u->arena;
    int C = ps->C, R = ps->R;
    /* sample with the EMA weights */
    float *keep = malloc(a->total * sizeof(float));
    size_t per = 3 * (size_t)C * R * R;
    float *all = malloc((size_t)count * per * sizeof(float)), *x = malloc((size_t)batch * per * sizeof(float)),
          *nx = malloc((size_t)batch * per * sizeof(float)), *tt = malloc((size_t)batch * sizeof(float));
    if (!keep || !all || !x || !nx || !tt) { free(keep), free(all), free(x), free(nx), free(tt); return ts_fail(err, TS_EINTERNAL, "out of memory"); }
    memcpy(keep, a->params, a->total * sizeof(float));
    memcpy(a->params, a->ema, a->total * sizeof(float));
    ts_rng r;
    rng_stream(&r, seed, 0x73616d706c6573ull);
    ts_progress pr;
    long total = (long)((count + batch - 1) / batch) * dd->T, done = 0;
    progress_begin(&pr, pm, "train", "sampling_step", total);
    for (int s0 = 0; s0 < count; s0 += batch) {
        int b = count - s0 < batch ? count - s0 : batch;
        size_t n = (size_t)b * per;
        for (size_t i = 0; i < n; i++) x[i] = (float)rng_normal(&r);
        for (int t = dd->T - 1; t >= 0; t--) {
            for (int i = 0; i < b; i++) tt[i] = (float)t;
            t4 in = {x, b * (cross ? 3 : 1), cross ? C : 3 * C, R, R};
            t4 eps = unet_forward(u, in, tt, NULL);
            ddpm_p_step(dd, t, x, eps.d, nx, n, &r);
            memcpy(x, nx, n * sizeof(float));
            progress_update(&pr, ++done, "samples");
        }
        memcpy(all + (size_t)s0 * per, x, n * sizeof(float));
    }
    progress_end(&pr, "samples");
    memcpy(a->params, keep, a->total * sizeof(float));
    /* in the planes layout, with the statistics and decoder of the training set */
    char tmp[PATH_MAX + 48];
    snprintf(tmp, sizeof tmp, "%s.tmp.%ld", path, (long)getpid());
    h5file f, src;
    int rc = h5_create(&f, tmp, err);
    if (!rc) {
        rc = planeset_create_planes(&f, (size_t)count, C, R, err);
        if (!rc) rc = h5_write_rows(&f, "planes", 0, (size_t)count, all, err);
        char **ids = calloc((size_t)count + 1, sizeof *ids), **doms = calloc((size_t)count + 1, sizeof *doms),
             **splits = calloc((size_t)count + 1, sizeof *splits);
        for (int i = 0; ids && doms && splits && i < count; i++) {
            ids[i] = malloc(32);
            if (ids[i]) snprintf(ids[i], 32, "sample-%04d", i);
            doms[i] = (char *)domain, splits[i] = "sample";
        }
        planeset meta = *ps;
        meta.N = (size_t)count, meta.ids = ids, meta.domains = doms, meta.splits = splits;
        if (!ids || !doms || !splits) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
        if (!rc) rc = planeset_write_meta(&f, &meta, err);
        h5_free_strings(ids, (size_t)count);
        free(doms), free(splits);
        /* statistics and decoder travel from the training planes */
        if (!rc && !(rc = h5_open_read(&src, planes_path, err))) {
            const char *copy[] = {"stats/mean", "stats/std", "stats/lo", "stats/hi"};
            for (int i = 0; i < 4 && !rc; i++) {
                if (!h5_exists(&src, copy[i])) continue; /* a planes set without statistics: samples stay as they are */
                float *d = NULL;
                size_t n, dm[H5T_MAX_RANK];
                int rank;
                rc = h5_read_f32(&src, copy[i], &d, &n, &rank, dm, err);
                if (!rc) rc = h5_write_f32(&f, copy[i], d, rank, dm, err);
                free(d);
            }
            int has_decoder = h5_exists(&src, "decoder/fc1.weight");
            h5_close(&src);
            if (!rc && has_decoder) {
                nn_arena da;
                rc = planeset_load_decoder(&da, planes_path, ps, err);
                if (!rc) rc = planeset_write_decoder(&f, &da, da.total, err);
                arena_free(&da);
            }
        }
        h5_close(&f);
        if (!rc) rc = fs_rename_durable(tmp, path, err);
        if (rc) unlink(tmp);
    }
    free(keep), free(all), free(x), free(nx), free(tt);
    return rc;
}

static int run(stage_ctx *S, ts_err *err) {
    char in_path[PATH_MAX + 32];
    snprintf(in_path, sizeof in_path, "%s/planes.h5", stage_in(S, "planes"));
    planeset ps;
    int rc = planeset_read(in_path, &ps, err);
    if (rc) { planeset_free(&ps); return rc; }
    int C = ps.C, R = ps.R, cross = !strcmp(stage_str(S, "plane_mode"), "crossplane");
    long want_r = stage_int(S, "resolution"), want_c = stage_int(S, "channels");
    if ((want_r && want_r != R) || (want_c && want_c != C)) {
        rc = ts_fail(err, TS_EINPUT, "%s: planes are [3, %d, %d, %d], the model is set up for [3, %ld, %ld, %ld]", in_path, C, R, R, want_c ? want_c : C,
                     want_r ? want_r : R, want_r ? want_r : R);
        planeset_free(&ps);
        return rc;
    }
    /* the domain and split to learn */
    const char *domain = stage_str(S, "domain"), *split = stage_str(S, "split");
    if (!domain[0]) {
        for (size_t i = 1; i < ps.N; i++)
            if (strcmp(ps.domains[i], ps.domains[0])) {
                rc = ts_fail(err, TS_EINPUT, "%s: the planes hold domains %s and %s: set the param domain to the one to learn", in_path, ps.domains[0],
                             ps.domains[i]);
                planeset_free(&ps);
                return rc;
            }
        domain = ps.N ? ps.domains[0] : "";
    }
    size_t per = 3 * (size_t)C * R * R, nd = 0;
    size_t *data = malloc((ps.N + 1) * sizeof *data);
    for (size_t i = 0; data && i < ps.N; i++)
        if (!strcmp(ps.domains[i], domain) && (!strcmp(split, "all") || !strcmp(ps.splits[i], split))) data[nd++] = i;
    if (!data || !nd) {
        rc = ts_fail(err, TS_EINPUT, "%s: no shape of domain '%s' in split '%s'", in_path, domain, split);
        free(data);
        planeset_free(&ps);
        return rc;
    }
    /* the model */
    unet_config uc = {0};
    uc.in_channels = uc.out_channels = cross ? C : 3 * C;
    uc.model_channels = (int)stage_int(S, "model_channels");
    uc.levels = parse_ints(stage_str(S, "channel_mult"), uc.channel_mult, UNET_MAX_LEVELS);
    int res[UNET_MAX_LEVELS], nres = parse_ints(stage_str(S, "attention_resolutions"), res, UNET_MAX_LEVELS);
    for (int i = 0; i < nres; i++) uc.attention_ds[uc.n_attention++] = res[i] > 0 ? R / res[i] : 0;
    uc.num_res_blocks = (int)stage_int(S, "num_res_blocks");
    uc.num_head_channels = (int)stage_int(S, "num_head_channels");
    uc.dropout = (float)stage_float(S, "dropout");
    uc.use_scale_shift_norm = stage_bool(S, "use_scale_shift_norm"), uc.resblock_updown = stage_bool(S, "resblock_updown"), uc.cross = cross;
    if (uc.levels < 1 || R % (1 << (uc.levels - 1)))
        rc = ts_fail(err, TS_EINPUT, "channel_mult: %d levels halve R=%d %d times, which does not divide it", uc.levels, R, uc.levels - 1);
    unet u;
    memset(&u, 0, sizeof u);
    if (!rc) rc = unet_build(&u, &uc, err);
    if (rc) { free(data); planeset_free(&ps); return rc; }
    unet_reset(&u, (uint64_t)stage_int(S, "seed"));
    nn_arena *a = &u.arena;
    nn_set_threads(S->threads);

    const char *out = stage_out(S, "model");
    char part[PATH_MAX], ckpt[PATH_MAX + 32];
    int resumed = 0;
    if ((rc = stage_out_dir_begin(out, S->resume, part, sizeof part, &resumed, err))) { unet_free(&u); free(data); planeset_free(&ps); return rc; }
    snprintf(ckpt, sizeof ckpt, "%s/.checkpoint.h5", part);
    long steps = stage_int(S, "steps"), every = stage_int(S, "checkpoint_every"), B = stage_int(S, "batch_size");
    float ema_rate = (float)stage_float(S, "ema_rate"), clip = (float)stage_float(S, "grad_clip");
    adam_config ac = adam_defaults((float)stage_float(S, "lr"));
    ddpm dd;
    if (ddpm_init(&dd, (int)stage_int(S, "diffusion_steps"))) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    /* state: step, rng, epoch order (nd entries) + cursor, loss history */
    long long step = 0, *state = malloc((nd + 1) * sizeof *state);
    float *hist = malloc(((size_t)steps + 1) * sizeof *hist);
    ts_rng r;
    rng_stream(&r, (uint64_t)stage_int(S, "seed"), 0x747261696eull);
    if (!state || !hist) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    if (!rc) { shuffle(state, nd, &r); state[nd] = 0; }
    if (!rc && resumed && fs_exists(ckpt)) {
        long long *extra = NULL;
        size_t ne = 0, nh = 0;
        float *h = NULL;
        rc = arena_load_state(a, ckpt, &step, &r, &extra, &ne, err);
        if (!rc && ne != nd + 1) rc = ts_fail(err, TS_EINPUT, "%s: the checkpoint's data order has %zu entries, the data %zu shapes", ckpt, ne, nd + 1);
        if (!rc) memcpy(state, extra, (nd + 1) * sizeof *state);
        if (!rc) rc = arena_load_history(ckpt, &h, &nh, err);
        if (!rc && nh != (size_t)step) rc = ts_fail(err, TS_EINPUT, "%s: %zu losses for %lld steps", ckpt, nh, step);
        if (!rc && nh) memcpy(hist, h, nh * sizeof *h);
        free(extra), free(h);
        if (!rc) fprintf(stderr, "trishift-train: resuming at step %lld of %ld\n", step, steps);
    }
    int planes_per = cross ? 3 : 1;
    size_t bn = (size_t)B * per;
    float *x0 = malloc(bn * sizeof *x0), *eps = malloc(bn * sizeof *eps), *xt = malloc(bn * sizeof *xt), *dy = malloc(bn * sizeof *dy),
          *tt = malloc((size_t)B * sizeof *tt);
    if (!rc && (!x0 || !eps || !xt || !dy || !tt)) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    ts_progress pr;
    progress_begin(&pr, S->progress, "train", "step", steps);
    double t0 = ts_now();
    long first = (long)step;
    while (!rc && step < steps) {
        if (stage_interrupted()) {
            nn_train_state st = {step, r, state, nd + 1, hist, (size_t)step};
            char cfg[2048];
            config_yaml(cfg, sizeof cfg, S, C, R, domain);
            rc = arena_save_state(a, ckpt, &st, cfg, err);
            if (!rc) rc = ts_fail(err, TS_EINTR, "interrupted at step %lld of %ld; checkpoint saved", step, steps);
            break;
        }
        for (long b = 0; b < B; b++) {
            if (state[nd] >= (long long)nd) { shuffle(state, nd, &r); state[nd] = 0; }
            size_t k = data[state[state[nd]++]];
            memcpy(x0 + (size_t)b * per, ps.planes + k * per, per * sizeof(float));
            int t = rng_int(&r, 0, dd.T - 1);
            tt[b] = (float)t;
            for (size_t i = 0; i < per; i++) eps[(size_t)b * per + i] = (float)rng_normal(&r);
            ddpm_q_sample(&dd, t, x0 + (size_t)b * per, eps + (size_t)b * per, xt + (size_t)b * per, per);
        }
        arena_zero_grad(a);
        t4 in = {xt, (int)B * planes_per, uc.in_channels, R, R};
        t4 y = unet_forward(&u, in, tt, uc.dropout > 0 ? &r : NULL);
        double loss = mse_forward(y.d, eps, bn);
        memset(dy, 0, bn * sizeof *dy);
        mse_backward(dy, y.d, eps, bn, 1.0f);
        t4 dyt = y;
        dyt.d = dy;
        unet_backward(&u, dyt);
        if (clip > 0) clip_grad_norm(a->grads, a->total, clip);
        step++;
        adam_step(a->params, a->grads, a->m, a->v, a->total, &ac, (long)step);
        ema_update(a->ema, a->params, a->total, ema_rate);
        hist[step - 1] = (float)loss;
        if (step % 5 == 0 || step == steps) {
            char extra[96];
            snprintf(extra, sizeof extra, "loss=%.5f steps_per_s=%.2f", loss, (double)(step - first) / (ts_now() - t0));
            progress_update(&pr, (long)step, extra);
        }
        if (step % every == 0 && step < steps) {
            nn_train_state st = {step, r, state, nd + 1, hist, (size_t)step};
            char cfg[2048];
            config_yaml(cfg, sizeof cfg, S, C, R, domain);
            rc = arena_save_state(a, ckpt, &st, cfg, err);
        }
    }
    double secs = ts_now() - t0;
    if (!rc) progress_end(&pr, NULL);
    /* the outputs */
    char p[PATH_MAX + 32];
    if (!rc) {
        char cfg[2048];
        config_yaml(cfg, sizeof cfg, S, C, R, domain);
        snprintf(p, sizeof p, "%s/model.h5", part);
        rc = arena_save(a, p, 1, cfg, err);
    }
    if (!rc) {
        snprintf(p, sizeof p, "%s/loss.tsv", part);
        fs_atomic fa;
        if (!(rc = fs_atomic_open(&fa, p, err))) {
            fprintf(fa.f, "step\tloss\n");
            for (long i = 0; i < steps; i++) fprintf(fa.f, "%ld\t%.6g\n", i + 1, hist[i]);
            rc = fs_atomic_commit(&fa, err);
        }
    }
    if (!rc) {
        snprintf(p, sizeof p, "%s/loss.png", part);
        rc = plot_curve_png(p, hist, (size_t)steps, 640, 360, err);
    }
    int ns = (int)stage_int(S, "samples");
    if (!rc && ns > 0) {
        snprintf(p, sizeof p, "%s/samples.h5", part);
        rc = write_samples(p, in_path, &ps, domain, &u, &dd, ns, (int)B, cross, (uint64_t)stage_int(S, "seed"), S->progress, err);
    }
    if (!rc) {
        remove(ckpt);
        rc = stage_out_dir_commit(out, part, err);
    }
    if (!rc) {
        double last = 0;
        long tail = steps < 50 ? steps : 50;
        for (long i = steps - tail; i < steps; i++) last += hist[i];
        size_t np = 0;
        for (size_t i = 0; i < a->np; i++) np += a->p[i].n;
        metrics_num(&S->metrics, "loss_final", last / (double)tail);
        metrics_num(&S->metrics, "loss_first", hist[0]);
        metrics_int(&S->metrics, "parameters", (long long)np);
        metrics_int(&S->metrics, "shapes", (long long)nd);
        metrics_str(&S->metrics, "domain", domain);
        metrics_num(&S->metrics, "steps_per_s", secs > 0 ? (double)(steps - first) / secs : 0);
        printf("train: %s, %zu shapes, %ld steps, loss %.4f -> %.4f, model in %s\n", domain, nd, steps, hist[0], last / (double)tail, out);
    }
    free(x0), free(eps), free(xt), free(dy), free(tt), free(state), free(hist), free(data);
    ddpm_free(&dd);
    unet_free(&u);
    planeset_free(&ps);
    return rc;
}

STAGE_MAIN("trishift-train", run)
