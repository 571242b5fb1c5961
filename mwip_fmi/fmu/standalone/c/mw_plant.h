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

#define MW_MAX_DRAWS 5000000 /* core/disturbances.py MAX_DRAWS */

/* sample_index(t, t0, noise_period) as a double (no cast: it may be huge or not a number) */
static double plant_sample_index(const mw_state *s, double t) {
    return floor((t - s->t0 + MW_TIME_EPS) / s->v[IX_noise_period]);
}

/* Disturbances.noise_samples' limit: MW_OK, or MW_ERROR with its message when reaching t's
 * sample index would draw more than MW_MAX_DRAWS samples (checked before anything is drawn) */
static int plant_noise_bound(const mw_state *s, double t, char *msg) {
    if (s->v[IX_noise_on] == 0.0) return MW_OK;
    double k = plant_sample_index(s, t), from = (double)s->noise_index, n = k - from;
    if (k <= from || (n <= MW_MAX_DRAWS && k < 9e18)) return MW_OK; /* 9e18: k fits an int64_t */
    snprintf(msg, MW_MSG, "the measurement noise would need %.3g samples at once (noise_period = %g s, up to sample "
             "%.3g from %.3g); at most %.0e: choose a larger noise_period or a shorter step", n,
             s->v[IX_noise_period], k, from, (double)MW_MAX_DRAWS);
    return MW_ERROR;
}

/* Disturbances.measurement_noise: the held noise triple at time t, drawing up to t's sample
 * index (plant_noise_bound passed for t: at most MW_MAX_DRAWS draws, the index fits) */
