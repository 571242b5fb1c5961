/* Range checks of the parameters (mwip_fmi.core.params.Spec.check) over the variable table. */
#ifndef MW_PARAMS_H
#define MW_PARAMS_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "mw_model.h"

/* MW_OK, or MW_ERROR with msg naming the parameter and its allowed range: the texts of
 * Spec.check (and the "invalid parameter: " the Python FMUs put before a ParameterError), over
 * the ranges and units the generated MW_VARS took from the core's parameter table */
static int mw_check_parameter(const mw_state *s, int i, char *msg) {
    const mw_var *var = &MW_VARS[i];
    double x = s->v[i];
    if (var->type == MW_BOOLEAN) return MW_OK; /* stored as 0 / 1 by the setters */
    if (!isfinite(x)) {
        snprintf(msg, MW_MSG, "invalid parameter: parameter %s = %s is not finite; allowed range %s", var->name,
                 isnan(x) ? "nan" : x > 0 ? "inf" : "-inf", var->range);
        return MW_ERROR;
    }
    if ((var->has_low && (var->low_open ? x <= var->low : x < var->low)) ||
        (var->has_high && (var->high_open ? x >= var->high : x > var->high))) {
        /* Spec.show: an Integer's value in full (2147483648, not 2.14748e+09) */
        if (var->type == MW_INTEGER && x == floor(x) && fabs(x) < 1e18)
            snprintf(msg, MW_MSG, "invalid parameter: parameter %s = %.0f%s is out of range; allowed %s", var->name,
                     x, var->unit, var->range);
        else
            snprintf(msg, MW_MSG, "invalid parameter: parameter %s = %g%s is out of range; allowed %s", var->name, x,
                     var->unit, var->range);
        return MW_ERROR;
    }
    if (var->type == MW_INTEGER && x != floor(x)) {
        snprintf(msg, MW_MSG, "invalid parameter: parameter %s = %.17g must be an integer", var->name, x);
        return MW_ERROR;
    }
    return MW_OK;
}

/* every parameter, ``first`` (if >= 0) before the others */
static int mw_check_parameters(const mw_state *s, int first, char *msg) {
    if (first >= 0 && mw_check_parameter(s, first, msg) != MW_OK) return MW_ERROR;
    for (int i = 0; i < MW_NVARS; i++)
        if (MW_VARS[i].causality == MW_PARAMETER && i != first && mw_check_parameter(s, i, msg) != MW_OK)
            return MW_ERROR;
    return MW_OK;
}

/* What every FMU state must satisfy (mw_state_reachable of the plant and the controllers adds its
 * own): a finite time, flags that are flags, Integer and Boolean values that are such, and once
 * initialized parameters a run accepts (mw_check_parameter: noise_period 0, substeps 1e9 or 0 are
 * refused here, as the Python FMUs refuse "a state no run can reach"). */
static int mw_state_common(const mw_state *s, char *msg) {
    if (!isfinite(s->time) || !isfinite(s->start_time)) {
        snprintf(msg, MW_MSG, "its time %g is not finite", isfinite(s->time) ? s->start_time : s->time);
        return MW_ERROR;
    }
    if (((s->valid | s->stale | s->fallen) & ~1) || (s->valid && !MW_RUNNING(s->phase))) {
        snprintf(msg, MW_MSG, "not a state of a run: flags %d %d %d in phase %d", s->valid, s->stale, s->fallen,
                 s->phase);
        return MW_ERROR;
    }
    for (int i = 0; i < MW_NVARS; i++) {
        const mw_var *var = &MW_VARS[i];
        double x = s->v[i];
        if ((var->type == MW_BOOLEAN && x != 0.0 && x != 1.0) ||
            (var->type == MW_INTEGER && !(x == floor(x) && x >= -2147483648.0 && x <= 2147483647.0))) {
            snprintf(msg, MW_MSG, "not a state of a run: %s = %.17g is not %s", var->name, x,
                     var->type == MW_BOOLEAN ? "a Boolean" : "an Integer");
            return MW_ERROR;
        }
        if (s->valid && var->causality == MW_PARAMETER && mw_check_parameter(s, i, msg) != MW_OK) return MW_ERROR;
    }
    return MW_OK;
}

/* x as Python's repr prints it for the values a message meets (0.0, -1.0, 0.001, nan, inf):
 * the shortest %g that reads back as x, with ".0" after a whole number */
static const char *mw_repr(double x, char buf[40]) {
    if (isnan(x)) return "nan";
    if (isinf(x)) return x > 0 ? "inf" : "-inf";
    for (int p = 1; p <= 17; p++) {
        snprintf(buf, 40, "%.*g", p, x);
        if (strtod(buf, NULL) == x) break;
    }
    if (!strpbrk(buf, ".e")) strcat(buf, ".0");
    return buf;
}

/* Model.check_step: the communication point and step a doStep is given, for every model (the
 * plant, the controllers and any model file that includes this); MW_OK, or MW_DISCARD and why */
static int mw_check_step(const mw_state *s, double t, double h, char *msg) {
    char a[40], b[40];
    if (!(isfinite(h) && h > 0)) {
        snprintf(msg, MW_MSG, "communication step size %s must be finite and > 0", mw_repr(h, a));
        return MW_DISCARD;
    }
    if (!isfinite(t)) {
        snprintf(msg, MW_MSG, "communication point %s is not finite", mw_repr(t, a));
        return MW_DISCARD;
    }
    double at = fabs(s->time);
    if (t < s->time - 1e-9 * (at > 1.0 ? at : 1.0)) {
        snprintf(msg, MW_MSG, "communication point t = %s s goes back in time (this instance is at t = %s s; "
                 "restore an FMU state to go back)", mw_repr(t, a), mw_repr(s->time, b));
        return MW_DISCARD;
    }
    return MW_OK;
}

static void mw_start_values(mw_state *s) {
    for (int i = 0; i < MW_NVARS; i++) s->v[i] = MW_VARS[i].start;
}

#endif
