#include "nn/judge.h"

#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"
#include "core/stage.h"
#include "core/ytree.h"
#include "nn/h5.h"

void judge_cfg_yaml(const judge_cfg *c, char *out, size_t cap) {
    char doms[JUDGE_MAX_CLASSES * 66] = "";
    size_t k = 0;
    for (int i = 0; i < c->classes; i++) k += (size_t)snprintf(doms + k, sizeof doms - k, "%s%s", i ? ", " : "", c->domains[i]);
    snprintf(out, cap, "kind: judge\nmodel: pointnet\ndomains: [%s]\nmlp: [%d, %d, %d]\nfc: [%d, %d]\npoints: %d\n", doms, c->mlp[0], c->mlp[1],
             c->mlp[2], c->fc[0], c->fc[1], c->points);
}

static int ints_of(const ytnode *n, int *v, int cap) {
    int k = 0;
    for (size_t i = 0; n && n->kind == YT_SEQ && i < n->n && k < cap; i++) v[k++] = atoi(n->items[i]->str);
    return k;
}

int judge_load(const char *path, pointnet *p, judge_cfg *c, ts_err *err) {
    char file[PATH_MAX + 16];
    if (fs_is_dir(path)) snprintf(file, sizeof file, "%s/judge.h5", path);
    else snprintf(file, sizeof file, "%s", path);
    memset(c, 0, sizeof *c);
    memset(p, 0, sizeof *p);
    ytdoc d;
    int rc = h5_config_doc(file, &d, err);
    if (rc) return rc;
    const ytnode *r = d.root, *n = NULL;
    if (!r || r->kind != YT_MAP || !(n = yt_get(r, "kind")) || strcmp(n->str, "judge"))
        rc = ts_fail(err, TS_EINPUT, "%s: not a judge (its config attribute has no 'kind: judge'; make one with trishift-pointnet)", file);
    if (!rc && (ints_of(yt_get(r, "mlp"), c->mlp, 3) != 3 || ints_of(yt_get(r, "fc"), c->fc, 2) != 2 || !(n = yt_get(r, "points"))))
        rc = ts_fail(err, TS_EINPUT, "%s: the judge's config needs mlp (3 widths), fc (2 widths) and points", file);
    if (!rc) c->points = atoi(n->str);
    if (!rc && (n = yt_get(r, "domains")) && n->kind == YT_SEQ)
        for (size_t i = 0; i < n->n && c->classes < JUDGE_MAX_CLASSES; i++) snprintf(c->domains[c->classes++], 64, "%s", n->items[i]->str);
    if (!rc && (c->classes < 2 || c->points < 1)) rc = ts_fail(err, TS_EINPUT, "%s: the judge's config gives fewer than 2 domains or no points", file);
    yt_free(&d);
    if (!rc) rc = pointnet_build(p, c->mlp, c->fc, c->classes, 0, err);
    if (!rc) rc = arena_load(&p->arena, file, "ema", NULL, err);
    return rc;
}

int judge_class(const judge_cfg *c, const char *domain) {
    for (int i = 0; i < c->classes; i++)
        if (!strcmp(c->domains[i], domain)) return i;
    return -1;
}

int judge_run(pointnet *p, const judge_cfg *c, const float *clouds, size_t n, int batch, float *feats, float *probs, ts_err *err) {
    size_t per = (size_t)c->points * 3;
    for (size_t b0 = 0; b0 < n; b0 += (size_t)batch) {
        int B = (int)(n - b0 < (size_t)batch ? n - b0 : (size_t)batch);
        const float *lg = pointnet_forward(p, clouds + b0 * per, B, c->points);
        if (!lg) return nn_out_of_memory(err, "the point-cloud judge");
        for (int b = 0; b < B; b++) {
            if (feats) memcpy(feats + (b0 + b) * c->mlp[2], p->pooled.d + (size_t)b * c->mlp[2], (size_t)c->mlp[2] * sizeof *feats);
            if (!probs) continue;
            const float *l = lg + (size_t)b * c->classes;
            float mx = l[0], s = 0;
            for (int k = 1; k < c->classes; k++) mx = l[k] > mx ? l[k] : mx;
            for (int k = 0; k < c->classes; k++) s += expf(l[k] - mx);
            for (int k = 0; k < c->classes; k++) probs[(b0 + b) * c->classes + k] = expf(l[k] - mx) / s;
        }
    }
    return TS_OK;
}
