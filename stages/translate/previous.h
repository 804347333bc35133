/* previous.h — a retry pass: an earlier translation of the same shapes and a
 * verdict on each of its results (evaluate's per_shape.tsv, judged by a judge
 * the final evaluation does not use). A result judged valid is kept as it
 * is, bytes and numbers; the others are translated again with fresh noise. */
#ifndef TS_TRANSLATE_PREVIOUS_H
#define TS_TRANSLATE_PREVIOUS_H

#include <stddef.h>

#include "core/err.h"

/* what one finished item records besides its planes: a row of per_shape.tsv, so also what a retry reads back of the previous pass */
typedef struct {
    double N, S, rms_cls, rms_str, p_target, p_judge, lowpass_rms;
    int attempt; /* 1: the first pass (a table without the column is one); a retry's fresh translation: the previous attempt + 1 */
} item_stats;

typedef struct {
    size_t n;
    float *planes; /* [n][per] the previous raw (denormalized) planes, in the caller's id order */
    int *keep;     /* [n] 1 where the verdict is valid */
    item_stats *rows;
    size_t kept;
} prev_pass;

/* Reads prev_dir/{triplanes.h5, per_shape.tsv} and verdict_dir/per_shape.tsv
 * for the results ids[0..n) (each must be there, with planes [3][C][R][R]);
 * a missing id, another shape count or size, or a verdict table without
 * output/valid columns is an input error naming the file. */
int prev_load(prev_pass *p, const char *prev_dir, const char *verdict_dir, char *const *ids, size_t n, int C, int R, ts_err *err);
void prev_free(prev_pass *p);

#endif
