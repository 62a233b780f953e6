/*
 * The raw-magnetometer fusion filter (fusion.h). Derivation:
 * docs/fusion.md#design.
 */
#include "loomcap/fusion.h"

#include <math.h>
#include <string.h>

#define LC_FUSION_PI 3.14159265358979323846
/* Kept out of line: inlined, the lever arm's code slowed every sample by
 * 4 % with no lever arm set (lc_fusion_batch, 400 000 samples, x86-64 gcc
 * -O3: 308 against 294 ns; out of line 292.7 against 293.3). */
#if defined(__GNUC__) || defined(__clang__)
#define LC_FUSION_COLD __attribute__((noinline))
#else
#define LC_FUSION_COLD
#endif
/* Standard gravity, m/s^2 (the CGPM's conventional value). */
#define LC_FUSION_GRAVITY 9.80665
/* An axis at this fraction of gyroscope_range_rad_s is clipped. */
#define LC_FUSION_RANGE_FRACTION 0.99
/* The rail: the largest or smallest rate an axis has shown, at or above
 * this in magnitude, rad/s (200 deg/s, assumed: below every range in use,
 * the thesis part's +-300 deg/s less its offset included). */
#define LC_FUSION_RAIL_MIN_RAD_S 3.5
/* The sample count at the rail from which an axis is taken as clipped (a real peak rarely repeats its code). */
#define LC_FUSION_RAIL_COUNT 4.0
/* The prior an estimate keeps after a clipped stretch, s of samples. */
#define LC_FUSION_SATURATION_PRIOR_S 0.1
/* How long a rejected innovation must follow a line at a drift's rate to be re-acquired, s. */
#define LC_FUSION_HEADING_RAMP_S 4.0
/* Memory of the line fitted to a rejected innovation, s. */
#define LC_FUSION_HEADING_RAMP_MEMORY_S 2.0

/* While the inclination is in its running-mean start, the heading averages over its latest 1 / this of it. */
#define LC_FUSION_HEADING_START_CUT 2

/* Filter gains for one sample interval, computed once per dt. */
typedef struct lc_fusion_gains {
    double inclination[4];      /* inertial-frame specific force low-pass: a11, a12, a21, a22 of its step */
    double magnetometer;        /* heading correction */
    double rest;                /* rest detector low-pass */
    double bias;                /* bias at rest */
    double magnetic_reference;  /* reference norm and dip learning */
    double bias_motion;         /* bias in motion, from the inclination correction */
    double bias_heading;        /* bias in motion, from the heading correction */
    double heading_fit;         /* forgetting of the heading drift fit (2 tau_magnetometer_s) */
    double bias_motion_accelerometer_m_s2; /* largest ||f| - |f_I|| that feeds the bias */
    double accelerometer_settled; /* samples before the inclination correction feeds the bias */
    double magnetometer_settled;  /* accepted samples before the heading correction does */
    double inclination_acceleration_m_s2; /* half-weight distance of |f| from g in the inclination low-pass */
    double gyroscope_clip_rad_s;  /* |rate| at which an axis is clipped */
    double saturation_prior_samples; /* samples of prior kept after a clipped stretch (at least 1) */
    int lever_arm;                /* 1: lever_arm_m is not zero */
} lc_fusion_gains;

static double lc_fusion_gain(double dt_s, double tau_s)
{
    return 1.0 - exp(-dt_s / tau_s);
}

/* The step over dt_s of a second-order Butterworth low-pass whose delay at
 * DC is tau_s: H(s) = w^2 / (s^2 + sqrt(2) w s + w^2), w = sqrt(2) / tau_s
 * rad/s (group delay at DC sqrt(2) / w), -40 dB per decade above w. State
 * (y, v = dy/dt); for an input u held over the step (zero-order hold) the
 * exact step is (y, v) - (u, 0) -> A (y - u, v) with A = exp(M dt),
 * M = [0 1; -w^2 -sqrt(2) w]. Its eigenvalues -a +- i a, a = w / sqrt(2),
 * give A = e^(-a dt) [cos(a dt) I + sin(a dt) (M + a I) / a], written into
 * a[0..3] = a11, a12 (s), a21 (1/s), a22. */
static void lc_fusion_butterworth_step(double tau_s, double dt_s, double a[4])
{
    double w = sqrt(2.0) / tau_s, alpha = w / sqrt(2.0);
    double e = exp(-alpha * dt_s), c = cos(alpha * dt_s), s = sin(alpha * dt_s);
    a[0] = e * (c + s);
    a[1] = e * s / alpha;
    a[2] = -e * s * w * w / alpha;
    a[3] = e * (c - s);
}

static lc_fusion_gains lc_fusion_make_gains(const lc_fusion_params *p, double dt_s)
{
    lc_fusion_gains g;
    lc_fusion_butterworth_step(p->tau_accelerometer_s, dt_s, g.inclination);
    g.magnetometer = lc_fusion_gain(dt_s, p->tau_magnetometer_s);
    g.rest = lc_fusion_gain(dt_s, p->rest_filter_tau_s);
    g.bias = lc_fusion_gain(dt_s, p->tau_bias_s);
    g.magnetic_reference = lc_fusion_gain(dt_s, p->tau_magnetic_reference_s);
    g.bias_motion = lc_fusion_gain(dt_s, p->tau_bias_motion_s);
    g.bias_heading = lc_fusion_gain(dt_s, p->tau_bias_heading_s);
    g.heading_fit = lc_fusion_gain(dt_s, 2.0 * p->tau_magnetometer_s);
    g.bias_motion_accelerometer_m_s2 = p->bias_motion_accelerometer_m_s2;
    g.accelerometer_settled = p->tau_accelerometer_s / dt_s;
    g.magnetometer_settled = p->tau_magnetometer_s / dt_s;
    g.inclination_acceleration_m_s2 = p->inclination_acceleration_m_s2;
    g.gyroscope_clip_rad_s = LC_FUSION_RANGE_FRACTION * p->gyroscope_range_rad_s;
    g.saturation_prior_samples = floor(LC_FUSION_SATURATION_PRIOR_S / dt_s);
    if (g.saturation_prior_samples < 1.0) g.saturation_prior_samples = 1.0;
    g.lever_arm = p->lever_arm_m[0] != 0.0 || p->lever_arm_m[1] != 0.0 || p->lever_arm_m[2] != 0.0;
    return g;
}

/* The gain of a low-pass filter that starts as a running mean: n is the
 * number of samples in the filter including the current one. */
static double lc_fusion_start_gain(double gain, uint64_t n)
{
    double mean = 1.0 / (double)n;
    return mean > gain ? mean : gain;
}

/* Angle wrapped into (-pi, pi], rad. */
static double lc_fusion_wrap(double angle)
{
    if (angle > LC_FUSION_PI || angle <= -LC_FUSION_PI) {
        angle = fmod(angle, 2.0 * LC_FUSION_PI);
        if (angle > LC_FUSION_PI) angle -= 2.0 * LC_FUSION_PI;
        if (angle <= -LC_FUSION_PI) angle += 2.0 * LC_FUSION_PI;
    }
    return angle;
}

