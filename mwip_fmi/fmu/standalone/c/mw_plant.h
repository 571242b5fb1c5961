/* The plant FMU's step logic (as mwip_fmi/fmu/models.py PlantModel over core/plant.py Plant and
 * core/disturbances.py), written once; included at the end of a generated plant model file,
 * which defines the IX_* value references and the traced plant_derived, plant_substep,
 * plant_upright and plant_measure. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "mw_model.h"
#include "mw_params.h"

#define MW_TIME_EPS 1e-9 /* core/disturbances.py TIME_EPS */

void mw_reset(mw_state *s) {
    mw_start_values(s);
    s->time = s->start_time;
    s->valid = 0;
    s->stale = 1;
    snprintf(s->invalid, MW_MSG, "not initialized");
}

/* Disturbances.measurement_noise: the held noise triple at time t, drawing up to t's sample index */
static void plant_noise(mw_state *s, double t, double n[3]) {
    n[0] = n[1] = n[2] = 0.0;
    if (s->v[IX_noise_on] == 0.0) return;
    int64_t k = (int64_t)floor((t - s->t0 + MW_TIME_EPS) / s->v[IX_noise_period]);
    if (k > s->noise_index) {
        double z[3] = {0.0, 0.0, 0.0};
        for (int64_t j = s->noise_index; j < k; j++)
            for (int c = 0; c < 3; c++) z[c] = mwip_rng_standard_normal(&s->rng) * s->sd[c];
        s->noise_index = k;
        memcpy(s->noise, z, sizeof z);
    }
    memcpy(n, s->noise, sizeof s->noise);
}

static void plant_publish(mw_state *s) {
    double n[3], y[4];
    static const int state[4] = {IX_th_w, IX_th_b, IX_dth_w, IX_dth_b};
    static const int meas[4] = {IX_th_w_meas, IX_th_b_meas, IX_dth_w_meas, IX_dth_b_meas};
    for (int i = 0; i < 4; i++) s->v[state[i]] = s->q[i];
    plant_noise(s, s->t, n);
    plant_measure(s->q, n, y);
    for (int i = 0; i < 4; i++) s->v[meas[i]] = y[i];
    s->v[IX_distance] = s->v[IX_r] * (s->q[0] - s->th_w0);
    s->v[IX_tau1] = s->tau1_applied;
    s->v[IX_fallen] = s->fallen ? 1.0 : 0.0;
}

int mw_initialize(mw_state *s, char *msg) {
    double par[MW_MAXV], z[3];
    if (mw_check_parameters(s, IX_substeps, msg) != MW_OK) return MW_ERROR;
    if (s->v[IX_tau1_t_off] < s->v[IX_tau1_t_on]) {
        snprintf(msg, MW_MSG, "invalid parameter: parameter tau1_t_off = %g s must be >= tau1_t_on = %g s",
                 s->v[IX_tau1_t_off], s->v[IX_tau1_t_on]);
        return MW_ERROR;
    }
    s->time = s->start_time;
    /* Disturbances.__init__: D_w, D_b, tau1 drawn first, always, in this order */
    mwip_rng_seed_u64(&s->rng, (uint64_t)s->v[IX_seed]);
    for (int i = 0; i < 3; i++) z[i] = mwip_rng_standard_normal(&s->rng);
    if (s->v[IX_damping_random] != 0.0) {
        double dw = s->v[IX_D_w] + sqrt(s->v[IX_D_w_var]) * z[0];
        double db = s->v[IX_D_b] + sqrt(s->v[IX_D_b_var]) * z[1];
        s->D_w = dw > 0.0 ? dw : 0.0; /* max(0.0, x) */
        s->D_b = db > 0.0 ? db : 0.0;
    } else {
        s->D_w = s->v[IX_D_w];
        s->D_b = s->v[IX_D_b];
    }
    s->tau1_amplitude = s->v[IX_tau1_mean] + sqrt(s->v[IX_tau1_var]) * z[2];
    s->sd[0] = sqrt(s->v[IX_noise_var_th_b]);
    s->sd[1] = sqrt(s->v[IX_noise_var_dth_w]);
    s->sd[2] = sqrt(s->v[IX_noise_var_dth_b]);
    s->noise_index = -1;
    s->noise[0] = s->noise[1] = s->noise[2] = 0.0;
    s->t0 = s->start_time;
    /* Plant.__init__: the parameters with the realised damping */
    memcpy(par, s->v, sizeof par);
    par[IX_D_w] = s->D_w;
    par[IX_D_b] = s->D_b;
    plant_derived(par, s->pp);
    s->t = s->start_time;
    s->q[0] = s->v[IX_th_w0];
    s->q[1] = s->v[IX_th_b0];
    s->q[2] = s->v[IX_dth_w0];
    s->q[3] = s->v[IX_dth_b0];
    s->th_w0 = s->v[IX_th_w0];
    s->fallen = 0;
    s->fall_time = NAN;
    s->tau1_applied = 0.0;
    if (plant_upright(s->q) == 0.0) {
        s->fallen = 1;
        s->fall_time = s->t;
    }
    plant_publish(s);
    return MW_OK;
}

