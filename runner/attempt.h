/* attempt.h — one key's work folder between runs. A runner builds a step in
 * store/work/KEY/ (out/, scratch/, log.txt) and leaves markers there:
 *   FAILED            the last attempt failed: the next one starts clean;
 *   FAILED_RESUMABLE  an internal error (exit 3) of a resumable stage: its
 *                     finished work stays valid and the next run resumes it;
 *   ATTEMPT           "threads=T ranks=R": the counts the attempt ran with.
 * This file is the only one that reads or writes them. */
#ifndef TS_ATTEMPT_H
#define TS_ATTEMPT_H

#include <stddef.h>

#include "core/err.h"
#include "core/schema.h"

/* 1 when the folder's last attempt failed and must not be resumed */
int attempt_failed(const char *work);

/* Readies the work folder for a new attempt at threads x ranks: resumes an
 * interrupted one (a resumable stage, not marked failed, and the same counts
 * when the stage's bytes depend on them) or removes it, then makes out/ and
 * scratch/. *resumed says which. reason (the step's "why it runs") is
 * replaced by the resume's or restart's own, except a resume's when keep_reason. */
int attempt_prepare(const char *work, const char *stage, const stage_schema *sc, int threads, int ranks, int keep_reason, int *resumed,
                    char *reason, size_t cap, ts_err *err);

/* Marks a failed attempt: FAILED, or FAILED_RESUMABLE for an internal error
 * of a resumable stage, whose finished work the next run resumes (reason
 * then says so). */
void attempt_mark_failed(const char *work, const stage_schema *sc, int exit_code, char *reason, size_t cap);

#endif