static int lc_fusion_finite3(const double v[3])
{
    return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]);
}

lc_fusion_params lc_fusion_default_params(void)
{
    lc_fusion_params p;
    p.tau_accelerometer_s = 3.0;
    p.tau_magnetometer_s = 9.0;
    p.rest_gyroscope_rad_s = 2.0 * LC_FUSION_PI / 180.0;
    p.rest_accelerometer_m_s2 = 0.5;
    p.rest_filter_tau_s = 0.5;
    p.rest_time_s = 1.5;
    p.tau_bias_s = 3.0;
    p.bias_max_rad_s = 10.0 * LC_FUSION_PI / 180.0;
    p.magnetic_norm_tolerance = 0.1;
    p.magnetic_dip_tolerance_rad = 10.0 * LC_FUSION_PI / 180.0;
    p.tau_magnetic_reference_s = 20.0;
    p.new_field_time_s = 20.0;
    p.tau_bias_motion_s = 200.0;
    p.tau_bias_heading_s = 300.0;
    p.bias_motion_accelerometer_m_s2 = 5.0;
    p.heading_tolerance_rad = 10.0 * LC_FUSION_PI / 180.0;
    p.heading_drift_rad_s = 0.2 * LC_FUSION_PI / 180.0;
    p.heading_new_field_time_s = 90.0;
    p.inclination_acceleration_m_s2 = 2.0;
    p.gyroscope_range_rad_s = 2000.0 * LC_FUSION_PI / 180.0;
    p.tau_accelerometer_fast_s = 1.0;
    p.bias_uncertainty_start = 1.0;
    p.gyroscope_instantaneous = 0.0;
    p.lever_arm_m[0] = p.lever_arm_m[1] = p.lever_arm_m[2] = 0.0;
    return p;
}

lc_status lc_fusion_check_params(const lc_fusion_params *p)
{
    if (!p) return LC_ERR_ARGUMENT;
    const double values[] = {p->tau_accelerometer_s,     p->tau_magnetometer_s,      p->rest_gyroscope_rad_s,
                             p->rest_accelerometer_m_s2, p->rest_filter_tau_s,       p->rest_time_s,
                             p->tau_bias_s,              p->bias_max_rad_s,          p->magnetic_norm_tolerance,
                             p->magnetic_dip_tolerance_rad, p->tau_magnetic_reference_s, p->new_field_time_s,
                             p->tau_bias_motion_s,       p->heading_tolerance_rad,   p->heading_drift_rad_s,
                             p->heading_new_field_time_s, p->tau_bias_heading_s,
                             p->bias_motion_accelerometer_m_s2, p->inclination_acceleration_m_s2,
                             p->gyroscope_range_rad_s, p->tau_accelerometer_fast_s, p->bias_uncertainty_start};
    for (size_t i = 0; i < sizeof values / sizeof values[0]; i++)
        if (!isfinite(values[i]) || !(values[i] > 0.0)) return LC_ERR_CONFIG;
    if (p->bias_uncertainty_start > 1.0) return LC_ERR_CONFIG;
    if (p->gyroscope_instantaneous != 0.0 && p->gyroscope_instantaneous != 1.0) return LC_ERR_CONFIG;
    if (!lc_fusion_finite3(p->lever_arm_m)) return LC_ERR_CONFIG;
    return LC_OK;
}

lc_status lc_fusion_init(lc_fusion_state *state)
{
    if (!state) return LC_ERR_ARGUMENT;
    memset(state, 0, sizeof *state);
    state->strapdown = lc_quat_identity();
    state->inclination = lc_quat_identity();
    for (int i = 0; i < 3; i++) state->bias_uncertainty[i] = 1.0;
    return LC_OK;
}

/* The heading correction as a quaternion: a turn about NED down (z). */
static lc_quat lc_fusion_heading_quat(double heading_rad)
{
    lc_quat q = {cos(0.5 * heading_rad), 0.0, 0.0, sin(0.5 * heading_rad)};
    return q;
}

static lc_quat lc_fusion_compose(const lc_fusion_state *s)
{
    lc_quat levelled = lc_quat_multiply(s->inclination, s->strapdown);
    return lc_quat_multiply(lc_fusion_heading_quat(s->heading_correction_rad), levelled);
}

/* Rest detector and bias estimate; s->at_rest is set from this sample. */
static void lc_fusion_rest(const lc_fusion_params *p, const lc_fusion_gains *g, lc_fusion_state *s,
                           const double w[3], const double f[3], double dt_s)
{
    s->rest_samples++;
    double k = lc_fusion_start_gain(g->rest, s->rest_samples);
    double gyro_dev2 = 0.0, acc_dev2 = 0.0;
    int slow = 1;
    for (int i = 0; i < 3; i++) {
        s->rest_gyroscope_lowpass[i] += k * (w[i] - s->rest_gyroscope_lowpass[i]);
        s->rest_accelerometer_lowpass[i] += k * (f[i] - s->rest_accelerometer_lowpass[i]);
        double dw = w[i] - s->rest_gyroscope_lowpass[i];
        double df = f[i] - s->rest_accelerometer_lowpass[i];
        gyro_dev2 += dw * dw;
        acc_dev2 += df * df;
        /* Slow: the low-pass rate is a bias the part can have and lies
         * within the bias estimate's uncertainty (plus the rest threshold)
         * of the estimate, so an unlearned bias never hides a still start
         * and a learned one keeps slow turns from counting as rest. */
        if (fabs(s->rest_gyroscope_lowpass[i]) > p->bias_max_rad_s ||
            fabs(s->rest_gyroscope_lowpass[i] - s->bias_rad_s[i]) >
                p->rest_gyroscope_rad_s + p->bias_max_rad_s * s->bias_uncertainty[i])
            slow = 0;
    }
    int steady = slow && gyro_dev2 <= p->rest_gyroscope_rad_s * p->rest_gyroscope_rad_s &&
                 acc_dev2 <= p->rest_accelerometer_m_s2 * p->rest_accelerometer_m_s2;
    s->rest_duration_s = steady ? s->rest_duration_s + dt_s : 0.0;
    s->at_rest = s->rest_duration_s >= p->rest_time_s;
    if (!s->at_rest) return;
    /* A bias learned at rest (rest_time_s + 3 tau_bias_s of rest) is as good
     * as the motion estimators' settled ones: they continue at their slow gains. */
    if (s->rest_duration_s >= p->rest_time_s + 3.0 * p->tau_bias_s) {
        s->bias_motion_time_s = 2.0 * p->tau_bias_motion_s;
        s->bias_heading_time_s = 2.0 * p->tau_bias_heading_s;
    }
    /* Each axis's gain is that of a Kalman update of a constant from the
     * low-pass rate: the bias variance (bias_max u)^2 against a measurement
     * variance rest_gyroscope^2 (the slow motion rest still admits), and at
     * least the gain of tau_bias_s. An unlearned bias thus jumps to the rest
     * rate at once; a learned one follows it with tau_bias_s. The variance
     * falls by the factor 1 - gain. */
    double measurement = p->rest_gyroscope_rad_s * p->rest_gyroscope_rad_s;
    for (int i = 0; i < 3; i++) {
        double sigma = p->bias_max_rad_s * s->bias_uncertainty[i];
        double kb = sigma * sigma / (sigma * sigma + measurement);
        if (kb < g->bias) kb = g->bias;
        double b = s->bias_rad_s[i] + kb * (s->rest_gyroscope_lowpass[i] - s->bias_rad_s[i]);
        if (b > p->bias_max_rad_s) b = p->bias_max_rad_s;
        if (b < -p->bias_max_rad_s) b = -p->bias_max_rad_s;
        s->bias_rad_s[i] = b;
        s->bias_uncertainty[i] *= sqrt(1.0 - kb);
    }
}

