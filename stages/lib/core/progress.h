/* progress.h — progress of long work: a bar with rate and ETA on a
 * terminal, or machine-readable lines that the runner parses:
 *   progress stage=fit item=12/200 rate=3.1/s eta_s=41 loss=0.031 */
#ifndef TS_PROGRESS_H
#define TS_PROGRESS_H

typedef enum { PROG_AUTO, PROG_BAR, PROG_LINES, PROG_NONE } prog_mode;

typedef struct {
    prog_mode mode;
    char stage[64], unit[32];
    long total, done;
    double t0, last_emit;
    int bar_drawn;
    long base;     /* the rate counts from here: the first update, or the last skip */
    double tbase;
    int based;
} ts_progress;

int progress_parse_mode(const char *s, prog_mode *m);
void progress_begin(ts_progress *p, prog_mode mode, const char *stage, const char *unit, long total);
/* extra: optional "key=value ..." text appended to the line (NULL for none). */
void progress_update(ts_progress *p, long done, const char *extra);
void progress_end(ts_progress *p, const char *extra);
/* Items an earlier, interrupted run finished: counted as done but not in the
 * rate, so a resumed run's rate and ETA are its own. */
void progress_skip(ts_progress *p, long done);
/* Items per second since the rate's base (0 until there is one). */
double progress_rate(const ts_progress *p, double now);
double ts_now(void); /* monotonic seconds */

#endif
