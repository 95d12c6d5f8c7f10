/* flexbeam_rt.c - the exported controller in real time on POSIX: inner and outer loop threads, the plant emulated in a third thread, measured latency. */
/*
 * Usage: flexbeam-rt [--duration S] [--square P0,P1,HALF | --target P] [--disturbance V]
 *                    [--out FILE.csv] [--stall-inner K,MS] [--stall-outer K,MS]
 *
 * Threads (each periodic with clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)):
 *  - plant, every dt at t_k: applies u_{k-1} over [t_{k-1}, t_k] (one exact ZOH step of the
 *    truth plant; it waits for u_{k-1} if the inner thread is late, counted), then measures
 *    y_k and publishes it: the emulation is in lockstep, so the log replays the SIL run;
 *  - inner, every dt at t_k + dt/4: reads y_k, runs flexbeam_controller_inner_step, publishes
 *    u_k; at a period boundary it first takes the next period's (x_r(kT), u_r) from the
 *    outer thread's double buffer, waiting for it if the outer thread is late (counted);
 *  - outer, every T at t = kT: flexbeam_controller_outer_step for period k+1 (x_r((k+1)T) and
 *    u_r depend only on period k's, known at kT), published through a double buffer indexed
 *    by an atomic period counter, due before (k+1)T; it writes period k+1's slot only once
 *    the inner thread has taken period k-1 from it (waiting if the inner thread is a period
 *    late, counted), so a slot is never read while it is written nor overwritten unread.
 * All three are in lockstep, so whatever the latencies and deadline misses the log is the
 * software-in-the-loop run (`flexbeam simulate --law`), sample for sample. --stall-inner K,MS
 * and --stall-outer K,MS inject one stall of MS ms before inner sample K or outer period K
 * (fault injection: the lockstep under a late thread, tests/test_export.py).
 * SCHED_FIFO (priorities 80, 70, 60 for plant, inner, outer) and mlockall where permitted,
 * a warning otherwise. Prints the wake-up latency (p50, p99, max), the compute time per
 * inner and outer step, the deadline misses and the closed-loop figures; writes the log.
 * Only this program uses threads, clocks, stdio and the heap; the controller does not.
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <sched.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

#include "flexbeam.h"
#include "flexbeam_controller_data.h"
#include "flexbeam_plant_data.h"
#include "flexbeam_sim.h"

#define NS 1000000000LL

typedef struct {
    flexbeam_real x_period[FLEXBEAM_MAX_STATES];
    flexbeam_real u_r;
    flexbeam_real target;
    int status;
} plan_slot;

typedef struct {
    /* settings */
    long samples, periods;
    double square[3], target, disturbance;
    int square_wave;
    long long t0, dt_ns, period_ns;
    /* plant -> inner: the measurement of sample k (seq = k + 1 when published) */
    double y[FLEXBEAM_ESTIMATOR_OUTPUTS], meas[FLEXBEAM_MAX_STATES];
    atomic_long y_seq;
    /* inner -> plant: the command of sample k (seq = k + 1 when published) */
    double u, s_u;
    atomic_long u_seq;
    /* outer -> inner: the plan of period k in slot k % 2, published = k */
    plan_slot slot[2];
    atomic_long published;
    /* controller state of the inner thread, and the outer thread's own */
    flexbeam_controller_state inner_state, outer_state;
    flexbeam_sim_state plant;
    /* measurements (allocated before the threads start) */
    double *log;                 /* samples x (FLEXBEAM_SIM_LOG + 2) */
    long long *lat_plant, *lat_inner, *lat_outer, *cpu_inner, *cpu_outer;
    long inner_misses, outer_misses, plant_stale, measurement_stale;   /* waits in 10 us polls */
    long plan_stale, slot_stale;  /* inner waiting for a plan, outer for a free slot (polls) */
    /* inner -> outer: the last period taken from its slot (the slot may then be rewritten) */
    atomic_long consumed;
    /* fault injection: one stall of stall_ms ms before inner sample / outer period (-1: none) */
    long stall_inner_at, stall_outer_at;
    double stall_inner_ms, stall_outer_ms;
    int fallback_periods;
} rt_shared;

static long long now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * NS + ts.tv_nsec;
}