/* One step of the specific force's low-pass on count channels: y the
 * output, v its rate, u the input; n the samples filtered including this
 * one, mean_gain this sample's share of the weights so far. Over the
 * first tau_accelerometer_s (settled samples) the output is the weighted
 * running mean of the input and v is 0; after that the Butterworth of step
 * a (lc_fusion_butterworth_step) continues from there (from rest at the
 * mean). Linear in the input for given weights and steps, so the
 * inclination's specific force and the tilt regressor, filtered by this
 * same function with the same weights and steps, keep the relation the
 * bias in motion relies on. */
static void lc_fusion_inclination_lowpass(const lc_fusion_gains *g, const double a[4], uint64_t n, double mean_gain,
                                          double *y, double *v, const double *u, int count)
{
    if ((double)n <= g->accelerometer_settled) {
        for (int i = 0; i < count; i++) {
            y[i] += mean_gain * (u[i] - y[i]);
            v[i] = 0.0;
        }
        return;
    }
    for (int i = 0; i < count; i++) {
        double d = (y[i] - u[i]);
        double next = u[i] + a[0] * d + a[1] * v[i];
        v[i] = a[2] * d + a[3] * v[i];
        y[i] = next;
    }
}

/* Takes the lever arm's acceleration about its point, alpha x r + omega x
 * (omega x r), out of the specific force in I: the time derivative in I of
 * the arm's velocity omega x r (in I), differenced between samples; the
 * first sample, and the first after a clipped stretch, has none
 * (docs/fusion.md, "The lever arm"). */
LC_FUSION_COLD static void lc_fusion_lever_arm(const lc_fusion_params *p, lc_fusion_state *s, const double w[3],
                                               double dt_s, lc_vec3 *inertial)
{
    const double *r = p->lever_arm_m;
    double b[3] = {w[0] - s->bias_rad_s[0], w[1] - s->bias_rad_s[1], w[2] - s->bias_rad_s[2]};
    lc_vec3 arm = {b[1] * r[2] - b[2] * r[1], b[2] * r[0] - b[0] * r[2], b[0] * r[1] - b[1] * r[0]};
    lc_vec3 u = lc_quat_rotate(s->strapdown, arm);
    if (s->lever_velocity_known) {
        inertial->x -= (u.x - s->lever_velocity[0]) / dt_s;
        inertial->y -= (u.y - s->lever_velocity[1]) / dt_s;
        inertial->z -= (u.z - s->lever_velocity[2]) / dt_s;
    }
    s->lever_velocity[0] = u.x;
    s->lever_velocity[1] = u.y;
    s->lever_velocity[2] = u.z;
    s->lever_velocity_known = 1;
}

/* Low-pass filter of the specific force in I and the inclination correction
 * that takes it to up, (0, 0, -1) in NED. */
static void lc_fusion_incline(const lc_fusion_params *p, const lc_fusion_gains *g, lc_fusion_state *s,
                              const double w[3], const double f[3], const double rows[9], double dt_s,
                              double correction[3])
{
    lc_vec3 body = {f[0], f[1], f[2]};
    lc_vec3 inertial = lc_quat_rotate(s->strapdown, body);
    double fn = sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
    if (g->lever_arm) {
        lc_fusion_lever_arm(p, s, w, dt_s, &inertial);
        fn = sqrt(inertial.x * inertial.x + inertial.y * inertial.y + inertial.z * inertial.z);
    }
    s->accelerometer_samples++;
    /* Body acceleration shows as a norm away from g: such a sample is
     * weighed down (docs/fusion.md, "Fast motion: the full-body garment"). */
    double off = (fn - LC_FUSION_GRAVITY) / g->inclination_acceleration_m_s2;
    double weight = 1.0 / (1.0 + off * off);
    s->accelerometer_weight_sum += weight;
    double mean_gain = weight / s->accelerometer_weight_sum;
    /* A second-order Butterworth: -40 dB per decade above the corner, so
     * body acceleration is rejected more than by one first-order stage. */
    const double in[3] = {inertial.x, inertial.y, inertial.z};
    /* The low-pass's delay: tau_accelerometer_s once the bias is known,
     * shorter while it is not (an unlearned bias b tilts the estimate by
     * about b times the delay); the step is recomputed when the delay moves
     * by more than 1 % (docs/fusion.md, "Fast motion: the full-body garment"). */
    double u = s->bias_uncertainty[0];
    if (s->bias_uncertainty[1] > u) u = s->bias_uncertainty[1];
    if (s->bias_uncertainty[2] > u) u = s->bias_uncertainty[2];
    if (u > 1.0) u = 1.0;
    double fast = p->tau_accelerometer_fast_s < p->tau_accelerometer_s ? p->tau_accelerometer_fast_s
                                                                       : p->tau_accelerometer_s;
    double tau = p->tau_accelerometer_s + u * (fast - p->tau_accelerometer_s);
    const double *step = g->inclination;
    if (tau < 0.99 * p->tau_accelerometer_s) {
        if (!(fabs(tau - s->inclination_tau_s) <= 0.01 * tau)) {
            s->inclination_tau_s = tau;
            lc_fusion_butterworth_step(tau, dt_s, s->inclination_step);
        }
        step = s->inclination_step;
    }
    lc_fusion_inclination_lowpass(g, step, s->accelerometer_samples, mean_gain, s->accelerometer_inertial,
                                  s->accelerometer_inertial_rate, in, 3);
    /* The levelled x and y axes in sensor coordinates through the same
     * filter: the inclination correction is the drift rate low-pass filtered
     * so, and with a constant bias error that is this filtered matrix times
     * the bias error (the regressor of the bias estimate). */
    lc_fusion_inclination_lowpass(g, step, s->accelerometer_samples, mean_gain, s->tilt_regressor,
                                  s->tilt_regressor_rate, rows, 6);

    lc_vec3 filtered = {s->accelerometer_inertial[0], s->accelerometer_inertial[1], s->accelerometer_inertial[2]};
    lc_vec3 v = lc_quat_rotate(s->inclination, filtered);
    double n = sqrt(v.x * v.x + v.y * v.y + v.z * v.z);
    correction[0] = correction[1] = correction[2] = 0.0;
    if (!(n > 0.0)) return;
    v.x /= n;
    v.y /= n;
    v.z /= n;
    /* Smallest rotation taking v to u = (0, 0, -1): (1 + v.u, v x u), normalised. */
    lc_quat r = {1.0 - v.z, -v.y, v.x, 0.0};
    if (r.w < 1e-12) {
        lc_quat half_turn = {0.0, 1.0, 0.0, 0.0};
        r = half_turn;
    }
    r = lc_quat_normalize(r);
    s->inclination = lc_quat_normalize(lc_quat_multiply(r, s->inclination));
    /* Rotation vector of the correction (small angle: 2 (x, y) / w), only
     * once the filter has settled (it fills from the first sample). */
    if ((double)s->accelerometer_samples >= g->accelerometer_settled && r.w > 0.5 &&
        fabs(fn - n) <= g->bias_motion_accelerometer_m_s2) {
        correction[0] = 2.0 * r.x / r.w;
        correction[1] = 2.0 * r.y / r.w;
    }
}

