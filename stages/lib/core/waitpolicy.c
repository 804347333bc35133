#include "core/waitpolicy.h"

#include <dirent.h>
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "core/stage.h"

int ts_wait_passive_for(int others, int threads, int cores) { return threads > 1 && others >= 0 && cores > 0 && others + threads > cores; }

/* the running count of /proc/loadavg ("0.52 0.58 0.59 R/T LAST"), this reader included */
static int runnable_now(void) {
    FILE *f = fopen("/proc/loadavg", "r");
    if (!f) return -1;
    double a, b, c;
    int running = -1, total;
    if (fscanf(f, "%lf %lf %lf %d/%d", &a, &b, &c, &running, &total) != 5) running = -1;
    fclose(f);
    return running;
}

/* this process's own runnable threads (the reader among them): a library's
 * pool spinning up at load time is not a neighbour */
static int own_runnable(void) {
    DIR *d = opendir("/proc/self/task");
    if (!d) return 1;
    int n = 0;
    struct dirent *e;
    while ((e = readdir(d))) {
        if (e->d_name[0] == '.') continue;
        char p[64], buf[512];
        snprintf(p, sizeof p, "/proc/self/task/%.20s/stat", e->d_name);
        FILE *f = fopen(p, "r");
        if (!f) continue;
        size_t len = fread(buf, 1, sizeof buf - 1, f);
        fclose(f);
        buf[len] = 0;
        const char *close = strrchr(buf, ')'); /* "pid (comm) S ...": comm may hold spaces */
        if (close && close[1] == ' ' && close[2] == 'R') n++;
    }
    closedir(d);
    return n > 0 ? n : 1;
}

int ts_runnable_others(void) {
    const char *force = getenv("TS_RUNNABLE_OTHERS");
    if (force && *force) return atoi(force);
    int fewest = -1;
    for (int k = 0; k < 5; k++) {
        int r = runnable_now();
        if (r < 0) return -1;
        r -= own_runnable();
        if (fewest < 0 || r < fewest) fewest = r;
        struct timespec ts = {0, 10 * 1000 * 1000};
        if (k < 4) nanosleep(&ts, NULL);
    }
    return fewest > 0 ? fewest : 0;
}

void ts_choose_wait_policy(const char *prog, int threads, char **argv) {
    if (threads < 2 || getenv("OMP_WAIT_POLICY") || getenv("TS_WAIT_POLICY_CHOSEN")) return;
    if (!dlsym(RTLD_DEFAULT, "omp_get_max_threads")) return; /* no OpenMP in this stage: nothing waits at its barriers */
    int cores = (int)sysconf(_SC_NPROCESSORS_ONLN), others = ts_runnable_others();
    setenv("TS_WAIT_POLICY_CHOSEN", "1", 1); /* once: the restarted stage keeps what it got */
    if (!ts_wait_passive_for(others, threads, cores)) return;
    fprintf(stderr, "%s: %d other runnable process%s on %d cores beside %d threads: idle threads sleep instead of spinning (OMP_WAIT_POLICY=passive)\n",
            prog, others, others == 1 ? "" : "es", cores, threads);
    /* a SIGINT/SIGTERM the stage's signal thread took while it looked would be lost
     * with this process image: stay, and let the stage stop with exit 75 */
    if (stage_interrupted()) return;
    setenv("OMP_WAIT_POLICY", "passive", 1);
    fflush(NULL);
    execv("/proc/self/exe", argv);
    /* exec failed: go on as we are */
}
