#include "eval/setmetrics.h"

#include <math.h>

double set_mmd(const double *D_sr, size_t ns, size_t nr, double *per_ref) {
    double sum = 0;
    for (size_t r = 0; r < nr; r++) {
        double best = INFINITY;
        for (size_t s = 0; s < ns; s++)
            if (D_sr[s * nr + r] < best) best = D_sr[s * nr + r];
        if (per_ref) per_ref[r] = best;
        sum += best;
    }
    return nr ? sum / (double)nr : NAN;
}

double set_cov(const double *D_sr, size_t ns, size_t nr, double *covered) {
    for (size_t r = 0; r < nr; r++) covered[r] = 0;
    for (size_t s = 0; s < ns && nr; s++) {
        size_t best = 0;
        for (size_t r = 1; r < nr; r++)
            if (D_sr[s * nr + r] < D_sr[s * nr + best]) best = r;
        covered[best] = 1;
    }
    size_t hit = 0;
    for (size_t r = 0; r < nr; r++) hit += covered[r] != 0;
    return nr ? (double)hit / (double)nr : NAN;
}

/* distance between union items i and j (samples 0..ns-1, then references) */
static double union_d(const double *D_ss, const double *D_sr, const double *D_rr, size_t ns, size_t nr, size_t i, size_t j) {
    if (i < ns && j < ns) return D_ss[i * ns + j];
    if (i < ns) return D_sr[i * nr + (j - ns)];
    if (j < ns) return D_sr[j * nr + (i - ns)];
    return D_rr[(i - ns) * nr + (j - ns)];
}

double set_1nna(const double *D_ss, const double *D_sr, const double *D_rr, size_t ns, size_t nr, double *correct) {
    size_t n = ns + nr, right = 0;
    if (n < 2) return NAN;
    for (size_t i = 0; i < n; i++) {
        size_t best = i == 0 ? 1 : 0;
        double bd = union_d(D_ss, D_sr, D_rr, ns, nr, i, best);
        for (size_t j = 0; j < n; j++) {
            if (j == i) continue;
            double d = union_d(D_ss, D_sr, D_rr, ns, nr, i, j);
            if (d < bd) bd = d, best = j;
        }
        int ok = (i < ns) == (best < ns);
        if (correct) correct[i] = ok;
        right += (size_t)ok;
    }
    return (double)right / (double)n;
}