/* Restarts the heading correction as a running mean with no disturbance,
 * allowance, lag or drift tracked: a new reference field or a steady new
 * heading. */
static void lc_fusion_restart_heading(lc_fusion_state *s)
{
    s->magnetometer_samples = 0;
    s->heading_disturbance = 0;
    s->heading_reject_duration_s = 0.0;
    s->heading_candidate_duration_s = 0.0;
    s->heading_candidate_rate_rad_s = 0.0;
    s->heading_ramp_duration_s = 0.0;
    s->heading_allowance_rad = 0.0;
    s->heading_rate_rad_s = 0.0;
    s->heading_lag_s = 0.0;
    s->heading_fit_lag_error = 0.0;
    s->heading_fit_lag_squared = 0.0;
}

/* Heading check of a sample that passed norm and dip: 1 to use it. error is
 * the innovation target - heading correction, rad. The drift the heading
 * correction follows, at rate d (heading_rate_rad_s), leaves an innovation
 * of d times the loop's lag (heading_lag_s + dt_s); a heading that departs
 * from that expected innovation by more than heading_tolerance_rad plus the
 * drift allowance is rejected. The allowance grows by heading_drift_rad_s
 * plus |d| while the heading runs on the gyroscope alone (a drift anywhere
 * between none and twice the estimate stays inside) and shrinks as the
 * heading correction absorbs the error (factor 1 - gain of
 * tau_magnetometer_s per accepted sample). A rejected innovation that stays
 * self-consistent for heading_new_field_time_s is accepted. */
static int lc_fusion_heading_check(const lc_fusion_params *p, const lc_fusion_gains *g, lc_fusion_state *s,
                                   double error, double dt_s)
{
    /* A jump of the heading (a world-fixed field coming in) moves the
     * innovation away from the expected one; the drift of an unlearned
     * bias does not, whatever the loop's start. */
    double drift = fabs(s->heading_rate_rad_s);
    double expected = (s->heading_lag_s + dt_s) * s->heading_rate_rad_s;
    double away_from_drift = lc_fusion_wrap(error - expected);
    double allowed = p->heading_tolerance_rad + s->heading_allowance_rad;
    if ((double)s->magnetometer_samples < g->magnetometer_settled || fabs(away_from_drift) <= allowed) {
        s->heading_disturbance = 0;
        s->heading_reject_duration_s = 0.0;
        s->heading_candidate_duration_s = 0.0;
        s->heading_ramp_duration_s = 0.0;
        s->heading_allowance_rad *= 1.0 - g->magnetometer;
        return 1;
    }
    s->heading_disturbance = 1;
    s->heading_reject_duration_s += dt_s;
    s->heading_lag_s += dt_s;
    s->heading_allowance_rad += (p->heading_drift_rad_s + drift) * dt_s;
    /* The rejected innovation is tracked as a line (value and rate, the
     * growing-memory least-squares filter, memory capped at
     * HEADING_RAMP_MEMORY_S); it is self-consistent while each sample stays
     * within heading_tolerance_rad of the line's prediction. */
    double predicted = lc_fusion_wrap(s->heading_candidate_rad + s->heading_candidate_rate_rad_s * dt_s);
    double away = lc_fusion_wrap(error - predicted);
    if (s->heading_candidate_duration_s > 0.0 && fabs(away) <= p->heading_tolerance_rad) {
        double n = s->heading_candidate_duration_s / dt_s + 1.0;
        if (n > LC_FUSION_HEADING_RAMP_MEMORY_S / dt_s) n = LC_FUSION_HEADING_RAMP_MEMORY_S / dt_s;
        if (n < 2.0) n = 2.0;
        double alpha = 2.0 * (2.0 * n - 1.0) / (n * (n + 1.0)), beta = 6.0 / (n * (n + 1.0));
        s->heading_candidate_rad = lc_fusion_wrap(predicted + alpha * away);
        s->heading_candidate_rate_rad_s += beta * away / dt_s;
        s->heading_candidate_duration_s += dt_s;
    } else {
        s->heading_candidate_rad = error;
        s->heading_candidate_rate_rad_s = 0.0;
        s->heading_candidate_duration_s = dt_s;
    }
    /* A drift the expected innovation misses (the lock-out of a wrong drift
     * estimate): a rejected innovation whose line keeps, for HEADING_RAMP_S,
     * a rate away from the drift estimate by more than the allowance grows
     * by (heading_drift_rad_s + |d|: it is never caught up) and within what a
     * gyroscope can drift (2 bias_max_rad_s) is the gyroscope's: the
     * heading is re-acquired. A world-fixed field leaves a step, after which
     * the line's rate is the drift's again, and stays rejected
     * (docs/fusion.md, "Fast motion: the full-body garment", heading lock-out). */
    double unexplained = fabs(s->heading_candidate_rate_rad_s - s->heading_rate_rad_s);
    if (unexplained > p->heading_drift_rad_s + drift &&
        fabs(s->heading_candidate_rate_rad_s) <= 2.0 * p->bias_max_rad_s)
        s->heading_ramp_duration_s += dt_s;
    else
        s->heading_ramp_duration_s = 0.0;
    if (s->heading_ramp_duration_s < LC_FUSION_HEADING_RAMP_S &&
        s->heading_candidate_duration_s < p->heading_new_field_time_s)
        return 0;
    /* A steady new heading: taken at once (the correction restarts as a
     * running mean), as a new norm and dip reference is. */
    lc_fusion_restart_heading(s);
    return 1;
}

/* Reference field learning, disturbance rejection and heading correction.
 * Returns the change of the heading correction that feeds the bias estimate,
 * rad (0 unless the sample was used by a settled filter). */
