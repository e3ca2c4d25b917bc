/* A fixed-period control loop in its own POSIX thread (dualadapt.harness).

   Every period the thread wakes at an absolute time (clock_nanosleep, TIMER_ABSTIME, so that
   lateness does not accumulate), calls the controller step on the robot's measured state, then
   the plant step (a simulated robot: one period with the torque held), and records how late it
   woke, how long the controller took and how long the plant took.  It asks for SCHED_FIFO and
   runs at the normal policy where that is not permitted (fifo_error says why).  The two steps
   are C functions (dualadapt.c_abi): no Python, no GIL, no allocation inside the loop.

   Built by the package on first use with the system's C compiler:
       cc -O2 -shared -fPIC -pthread realtime_loop.c -o <cache>/realtime_loop-<hash>.so */

#define _GNU_SOURCE
#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <sched.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

typedef int32_t (*controller_step)(double t, const double *q, const double *dq, const double *z, double *z_next,
                                   double *tau);
typedef int32_t (*plant_step)(double t, double *x, const double *tau);

typedef struct {
    controller_step controller; /* in */
    plant_step plant;
    int64_t n, nz;
    double *x;      /* the plant's state [q, dq, its parts' states], advanced in place */
    double *z;      /* the controller's state, advanced in place */
    double *z_next; /* work: nz */
    double *tau;    /* work: n, the last torque */
    int64_t period_ns;
    double period_s; /* the steps' time is k * period_s, as the simulator's */
    int64_t cycles;
    int64_t *wake_ns;       /* per cycle: how late the thread woke */
    int64_t *controller_ns; /* per cycle: the controller step's time */
    int64_t *plant_ns;      /* per cycle: the plant step's time */
    int64_t priority;       /* SCHED_FIFO priority asked for (0: do not ask) */
    int64_t nx;             /* the plant state's size */
    double bound;           /* a state beyond this in absolute value has diverged */
    volatile int64_t stop;  /* in: set to 1 (from another thread) to end the loop after its cycle */
    int64_t done;           /* out: cycles run */
    int64_t misses;         /* out: cycles whose torque came after the cycle's deadline */
    int64_t status;         /* out: 0, or the failing step's code (controller < 0, plant 100 + code) */
    int64_t fifo;           /* out: 1 if the thread ran under SCHED_FIFO */
    int64_t fifo_error;     /* out: errno of the refused SCHED_FIFO request */
} loop_t;

/* the status of a diverged state (as the simulator's: 2 beyond the bound) */
static int32_t diverged(const double *x, int64_t nx, double bound) {
    for (int64_t i = 0; i < nx; i++) {
        if (!(fabs(x[i]) <= bound)) return isfinite(x[i]) ? 2 : 1;
    }
    return 0;
}

static int64_t stamp(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000LL + t.tv_nsec;
}

static struct timespec at(int64_t ns) {
    struct timespec t;
    t.tv_sec = ns / 1000000000LL;
    t.tv_nsec = ns % 1000000000LL;
    return t;
}

static void *run(void *arg) {
    loop_t *L = (loop_t *)arg;
    const int64_t n = L->n;
    int64_t next = stamp() + L->period_ns;
    for (int64_t k = 0; k < L->cycles && !L->stop; k++) {
        struct timespec wake = at(next);
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &wake, NULL) == EINTR) {
        }
        int64_t a = stamp();
        double t = (double)k * L->period_s;
        int32_t code = L->controller(t, L->x, L->x + n, L->z, L->z_next, L->tau);
        int64_t b = stamp();
        L->wake_ns[k] = a - next;
        L->controller_ns[k] = b - a;
        if (code < 0) {
            L->status = code;
            break;
        }
        if (b > next + L->period_ns) {
            L->misses++;
        }
        memcpy(L->z, L->z_next, (size_t)L->nz * sizeof(double));
        code = L->plant(t, L->x, L->tau);
        L->plant_ns[k] = stamp() - b;
        L->done = k + 1;
        if (code == 0) code = diverged(L->x, L->nx, L->bound);
        if (code != 0) {
            L->status = 100 + code;
            break;
        }
        next += L->period_ns;
    }
    return NULL;
}

/* the loop's thread: 8 MB of stack (the compiled dynamics keep their work there, about 64 kB a
   kernel), under SCHED_FIFO at priority L->priority if asked and permitted */
static int start(pthread_t *thread, loop_t *L, int fifo) {
    pthread_attr_t attr;
    int err = pthread_attr_init(&attr);
    if (err != 0) return err;
    err = pthread_attr_setstacksize(&attr, (size_t)8 << 20);
    if (err == 0 && fifo) {
        struct sched_param sp;
        memset(&sp, 0, sizeof sp);
        sp.sched_priority = (int)L->priority;
        err = pthread_attr_setinheritsched(&attr, PTHREAD_EXPLICIT_SCHED);
        if (err == 0) err = pthread_attr_setschedpolicy(&attr, SCHED_FIFO);
        if (err == 0) err = pthread_attr_setschedparam(&attr, &sp);
    }
    if (err == 0) err = pthread_create(thread, &attr, run, L);
    pthread_attr_destroy(&attr);
    return err;
}

int64_t dualadapt_run_loop(loop_t *L) {
    pthread_t thread;
    L->done = L->misses = L->status = L->fifo = L->fifo_error = 0;
    int err = L->priority > 0 ? start(&thread, L, 1) : EPERM;
    if (err == 0) {
        L->fifo = 1;
    } else {
        L->fifo_error = err;
        err = start(&thread, L, 0);
        if (err != 0) return -err;
    }
    pthread_join(thread, NULL);
    return 0;
}
