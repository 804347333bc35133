/* setmetrics.h — the set-to-set generation metrics as PointFlow defines
 * them, from matrices of Chamfer distances between clouds:
 *   MMD  = mean over references r of min over samples s of D(s, r)
 *   COV  = share of references that are the nearest reference of some sample
 *   1-NNA = leave-one-out accuracy of the 1-nearest-neighbour classifier on
 *           samples ∪ references (0.5 is ideal: the sets are indistinguishable)
 * Matrices are row-major: D_sr[s * nr + r]. Each function also returns the
 * per-item values its number is the mean of (for bootstrap intervals). */
#ifndef TS_SETMETRICS_H
#define TS_SETMETRICS_H

#include <stddef.h>

/* per_ref[nr]: min over samples, may be NULL */
double set_mmd(const double *D_sr, size_t ns, size_t nr, double *per_ref);
/* covered[nr] (required): 1 if reference r is some sample's nearest (the first on ties) */
double set_cov(const double *D_sr, size_t ns, size_t nr, double *covered);
/* correct[ns + nr]: samples first, then references; ties go to the earlier
 * item of the union (samples before references), as a stable argmin */
double set_1nna(const double *D_ss, const double *D_sr, const double *D_rr, size_t ns, size_t nr, double *correct);

#endif
