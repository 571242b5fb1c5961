/* The Model Exchange side of a standalone FMU: what the Model Exchange layers (fmi2me.c,
 * fmi3me.c) call beside mw_model.h, defined by the model file's Model Exchange logic
 * (mw_plant_me.h for the plant). */
#ifndef MW_ME_H
#define MW_ME_H

#include <stddef.h>
#include "mw_model.h"

extern const int MW_NX; /* continuous states */
extern const int MW_NZ; /* event indicators */

typedef struct {
    int terminate;      /* the run ends here (a fall, fall_action = stop) */
    int states_changed; /* the continuous states jumped (a fall, fall_action = hold: the rates are 0) */
    int next_defined;   /* a time event is due at `next` */
    double next;
} mw_event;

/* MW_OK, or MW_DISCARD / MW_ERROR with msg saying why */
int mw_me_set_time(mw_state *s, double t, char *msg);
int mw_me_set_states(mw_state *s, const double *x, char *msg); /* MW_NX values */
void mw_me_get_states(const mw_state *s, double *x);
void mw_me_nominals(double *x);
int mw_me_derivatives(mw_state *s, double *dx, char *msg);
void mw_me_indicators(const mw_state *s, double *z); /* MW_NZ values */
/* the event at s->time: MW_OK, MW_WARNING (msg for the log: the fall) or MW_ERROR (msg) */
int mw_me_update(mw_state *s, mw_event *e, char *msg);

#endif
