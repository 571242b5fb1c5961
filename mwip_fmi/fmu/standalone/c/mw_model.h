/* The model side of the standalone FMUs: what the shared FMI layers (fmi2.c, fmi3.c) call.
 *
 * Each FMU has one generated model file (its variable table and the arithmetic traced from the
 * core) that includes mw_plant.h or mw_controller.h, the step logic written once for every
 * plant or controller FMU (as mwip_fmi/fmu/models.py is for the Python FMUs).
 * Every value is held as a double in mw_state.v, indexed by value reference; the whole
 * instance state is plain data, so an FMU state is a copy of it. */
#ifndef MW_MODEL_H
#define MW_MODEL_H

#include <stddef.h>
#include <stdint.h>
#include "mwip_rng.h"

#define MW_MAXV 64   /* variables per FMU */
#define MW_MAXP 16   /* derived plant parameters */
#define MW_MAXMEM 8  /* controller memory values */
#define MW_MAXPLAN 8 /* a designed controller's plan (the LQR's K, x*, tau*) */
#define MW_MSG 512

enum { MW_REAL = 0, MW_INTEGER = 1, MW_BOOLEAN = 2 };
enum { MW_PARAMETER = 0, MW_INPUT = 1, MW_OUTPUT = 2, MW_CONSTANT = 3, MW_INDEPENDENT = 4 /* FMI 3.0 time */,
       MW_LOCAL = 5 /* Model Exchange: a state derivative, the event indicator */ };
enum { MW_OK = 0, MW_WARNING = 1, MW_DISCARD = 2, MW_ERROR = 3 };
/* life cycle, as the FMI layers see it (Model Exchange: Event Mode and Continuous-Time Mode for
 * Step Mode) */
enum { MW_INSTANTIATED = 0, MW_INIT_MODE = 1, MW_STEP_MODE = 2, MW_TERMINATED = 3, MW_EVENT_MODE = 4,
       MW_CT_MODE = 5 };
#define MW_RUNNING(phase) ((phase) == MW_STEP_MODE || (phase) == MW_EVENT_MODE || (phase) == MW_CT_MODE)

typedef struct {
    const char *name;
    int type;        /* MW_REAL, MW_INTEGER, MW_BOOLEAN */
    int causality;   /* MW_PARAMETER, MW_INPUT, MW_OUTPUT, MW_CONSTANT */
    double start;    /* outputs: 0 / false until initialized */
    int has_low, low_open, has_high, high_open;
    double low, high;
    const char *range; /* the range and unit as Spec.check prints them ("(0, inf) s"), for messages */
    const char *unit;  /* " s" after a value, "" for none or "1" (Spec._unit) */
    int tunable;       /* a parameter that may change after initialization (mw_tune) */
} mw_var;

typedef struct mw_state {
    uint32_t magic, version;        /* MW_STATE_MAGIC, MW_STATE_VERSION */
    uint64_t token;                 /* hash of the FMU's instantiation token: a state fits one FMU */
    double v[MW_MAXV];
    double time, start_time;
    int phase;
    int valid;                      /* initialized successfully and not terminated */
    int stale;                      /* a value changed since the controller outputs were computed */
    char invalid[MW_MSG];           /* why steps are refused */
    /* plant */
    double pp[MW_MAXP], q[4], th_w0, fall_time, tau1_applied, t, D_w, D_b, tau1_amplitude, t0, sd[3];
    double noise[3];
    int64_t noise_index;
    int fallen;
    double tau1_held;               /* Model Exchange: the body disturbance since the last event */
    mwip_rng rng;
    /* controller */
    double mem[MW_MAXMEM];
    double plan[MW_MAXPLAN], plan_ref; /* a designed law's plan and the reference it is for */
    int ready;                      /* initialized: the outputs are computed on read */
    int output_failed;
    char output_error[MW_MSG];
} mw_state;

#define MW_STATE_MAGIC 0x4d574950u /* "MWIP" */
#define MW_STATE_VERSION 4u /* 2: the checksum is keyed; 3: a designed law's plan (the LQR's K), the controller's
                               `ready`; 4: Model Exchange (its phases, tau1_held) */

/* the generated model file defines these */
extern const mw_var MW_VARS[];
extern const int MW_NVARS;
extern const char MW_TOKEN[];      /* guid (FMI 2.0) / instantiationToken (FMI 3.0) */
extern const char MW_MODEL_NAME[];

/* and, through mw_plant.h or mw_controller.h, these */
void mw_reset(mw_state *s);                                  /* start values, not initialized */
int mw_initialize(mw_state *s, char *msg);                   /* MW_OK or MW_ERROR (msg says why) */
int mw_step(mw_state *s, double t, double h, char *msg);     /* MW_OK, MW_WARNING (taken; msg for the log) or
                                                               MW_DISCARD (msg says why) */
void mw_refresh(mw_state *s);                                /* outputs computed on read */
int mw_finished(const mw_state *s);                          /* no further step possible (a fall) */
int mw_state_reachable(const mw_state *s, char *msg);        /* MW_OK, or MW_ERROR: no run reaches it (why) */
int mw_tune(mw_state *s, int vr, double x, char *msg);       /* a tunable parameter: MW_OK or MW_ERROR */
/* fmiXGetDirectionalDerivative: out[i] = sum_j d unknown[i] / d known[j] * seed[j] (every reference a
 * Real of this FMU, checked by mw_directional.h; ``init``: in Initialization Mode, on an initialized
 * copy of the state): MW_OK, or MW_ERROR (msg names the reference) */
int mw_directional(const mw_state *s, int init, const unsigned *unknown, size_t nu, const unsigned *known,
                   size_t nk, const double *seed, double *out, char *msg);

uint64_t mw_hash(const void *data, size_t n, uint64_t h);    /* FNV-1a 64 */

#endif
