#include "nn/modelcfg.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/sha256.h"
#include "core/ytree.h"
#include "nn/gemm.h"
#include "nn/h5.h"
#include "nn/trainloop.h"
#include "nn/planeset.h"

/* attention at the given resolutions as downsampling factors; the level count against R */
static int finish(modelcfg *m, ts_err *err) {
    unet_config *u = &m->u;
    u->n_attention = 0;
    for (int i = 0; i < m->n_attention_res; i++) u->attention_ds[u->n_attention++] = m->attention_res[i] > 0 ? m->R / m->attention_res[i] : 0;
    int image_channels = m->cross ? m->C : 3 * m->C;
    u->in_channels = m->self_condition ? 2 * image_channels : image_channels; /* x_t, then the x0 estimate */
    u->out_channels = u->encoder ? m->ndomains : image_channels;
    u->cross = m->cross;
    u->image_size = m->R;
    u->num_classes = m->nclasses > 0 ? m->nclasses + 1 : 0;
    if (u->levels < 1 || m->R % (1 << (u->levels - 1)))
        return ts_fail(err, TS_EINPUT, "channel_mult: %d levels halve R=%d %d times, which does not divide it", u->levels, m->R, u->levels - 1);
    return TS_OK;
}

int modelcfg_from_stage(modelcfg *m, const stage_ctx *S, int C, int R, int classes, ts_err *err) {
    memset(m, 0, sizeof *m);
    unet_config *u = &m->u;
    m->C = C, m->R = R, m->T = (int)stage_int(S, "diffusion_steps");
    m->sigma_data = 1;
    m->cross = !strcmp(stage_str(S, "plane_mode"), "crossplane");
    u->model_channels = (int)stage_int(S, "model_channels");
    u->levels = stage_ints(S, "channel_mult", u->channel_mult, UNET_MAX_LEVELS);
    m->n_attention_res = stage_ints(S, "attention_resolutions", m->attention_res, UNET_MAX_LEVELS);
    u->num_res_blocks = (int)stage_int(S, "num_res_blocks");
    u->num_head_channels = (int)stage_int(S, "num_head_channels");
    u->dropout = (float)stage_float(S, "dropout");
    u->use_scale_shift_norm = stage_bool(S, "use_scale_shift_norm"), u->resblock_updown = stage_bool(S, "resblock_updown");
    u->encoder = classes > 0;
    m->ndomains = classes > 0 ? classes : 1;
    m->steps = stage_int(S, "steps");
    return finish(m, err);
}

static void join_ints(char *out, size_t cap, const int *v, int n) {
    size_t k = 0;
    out[0] = 0;
    for (int i = 0; i < n && k < cap; i++) k += (size_t)snprintf(out + k, cap - k, "%s%d", i ? ", " : "", v[i]);
}

void modelcfg_yaml(const modelcfg *m, char *out, size_t cap) {
    const unet_config *u = &m->u;
    char sd[48] = ""; /* only where it is not 1, so the configs of before it read the same */
    if (!u->encoder && m->prediction == 2 && m->sigma_data > 0 && m->sigma_data != 1) {
        snprintf(sd, sizeof sd, "sigma_data: %g\n", m->sigma_data);
        if (strtod(sd + 12, NULL) != m->sigma_data) snprintf(sd, sizeof sd, "sigma_data: %.17g\n", m->sigma_data);
    }
    char mult[128], att[128], doms[MODELCFG_MAX_DOMAINS * 70] = "", cls[MODELCFG_MAX_DOMAINS * 70 + 16] = "";
    join_ints(mult, sizeof mult, u->channel_mult, u->levels);
    join_ints(att, sizeof att, m->attention_res, m->n_attention_res);
    size_t k = 0;
    for (int i = 0; i < m->ndomains; i++) k += (size_t)snprintf(doms + k, sizeof doms - k, "%s%s", i ? ", " : "", m->domains[i]);
    k = 0;
    for (int i = 0; i < m->nclasses; i++) k += (size_t)snprintf(cls + k, sizeof cls - k, "%s%s%s", i ? ", " : "classes: [", m->classes[i], i == m->nclasses - 1 ? "]\n" : "");
    snprintf(out, cap,
             "kind: %s\nplane_mode: %s\nchannels: %d\nresolution: %d\n%s: %s%s%s\ndiffusion_steps: %d\nbeta_schedule: linear\nmodel_channels: %d\n"
             "channel_mult: [%s]\nnum_res_blocks: %d\nattention_resolutions: [%s]\nnum_head_channels: %d\ndropout: %g\n"
             "use_scale_shift_norm: %s\nresblock_updown: %s\nsteps: %lld\nplanes_fingerprint: \"%s\"\n%s%s%s%s",
             u->encoder ? "classifier" : "diffusion", m->cross ? "crossplane" : "concat", m->C, m->R, u->encoder ? "domains" : "domain",
             u->encoder ? "[" : "", doms, u->encoder ? "]" : "", m->T, u->model_channels, mult, u->num_res_blocks, att, u->num_head_channels,
             (double)u->dropout, u->use_scale_shift_norm ? "true" : "false", u->resblock_updown ? "true" : "false", m->steps, m->fingerprint,
             u->encoder ? "" : m->prediction == 1 ? "prediction: x0\n" : m->prediction == 2 ? "prediction: v\n" : "prediction: eps\n", cls,
             m->self_condition ? "self_condition: true\n" : "", sd);
}

