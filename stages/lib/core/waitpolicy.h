/* waitpolicy.h — how a stage's idle OpenMP threads wait. libgomp's default
 * spins for milliseconds at every barrier, the right thing on cores of one's
 * own; beside another runnable process (a neighbour on a shared node) the
 * spinning thread holds a core that the slowest thread needs, and the stage
 * loses far more than its share (the demo model's training step: 0.28x of its
 * alone rate beside one busy process; 0.62x with sleeping waits, which cost
 * 16% alone). So a stage with more than one thread that runs OpenMP (libgomp
 * loaded) looks at the machine when it starts: when the other runnable processes and its own threads outnumber
 * the cores, it starts itself again, once, with OMP_WAIT_POLICY=passive
 * (libgomp reads it only when it loads). The policy changes no result, only
 * the waiting; a user's own OMP_WAIT_POLICY is kept. */
#ifndef TS_WAITPOLICY_H
#define TS_WAITPOLICY_H

/* 1 when `others` runnable processes besides this one and `threads` of its
 * own outnumber `cores` */
int ts_wait_passive_for(int others, int threads, int cores);

/* The other runnable processes now: the fewest of a few looks at
 * /proc/loadavg (a process that ran for an instant is not a neighbour), less
 * this process's own runnable threads (a library's pool spinning up is not one);
 * TS_RUNNABLE_OTHERS overrides it (tests). -1 when it cannot tell. */
int ts_runnable_others(void);

/* At a stage's start: re-executes argv with OMP_WAIT_POLICY=passive when the
 * machine is busy (see above); returns when it keeps the policy it has. */
void ts_choose_wait_policy(const char *prog, int threads, char **argv);

#endif