static void sleep_until(long long t)
{
    struct timespec ts;
    ts.tv_sec = (time_t)(t / NS);
    ts.tv_nsec = (long)(t % NS);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
    }
}

/* Sleep ms milliseconds (relative): the injected stalls. */
static void stall(double ms)
{
    long long ns = (long long)(ms * 1e6);
    struct timespec ts;
    ts.tv_sec = (time_t)(ns / NS);
    ts.tv_nsec = (long)(ns % NS);
    while (nanosleep(&ts, &ts) == EINTR) {
    }
}

/* Sleep 10 us (relative): a wait that lets lower-priority threads run. */
static void pause_briefly(void)
{
    struct timespec ts = {0, 10000};
    nanosleep(&ts, NULL);
}

static double target_at(const rt_shared *sh, double t)
{
    if (!sh->square_wave) {
        return sh->target;
    }
    return ((long)floor(t / sh->square[2] + 1e-9) % 2 == 0) ? sh->square[0] : sh->square[1];
}

static void *plant_thread(void *arg)
{
    rt_shared *sh = (rt_shared *)arg;
    const flexbeam_sim_params *p = &flexbeam_data_plant;
    long k;
    for (k = 0; k < sh->samples; ++k) {
        long long due = sh->t0 + k * sh->dt_ns, woke;
        sleep_until(due);
        woke = now_ns();
        sh->lat_plant[k] = woke - due;
        if (k > 0) {
            double drive;
            /* lockstep: wait for u_{k-1} (counted; a blocking wait, so that a lower-priority
             * thread on this CPU can run) */
            while (atomic_load_explicit(&sh->u_seq, memory_order_acquire) < k) {
                ++sh->plant_stale;
                pause_briefly();
            }
            drive = sh->s_u + sh->disturbance;
            flexbeam_plant_advance(p, &sh->plant, drive);
        }
        flexbeam_plant_measure(p, &sh->plant, NULL, sh->meas, sh->y);
        {
            double *row = sh->log + k * (FLEXBEAM_SIM_LOG + 2);
            flexbeam_plant_log_row(p, &sh->plant, 0.0, 0.0, 0.0, 0, row);
        }
        atomic_store_explicit(&sh->y_seq, k + 1, memory_order_release);
    }
    return NULL;
}

static void *inner_thread(void *arg)
{
    rt_shared *sh = (rt_shared *)arg;
    const flexbeam_controller *c = &flexbeam_data_controller;
    flexbeam_real m[FLEXBEAM_MAX_STATES];
    flexbeam_inner_output io;
    long k;
    int i;
    for (k = 0; k < sh->samples; ++k) {
        long long due = sh->t0 + k * sh->dt_ns + sh->dt_ns / 4, woke, done;
        long period = k / c->steps_per_period;
        double *row = sh->log + k * (FLEXBEAM_SIM_LOG + 2);
        int status;
        double u;
        sleep_until(due);
        if (k == sh->stall_inner_at) {
            stall(sh->stall_inner_ms);
        }
        woke = now_ns();
        sh->lat_inner[k] = woke - due;
        if (k % c->steps_per_period == 0 && period > 0) {
            const plan_slot *ps = &sh->slot[period % 2];
            /* lockstep: wait for this period's plan (the outer thread is late: counted, and
             * its deadline miss too); holding the reference instead would leave the SIL run */
            while (atomic_load_explicit(&sh->published, memory_order_acquire) < period) {
                ++sh->plan_stale;
                pause_briefly();
            }
            flexbeam_controller_hold(c, &sh->inner_state, ps->x_period, ps->u_r);
            sh->inner_state.target = ps->target;
            atomic_store_explicit(&sh->consumed, period, memory_order_release);
        }
        while (atomic_load_explicit(&sh->y_seq, memory_order_acquire) < k + 1) {
            ++sh->measurement_stale;          /* the plant is late: wait for y_k */
            pause_briefly();
        }
        if (c->estimator) {
            m[0] = (flexbeam_real)sh->y[0];
            m[1] = (flexbeam_real)sh->y[1];
        } else {
            for (i = 0; i < c->n_ref; ++i) {
                m[i] = (flexbeam_real)sh->meas[i];
            }
        }
        row[FLEXBEAM_SIM_LOG] = (double)sh->inner_state.u_r;
        row[FLEXBEAM_SIM_LOG + 1] = (double)sh->inner_state.target;
        status = flexbeam_controller_inner_step(c, &sh->inner_state, m, &io);
        u = (double)io.u;
        sh->u = u;
        sh->s_u = u != u ? 0.0 : u > flexbeam_data_plant.input_limit ? flexbeam_data_plant.input_limit
                  : (u < -flexbeam_data_plant.input_limit ? -flexbeam_data_plant.input_limit : u);
        atomic_store_explicit(&sh->u_seq, k + 1, memory_order_release);
        done = now_ns();
        sh->cpu_inner[k] = done - woke;
        if (done > sh->t0 + (k + 1) * sh->dt_ns) {
            ++sh->inner_misses;              /* u_k not ready when the plant needs it */
        }
        row[0] = u;
        row[1] = sh->s_u;
        row[7] = (double)io.V;
        row[8] = (double)status;
    }
    return NULL;
}

