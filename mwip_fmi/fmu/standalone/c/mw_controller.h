/* A controller FMU's step logic (as mwip_fmi/fmu/models.py ControllerModel), written once;
 * included at the end of a generated controller model file, which defines IX_Y (the measured
 * inputs), IX_REF, IX_TAU, IX_DIAG, CTL_NMEM, CTL_MEM0, CTL_FIXED, CTL_DESIGN_REF and the traced
 * ctl_output and ctl_advance. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "mw_model.h"
#include "mw_params.h"

void mw_reset(mw_state *s) {
    mw_start_values(s);
    s->time = s->start_time;
    s->valid = 0;
    s->ready = 0;
    s->stale = 1;
    snprintf(s->invalid, MW_MSG, "not initialized");
}

void mw_refresh(mw_state *s) {
    if (!s->ready || !s->stale) return;
    double y[4], ref = s->v[IX_REF], tau = NAN, diag = NAN;
    int finite = isfinite(ref) && isfinite(s->time);
    for (int i = 0; i < 4; i++) {
        y[i] = s->v[IX_Y[i]];
        finite = finite && isfinite(y[i]);
    }
    for (int i = 0; i < CTL_NMEM; i++) finite = finite && isfinite(s->mem[i]);
    s->output_failed = 0;
    if (finite) {
        if (CTL_FIXED && ref != CTL_DESIGN_REF) {
            s->output_failed = 1;
            snprintf(s->output_error, MW_MSG, "ValueError: this standalone FMU's design was made at build time for "
                     "dth_w_ref = %.17g rad/s, not %.17g (use the Python FMU to change the reference)",
                     CTL_DESIGN_REF, ref);
        } else {
            double t_, s_;
            if (ctl_output(s->v, y, ref, s->time, s->mem, &t_, &s_)) {
                s->output_failed = 1; /* Python raised: ValueError (no equilibrium) or ArithmeticError */
                snprintf(s->output_error, MW_MSG, "ValueError: a math domain error or overflow in the control "
                         "law (no upright equilibrium for dth_w_ref = %.17g, or a huge input)", ref);
            } else {
                tau = t_;
                diag = s_;
            }
        }
    }
    s->v[IX_TAU] = tau;
    s->v[IX_DIAG] = diag;
    s->stale = 0;
}

int mw_finished(const mw_state *s) { (void)s; return 0; }

int mw_initialize(mw_state *s, char *msg) {
    if (mw_check_parameters(s, -1, msg) != MW_OK) return MW_ERROR;
    s->time = s->start_time;
    if (CTL_FIXED && s->v[IX_REF] != CTL_DESIGN_REF) {
        snprintf(msg, MW_MSG, "ValueError: this standalone FMU's design was made at build time for dth_w_ref = "
                 "%.17g rad/s, not %.17g (use the Python FMU to change the reference)", CTL_DESIGN_REF,
                 s->v[IX_REF]);
        return MW_ERROR;
    }
    for (int i = 0; i < CTL_NMEM; i++) s->mem[i] = CTL_MEM0[i];
    s->ready = 1;
    s->stale = 1;
    mw_refresh(s);
    return MW_OK;
}

int mw_step(mw_state *s, double t, double h, char *msg) {
    if (!(isfinite(h) && h > 0)) {
        snprintf(msg, MW_MSG, "communication step size %.17g must be finite and > 0", h);
        return MW_DISCARD;
    }
    if (!isfinite(t)) {
        snprintf(msg, MW_MSG, "communication point %.17g is not finite", t);
        return MW_DISCARD;
    }
    double a = fabs(s->time);
    if (t < s->time - 1e-9 * (a > 1.0 ? a : 1.0)) {
        snprintf(msg, MW_MSG, "communication point t = %.17g s goes back in time (this instance is at t = %.17g s; "
                 "restore an FMU state to go back)", t, s->time);
        return MW_DISCARD;
    }
    for (int i = 0; i < MW_NVARS; i++)
        if (MW_VARS[i].causality == MW_INPUT && !isfinite(s->v[i])) {
            snprintf(msg, MW_MSG, "input %s = %g is not finite", MW_VARS[i].name, s->v[i]);
            return MW_DISCARD;
        }
    mw_refresh(s);
    if (s->output_failed) {
        snprintf(msg, MW_MSG, "the control law failed: %s", s->output_error);
        return MW_DISCARD;
    }
    double mem[MW_MAXMEM];
    memcpy(mem, s->mem, sizeof mem);
    ctl_advance(s->v, h, s->v[IX_REF], mem);
    memcpy(s->mem, mem, sizeof mem);
    s->time = t + h;
    s->stale = 1;
    return MW_OK;
}