static double lc_fusion_heading(const lc_fusion_params *p, const lc_fusion_gains *g, lc_fusion_state *s,
                                const double m[3], const double rows[9], double dt_s, uint8_t *flags)
{
    lc_vec3 body = {m[0], m[1], m[2]};
    lc_vec3 levelled = lc_quat_rotate(lc_quat_multiply(s->inclination, s->strapdown), body);
    double horizontal = hypot(levelled.x, levelled.y);
    double norm = sqrt(horizontal * horizontal + levelled.z * levelled.z);
    if (!(horizontal > 0.0)) {
        s->magnetic_disturbance = 1;
        s->heading_lag_s += dt_s;
        *flags |= LC_FUSION_FLAG_MAGNETIC_DISTURBANCE;
        return 0.0;
    }
    double dip = atan2(levelled.z, horizontal);
    double target = -atan2(levelled.y, levelled.x);

    if (!s->magnetic_reference_known) {
        s->magnetic_reference_known = 1;
        s->magnetic_norm_uT = norm;
        s->magnetic_dip_rad = dip;
        s->magnetometer_samples = 1;
        s->heading_correction_rad = lc_fusion_wrap(target);
        s->magnetic_disturbance = 0;
        s->candidate_duration_s = 0.0;
        s->magnetic_reference_accepted_s = dt_s;
        *flags |= LC_FUSION_FLAG_MAGNETOMETER_USED;
        return 0.0;
    }

    /* While the inclination is in its running-mean start its levelling, and
     * so the dip, is still moving: the dip is not tested, and the heading
     * correction and the reference average over the latest half of the
     * start only (docs/fusion.md, "Fast motion: the full-body garment", start-up). */
    int inclination_start = (double)s->accelerometer_samples <= g->accelerometer_settled;
    int accepted = fabs(norm - s->magnetic_norm_uT) <= p->magnetic_norm_tolerance * s->magnetic_norm_uT &&
                   (inclination_start || fabs(dip - s->magnetic_dip_rad) <= p->magnetic_dip_tolerance_rad);
    uint64_t start_samples = s->accelerometer_samples / LC_FUSION_HEADING_START_CUT;
    if (accepted && inclination_start && s->magnetometer_samples > start_samples)
        s->magnetometer_samples = start_samples;
    if (accepted) {
        s->magnetic_disturbance = 0;
        s->candidate_duration_s = 0.0;
        s->magnetic_reference_accepted_s += dt_s;
        double error = lc_fusion_wrap(target - s->heading_correction_rad);
        if (!lc_fusion_heading_check(p, g, s, error, dt_s)) {
            *flags |= LC_FUSION_FLAG_HEADING_DISTURBANCE;
            return 0.0;
        }
        int settled = (double)s->magnetometer_samples >= g->magnetometer_settled;
        s->magnetometer_samples++;
        double k = lc_fusion_start_gain(g->magnetometer, s->magnetometer_samples);
        double step = k * error;
        s->heading_correction_rad = lc_fusion_wrap(s->heading_correction_rad + step);
        /* The vertical in sensor coordinates through the heading's own
         * low-pass: the regressor of the bias estimate from the heading. */
        for (int i = 0; i < 3; i++) s->turn_regressor[i] += k * (rows[6 + i] - s->turn_regressor[i]);
        double kr = lc_fusion_start_gain(g->magnetic_reference, s->magnetometer_samples);
        s->magnetic_norm_uT += kr * (norm - s->magnetic_norm_uT);
        s->magnetic_dip_rad += kr * (dip - s->magnetic_dip_rad);
        *flags |= LC_FUSION_FLAG_MAGNETOMETER_USED;
        /* The drift the correction follows, rad/s: a drift d leaves the
         * innovation d (lag + dt) before the step, where lag is the loop's
         * lag behind a ramp (0 at a start, (1 - k)(lag + dt) at each
         * accepted sample, + dt at each rejected one; (n - 1) dt / 2 for a
         * running mean, tau_magnetometer_s once settled). d is the least
         * squares fit of the innovations on those lags, forgetting with
         * 2 tau_magnetometer_s: unbiased through the running-mean start,
         * where the correction's own rate is half the drift. */
        double lag = s->heading_lag_s + dt_s;
        s->heading_fit_lag_error = (1.0 - g->heading_fit) * s->heading_fit_lag_error + error * lag;
        s->heading_fit_lag_squared = (1.0 - g->heading_fit) * s->heading_fit_lag_squared + lag * lag;
        if (s->heading_fit_lag_squared > 0.0) /* 0 only if lag^2 underflows (a dt near 1e-160 s) */
            s->heading_rate_rad_s = s->heading_fit_lag_error / s->heading_fit_lag_squared;
        s->heading_lag_s = (1.0 - k) * lag;
        return settled ? step : 0.0;
    }

    s->magnetic_disturbance = 1;
    s->heading_reject_duration_s += dt_s;
    s->heading_lag_s += dt_s;
    s->heading_allowance_rad += (p->heading_drift_rad_s + fabs(s->heading_rate_rad_s)) * dt_s;
    *flags |= LC_FUSION_FLAG_MAGNETIC_DISTURBANCE;
    int consistent = s->candidate_duration_s > 0.0 &&
                     fabs(norm - s->candidate_norm_uT) <= p->magnetic_norm_tolerance * s->candidate_norm_uT &&
                     fabs(dip - s->candidate_dip_rad) <= p->magnetic_dip_tolerance_rad;
    if (!consistent) {
        s->candidate_norm_uT = norm;
        s->candidate_dip_rad = dip;
        s->candidate_duration_s = dt_s;
        return 0.0;
    }
    s->candidate_duration_s += dt_s;
    /* The candidate's norm and dip: the running mean of its samples, then
     * a low-pass of tau_magnetic_reference_s. */
    double kc = s->candidate_duration_s > 0.0 ? dt_s / s->candidate_duration_s : 1.0;
    if (kc < g->magnetic_reference) kc = g->magnetic_reference;
    s->candidate_norm_uT += kc * (norm - s->candidate_norm_uT);
    s->candidate_dip_rad += kc * (dip - s->candidate_dip_rad);
    /* A provisional reference (it has accepted less than
     * tau_accelerometer_s of samples: e.g. one taken from a moving start,
     * with the inclination of a few specific forces) gives way to a
     * candidate self-consistent for tau_accelerometer_s longer than the
     * reference has accepted samples; a confirmed one only to a candidate
     * steady for new_field_time_s. */
    int provisional = s->magnetic_reference_accepted_s < p->tau_accelerometer_s;
    double needed = p->new_field_time_s;
    if (provisional && p->tau_accelerometer_s + s->magnetic_reference_accepted_s < needed)
        needed = p->tau_accelerometer_s + s->magnetic_reference_accepted_s;
    if (s->candidate_duration_s >= needed) {
        /* A new, steady field: it becomes the (provisional) reference and,
         * unless it only replaces a provisional one, the heading correction
         * restarts as a running mean. */
        s->magnetic_norm_uT = s->candidate_norm_uT;
        s->magnetic_dip_rad = s->candidate_dip_rad;
        s->candidate_duration_s = 0.0;
        s->magnetic_reference_accepted_s = 0.0;
        if (!provisional) lc_fusion_restart_heading(s);
    }
    return 0.0;
}

/* Bias in motion: the corrections (levelled frame, rad) taken back to the
 * sensor frame through the regressors (the sensor -> levelled rows filtered
 * as each correction is) and divided by dt are the rate the gyroscope
 * missed; the bias follows minus that, the inclination part with
 * tau_bias_motion_s and the heading part with tau_bias_heading_s, each axis
 * of the missed rates clipped to bias_max and the bias clipped to bias_max. */