static int need(const ytnode *root, const char *key, const char *path, const ytnode **out, ts_err *err) {
    *out = yt_get(root, key);
    if (!*out) return ts_fail(err, TS_EINPUT, "%s: the config attribute has no '%s'", path, key);
    return TS_OK;
}

static int ints_of(const ytnode *n, int *v, int cap) {
    int k = 0;
    if (n->kind == YT_SCALAR) return ts_parse_ints(n->str, v, cap);
    for (size_t i = 0; n->kind == YT_SEQ && i < n->n && k < cap; i++) v[k++] = atoi(n->items[i]->str);
    return k;
}

int modelcfg_load(modelcfg *m, const char *h5path, ts_err *err) {
    memset(m, 0, sizeof *m);
    ytdoc d;
    int rc = h5_config_doc(h5path, &d, err);
    if (rc) return rc;
    const ytnode *r = d.root, *n;
    unet_config *u = &m->u;
    if (!r || r->kind != YT_MAP) rc = ts_fail(err, TS_EINPUT, "%s: the config attribute is not a YAML map", h5path);
    if (!rc && !(rc = need(r, "plane_mode", h5path, &n, err))) m->cross = !strcmp(n->str, "crossplane");
    if (!rc && !(rc = need(r, "channels", h5path, &n, err))) m->C = atoi(n->str);
    if (!rc && !(rc = need(r, "resolution", h5path, &n, err))) m->R = atoi(n->str);
    if (!rc && !(rc = need(r, "diffusion_steps", h5path, &n, err))) m->T = atoi(n->str);
    if (!rc && !(rc = need(r, "model_channels", h5path, &n, err))) u->model_channels = atoi(n->str);
    if (!rc && !(rc = need(r, "channel_mult", h5path, &n, err))) u->levels = ints_of(n, u->channel_mult, UNET_MAX_LEVELS);
    if (!rc && !(rc = need(r, "num_res_blocks", h5path, &n, err))) u->num_res_blocks = atoi(n->str);
    if (!rc && !(rc = need(r, "attention_resolutions", h5path, &n, err))) m->n_attention_res = ints_of(n, m->attention_res, UNET_MAX_LEVELS);
    if (!rc && !(rc = need(r, "num_head_channels", h5path, &n, err))) u->num_head_channels = atoi(n->str);
    if (!rc && (n = yt_get(r, "dropout"))) u->dropout = (float)atof(n->str);
    if (!rc && !(rc = need(r, "use_scale_shift_norm", h5path, &n, err))) u->use_scale_shift_norm = !strcmp(n->str, "true");
    if (!rc && !(rc = need(r, "resblock_updown", h5path, &n, err))) u->resblock_updown = !strcmp(n->str, "true");
    if (!rc && (n = yt_get(r, "steps"))) m->steps = atoll(n->str);
    if (!rc && (n = yt_get(r, "prediction"))) { /* absent in models from before it: eps */
        m->prediction = !strcmp(n->str, "eps") ? 0 : !strcmp(n->str, "x0") ? 1 : !strcmp(n->str, "v") ? 2 : -1;
        if (m->prediction < 0) rc = ts_fail(err, TS_EINPUT, "%s: the config's prediction is '%s' (eps, x0 or v)", h5path, n->str);
    }
    if (!rc && (n = yt_get(r, "self_condition"))) m->self_condition = !strcmp(n->str, "true"); /* absent: off */
    m->sigma_data = 1;
    if (!rc && (n = yt_get(r, "sigma_data"))) {
        char *end;
        m->sigma_data = strtod(n->str, &end);
        if (end == n->str || *end || !(m->sigma_data > 0) || !isfinite(m->sigma_data))
            rc = ts_fail(err, TS_EINPUT, "%s: the config's sigma_data is '%s' (a positive number)", h5path, n->str);
    }
    if (!rc && (n = yt_get(r, "planes_fingerprint"))) snprintf(m->fingerprint, sizeof m->fingerprint, "%s", n->str);
    if (!rc && (n = yt_get(r, "domains")) && n->kind == YT_SEQ) {
        u->encoder = 1;
        for (size_t i = 0; i < n->n && m->ndomains < MODELCFG_MAX_DOMAINS; i++) snprintf(m->domains[m->ndomains++], 64, "%s", n->items[i]->str);
    } else if (!rc && (n = yt_get(r, "domain"))) {
        m->ndomains = 1;
        snprintf(m->domains[0], 64, "%s", n->str);
    }
    if (!rc && (n = yt_get(r, "classes")) && n->kind == YT_SEQ)
        for (size_t i = 0; i < n->n && m->nclasses < MODELCFG_MAX_DOMAINS; i++) snprintf(m->classes[m->nclasses++], 64, "%s", n->items[i]->str);
    if (!rc && (m->C < 1 || m->R < 1 || m->T < 2 || u->model_channels < 1 || m->ndomains < 1))
        rc = ts_fail(err, TS_EINPUT, "%s: the config attribute gives no usable C, R, T, model_channels or domain", h5path);
    if (!rc) rc = finish(m, err);
    yt_free(&d);
    return rc;
}

