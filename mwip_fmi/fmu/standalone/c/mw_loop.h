/* The loop FMU's step logic (plant + one controller in one FMU), written once; included at the
 * end of a generated loop model file, which includes mw_plant.h with its functions renamed
 * mw_plant_* and mw_controller.h with its functions renamed mw_ctl_*, both over one value table:
 * the controller reads the plant's measurements where the plant writes them, the plant reads
 * its torque where the controller writes it.  The coupling is the master's Gauss-Seidel run of
 * plant_<kind>.ssp (mwip_fmi/cosim/loop.py): the controller's torque is computed on read from
 * the measurement at the communication point, then the plant steps with it, then the
 * controller; the initial exchange is the torque of the plant's initial measurement. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "mw_model.h"

void mw_reset(mw_state *s) {
    mw_plant_reset(s);
    mw_ctl_reset(s);
}

/* the plant first (the master initializes the components in the SSD's order), then the
 * controller, whose torque on read is then that of the initial measurement: the initial exchange */
int mw_initialize(mw_state *s, char *msg) {
    if (mw_plant_initialize(s, msg) != MW_OK) return MW_ERROR;
    return mw_ctl_initialize(s, msg);
}

void mw_refresh(mw_state *s) { mw_ctl_refresh(s); }

int mw_step(mw_state *s, double t, double h, char *msg) {
    double time = s->time;
    for (int i = 0; i < MW_NVARS; i++) /* the controller's check, before the plant takes the torque */
        if (MW_VARS[i].causality == MW_INPUT && !isfinite(s->v[i])) {
            snprintf(msg, MW_MSG, "input %s = %g is not finite", MW_VARS[i].name, s->v[i]);
            return MW_DISCARD;
        }
    mw_ctl_refresh(s); /* the torque at t, from the measurement at t */
    if (s->ready && s->output_failed) { /* the plant would refuse the non-finite torque: say why */
        snprintf(msg, MW_MSG, "the control law failed: %s", s->output_error);
        return MW_DISCARD;
    }
    int st = mw_plant_step(s, t, h, msg);
    if (st != MW_OK && st != MW_WARNING) return st; /* a fall: the master stops there too, the controller not stepped */
    s->time = time; /* each part keeps the communication time as its own FMU does */
    char said[MW_MSG];
    memcpy(said, msg, MW_MSG); /* the plant's warning (a fall with fall_action = hold): the loop goes on */
    int ctl = mw_ctl_step(s, t, h, msg);
    s->time = t + h;
    if (ctl == MW_OK && st == MW_WARNING) memcpy(msg, said, MW_MSG);
    return ctl == MW_OK ? st : ctl;
}

int mw_finished(const mw_state *s) { return mw_plant_finished(s) || mw_ctl_finished(s); }

/* a state both parts can reach (each part's own checks over the one value table) */
int mw_state_reachable(const mw_state *s, char *msg) {
    if (mw_plant_state_reachable(s, msg) != MW_OK) return MW_ERROR;
    return mw_ctl_state_reachable(s, msg);
}

/* a tunable parameter goes to the part it belongs to (its name: "controller.<name>") */
int mw_tune(mw_state *s, int vr, double x, char *msg) {
    static const char ctl[] = "controller.";
    if (strncmp(MW_VARS[vr].name, ctl, sizeof ctl - 1) == 0) return mw_ctl_tune(s, vr, x, msg);
    return mw_plant_tune(s, vr, x, msg);
}

/* directional derivatives: not provided by the loop FMUs (providesDirectionalDerivative is false) */
int mw_directional(const mw_state *s, int init, const unsigned *unknown, size_t nu, const unsigned *known,
                   size_t nk, const double *seed, double *out, char *msg) {
    (void)s, (void)init, (void)unknown, (void)nu, (void)known, (void)nk, (void)seed, (void)out;
    snprintf(msg, MW_MSG, "not provided by this FMU (providesDirectionalDerivative is false)");
    return MW_ERROR;
}