static int plant_reject(char *msg, const char *why, double t) {
    snprintf(msg, MW_MSG, why, t);
    return MW_DISCARD;
}

int mw_step(mw_state *s, double t, double h, char *msg) {
    double tau = s->v[IX_tau], tau_ext = s->v[IX_tau_ext];
    if (s->fallen) return plant_reject(msg, "the body fell at t = %.6g s; no further steps", s->fall_time);
    if (!(isfinite(h) && h > 0)) return plant_reject(msg, "communication step size %.17g must be finite and > 0", h);
    if (!isfinite(t)) return plant_reject(msg, "communication point %.17g is not finite", t);
    double a = fabs(s->time);
    if (t < s->time - 1e-9 * (a > 1.0 ? a : 1.0)) {
        snprintf(msg, MW_MSG, "communication point t = %.17g s goes back in time (this instance is at t = %.17g s; "
                 "restore an FMU state to go back)", t, s->time);
        return MW_DISCARD;
    }
    if (!isfinite(tau)) return plant_reject(msg, "input tau = %g is not finite", tau);
    if (!isfinite(tau_ext)) return plant_reject(msg, "input tau_ext = %g is not finite", tau_ext);
    s->t = t;
    /* Disturbances.tau1 at the step's start, plus the external torque */
    int on = s->v[IX_tau1_on] != 0.0 && s->v[IX_tau1_t_on] <= t + MW_TIME_EPS && t + MW_TIME_EPS < s->v[IX_tau1_t_off];
    double tau1 = (on ? s->tau1_amplitude : 0.0) + tau_ext;
    s->tau1_applied = tau1;
    int substeps = (int)s->v[IX_substeps], fell = 0;
    double dt = h / substeps;
    for (int i = 0; i < substeps; i++) {
        double t_sub = t + (double)(i + 1) * dt, q[4];
        int err = 0;
        memcpy(q, s->q, sizeof q);
        double ok = plant_substep(s->pp, q, dt, tau, tau1, &err);
        if (err) { /* Python raised inside a stage: a fall, the last state kept */
            s->fallen = 1;
            s->fall_time = t_sub;
            s->t = t_sub;
            snprintf(msg, MW_MSG, "the body fell (non-finite state: the step with tau = %.6g N m overflowed) at "
                     "t = %.6g s", tau, t_sub);
            fell = 1;
            break;
        }
        memcpy(s->q, q, sizeof q);
        if (ok == 0.0) {
            s->fallen = 1;
            if (isnan(s->fall_time)) s->fall_time = t_sub;
            s->t = t_sub;
            int finite = isfinite(q[0]) && isfinite(q[1]) && isfinite(q[2]) && isfinite(q[3]);
            snprintf(msg, MW_MSG, "the body fell (%s) at t = %.6g s", finite ? "|th_b| >= 90 deg" : "non-finite state",
                     s->fall_time);
            fell = 1;
            break;
        }
    }
    if (!fell) s->t += h;
    s->time = t + h;
    plant_publish(s);
    return fell ? MW_DISCARD : MW_OK;
}

void mw_refresh(mw_state *s) { (void)s; }

int mw_finished(const mw_state *s) { return s->fallen; }

/* the plant has no tunable parameter (its masses and geometry shape the run) */
int mw_tune(mw_state *s, int vr, double x, char *msg) {
    (void)s, (void)x;
    snprintf(msg, MW_MSG, "%s is not tunable", MW_VARS[vr].name);
    return MW_ERROR;
}