int modelcfg_set_self_condition(modelcfg *m, int on, ts_err *err) {
    m->self_condition = on;
    return finish(m, err);
}

int modelcfg_build_ema(unet *u, modelcfg *m, const char *h5path, ts_err *err) {
    memset(u, 0, sizeof *u);
    int rc = unet_build(u, &m->u, err);
    if (!rc) rc = arena_load(&u->arena, h5path, "ema", u->arena.params, err);
    if (rc) unet_free(u);
    return rc;
}

int planes_fingerprint(const char *planes_h5, char hex[65], ts_err *err) {
    planeset ps;
    memset(&ps, 0, sizeof ps);
    h5file f;
    int rc = h5_open_read(&f, planes_h5, err);
    if (rc) return rc;
    sha256_ctx c;
    sha256_init(&c);
    const char *stats[] = {"stats/lo", "stats/hi"};
    for (int i = 0; i < 2 && !rc; i++) {
        float *d = NULL;
        size_t n = 0;
        if (!h5_exists(&f, stats[i])) { sha256_field(&c, "none"); continue; }
        rc = h5_read_f32(&f, stats[i], &d, &n, NULL, NULL, err);
        if (!rc) sha256_update(&c, d, n * sizeof *d);
        free(d);
    }
    double R = 0, C = 0, M = 0, H = 0;
    if (!rc) rc = h5_get_attr_f64(&f, "R", &R, err);
    if (!rc) rc = h5_get_attr_f64(&f, "C", &C, err);
    if (!rc) rc = h5_get_attr_f64(&f, "fourier_features", &M, err);
    if (!rc) rc = h5_get_attr_f64(&f, "hidden", &H, err);
    int has_decoder = h5_exists(&f, "decoder/fc1.weight");
    h5_close(&f);
    if (!rc && has_decoder) {
        ps.C = (int)C, ps.R = (int)R, ps.M = M, ps.H = H;
        nn_arena a;
        rc = planeset_load_decoder(&a, planes_h5, &ps, err);
        if (!rc) sha256_update(&c, a.params, a.total * sizeof(float));
        arena_free(&a);
    }
    uint8_t dg[32];
    sha256_final(&c, dg);
    sha256_to_hex(dg, hex);
    return rc;
}

int modelcfg_training_begin(const modelcfg *mc, unet *u, uint64_t seed, int threads, const ts_dist *dist, const char *out, int resume, model_training *t,
                            ts_err *err) {
    memset(t, 0, sizeof *t);
    int rc = unet_build(u, &mc->u, err);
    if (rc) return rc;
    t->built = 1;
    unet_reset(u, seed);
    nn_set_threads(threads);
    modelcfg_yaml(mc, t->cfg, sizeof t->cfg);
    return trainloop_output_begin_ranks(dist, out, resume, t->part, sizeof t->part, t->ckpt, sizeof t->ckpt, &t->resumed, err);
}

int planes_append_extra(planeset *ps, const char *in_path, const char *fingerprint, const char *extra_dir, ts_err *err) {
    char path[PATH_MAX + 32], fp[65];
    snprintf(path, sizeof path, "%s/planes.h5", extra_dir);
    int rc = planes_fingerprint(path, fp, err);
    if (!rc && strcmp(fp, fingerprint))
        rc = ts_fail(err, TS_EINPUT, "%s: not normalized with the statistics and decoder of %s (normalize it with stats: that set, fit it with its decoder)",
                     path, in_path);
    planeset more;
    if (!rc) rc = planeset_read(path, &more, err);
    if (rc) return rc;
    rc = planeset_append(ps, &more, in_path, path, err);
    planeset_free(&more);
    return rc;
}
