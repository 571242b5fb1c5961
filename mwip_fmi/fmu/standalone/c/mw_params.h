/* Range checks of the parameters (mwip_fmi.core.params.Spec.check) over the variable table. */
#ifndef MW_PARAMS_H
#define MW_PARAMS_H

#include <math.h>
#include <stdio.h>
#include "mw_model.h"

/* MW_OK, or MW_ERROR with msg naming the parameter and its allowed range */
static int mw_check_parameter(const mw_state *s, int i, char *msg) {
    const mw_var *var = &MW_VARS[i];
    double x = s->v[i];
    /* the words of Spec.check, byte for byte: %g is Python's :g, the unit after the value and the
     * range unless dimensionless (Spec._unit) */
    const char *sep = var->unit[0] ? " " : "";
    if (var->type == MW_BOOLEAN) return MW_OK; /* stored as 0 / 1 by the setters */
    if (!isfinite(x)) {
        /* repr(nan) is "nan" whatever its sign bit; glibc's %g may print "-nan" */
        snprintf(msg, MW_MSG, "invalid parameter: parameter %s = %s is not finite; allowed range %s%s%s", var->name,
                 isnan(x) ? "nan" : x > 0 ? "inf" : "-inf", var->range, sep, var->unit);
        return MW_ERROR;
    }
    if ((var->has_low && (var->low_open ? x <= var->low : x < var->low)) ||
        (var->has_high && (var->high_open ? x >= var->high : x > var->high))) {
        snprintf(msg, MW_MSG, "invalid parameter: parameter %s = %g%s%s is out of range; allowed %s%s%s", var->name,
                 x, sep, var->unit, var->range, sep, var->unit);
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

static void mw_start_values(mw_state *s) {
    for (int i = 0; i < MW_NVARS; i++) s->v[i] = MW_VARS[i].start;
}

#endif
