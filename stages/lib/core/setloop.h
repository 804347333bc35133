/* setloop.h — the loop every set stage runs over its items (synth, import,
 * watertight, sample, extract): this run's share of them (--shard), an
 * interrupt checked between items, items an earlier run rejected skipped,
 * items it finished taken from its records, the rest processed and
 * recorded or rejected, progress with a rate of this run's own, and at the
 * end the rejects' verdict (max_rejects, all rejected).
 *
 * The stage keeps what it builds (index rows, report lines) in its own
 * context, through the callbacks; the loop knows only positions and ids.
 *
 * Items may run several at once: with `work` set and `slots` > 1, up to
 * `slots` pending items are worked on concurrently, one thread each, and
 * then recorded one by one in input order, so what the stage records, and
 * in what order, is what the serial loop records. A shape's own steps are
 * largely serial (a level set, a BVH), so two shapes at once keep two cores
 * busy where one shape's threads keep them a third idle. */
#ifndef TS_SETLOOP_H
#define TS_SETLOOP_H

#include <stddef.h>

#include "core/err.h"
#include "core/rejects.h"
#include "core/stage.h"

typedef struct {
    const stage_ctx *S;
    const char *name;  /* the progress label: "watertight" */
    const char *unit;  /* "shape" */
    size_t n;          /* items in the input */
    rejects *rej;      /* NULL: the stage rejects nothing (synth) */
    void *ctx;
    const char *(*id)(void *ctx, size_t i);
    const char *(*source)(void *ctx, size_t i); /* what a reject names (the item's file) */
    /* 1 when an earlier run finished item i; the stage takes its record in */
    int (*earlier)(void *ctx, size_t i);
    /* processes and records item i; TS_OK with why[0] set rejects it */
    int (*process)(void *ctx, size_t i, char *why, size_t cap, ts_err *err);
    /* optional: 1 for items this run leaves out altogether (another split) */
    int (*excluded)(void *ctx, size_t i);
    size_t kept, fresh; /* out: items kept (earlier ones included), processed now */
    /* optional, instead of process: work on item i in `slot` (0 .. slots-1),
     * concurrently with the other slots, touching only the slot's own state
     * and the item's own files; TS_OK with why[0] set rejects it. Then
     * record(i, slot) runs alone, in input order, for each item kept. */
    int slots;
    int (*work)(void *ctx, size_t i, int slot, char *why, size_t cap, ts_err *err);
    int (*record)(void *ctx, size_t i, int slot, ts_err *err);
} set_loop;

/* How many items to work on at once: one a thread, at most `max` (0: no
 * bound) and at most n (at least 1). */
int set_loop_slots(int threads, int max, size_t n);

/* The threads each slot's item gets for its own parallel work: an even
 * share of `threads`, at least 1. */
int set_loop_slot_threads(int threads, int slots);

/* Runs the loop; then rejects_finish(kept, items considered). */
int set_loop_run(set_loop *L, ts_err *err);

#endif