static void lc_fusion_bias_in_motion(const lc_fusion_params *p, const lc_fusion_gains *g, lc_fusion_state *s,
                                     const double correction[3], double dt_s)
{
    /* Each part's gain starts fast and slows down as motion is seen: its
     * time constant is the lag of its correction loop (tau_acc for the
     * inclination, tau_mag for the heading) plus half the time that part has
     * fed the bias, until it reaches tau_bias_motion_s / tau_bias_heading_s. */
    double k_tilt = 0.0, k_turn = 0.0;
    if (correction[0] != 0.0 || correction[1] != 0.0) {
        double tau = p->tau_accelerometer_s + 0.5 * s->bias_motion_time_s;
        s->bias_motion_time_s += dt_s;
        k_tilt = tau < p->tau_bias_motion_s ? dt_s / tau : g->bias_motion;
    }
    if (correction[2] != 0.0) {
        double tau = p->tau_magnetometer_s + 0.5 * s->bias_heading_time_s;
        s->bias_heading_time_s += dt_s;
        k_turn = tau < p->tau_bias_heading_s ? dt_s / tau : g->bias_heading;
    }
    if (k_tilt == 0.0 && k_turn == 0.0) return;
    for (int i = 0; i < 3; i++) {
        /* The rate missed, in sensor coordinates: the corrections through the
         * transposed (filtered) sensor -> levelled rows. */
        double r1 = (s->tilt_regressor[i] * correction[0] + s->tilt_regressor[3 + i] * correction[1]) / dt_s;
        double r2 = s->turn_regressor[i] * correction[2] / dt_s;
        if (r1 > p->bias_max_rad_s) r1 = p->bias_max_rad_s;
        if (r1 < -p->bias_max_rad_s) r1 = -p->bias_max_rad_s;
        if (r2 > p->bias_max_rad_s) r2 = p->bias_max_rad_s;
        if (r2 < -p->bias_max_rad_s) r2 = -p->bias_max_rad_s;
        double value = s->bias_rad_s[i] - k_tilt * r1 - k_turn * r2;
        if (value > p->bias_max_rad_s) value = p->bias_max_rad_s;
        if (value < -p->bias_max_rad_s) value = -p->bias_max_rad_s;
        s->bias_rad_s[i] = value;
        /* The uncertainty of each sensor axis shrinks by the gain times how
         * much of that axis each correction observes (its squared
         * regressor: horizontal for the inclination, vertical for the
         * heading). */
        double tilt_seen = s->tilt_regressor[i] * s->tilt_regressor[i] +
                           s->tilt_regressor[3 + i] * s->tilt_regressor[3 + i];
        double turn_seen = s->turn_regressor[i] * s->turn_regressor[i];
        double shrink = (1.0 - k_tilt * (tilt_seen < 1.0 ? tilt_seen : 1.0)) *
                        (1.0 - k_turn * (turn_seen < 1.0 ? turn_seen : 1.0));
        s->bias_uncertainty[i] *= shrink;
    }
}

/* The end of a clipped stretch: the inclination low-pass starts again as a
 * running mean whose prior is its output of before with the weight of
 * SATURATION_PRIOR_S of samples, and the heading correction's running mean
 * is cut to as many samples (its drift fit and allowance kept). */
static void lc_fusion_after_saturation(const lc_fusion_gains *g, lc_fusion_state *s)
{
    double prior = g->saturation_prior_samples;
    s->accelerometer_samples = (uint64_t)prior;
    s->accelerometer_weight_sum = prior;
    for (int i = 0; i < 3; i++) s->accelerometer_inertial_rate[i] = 0.0;
    for (int i = 0; i < 6; i++) s->tilt_regressor_rate[i] = 0.0;
    s->lever_velocity_known = 0; /* its last velocity came from clipped rates */
    if ((double)s->magnetometer_samples > prior) s->magnetometer_samples = (uint64_t)prior;
}

/* The strapdown's rotation over the interval ending at this sample, both
 * ends bias-corrected with the current bias. Interval-mean samples: the
 * rotation vector w dt. Instantaneous samples (gyroscope_instantaneous),
 * the rate taken as linear between the previous sample a and this one b:
 * the rotation vector (a + b) dt / 2 + (a x b) dt^2 / 12, exact to third
 * order in dt (the coning term; docs/fusion.md, "The gyroscope update");
 * the first instantaneous sample starts the strapdown (no interval before
 * it: no rotation). */
static lc_quat lc_fusion_increment(const lc_fusion_params *p, lc_fusion_state *s, const double w[3], double dt_s)
{
    double b[3] = {w[0] - s->bias_rad_s[0], w[1] - s->bias_rad_s[1], w[2] - s->bias_rad_s[2]};
    lc_vec3 rate = {b[0] * dt_s, b[1] * dt_s, b[2] * dt_s};
    if (p->gyroscope_instantaneous != 0.0 && !s->gyroscope_previous_known) {
        rate.x = rate.y = rate.z = 0.0;
    } else if (p->gyroscope_instantaneous != 0.0) {
        double a[3];
        for (int i = 0; i < 3; i++) a[i] = s->gyroscope_previous_rad_s[i] - s->bias_rad_s[i];
        double c = dt_s * dt_s / 12.0;
        rate.x = 0.5 * (a[0] + b[0]) * dt_s + c * (a[1] * b[2] - a[2] * b[1]);
        rate.y = 0.5 * (a[1] + b[1]) * dt_s + c * (a[2] * b[0] - a[0] * b[2]);
        rate.z = 0.5 * (a[2] + b[2]) * dt_s + c * (a[0] * b[1] - a[1] * b[0]);
    }
    for (int i = 0; i < 3; i++) s->gyroscope_previous_rad_s[i] = w[i];
    s->gyroscope_previous_known = 1;
    return lc_quat_from_rotation_vector(rate);
}

/* The bias's prior at the first sample: its uncertainty, and the bias
 * estimators in motion as far settled as it is known (docs/fusion.md,
 * "Calibrated nodes"). */
static void lc_fusion_start_bias(const lc_fusion_params *p, lc_fusion_state *s)
{
    double u = p->bias_uncertainty_start;
    for (int i = 0; i < 3; i++) s->bias_uncertainty[i] = u;
    s->bias_motion_time_s = 2.0 * p->tau_bias_motion_s * (1.0 - u);
    s->bias_heading_time_s = 2.0 * p->tau_bias_heading_s * (1.0 - u);
}

