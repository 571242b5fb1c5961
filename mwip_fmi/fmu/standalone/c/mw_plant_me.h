/* The plant's Model Exchange logic, written once; included at the end of the generated Model
 * Exchange plant model file after mw_plant.h (whose mw_initialize and mw_refresh it renamed
 * mw_cs_initialize and mw_cs_refresh), which defines the traced plant_derivative (the core's
 * right-hand side, dynamics.derivative) and plant_fall_margin (plant.fall_margin).
 *
 * The continuous state is q = (th_w, th_b, dth_w, dth_b), dq/dt = plant_derivative(pp, q, tau,
 * tau1): the host's solver integrates what the co-simulation plant integrates with RK4.  What
 * the co-simulation plant does at its steps happens here at events, with the same meaning:
 *   - the fall: a state event, indicator fall_margin(q) = 90 deg - |th_b|; at it the run ends
 *     (terminateSimulation and the co-simulation plant's message) or, with fall_action = hold,
 *     the body lies still (its rates set to 0, the derivatives 0 from then on);
 *   - the measurement noise: a time event at each sample instant t0 + k noise_period, where the
 *     next triple of the same random stream is drawn (Disturbances.measurement_noise);
 *   - tau1: time events at tau1_t_on and tau1_t_off (Disturbances.tau1, held between events). */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "mw_me.h"

const int MW_NX = 4;
const int MW_NZ = 1;

static const int ME_STATE[4] = {IX_th_w, IX_th_b, IX_dth_w, IX_dth_b};
static const int ME_DER[4] = {IX_der_th_w, IX_der_th_b, IX_der_dth_w, IX_der_dth_b};

/* Disturbances.tau1 at time t: the body disturbance from the event at t to the next one */
static double me_tau1(const mw_state *s, double t) {
    int on = s->v[IX_tau1_on] != 0.0 && s->v[IX_tau1_t_on] <= t + MW_TIME_EPS && t + MW_TIME_EPS < s->v[IX_tau1_t_off];
    return on ? s->tau1_amplitude : 0.0;
}

static int me_lies_still(const mw_state *s) { return s->fallen && plant_holds(s); }

/* the body torque acting now: the held disturbance plus the external input (none once fallen) */
static double me_body_torque(const mw_state *s) { return s->fallen ? 0.0 : s->tau1_held + s->v[IX_tau_ext]; }

/* dq/dt at the instance's state and inputs (0 while the body lies still): MW_OK, or MW_DISCARD
 * with msg (a non-finite input, a right-hand side that overflowed) */
static int me_rhs(const mw_state *s, double dq[4], char *msg) {
    double tau = s->v[IX_tau], tau_ext = s->v[IX_tau_ext];
    dq[0] = dq[1] = dq[2] = dq[3] = 0.0;
    if (me_lies_still(s)) return MW_OK;
    if (!isfinite(tau)) return plant_reject(msg, "input tau = %g is not finite", tau);
    if (!isfinite(tau_ext)) return plant_reject(msg, "input tau_ext = %g is not finite", tau_ext);
    if (plant_derivative(s->pp, s->q, tau, me_body_torque(s), dq)) {
        snprintf(msg, MW_MSG, "the right-hand side overflowed (non-finite state: th_b = %g rad, tau = %g N m) at "
                 "t = %.6g s", s->q[1], tau, s->time);
        return MW_DISCARD;
    }
    return MW_OK;
}

/* the outputs, derivatives and event indicator of the current state (no noise drawn: the held
 * sample; a new one only at its event) */
static void me_publish(mw_state *s) {
    static const int meas[4] = {IX_th_w_meas, IX_th_b_meas, IX_dth_w_meas, IX_dth_b_meas};
    double n[3] = {0.0, 0.0, 0.0}, y[4], dq[4], z[1];
    char msg[MW_MSG];
    if (s->v[IX_noise_on] != 0.0) memcpy(n, s->noise, sizeof n);
    for (int i = 0; i < 4; i++) s->v[ME_STATE[i]] = s->q[i];
    plant_measure(s->q, n, y);
    for (int i = 0; i < 4; i++) s->v[meas[i]] = y[i];
    s->v[IX_distance] = s->v[IX_r] * (s->q[0] - s->th_w0);
    s->tau1_applied = me_body_torque(s);
    s->v[IX_tau1] = s->tau1_applied;
    s->v[IX_fallen] = s->fallen ? 1.0 : 0.0;
    int ok = me_rhs(s, dq, msg) == MW_OK;
    for (int i = 0; i < 4; i++) s->v[ME_DER[i]] = ok ? dq[i] : NAN;
    mw_me_indicators(s, z);
    s->v[IX_fall_margin] = z[0];
}

