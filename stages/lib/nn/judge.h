/* judge.h — the PointNet judge of translations (pointnet trains it,
 * evaluate uses it): the model file judge.h5 (weights, EMA weights and the
 * YAML config attribute: classes in label order, widths, points per cloud),
 * loading with the EMA weights, and a batched pass giving each cloud's
 * 1024-d global feature (FPD) and class probabilities (success rate). */
#ifndef TS_NN_JUDGE_H
#define TS_NN_JUDGE_H

#include <stddef.h>

#include "core/err.h"
#include "nn/mlp.h"

#define JUDGE_MAX_CLASSES 16

typedef struct {
    int mlp[3], fc[2], classes, points;
    char domains[JUDGE_MAX_CLASSES][64];
} judge_cfg;

void judge_cfg_yaml(const judge_cfg *c, char *out, size_t cap);
/* path: the judge folder (judge.h5 inside) or the .h5 itself */
int judge_load(const char *path, pointnet *p, judge_cfg *c, ts_err *err);
/* index of a domain among the classes, or -1 */
int judge_class(const judge_cfg *c, const char *domain);
/* clouds[n][points][3] -> feats[n][mlp[2]] (if not NULL), probs[n][classes] (if not NULL); batches of `batch` */
int judge_run(pointnet *p, const judge_cfg *c, const float *clouds, size_t n, int batch, float *feats, float *probs, ts_err *err);

#endif
