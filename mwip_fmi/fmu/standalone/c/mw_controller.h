/* A controller FMU's step logic (as mwip_fmi/fmu/models.py ControllerModel), written once;
 * included at the end of a generated controller model file, which defines IX_Y (the measured
 * inputs), IX_REF, IX_TAU, IX_DIAG, CTL_NMEM, CTL_MEM0, CTL_FIXED, CTL_DESIGN_REF, CTL_NPLAN,
 * CTL_NPROBLEM, CTL_DESIGN_FAILED and the traced ctl_output, ctl_advance, ctl_nominal, ctl_relations (a
 * parametric law) and ctl_problem (a designed law, the LQR).
 *
 * A designed law reads a plan (the LQR's K, x* and tau*) solved from the traced problem by
 * mw_care (the core's care.py in C): at initialization, when dth_w_ref changes (as LQR.output
 * redesigns) and when a tunable parameter is set (mw_tune). */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "mw_model.h"
#include "mw_params.h"
#if CTL_NPLAN > 0
#include "mw_care.h"
#if CTL_NPLAN > MW_MAXPLAN || CTL_NPROBLEM != 20
#error "the LQR's plan and problem (mwip_fmi/core/controllers/lqr.py) do not fit"
#endif
#endif

/* The plan for the reference `ref` from the parameters in s->v (lqr.solve_plan): MW_OK, or
 * MW_ERROR with msg saying why (no equilibrium (6), no stabilising Riccati solution). */
static int ctl_design(mw_state *s, double ref, char *msg) {
#if CTL_NPLAN > 0
    double prob[CTL_NPROBLEM], K[3], P[9];
    if (ctl_problem(s->v, ref, prob)) {
        snprintf(msg, MW_MSG, "NoEquilibrium: eq. (6): no upright equilibrium of the nominal model for "
                 "dth_w_ref = %.17g rad/s", ref);
        return MW_ERROR;
    }
    if (!mw_care(prob + 4, prob + 13, prob + 16, prob[19], K, P)) {
        snprintf(msg, MW_MSG, "%s", CTL_DESIGN_FAILED);
        return MW_ERROR;
    }
    for (int i = 0; i < 3; i++) s->plan[i] = K[i];
    for (int i = 0; i < 4; i++) s->plan[3 + i] = prob[i]; /* x1*, x2*, x3*, tau* */
    s->plan_ref = ref;
#else
    (void)s, (void)ref, (void)msg;
#endif
    return MW_OK;
}

/* the parameter set's relations (ParamSet.relations), for a parametric law */
static int ctl_check_relations(const mw_state *s, char *msg) {
#if CTL_FIXED
    (void)s, (void)msg;
    return MW_OK;
#else
    return ctl_relations(s->v, msg) ? MW_ERROR : MW_OK;
#endif
}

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
        } else if (CTL_NPLAN > 0 && ref != s->plan_ref && ctl_design(s, ref, s->output_error) != MW_OK) {
            s->output_failed = 1; /* as LQR.output: the design for the new reference failed */
        } else {
            double t_, s_;
            if (ctl_output(s->v, y, ref, s->time, s->mem, s->plan, &t_, &s_)) {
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

/* the shared checks (time, flags, parameters); the memory is whatever the law made of its inputs */
int mw_state_reachable(const mw_state *s, char *msg) { return mw_state_common(s, msg); }

/* A tunable parameter set after initialization (as ControllerModel.tune): checked as at
 * initialization (its range, the relations, a designed law's new plan); on success it is used from
 * now on (the outputs on read, the next step), else MW_ERROR with msg and nothing changes. */
int mw_tune(mw_state *s, int i, double x, char *msg) {
    if (CTL_FIXED) {
        snprintf(msg, MW_MSG, "the parameters of a fixed design cannot change");
        return MW_ERROR;
    }
    double old = s->v[i], plan[MW_MAXPLAN], plan_ref = s->plan_ref;
    memcpy(plan, s->plan, sizeof plan);
    s->v[i] = x;
    if (mw_check_parameter(s, i, msg) != MW_OK || ctl_check_relations(s, msg) != MW_OK ||
        ctl_design(s, s->v[IX_REF], msg) != MW_OK) {
        s->v[i] = old;
        memcpy(s->plan, plan, sizeof plan);
        s->plan_ref = plan_ref;
        return MW_ERROR;
    }
    s->stale = 1;
    return MW_OK;
}

int mw_initialize(mw_state *s, char *msg) {
    if (mw_check_parameters(s, -1, msg) != MW_OK) return MW_ERROR;
    if (ctl_nominal(s->v)) { /* Controller.__init__ raised on the nominal model (r = 1e300) */
        snprintf(msg, MW_MSG, "OverflowError: (34, 'Numerical result out of range')");
        return MW_ERROR;
    }
    s->time = s->start_time;
    if (CTL_FIXED && s->v[IX_REF] != CTL_DESIGN_REF) {
        snprintf(msg, MW_MSG, "ValueError: this standalone FMU's design was made at build time for dth_w_ref = "
                 "%.17g rad/s, not %.17g (use the Python FMU to change the reference)", CTL_DESIGN_REF,
                 s->v[IX_REF]);
        return MW_ERROR;
    }
    if (ctl_check_relations(s, msg) != MW_OK || ctl_design(s, s->v[IX_REF], msg) != MW_OK) return MW_ERROR;
    for (int i = 0; i < CTL_NMEM; i++) s->mem[i] = CTL_MEM0[i];
    s->ready = 1;
    s->stale = 1;
    mw_refresh(s);
    return MW_OK;
}

int mw_step(mw_state *s, double t, double h, char *msg) {
    if (mw_check_step(s, t, h, msg) != MW_OK) return MW_DISCARD;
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

/* directional derivatives: not provided by the controller FMUs (providesDirectionalDerivative is
 * false in their modelDescription.xml) */
int mw_directional(const mw_state *s, int init, const unsigned *unknown, size_t nu, const unsigned *known,
                   size_t nk, const double *seed, double *out, char *msg) {
    (void)s, (void)init, (void)unknown, (void)nu, (void)known, (void)nk, (void)seed, (void)out;
    snprintf(msg, MW_MSG, "not provided by this FMU (providesDirectionalDerivative is false)");
    return MW_ERROR;
}