int mw_initialize(mw_state *s, char *msg) {
    if (mw_cs_initialize(s, msg) != MW_OK) return MW_ERROR;
    s->tau1_held = me_tau1(s, s->time);
    me_publish(s);
    return MW_OK;
}

/* outputs on read: in Event and Continuous-Time Mode from the state the host set */
void mw_refresh(mw_state *s) {
    if (s->valid && (s->phase == MW_EVENT_MODE || s->phase == MW_CT_MODE)) me_publish(s);
}

int mw_me_set_time(mw_state *s, double t, char *msg) {
    if (!isfinite(t)) return plant_reject(msg, "time %g is not finite", t);
    if (mw_finished(s) && t > s->fall_time)
        return plant_reject(msg, "the body fell at t = %.6g s; no further steps", s->fall_time);
    s->time = s->t = t;
    return MW_OK;
}

int mw_me_set_states(mw_state *s, const double *x, char *msg) {
    static const char *const names[4] = {"th_w", "th_b", "dth_w", "dth_b"};
    for (int i = 0; i < 4; i++)
        if (!isfinite(x[i])) {
            snprintf(msg, MW_MSG, "continuous state %s = %g is not finite", names[i], x[i]);
            return MW_DISCARD;
        }
    memcpy(s->q, x, sizeof s->q);
    return MW_OK;
}

void mw_me_get_states(const mw_state *s, double *x) { memcpy(x, s->q, sizeof s->q); }

/* the states' scale: angles and rates of order 1 */
void mw_me_nominals(double *x) {
    for (int i = 0; i < 4; i++) x[i] = 1.0;
}

int mw_me_derivatives(mw_state *s, double *dx, char *msg) { return me_rhs(s, dx, msg); }

/* > 0 while upright, <= 0 at and after the fall (-1 once fallen: no further crossing) */
void mw_me_indicators(const mw_state *s, double *z) {
    double m = plant_fall_margin(s->q);
    z[0] = s->fallen || !isfinite(m) ? -1.0 : m;
}

/* the next time event after t: a noise sample instant, tau1 switching on or off */
static void me_next_event(const mw_state *s, double t, mw_event *e) {
    double next = INFINITY;
    if (s->v[IX_noise_on] != 0.0)
        next = s->t0 + ((double)s->noise_index + 1.0) * s->v[IX_noise_period];
    if (s->v[IX_tau1_on] != 0.0 && !s->fallen) {
        if (t + MW_TIME_EPS < s->v[IX_tau1_t_on]) next = fmin(next, s->v[IX_tau1_t_on]);
        else if (t + MW_TIME_EPS < s->v[IX_tau1_t_off]) next = fmin(next, s->v[IX_tau1_t_off]);
    }
    e->next_defined = isfinite(next);
    e->next = e->next_defined ? next : 0.0;
}

int mw_me_update(mw_state *s, mw_event *e, char *msg) {
    int status = MW_OK;
    double t = s->time, n[3];
    memset(e, 0, sizeof *e);
    if (mw_finished(s)) {
        e->terminate = 1;
        return MW_OK;
    }
    if (!s->fallen && plant_upright(s->q) == 0.0) { /* the state event: as mw_step finds a fall */
        int finite = isfinite(s->q[0]) && isfinite(s->q[1]) && isfinite(s->q[2]) && isfinite(s->q[3]);
        s->fallen = 1;
        s->fall_time = t;
        snprintf(msg, MW_MSG, "the body fell (%s) at t = %.6g s", finite ? "|th_b| >= 90 deg" : "non-finite state",
                 t);
        status = MW_WARNING;
        if (plant_holds(s)) {
            size_t k = strlen(msg);
            snprintf(msg + k, MW_MSG - k, "; the body lies still from here (fall_action = hold)");
            s->q[2] = s->q[3] = 0.0;
            e->states_changed = 1;
        } else {
            e->terminate = 1;
        }
    }
    if (!e->terminate) {
        if (plant_noise_bound(s, t, msg) != MW_OK) return MW_ERROR; /* a host that jumped over the samples */
        plant_noise(s, t, n); /* the sample of t's index, drawn now: the co-simulation plant's stream */
        s->tau1_held = me_tau1(s, t);
        me_next_event(s, t, e);
    }
    me_publish(s);
    return status;
}