static void *outer_thread(void *arg)
{
    rt_shared *sh = (rt_shared *)arg;
    const flexbeam_controller *c = &flexbeam_data_controller;
    double T = flexbeam_data_plant.dt * c->steps_per_period;
    flexbeam_outer_output oo;
    long k;
    int i;
    for (k = 0; k + 1 < sh->periods; ++k) {
        long long due = sh->t0 + k * sh->period_ns, woke, done;
        plan_slot *ps = &sh->slot[(k + 1) % 2];
        double target = target_at(sh, (double)(k + 1) * T);
        int status;
        sleep_until(due);
        if (k == sh->stall_outer_at) {
            stall(sh->stall_outer_ms);
        }
        woke = now_ns();
        sh->lat_outer[k] = woke - due;
        if (c->law) {
            status = flexbeam_controller_outer_step(c, &sh->outer_state, (flexbeam_real)target,
                                                    &oo);
            sh->fallback_periods += oo.action == FLEXBEAM_OUTER_TAIL
                                    || oo.action == FLEXBEAM_OUTER_BRAKE
                                    || oo.action == FLEXBEAM_OUTER_HOLD;
        } else {
            flexbeam_real rest[FLEXBEAM_MAX_STATES] = {0};
            rest[c->base_index] = (flexbeam_real)target;
            status = flexbeam_controller_hold(c, &sh->outer_state, rest, 0.0);
        }
        /* period k+1 shares its slot with period k-1: write it once the inner thread has
         * taken k-1 (a blocking wait, counted; the inner thread is then a period late) */
        while (atomic_load_explicit(&sh->consumed, memory_order_acquire) < k - 1) {
            ++sh->slot_stale;
            pause_briefly();
        }
        for (i = 0; i < c->n_ref; ++i) {
            ps->x_period[i] = sh->outer_state.x_period[i];
        }
        ps->u_r = sh->outer_state.u_r;
        ps->target = (flexbeam_real)target;
        ps->status = status;
        atomic_store_explicit(&sh->published, k + 1, memory_order_release);
        done = now_ns();
        sh->cpu_outer[k] = done - woke;
        if (done > sh->t0 + (k + 1) * sh->period_ns) {
            ++sh->outer_misses;
        }
    }
    return NULL;
}

static int compare_ll(const void *a, const void *b)
{
    long long x = *(const long long *)a, y = *(const long long *)b;
    return (x > y) - (x < y);
}

static void stats(const char *name, long long *v, long n)
{
    if (n <= 0) {
        return;
    }
    qsort(v, (size_t)n, sizeof *v, compare_ll);
    printf("| %-22s | %9.1f | %9.1f | %9.1f | %7ld |\n", name, (double)v[n / 2] / 1e3,
           (double)v[(long)(0.99 * (double)(n - 1))] / 1e3, (double)v[n - 1] / 1e3, n);
}

static int start_thread(pthread_t *th, void *(*fn)(void *), void *arg, int priority,
                        int *realtime)
{
    pthread_attr_t attr;
    struct sched_param sp;
    int rc;
    if (*realtime) {
        pthread_attr_init(&attr);
        pthread_attr_setinheritsched(&attr, PTHREAD_EXPLICIT_SCHED);
        pthread_attr_setschedpolicy(&attr, SCHED_FIFO);
        sp.sched_priority = priority;
        pthread_attr_setschedparam(&attr, &sp);
        rc = pthread_create(th, &attr, fn, arg);
        pthread_attr_destroy(&attr);
        if (rc == 0) {
            return 0;
        }
        fprintf(stderr, "flexbeam-rt: warning: SCHED_FIFO refused (%s); running with the "
                        "default scheduler, latencies are not real-time\n", strerror(rc));
        *realtime = 0;
    }
    return pthread_create(th, NULL, fn, arg);
}