static void plant_noise(mw_state *s, double t, double n[3]) {
    n[0] = n[1] = n[2] = 0.0;
    if (s->v[IX_noise_on] == 0.0) return;
    double kd = plant_sample_index(s, t);
    if (kd > (double)s->noise_index && kd - (double)s->noise_index <= MW_MAX_DRAWS && kd < 9e18) {
        int64_t k = (int64_t)kd;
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

/* The derived parameters rk4_step reads, from the raw ones with the realised damping; MW_ERROR
 * where Python's arithmetic raises (an overflowing power: r = 1e200), as PlantParams does */
static int plant_parameters(const mw_state *s, double D_w, double D_b, double pp[MW_MAXP], char *msg) {
    double par[MW_MAXV];
    memcpy(par, s->v, sizeof par);
    par[IX_D_w] = D_w;
    par[IX_D_b] = D_b;
    if (plant_derived(par, pp)) {
        snprintf(msg, MW_MSG, "OverflowError: (34, 'Numerical result out of range')");
        return MW_ERROR;
    }
    return MW_OK;
}

int mw_initialize(mw_state *s, char *msg) {
    double z[3];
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
    if (plant_parameters(s, s->D_w, s->D_b, s->pp, msg) != MW_OK) return MW_ERROR;
    s->t = s->start_time;
    s->q[0] = s->v[IX_th_w0];
    s->q[1] = s->v[IX_th_b0];
    s->q[2] = s->v[IX_dth_w0];
    s->q[3] = s->v[IX_dth_b0];
    s->th_w0 = s->v[IX_th_w0];
    s->fallen = 0;
    s->fall_time = NAN;
    s->tau1_applied = 0.0;
    s->tau1_held = 0.0;
    if (plant_upright(s->q) == 0.0) {
        s->fallen = 1;
        s->fall_time = s->t;
    }
    if (plant_noise_bound(s, s->t, msg) != MW_OK) { /* a ParameterError in Python, said as the Python FMU does */
        char why[MW_MSG];
        memcpy(why, msg, MW_MSG);
        snprintf(msg, MW_MSG, "invalid parameter: %.*s", MW_MSG - 32, why);
        return MW_ERROR;
    }
    plant_publish(s);
    return MW_OK;
}

static int plant_reject(char *msg, const char *why, double t) {
    snprintf(msg, MW_MSG, why, t);
    return MW_DISCARD;
}

/* fall_action = hold (core/params.py FALL_ACTIONS): after the fall the body lies still */
static int plant_holds(const mw_state *s) { return s->v[IX_fall_action] == 1.0; }

/* Plant.lie_still: at rest where it fell, no torque acting, while time goes on (fall_action = hold) */
static int plant_lie_still(mw_state *s, double t, double h, char *msg) {
    if (mw_check_step(s, t, h, msg) != MW_OK) return MW_DISCARD;
    if (plant_noise_bound(s, t + h, msg) != MW_OK) return MW_DISCARD;
    s->q[2] = s->q[3] = 0.0;
    s->tau1_applied = 0.0;
    s->t = t + h;
    s->time = t + h;
    plant_publish(s);
    return MW_OK;
}

/* MW_OK; MW_WARNING: the step was taken and msg is for the log (the fall, fall_action = hold);
 * MW_DISCARD with msg: refused, or the step in which the body fell (fall_action = stop) */
int mw_step(mw_state *s, double t, double h, char *msg) {
    double tau = s->v[IX_tau], tau_ext = s->v[IX_tau_ext];
    if (s->fallen && plant_holds(s)) return plant_lie_still(s, t, h, msg);
    if (s->fallen) return plant_reject(msg, "the body fell at t = %.6g s; no further steps", s->fall_time);
    if (mw_check_step(s, t, h, msg) != MW_OK) return MW_DISCARD;
    if (!isfinite(tau)) return plant_reject(msg, "input tau = %g is not finite", tau);
    if (!isfinite(tau_ext)) return plant_reject(msg, "input tau_ext = %g is not finite", tau_ext);
    if (plant_noise_bound(s, t + h, msg) != MW_OK) return MW_DISCARD; /* before anything changes */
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
    if (fell && plant_holds(s)) { /* as PlantModel.step: taken, its time the fall's, said as a warning */
        size_t n = strlen(msg);
        snprintf(msg + n, MW_MSG - n, "; the body lies still from here (fall_action = hold)");
        s->time = s->t;
        return MW_WARNING;
    }
    return fell ? MW_DISCARD : MW_OK;
}

void mw_refresh(mw_state *s) { (void)s; }

static int plant_unreachable(char *msg, const char *why, double x) {
    snprintf(msg, MW_MSG, "not a state of a run of this plant: %s %.17g", why, x);
    return MW_ERROR;
}

/* Plant.set_state and Disturbances.set_state's checks, and what ties the C state together
 * (the derived parameters, the noise's spread, the sample index at the plant's time) */
int mw_state_reachable(const mw_state *s, char *msg) {
    if (mw_state_common(s, msg) != MW_OK) return MW_ERROR;
    if (!s->valid) return MW_OK; /* not initialized: only the values, checked at initialization */
    const double f[] = {s->t, s->t0, s->tau1_applied, s->th_w0, s->q[0], s->q[1], s->q[2], s->q[3],
                        s->noise[0], s->noise[1], s->noise[2], s->tau1_held};
    static const char *const fn[] = {"t", "t0", "tau1_applied", "th_w0", "q[0]", "q[1]", "q[2]", "q[3]",
                                     "noise[0]", "noise[1]", "noise[2]", "tau1_held"};
    for (size_t i = 0; i < sizeof f / sizeof f[0]; i++)
        if (!isfinite(f[i])) return plant_unreachable(msg, fn[i], f[i]);
    if (!(isfinite(s->D_w) && s->D_w >= 0)) return plant_unreachable(msg, "realised D_w", s->D_w);
    if (!(isfinite(s->D_b) && s->D_b >= 0)) return plant_unreachable(msg, "realised D_b", s->D_b);
    double mean = s->v[IX_tau1_mean], spread = 10 * sqrt(s->v[IX_tau1_var]) + 1e-9 * fmax(1.0, fabs(mean));
    if (!(fabs(s->tau1_amplitude - mean) <= spread))
        return plant_unreachable(msg, "tau1 amplitude (more than 10 standard deviations from tau1_mean)",
                                 s->tau1_amplitude);
    if (!(isnan(s->fall_time) || isfinite(s->fall_time))) return plant_unreachable(msg, "fall_time", s->fall_time);
    if (s->noise_index < -1) return plant_unreachable(msg, "noise_index (before the first sample)",
                                                      (double)s->noise_index);
    if (s->v[IX_noise_on] != 0.0 && (double)s->noise_index > fmax(-1.0, plant_sample_index(s, s->t)))
        return plant_unreachable(msg, "noise_index (after the sample of the plant's time)", (double)s->noise_index);
    const double sd[3] = {sqrt(s->v[IX_noise_var_th_b]), sqrt(s->v[IX_noise_var_dth_w]),
                          sqrt(s->v[IX_noise_var_dth_b])};
    for (int i = 0; i < 3; i++)
        if (s->sd[i] != sd[i]) return plant_unreachable(msg, "noise standard deviation", s->sd[i]);
    double pp[MW_MAXP];
    if (plant_parameters(s, s->D_w, s->D_b, pp, msg) != MW_OK) return MW_ERROR;
    for (int i = 0; i < MW_NPP; i++)
        if (memcmp(&pp[i], &s->pp[i], sizeof pp[i]) != 0) /* bits: NaN and inf as Python computes them */
            return plant_unreachable(msg, "derived parameter (not those of its parameters)", s->pp[i]);
    return MW_OK;
}

/* a fall ends the run unless the body is to lie still (fall_action = hold) */
int mw_finished(const mw_state *s) { return s->fallen && !plant_holds(s); }

/* the plant has no tunable parameter (its masses and geometry shape the run) */
int mw_tune(mw_state *s, int vr, double x, char *msg) {
    (void)s, (void)x;
    snprintf(msg, MW_MSG, "%s is not tunable", MW_VARS[vr].name);
    return MW_ERROR;
}

/* ---- directional derivatives (fmi2GetDirectionalDerivative, fmi3GetDirectionalDerivative) ----
 * Co-simulation: the knowns are the inputs tau and tau_ext and the unknowns the Real outputs, at
 * a communication point.  No output depends on an input there (the state moves only in a step;
 * the ModelStructure lists no such dependency), so every one of these derivatives is 0 by
 * structure: checked, not computed.  The same in Initialization Mode (no initial unknown depends
 * on an input either). */
static int plant_not_known(char *msg, unsigned vr, const char *knowns) {
    snprintf(msg, MW_MSG, "value reference %u (%s) is not a known of the directional derivatives (%s)", vr,
             MW_VARS[vr].name, knowns);
    return MW_ERROR;
}

static int plant_not_unknown(char *msg, unsigned vr, const char *unknowns) {
    snprintf(msg, MW_MSG, "value reference %u (%s) is not an unknown of the directional derivatives (%s)", vr,
             MW_VARS[vr].name, unknowns);
    return MW_ERROR;
}

int mw_directional(const mw_state *s, int init, const unsigned *unknown, size_t nu, const unsigned *known,
                   size_t nk, const double *seed, double *out, char *msg) {
    (void)s, (void)init, (void)seed;
    char knowns[128];
    snprintf(knowns, sizeof knowns, "co-simulation: the inputs tau (%d) and tau_ext (%d)", IX_tau, IX_tau_ext);
    for (size_t j = 0; j < nk; j++)
        if (known[j] != IX_tau && known[j] != IX_tau_ext) return plant_not_known(msg, known[j], knowns);
    for (size_t i = 0; i < nu; i++) {
        if (MW_VARS[unknown[i]].causality != MW_OUTPUT)
            return plant_not_unknown(msg, unknown[i], "co-simulation: the Real outputs");
        out[i] = 0.0;
    }
    return MW_OK;
}