/* ---- directional derivatives (fmi2GetDirectionalDerivative, fmi3GetDirectionalDerivative) ----
 * The knowns: the states th_w, th_b, dth_w, dth_b and the inputs tau, tau_ext; the unknowns:
 * der(th_w) ... der(dth_b) and the Real outputs.  One call of the generated plant_jvp (forward
 * mode of the traced right-hand side and outputs) along the seeded direction, at the instance's
 * state and inputs, with what me_rhs and me_publish use: the body torque me_body_torque (tau_ext
 * acts through it until the fall), the derivatives 0 while the body lies still.  In
 * Initialization Mode (on the state as initialization will make it) the knowns are the inputs. */
static int me_find(unsigned vr, const int *ix, int n) {
    for (int i = 0; i < n; i++)
        if ((unsigned)ix[i] == vr) return i;
    return -1;
}

int mw_directional(const mw_state *s, int init, const unsigned *unknown, size_t nu, const unsigned *known,
                   size_t nk, const double *seed, double *out, char *msg) {
    static const int outputs[10] = {IX_th_w, IX_th_b, IX_dth_w, IX_dth_b, IX_th_w_meas, IX_th_b_meas,
                                    IX_dth_w_meas, IX_dth_b_meas, IX_distance, IX_tau1};
    double dq[4] = {0.0, 0.0, 0.0, 0.0}, dtau = 0.0, dtau_ext = 0.0, f[4], df[4], dy[10], n[3] = {0.0, 0.0, 0.0};
    for (size_t j = 0; j < nk; j++) {
        int i = me_find(known[j], ME_STATE, 4);
        if (i >= 0 && init) {
            snprintf(msg, MW_MSG, "value reference %u (%s) is not a known in Initialization Mode (a state: its "
                     "start comes from the parameter %s0; the inputs tau, tau_ext are knowns there)", known[j],
                     MW_VARS[known[j]].name, MW_VARS[known[j]].name);
            return MW_ERROR;
        }
        if (i >= 0) dq[i] += seed[j];
        else if (known[j] == IX_tau) dtau += seed[j];
        else if (known[j] == IX_tau_ext) dtau_ext += seed[j];
        else return plant_not_known(msg, known[j], "model exchange: the states th_w, th_b, dth_w, dth_b and the "
                                    "inputs tau, tau_ext");
    }
    for (size_t i = 0; i < nu; i++)
        if (me_find(unknown[i], ME_DER, 4) < 0 && me_find(unknown[i], outputs, 10) < 0)
            return plant_not_unknown(msg, unknown[i], "model exchange: der(th_w) .. der(dth_b) and the Real outputs");
    double tau = s->v[IX_tau];
    if (!isfinite(tau) || !isfinite(s->v[IX_tau_ext])) {
        snprintf(msg, MW_MSG, "input %s = %g is not finite", isfinite(tau) ? "tau_ext" : "tau",
                 isfinite(tau) ? s->v[IX_tau_ext] : tau);
        return MW_ERROR;
    }
    if (s->v[IX_noise_on] != 0.0) memcpy(n, s->noise, sizeof n);
    if (plant_jvp(s->pp, s->q, tau, me_body_torque(s), n, s->v[IX_r], s->th_w0, dq, dtau,
                  s->fallen ? 0.0 : dtau_ext, f, df, dy)) {
        snprintf(msg, MW_MSG, "the right-hand side overflowed at this state (th_b = %g rad, tau = %g N m)", s->q[1],
                 tau);
        return MW_ERROR;
    }
    for (size_t i = 0; i < nu; i++) {
        int d = me_find(unknown[i], ME_DER, 4);
        out[i] = d >= 0 ? (me_lies_still(s) ? 0.0 : df[d]) : dy[me_find(unknown[i], outputs, 10)];
    }
    return MW_OK;
}