int main(int argc, char **argv)
{
    const flexbeam_controller *c = &flexbeam_data_controller;
    static rt_shared sh;
    double duration = 10.0, T;
    const char *path = "flexbeam-rt.csv";
    flexbeam_real x_ref0[FLEXBEAM_MAX_STATES] = {0};
    pthread_t th[3];
    int i, realtime = 1, locked, status;
    long k, cols = FLEXBEAM_SIM_LOG + 2;
    double peak_w = 0.0, max_u = 0.0;
    FILE *out;

    sh.square_wave = 1;
    sh.stall_inner_at = -1;
    sh.stall_outer_at = -1;
    sh.square[0] = 0.0;
    sh.square[1] = 0.4;
    sh.square[2] = 1.0;
    for (i = 1; i + 1 < argc; i += 2) {
        if (strcmp(argv[i], "--duration") == 0) {
            duration = atof(argv[i + 1]);
        } else if (strcmp(argv[i], "--target") == 0) {
            sh.square_wave = 0;
            sh.target = atof(argv[i + 1]);
        } else if (strcmp(argv[i], "--square") == 0) {
            if (sscanf(argv[i + 1], "%lf,%lf,%lf", &sh.square[0], &sh.square[1],
                       &sh.square[2]) != 3 || !(sh.square[2] > 0.0)) {
                fprintf(stderr, "flexbeam-rt: --square = %s: must be P0,P1,HALF with HALF > 0\n",
                        argv[i + 1]);
                return 2;
            }
        } else if (strcmp(argv[i], "--disturbance") == 0) {
            sh.disturbance = atof(argv[i + 1]);
        } else if (strcmp(argv[i], "--out") == 0) {
            path = argv[i + 1];
        } else if (strcmp(argv[i], "--stall-inner") == 0
                   || strcmp(argv[i], "--stall-outer") == 0) {
            int inner = strcmp(argv[i], "--stall-inner") == 0;
            long at;
            double ms;
            if (sscanf(argv[i + 1], "%ld,%lf", &at, &ms) != 2 || at < 0
                || !(ms > 0.0 && ms <= 10000.0)) {
                fprintf(stderr, "flexbeam-rt: %s = %s: must be K,MS with K >= 0 and MS in "
                                "(0, 10000]\n", argv[i], argv[i + 1]);
                return 2;
            }
            *(inner ? &sh.stall_inner_at : &sh.stall_outer_at) = at;
            *(inner ? &sh.stall_inner_ms : &sh.stall_outer_ms) = ms;
        } else {
            fprintf(stderr, "flexbeam-rt: unknown option %s\n", argv[i]);
            return 2;
        }
    }
    if (i < argc || !(duration > 0.0 && duration <= 3600.0)) {
        fprintf(stderr, "flexbeam-rt: options come in pairs; --duration in (0, 3600] s\n");
        return 2;
    }
    status = flexbeam_controller_check(c);
    if (status) {
        fprintf(stderr, "flexbeam-rt: controller refused: %s\n", flexbeam_status_message(status));
        return 1;
    }
    T = flexbeam_data_plant.dt * c->steps_per_period;
    sh.periods = (long)(duration / T + 1.0 - 1e-9);
    sh.samples = sh.periods * c->steps_per_period;
    sh.dt_ns = (long long)llround(flexbeam_data_plant.dt * 1e9);
    sh.period_ns = sh.dt_ns * c->steps_per_period;
    sh.log = (double *)calloc((size_t)(sh.samples * cols), sizeof(double));
    sh.lat_plant = (long long *)calloc((size_t)sh.samples, sizeof(long long));
    sh.lat_inner = (long long *)calloc((size_t)sh.samples, sizeof(long long));
    sh.cpu_inner = (long long *)calloc((size_t)sh.samples, sizeof(long long));
    sh.lat_outer = (long long *)calloc((size_t)sh.periods, sizeof(long long));
    sh.cpu_outer = (long long *)calloc((size_t)sh.periods, sizeof(long long));
    if (!sh.log || !sh.lat_plant || !sh.lat_inner || !sh.cpu_inner || !sh.lat_outer
        || !sh.cpu_outer) {
        fprintf(stderr, "flexbeam-rt: out of memory for %ld samples\n", sh.samples);
        return 1;
    }
    x_ref0[c->base_index] = 0.0;
    flexbeam_controller_init(c, &sh.inner_state, x_ref0, (flexbeam_real)target_at(&sh, 0.0));
    sh.outer_state = sh.inner_state;
    memset(&sh.plant, 0, sizeof sh.plant);
    atomic_init(&sh.y_seq, 0);
    atomic_init(&sh.u_seq, 0);
    atomic_init(&sh.published, 0);
    atomic_init(&sh.consumed, 0);
    locked = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
    if (!locked) {
        fprintf(stderr, "flexbeam-rt: warning: mlockall refused (%s); page faults may add "
                        "latency\n", strerror(errno));
    }
    sh.t0 = now_ns() + 50000000LL;      /* start in 50 ms */
    if (start_thread(&th[0], plant_thread, &sh, 80, &realtime)
        || start_thread(&th[1], inner_thread, &sh, 70, &realtime)
        || start_thread(&th[2], outer_thread, &sh, 60, &realtime)) {
        fprintf(stderr, "flexbeam-rt: cannot start the threads\n");
        return 1;
    }
    for (i = 0; i < 3; ++i) {
        pthread_join(th[i], NULL);
    }
    out = fopen(path, "w");
    if (!out) {
        fprintf(stderr, "flexbeam-rt: --out = %s: cannot be written\n", path);
        return 2;
    }
    fprintf(out, "t,u,u_applied,tip_position,tip_deflection,tip_deflection_rate,base_position,"
                 "base_velocity,V,status,u_r,target\n");
    for (k = 0; k < sh.samples; ++k) {
        const double *row = sh.log + k * cols;
        fprintf(out, "%.17g", (double)k * flexbeam_data_plant.dt);
        for (i = 0; i < cols; ++i) {
            fprintf(out, ",%.17g", row[i]);
        }
        fprintf(out, "\n");
        peak_w = fabs(row[3]) > peak_w ? fabs(row[3]) : peak_w;
        max_u = fabs(row[0]) > max_u ? fabs(row[0]) : max_u;
    }
    fclose(out);
    printf("flexbeam-rt: %.3g s, inner %g Hz, outer %g Hz, SCHED_FIFO %s, mlockall %s\n",
           (double)sh.samples * flexbeam_data_plant.dt, 1.0 / flexbeam_data_plant.dt, 1.0 / T,
           realtime ? "yes" : "no", locked ? "yes" : "no");
    printf("| %-22s | %9s | %9s | %9s | %7s |\n", "(us)", "p50", "p99", "max", "count");
    printf("|%s|%s|%s|%s|%s|\n", "------------------------", "-----------", "-----------",
           "-----------", "---------");
    stats("wake-up latency plant", sh.lat_plant, sh.samples);
    stats("wake-up latency inner", sh.lat_inner, sh.samples);
    stats("wake-up latency outer", sh.lat_outer, sh.periods - 1);
    stats("compute inner step", sh.cpu_inner, sh.samples);
    stats("compute outer step", sh.cpu_outer, sh.periods - 1);
    printf("deadline misses: inner %ld, outer %ld; plant waited for u %ld times, inner for y "
           "%ld polls, inner for a plan %ld polls, outer for a free slot %ld polls; outer "
           "fallbacks %d\n", sh.inner_misses, sh.outer_misses, sh.plant_stale,
           sh.measurement_stale, sh.plan_stale, sh.slot_stale, sh.fallback_periods);
    printf("closed loop: peak |w| %.4g mm, max |u| %.4g V, final tip %.6g m (target %.6g m); "
           "log %s\n", 1e3 * peak_w, max_u, sh.log[(sh.samples - 1) * cols + 2],
           sh.log[(sh.samples - 1) * cols + FLEXBEAM_SIM_LOG + 1], path);
    return sh.inner_misses || sh.outer_misses ? 3 : 0;
}