/* One sample with validated inputs and precomputed gains. */
static uint8_t lc_fusion_step(const lc_fusion_params *p, const lc_fusion_gains *g, lc_fusion_state *s,
                              const double w[3], const double f[3], const double *m, double dt_s)
{
    uint8_t flags = 0;
    if (s->samples == 0 && p->bias_uncertainty_start < 1.0) lc_fusion_start_bias(p, s);
    const double bias_before[3] = {s->bias_rad_s[0], s->bias_rad_s[1], s->bias_rad_s[2]};
    /* Saturation: an axis at the part's range, or at its rail (the largest
     * or smallest rate it has shown, held exactly for the RAIL_COUNT-th
     * sample or more), is clipped; the strapdown then misses an unknown
     * rotation. When the clipping ends the inclination low-pass and the
     * heading correction start again as running means that keep the
     * estimate of before as a prior (docs/fusion.md, "Fast motion: the full-body garment", saturation). */
    int clipped = 0;
    for (int i = 0; i < 3; i++) {
        double a = fabs(w[i]);
        if (a >= g->gyroscope_clip_rad_s) clipped = 1;
        if (w[i] > s->gyroscope_high_rad_s[i]) {
            s->gyroscope_high_rad_s[i] = w[i];
            s->gyroscope_high_count[i] = 1.0;
        } else if (w[i] == s->gyroscope_high_rad_s[i]) {
            s->gyroscope_high_count[i] += 1.0;
            if (a >= LC_FUSION_RAIL_MIN_RAD_S && s->gyroscope_high_count[i] >= LC_FUSION_RAIL_COUNT) clipped = 1;
        }
        if (w[i] < s->gyroscope_low_rad_s[i]) {
            s->gyroscope_low_rad_s[i] = w[i];
            s->gyroscope_low_count[i] = 1.0;
        } else if (w[i] == s->gyroscope_low_rad_s[i]) {
            s->gyroscope_low_count[i] += 1.0;
            if (a >= LC_FUSION_RAIL_MIN_RAD_S && s->gyroscope_low_count[i] >= LC_FUSION_RAIL_COUNT) clipped = 1;
        }
    }
    if (clipped) {
        flags |= LC_FUSION_FLAG_SATURATED;
        s->saturated = 1;
    } else if (s->saturated) {
        s->saturated = 0;
        lc_fusion_after_saturation(g, s);
    }
    lc_fusion_rest(p, g, s, w, f, dt_s);
    if (s->at_rest) flags |= LC_FUSION_FLAG_AT_REST;

    s->strapdown = lc_quat_normalize(lc_quat_multiply(s->strapdown, lc_fusion_increment(p, s, w, dt_s)));

    /* Rows of the sensor -> levelled rotation matrix: the levelled x, y and
     * z axes in sensor coordinates. */
    lc_quat q = lc_quat_multiply(s->inclination, s->strapdown);
    const double rows[9] = {1.0 - 2.0 * (q.y * q.y + q.z * q.z), 2.0 * (q.x * q.y - q.w * q.z),
                            2.0 * (q.x * q.z + q.w * q.y),       2.0 * (q.x * q.y + q.w * q.z),
                            1.0 - 2.0 * (q.x * q.x + q.z * q.z), 2.0 * (q.y * q.z - q.w * q.x),
                            2.0 * (q.x * q.z - q.w * q.y),       2.0 * (q.y * q.z + q.w * q.x),
                            1.0 - 2.0 * (q.x * q.x + q.y * q.y)};
    double correction[3];
    lc_fusion_incline(p, g, s, w, f, rows, dt_s, correction);
    if (m) correction[2] = lc_fusion_heading(p, g, s, m, rows, dt_s, &flags);
    if (!s->at_rest) lc_fusion_bias_in_motion(p, g, s, correction, dt_s);
    /* A change of the bias estimate changes the heading drift by its
     * component about the vertical (the levelled z axis in sensor
     * coordinates): the drift estimate, and its fit, follow at once, also
     * while the heading is rejected. */
    double shift = 0.0;
    for (int i = 0; i < 3; i++) shift += rows[6 + i] * (s->bias_rad_s[i] - bias_before[i]);
    s->heading_rate_rad_s += shift;
    s->heading_fit_lag_error += s->heading_fit_lag_squared * shift;
    s->samples++;
    return flags;
}

static lc_status lc_fusion_check_sample(const double *w, const double *f, const double *m)
{
    if (!lc_fusion_finite3(w) || !lc_fusion_finite3(f)) return LC_ERR_ARGUMENT;
    if (m && !lc_fusion_finite3(m)) return LC_ERR_ARGUMENT;
    return LC_OK;
}

lc_status lc_fusion_update(const lc_fusion_params *params, lc_fusion_state *state, const double gyroscope_rad_s[3],
                           const double accelerometer_m_s2[3], const double *magnetometer_uT, double dt_s,
                           lc_quat *orientation_out)
{
    if (!params || !state || !gyroscope_rad_s || !accelerometer_m_s2 || !orientation_out) return LC_ERR_ARGUMENT;
    if (lc_fusion_check_params(params) != LC_OK) return LC_ERR_CONFIG;
    if (!isfinite(dt_s) || !(dt_s > 0.0)) return LC_ERR_ARGUMENT;
    if (lc_fusion_check_sample(gyroscope_rad_s, accelerometer_m_s2, magnetometer_uT) != LC_OK)
        return LC_ERR_ARGUMENT;
    lc_fusion_gains gains = lc_fusion_make_gains(params, dt_s);
    (void)lc_fusion_step(params, &gains, state, gyroscope_rad_s, accelerometer_m_s2, magnetometer_uT, dt_s);
    *orientation_out = lc_fusion_compose(state);
    return LC_OK;
}

lc_status lc_fusion_batch(const lc_fusion_params *params, lc_fusion_state *state, size_t count,
                          const double *gyroscope_rad_s, const double *accelerometer_m_s2,
                          const double *magnetometer_uT, double dt_s, double *orientation_wxyz, uint8_t *flags_out,
                          double *bias_out, size_t *processed_out)
{
    if (processed_out) *processed_out = 0;
    if (!params || !state || (count > 0 && (!gyroscope_rad_s || !accelerometer_m_s2 || !orientation_wxyz)))
        return LC_ERR_ARGUMENT;
    if (lc_fusion_check_params(params) != LC_OK) return LC_ERR_CONFIG;
    if (!isfinite(dt_s) || !(dt_s > 0.0)) return LC_ERR_ARGUMENT;
    lc_fusion_gains gains = lc_fusion_make_gains(params, dt_s);
    for (size_t k = 0; k < count; k++) {
        const double *w = gyroscope_rad_s + 3 * k;
        const double *f = accelerometer_m_s2 + 3 * k;
        const double *m = magnetometer_uT ? magnetometer_uT + 3 * k : NULL;
        if (lc_fusion_check_sample(w, f, m) != LC_OK) {
            if (processed_out) *processed_out = k;
            return LC_ERR_ARGUMENT;
        }
        uint8_t flags = lc_fusion_step(params, &gains, state, w, f, m, dt_s);
        lc_quat q = lc_fusion_compose(state);
        double *out = orientation_wxyz + 4 * k;
        out[0] = q.w;
        out[1] = q.x;
        out[2] = q.y;
        out[3] = q.z;
        if (flags_out) flags_out[k] = flags;
        if (bias_out) {
            bias_out[3 * k] = state->bias_rad_s[0];
            bias_out[3 * k + 1] = state->bias_rad_s[1];
            bias_out[3 * k + 2] = state->bias_rad_s[2];
        }
    }
    if (processed_out) *processed_out = count;
    return LC_OK;
}

/* The state of a filter running the other way in time at the same sample:
 * the gyroscope's rates, and so its bias and low-pass rate, change sign, as
 * do the time derivatives in the inclination low-pass's state. */
