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
} ts_progress;

int progress_parse_mode(const char *s, prog_mode *m);
void progress_begin(ts_progress *p, prog_mode mode, const char *stage, const char *unit, long total);
/* extra: optional "key=value ..." text appended to the line (NULL for none). */
void progress_update(ts_progress *p, long done, const char *extra);
void progress_end(ts_progress *p, const char *extra);
double ts_now(void); /* monotonic seconds */

#endif