static void lc_fusion_reverse(lc_fusion_state *s)
{
    for (int i = 0; i < 3; i++) {
        s->bias_rad_s[i] = -s->bias_rad_s[i];
        s->rest_gyroscope_lowpass[i] = -s->rest_gyroscope_lowpass[i];
        s->accelerometer_inertial_rate[i] = -s->accelerometer_inertial_rate[i];
    }
    for (int i = 0; i < 6; i++) s->tilt_regressor_rate[i] = -s->tilt_regressor_rate[i];
    for (int i = 0; i < 3; i++) s->lever_velocity[i] = -s->lever_velocity[i];
    s->heading_rate_rad_s = -s->heading_rate_rad_s;
    s->heading_fit_lag_error = -s->heading_fit_lag_error;
    for (int i = 0; i < 3; i++) s->gyroscope_previous_rad_s[i] = -s->gyroscope_previous_rad_s[i];
}

lc_status lc_fusion_offline(const lc_fusion_params *params, size_t count, const double *gyroscope_rad_s,
                            const double *accelerometer_m_s2, const double *magnetometer_uT, double dt_s,
                            double *orientation_wxyz, uint8_t *flags_out, double *bias_out, size_t *processed_out)
{
    if (processed_out) *processed_out = 0;
    if (!params || (count > 0 && (!gyroscope_rad_s || !accelerometer_m_s2 || !orientation_wxyz)))
        return LC_ERR_ARGUMENT;
    if (lc_fusion_check_params(params) != LC_OK) return LC_ERR_CONFIG;
    if (!isfinite(dt_s) || !(dt_s > 0.0)) return LC_ERR_ARGUMENT;
    if (count == 0) return LC_OK;
    lc_fusion_gains gains = lc_fusion_make_gains(params, dt_s);
    lc_fusion_state s;
    if (lc_fusion_init(&s) != LC_OK) return LC_ERR_ARGUMENT;

    /* Pass 1: forward, learning; every sample is checked here. */
    for (size_t k = 0; k < count; k++) {
        const double *w = gyroscope_rad_s + 3 * k;
        const double *f = accelerometer_m_s2 + 3 * k;
        const double *m = magnetometer_uT ? magnetometer_uT + 3 * k : NULL;
        if (lc_fusion_check_sample(w, f, m) != LC_OK) {
            if (processed_out) *processed_out = k;
            return LC_ERR_ARGUMENT;
        }
        (void)lc_fusion_step(params, &gains, &s, w, f, m, dt_s);
    }

    /* Pass 2: backward. Sample k follows sample k + 1 by the rotation
     * -omega_(k+1) dt for interval-mean rates; for instantaneous rates by
     * the second-order update from -omega_(k+1) (the state's previous
     * rate) to -omega_k. The last sample repeats its own rate (its state
     * is already that sample's). */
    lc_fusion_reverse(&s);
    int instantaneous = params->gyroscope_instantaneous != 0.0;
    for (size_t j = 0; j < count; j++) {
        size_t k = count - 1 - j;
        size_t r = k + 1 < count && !instantaneous ? k + 1 : k;
        const double w[3] = {-gyroscope_rad_s[3 * r], -gyroscope_rad_s[3 * r + 1], -gyroscope_rad_s[3 * r + 2]};
        const double *m = magnetometer_uT ? magnetometer_uT + 3 * k : NULL;
        if (j == 0) {
            /* Pass 1's state already holds sample count - 1. */
            lc_quat q = lc_fusion_compose(&s);
            orientation_wxyz[4 * k] = q.w;
            orientation_wxyz[4 * k + 1] = q.x;
            orientation_wxyz[4 * k + 2] = q.y;
            orientation_wxyz[4 * k + 3] = q.z;
            if (flags_out) flags_out[k] = 0;
            if (bias_out)
                for (int i = 0; i < 3; i++) bias_out[3 * k + (size_t)i] = -s.bias_rad_s[i];
            continue;
        }
        uint8_t flags = lc_fusion_step(params, &gains, &s, w, accelerometer_m_s2 + 3 * k, m, dt_s);
        lc_quat q = lc_fusion_compose(&s);
        orientation_wxyz[4 * k] = q.w;
        orientation_wxyz[4 * k + 1] = q.x;
        orientation_wxyz[4 * k + 2] = q.y;
        orientation_wxyz[4 * k + 3] = q.z;
        if (flags_out) flags_out[k] = flags;
        if (bias_out)
            for (int i = 0; i < 3; i++) bias_out[3 * k + (size_t)i] = -s.bias_rad_s[i];
    }

    /* Pass 3: forward from pass 2's state at sample 0, blended with pass 2.
     * Sample 0 is pass 2's state itself. */
    lc_fusion_reverse(&s);
    for (size_t k = 0; k < count; k++) {
        uint8_t flags = 0;
        if (k > 0) {
            const double *m = magnetometer_uT ? magnetometer_uT + 3 * k : NULL;
            flags = lc_fusion_step(params, &gains, &s, gyroscope_rad_s + 3 * k, accelerometer_m_s2 + 3 * k, m, dt_s);
        }
        lc_quat q = lc_fusion_compose(&s);
        double *out = orientation_wxyz + 4 * k;
        double sign = q.w * out[0] + q.x * out[1] + q.y * out[2] + q.z * out[3] < 0.0 ? -1.0 : 1.0;
        lc_quat mean = {out[0] + sign * q.w, out[1] + sign * q.x, out[2] + sign * q.y, out[3] + sign * q.z};
        mean = lc_quat_normalize(mean);
        out[0] = mean.w;
        out[1] = mean.x;
        out[2] = mean.y;
        out[3] = mean.z;
        if (flags_out) flags_out[k] = (uint8_t)(flags_out[k] | flags);
        if (bias_out)
            for (int i = 0; i < 3; i++)
                bias_out[3 * k + (size_t)i] = 0.5 * (bias_out[3 * k + (size_t)i] + s.bias_rad_s[i]);
    }
    if (processed_out) *processed_out = count;
    return LC_OK;
}

lc_status lc_fusion_orientation(const lc_fusion_state *state, lc_quat *orientation_out)
{
    if (!state || !orientation_out) return LC_ERR_ARGUMENT;
    *orientation_out = lc_fusion_compose(state);
    return LC_OK;
}

lc_status lc_fusion_get_diagnostics(const lc_fusion_state *state, lc_fusion_diagnostics *out)
{
    if (!state || !out) return LC_ERR_ARGUMENT;
    for (int i = 0; i < 3; i++) out->bias_rad_s[i] = state->bias_rad_s[i];
    out->magnetic_norm_uT = state->magnetic_reference_known ? state->magnetic_norm_uT : (double)NAN;
    out->magnetic_dip_rad = state->magnetic_reference_known ? state->magnetic_dip_rad : (double)NAN;
    out->heading_correction_rad = state->heading_correction_rad;
    out->rest_duration_s = state->rest_duration_s;
    out->at_rest = state->at_rest;
    out->magnetic_disturbance = state->magnetic_disturbance;
    out->heading_disturbance = state->heading_disturbance;
    out->heading_reject_duration_s = state->heading_reject_duration_s;
    return LC_OK;
}
