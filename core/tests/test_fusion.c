#include <math.h>
#include <stdint.h>
#include <string.h>

#include "harness.h"
#include "loomcap/euler.h"
#include "loomcap/fusion.h"
#include "loomcap/quaternion.h"

#define PI 3.14159265358979323846
#define DEG (PI / 180.0)
#define GRAVITY 9.81
#define FIELD_UT 50.0
#define DIP (65.0 * DEG)
#define RATE_HZ 100.0

/* Rotation angle (rad) between a and b, accurate for tiny angles. */
static double rotation_distance(lc_quat a, lc_quat b)
{
    double d = a.w * b.w + a.x * b.x + a.y * b.y + a.z * b.z;
    double s = d < 0.0 ? -1.0 : 1.0;
    double dw = a.w - s * b.w, dx = a.x - s * b.x, dy = a.y - s * b.y, dz = a.z - s * b.z;
    double half = 0.5 * sqrt(dw * dw + dx * dx + dy * dy + dz * dz);
    return 4.0 * asin(half > 1.0 ? 1.0 : half); /* |a - b| = 2 sin(angle / 4) */
}

/* The sensor-frame readings of a sensor at rest with orientation q (sensor -> NED):
 * specific force (0, 0, -g) and field (B cos dip, 0, B sin dip) in NED. */
static void readings(lc_quat q, double f[3], double m[3])
{
    lc_quat qc = lc_quat_conjugate(q);
    lc_vec3 up = {0.0, 0.0, -GRAVITY};
    lc_vec3 field = {FIELD_UT * cos(DIP), 0.0, FIELD_UT * sin(DIP)};
    lc_vec3 fs = lc_quat_rotate(qc, up), ms = lc_quat_rotate(qc, field);
    f[0] = fs.x;
    f[1] = fs.y;
    f[2] = fs.z;
    m[0] = ms.x;
    m[1] = ms.y;
    m[2] = ms.z;
}

static void test_at_rest_matches_gravity_and_field(void)
{
    lc_fusion_params p = lc_fusion_default_params();
    lc_fusion_state s;
    CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
    lc_quat truth = lc_quat_from_heading_pitch_roll(90.0 * DEG, 20.0 * DEG, -30.0 * DEG);
    double w[3] = {0.0, 0.0, 0.0}, f[3], m[3];
    readings(truth, f, m);
    lc_quat q = lc_quat_identity();
    for (int k = 0; k < 200; k++) CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, m, 1.0 / RATE_HZ, &q), LC_OK);
    CHECK(rotation_distance(q, truth) < 1e-9);
    lc_heading_pitch_roll hpr;
    CHECK_EQ_INT(lc_quat_to_heading_pitch_roll(q, &hpr), LC_OK);
    CHECK_NEAR(hpr.heading, 90.0 * DEG, 1e-9);
    CHECK_NEAR(hpr.pitch, 20.0 * DEG, 1e-9);
    CHECK_NEAR(hpr.roll, -30.0 * DEG, 1e-9);
    /* The estimate takes the measured specific force to (0, 0, -g) in NED. */
    lc_vec3 fs = {f[0], f[1], f[2]};
    lc_vec3 fe = lc_quat_rotate(q, fs);
    CHECK_NEAR(fe.x, 0.0, 1e-9);
    CHECK_NEAR(fe.y, 0.0, 1e-9);
    CHECK_NEAR(fe.z, -GRAVITY, 1e-9);
    lc_fusion_diagnostics d;
    CHECK_EQ_INT(lc_fusion_get_diagnostics(&s, &d), LC_OK);
    CHECK_NEAR(d.magnetic_norm_uT, FIELD_UT, 1e-9);
    CHECK_NEAR(d.magnetic_dip_rad, DIP, 1e-9);
    CHECK_EQ_INT(d.at_rest, 1);
    CHECK_EQ_INT(d.magnetic_disturbance, 0);

    /* 6-axis: the inclination is that of gravity; the estimate differs from
     * the truth only by a turn about the vertical (q (x) truth* has no x, y). */
    CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
    for (int k = 0; k < 50; k++) CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, NULL, 1.0 / RATE_HZ, &q), LC_OK);
    lc_quat difference = lc_quat_multiply(q, lc_quat_conjugate(truth));
    CHECK_NEAR(difference.x, 0.0, 1e-9);
    CHECK_NEAR(difference.y, 0.0, 1e-9);
    CHECK(fabs(difference.z) > 0.1); /* the heading is not known without the magnetometer */
}

/* A constant sensor-frame rate about a fixed axis: the truth is
 * q0 (x) (cos(|w| t / 2), sin(|w| t / 2) axis), and consistent readings follow it. */
static void track_constant_rate(const double rate_rad_s[3], int use_magnetometer)
{
    lc_fusion_params p = lc_fusion_default_params();
    lc_fusion_state s;
    CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
    lc_quat q0 = lc_quat_from_heading_pitch_roll(30.0 * DEG, 10.0 * DEG, 5.0 * DEG);
    double dt = 1.0 / RATE_HZ, worst = 0.0, f[3], m[3];
    lc_quat q = lc_quat_identity(), truth = q0, first = q0;
    for (int k = 0; k <= 1000; k++) {
        double t = k * dt;
        lc_vec3 r = {rate_rad_s[0] * t, rate_rad_s[1] * t, rate_rad_s[2] * t};
        truth = lc_quat_multiply(q0, lc_quat_from_rotation_vector(r));
        readings(truth, f, m);
        CHECK_EQ_INT(lc_fusion_update(&p, &s, rate_rad_s, f, use_magnetometer ? m : NULL, dt, &q), LC_OK);
        if (k == 0) first = q;
        double e;
        if (use_magnetometer) {
            e = rotation_distance(q, truth);
        } else {
            /* 6-axis: the rotation since the first sample, in the sensor
             * frame, is exp(omega t). */
            e = rotation_distance(lc_quat_multiply(lc_quat_conjugate(first), q), lc_quat_from_rotation_vector(r));
        }
        if (e > worst) worst = e;
        CHECK_EQ_INT(s.at_rest, 0);
    }
    CHECK(worst < 1e-3);
    /* Consistent readings: the corrections are rounding, the bias stays ~0. */
    CHECK_NEAR(s.bias_rad_s[0], 0.0, 1e-12);
    CHECK_NEAR(s.bias_rad_s[1], 0.0, 1e-12);
    CHECK_NEAR(s.bias_rad_s[2], 0.0, 1e-12);
}

static void test_constant_rate_is_tracked(void)
{
    const double yaw[3] = {0.0, 0.0, 0.5};
    const double tilt[3] = {0.3, -0.2, 0.1};
    track_constant_rate(yaw, 1);
    track_constant_rate(tilt, 1);
    track_constant_rate(yaw, 0);
    track_constant_rate(tilt, 0);
}

static void test_bias_is_learned_at_rest(void)
{
    lc_fusion_params p = lc_fusion_default_params();
    lc_fusion_state s;
    CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
    const double bias[3] = {0.01, -0.02, 0.005}; /* rad/s, below bias_max 10 deg/s */
    lc_quat truth = lc_quat_from_heading_pitch_roll(200.0 * DEG, -5.0 * DEG, 40.0 * DEG);
    double f[3], m[3];
    readings(truth, f, m);
    lc_quat q = lc_quat_identity();
    /* Rest holds from the first sample (steady readings): at rest after
     * rest_time_s = 1.5 s, then the bias converges with tau_bias_s = 3 s:
     * after 20 s the error is below 0.02 exp(-18.5 / 3) = 4.2e-5 rad/s. */
    for (int k = 0; k < (int)(20.0 * RATE_HZ); k++)
        CHECK_EQ_INT(lc_fusion_update(&p, &s, bias, f, m, 1.0 / RATE_HZ, &q), LC_OK);
    lc_fusion_diagnostics d;
    CHECK_EQ_INT(lc_fusion_get_diagnostics(&s, &d), LC_OK);
    CHECK_EQ_INT(d.at_rest, 1);
    for (int i = 0; i < 3; i++) CHECK_NEAR(d.bias_rad_s[i], bias[i], 5e-5);
    /* Not before rest_time_s: a fresh filter after 1.4 s has learned nothing. */
    CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
    for (int k = 0; k < 140; k++) CHECK_EQ_INT(lc_fusion_update(&p, &s, bias, f, m, 1.0 / RATE_HZ, &q), LC_OK);
    CHECK_EQ_INT(s.at_rest, 0);
    CHECK_NEAR(s.bias_rad_s[0], 0.0, 0.0);
    /* The learned bias keeps a gyro-only (6-axis) heading from drifting. The
     * heading drifts at the bias's component along the vertical, b . v with
     * v = truth* (x) (0, 0, 1) (x) truth: over 60 s without learning by
     * 60 b.v; with learning by about b.v 1.5 s: the time to rest, after
     * which the unlearned bias (uncertainty bias_max = 10 deg/s against the
     * rest threshold 2 deg/s) takes the rest rate with gain 100/104 at once;
     * the remaining 4 % goes within a few samples (the gain falls as the
     * variance does: 1/2, 1/3, ...), so nothing measurable is added. */
    lc_vec3 down = {0.0, 0.0, 1.0};
    lc_vec3 vertical = lc_quat_rotate(lc_quat_conjugate(truth), down);
    double vertical_bias = fabs(bias[0] * vertical.x + bias[1] * vertical.y + bias[2] * vertical.z);
    for (int learn = 0; learn < 2; learn++) {
        lc_fusion_params used = p;
        if (!learn) used.bias_max_rad_s = 1e-12;
        CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
        lc_quat first = lc_quat_identity();
        for (int k = 0; k < (int)(60.0 * RATE_HZ); k++) {
            CHECK_EQ_INT(lc_fusion_update(&used, &s, bias, f, NULL, 1.0 / RATE_HZ, &q), LC_OK);
            if (k == 0) first = q;
        }
        lc_quat turn = lc_quat_multiply(q, lc_quat_conjugate(first)); /* earth-frame change */
        double heading_drift = 2.0 * fabs(atan2(turn.z, turn.w));
        double expected = vertical_bias * (learn ? 1.5 : 60.0 - 0.01);
        CHECK_NEAR(heading_drift, expected, 0.05 * expected);
    }
}

static void test_magnetic_disturbance_is_rejected(void)
{
    lc_fusion_params p = lc_fusion_default_params();
    lc_fusion_state s;
    CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
    lc_quat truth = lc_quat_from_heading_pitch_roll(45.0 * DEG, 0.0, 0.0);
    double w[3] = {0.0, 0.0, 0.0}, f[3], m[3];
    readings(truth, f, m);
    lc_quat q = lc_quat_identity();
    for (int k = 0; k < 300; k++) CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, m, 1.0 / RATE_HZ, &q), LC_OK);
    double heading_before = s.heading_correction_rad;
    /* A magnet adds 25 uT along sensor x: the norm grows from 50 to 62 uT. */
    double disturbed[3] = {m[0] + 25.0, m[1], m[2]};
    for (int k = 0; k < 500; k++) {
        CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, disturbed, 1.0 / RATE_HZ, &q), LC_OK);
        CHECK_EQ_INT(s.magnetic_disturbance, 1);
    }
    CHECK_NEAR(s.heading_correction_rad, heading_before, 0.0);
    CHECK(rotation_distance(q, truth) < 1e-9);
    /* A field that stays for new_field_time_s (20 s) becomes the reference. */
    for (int k = 0; k < (int)(16.0 * RATE_HZ); k++)
        CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, disturbed, 1.0 / RATE_HZ, &q), LC_OK);
    CHECK_EQ_INT(s.magnetic_disturbance, 0);
}

/* A reference that has accepted less than tau_accelerometer_s (3 s) of
 * samples is provisional: a candidate self-consistent for tau_accelerometer_s
 * longer than that replaces it, without restarting the heading. One that has
 * accepted more is confirmed and holds for new_field_time_s (20 s). */
static void test_provisional_reference_gives_way(void)
{
    lc_fusion_params p = lc_fusion_default_params();
    lc_fusion_state s;
    lc_fusion_diagnostics d;
    CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
    lc_quat truth = lc_quat_from_heading_pitch_roll(30.0 * DEG, 0.0, 0.0);
    double w[3] = {0.0, 0.0, 0.0}, f[3], m[3];
    readings(truth, f, m);
    /* The first sample's field has 25 uT more along sensor x (norm 62 uT,
     * heading 16.3 deg off): it becomes the reference, and every clean
     * sample after it is rejected (norm 50 uT, 20 % off). */
    double disturbed[3] = {m[0] + 25.0, m[1], m[2]};
    lc_quat q = lc_quat_identity();
    CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, disturbed, 1.0 / RATE_HZ, &q), LC_OK);
    CHECK_EQ_INT(lc_fusion_get_diagnostics(&s, &d), LC_OK);
    CHECK(d.magnetic_norm_uT > 60.0);
    /* It accepted 0.01 s: the clean field is taken once it has stayed
     * consistent for 3.01 s, i.e. at sample 301 or 302. */
    for (int k = 1; k < 1000; k++) {
        CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, m, 1.0 / RATE_HZ, &q), LC_OK);
        if (k < 300) CHECK_EQ_INT(s.magnetic_disturbance, 1);
        if (k > 302) CHECK_EQ_INT(s.magnetic_disturbance, 0);
    }
    CHECK_EQ_INT(lc_fusion_get_diagnostics(&s, &d), LC_OK);
    CHECK_NEAR(d.magnetic_norm_uT, FIELD_UT, 1e-9);
    CHECK_NEAR(d.magnetic_dip_rad, DIP, 1e-9);
    /* The heading's running mean went on (no restart): the first target's
     * 16.3 deg weigh 1/699 after 698 clean samples, 0.023 deg. */
    double error = rotation_distance(q, truth);
    CHECK(error > 0.01 * DEG && error < 0.04 * DEG);

    /* Confirmed after 4 s of clean field: a magnet is rejected for 20 s. */
    CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
    for (int k = 0; k < 400; k++) CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, m, 1.0 / RATE_HZ, &q), LC_OK);
    for (int k = 0; k < 1990; k++) {
        CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, disturbed, 1.0 / RATE_HZ, &q), LC_OK);
        CHECK_EQ_INT(s.magnetic_disturbance, 1);
    }
    CHECK(rotation_distance(q, truth) < 1e-9);
    for (int k = 0; k < 20; k++)
        CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, disturbed, 1.0 / RATE_HZ, &q), LC_OK);
    CHECK_EQ_INT(s.magnetic_disturbance, 0);
}

/* A sensor that never rests and turns about all axes: heading 0.5 t,
 * pitch 20 deg sin(0.9 t), roll 25 deg sin(1.3 t) (t in s). truth(t) and the
 * sensor-frame rate at t from the ZYX kinematics. */
static lc_quat swaying_truth(double t)
{
    return lc_quat_from_heading_pitch_roll(0.5 * t, 20.0 * DEG * sin(0.9 * t), 25.0 * DEG * sin(1.3 * t));
}

static void swaying_rate(double t, double omega[3])
{
    double theta = 20.0 * DEG * sin(0.9 * t), phi = 25.0 * DEG * sin(1.3 * t);
    double psi_dot = 0.5, theta_dot = 0.9 * 20.0 * DEG * cos(0.9 * t), phi_dot = 1.3 * 25.0 * DEG * cos(1.3 * t);
    omega[0] = phi_dot - psi_dot * sin(theta);
    omega[1] = theta_dot * cos(phi) + psi_dot * sin(phi) * cos(theta);
    omega[2] = -theta_dot * sin(phi) + psi_dot * cos(phi) * cos(theta);
}

/* Sample k at RATE_HZ: the truth and readings at t_k, the rate at the middle
 * of the interval ending at t_k plus bias (the rate that interval integrates). */
static void swaying_sample(int k, const double bias[3], lc_quat *truth, double w[3], double f[3], double m[3])
{
    double dt = 1.0 / RATE_HZ;
    *truth = swaying_truth(k * dt);
    swaying_rate((k - 0.5) * dt, w);
    for (int i = 0; i < 3; i++) w[i] += bias[i];
    readings(*truth, f, m);
}

/* The rotation about NED down between two orientations, rad, in (-pi, pi]. */
static double heading_difference(lc_quat estimate, lc_quat truth)
{
    lc_quat e = lc_quat_multiply(estimate, lc_quat_conjugate(truth));
    double h = 2.0 * atan2(e.z, e.w);
    if (h > PI) h -= 2.0 * PI;
    if (h <= -PI) h += 2.0 * PI;
    return h;
}

static void test_bias_is_learned_in_motion(void)
{
    /* Never at rest; consistent readings; a constant bias of 0.5, -0.4,
     * 0.3 deg/s. The inclination and heading corrections learn it: within
     * 0.1 deg/s per axis after 120 s (measured: 0.07, 0.05, 0.01 deg/s). */
    for (int use_mag = 1; use_mag >= 0; use_mag--) {
        lc_fusion_params p = lc_fusion_default_params();
        lc_fusion_state s;
        CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
        const double bias[3] = {0.5 * DEG, -0.4 * DEG, 0.3 * DEG};
        double w[3], f[3], m[3], early = 0.0;
        lc_quat q, truth;
        for (int k = 0; k <= (int)(120.0 * RATE_HZ); k++) {
            swaying_sample(k, bias, &truth, w, f, m);
            CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, use_mag ? m : NULL, 1.0 / RATE_HZ, &q), LC_OK);
            CHECK_EQ_INT(s.at_rest, 0);
            if (k == (int)(5.0 * RATE_HZ)) early = fabs(s.bias_rad_s[0] - bias[0]);
        }
        CHECK(early > 0.1 * DEG); /* not known at once */
        /* 6-axis: the sensor's z axis stays within 32 deg of the vertical,
         * about which gravity says nothing: only x and y are learned well. */
        for (int i = 0; i < (use_mag ? 3 : 2); i++) CHECK_NEAR(s.bias_rad_s[i], bias[i], 0.1 * DEG);
        if (use_mag) CHECK(rotation_distance(q, truth) < 0.5 * DEG);
    }
}

/* The relation the bias in motion rests on (docs/fusion.md, design item 6):
 * with a constant bias error db the inclination correction's rotation
 * vector c (levelled frame, rad per sample) is dt LP(R_sensor->levelled)_xy
 * db with sign -, LP the specific force's low-pass, and tilt_regressor is
 * that filtered matrix. On the swaying sensor (it turns at 0.5 rad/s, above
 * the low-pass's corner, so the filtered rows are attenuated and lag by
 * tens of degrees) with the bias held at zero, c / dt must match
 * -tilt_regressor db sample by sample; a regressor filtered differently
 * from the specific force (another corner or order) breaks it. */
static void tilt_correction_matches_its_regressor(int adaptive_delay)
{
    lc_fusion_params p = lc_fusion_default_params();
    /* Without the adaptive delay the low-pass keeps tau_accelerometer_s. */
    if (!adaptive_delay) p.tau_accelerometer_fast_s = p.tau_accelerometer_s;
    lc_fusion_state s;
    CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
    const double bias[3] = {0.5 * DEG, -0.4 * DEG, 0.3 * DEG};
    const double dt = 1.0 / RATE_HZ;
    double w[3], f[3], m[3], residual2 = 0.0, signal2 = 0.0, attenuation = 0.0;
    int n = 0;
    lc_quat q, truth;
    for (int k = 0; k <= (int)(60.0 * RATE_HZ); k++) {
        swaying_sample(k, bias, &truth, w, f, m);
        for (int i = 0; i < 3; i++) s.bias_rad_s[i] = 0.0; /* the error stays db */
        lc_quat before = s.inclination;
        CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, NULL, dt, &q), LC_OK);
        CHECK_EQ_INT(s.at_rest, 0);
        if (k < (int)(20.0 * RATE_HZ)) continue;
        lc_quat r = lc_quat_multiply(s.inclination, lc_quat_conjugate(before));
        if (r.w < 0.0) r = (lc_quat){-r.w, -r.x, -r.y, -r.z};
        const double c[2] = {2.0 * r.x / r.w / dt, 2.0 * r.y / r.w / dt};
        const double *R = s.tilt_regressor;
        const double expected[2] = {-(R[0] * bias[0] + R[1] * bias[1] + R[2] * bias[2]),
                                    -(R[3] * bias[0] + R[4] * bias[1] + R[5] * bias[2])};
        for (int j = 0; j < 2; j++) {
            residual2 += (c[j] - expected[j]) * (c[j] - expected[j]);
            signal2 += expected[j] * expected[j];
        }
        attenuation += sqrt(R[0] * R[0] + R[1] * R[1] + R[2] * R[2]);
        n++;
    }
    double relative = sqrt(residual2 / signal2);
    /* Measured: 1.4 % residual (1.0 % with the former two first-order
     * stages, filtered alike); 38 % with the specific force through the
     * Butterworth and the regressor through the two stages. The filtered
     * rows' mean norm is 0.64 (not 1: attenuated). With the delay moving
     * with the bias uncertainty (the same time-varying filter on both) the
     * relation holds as well. */
    CHECK(relative < 0.03);
    if (!adaptive_delay) CHECK(attenuation / n < 0.8);
}

static void test_tilt_correction_matches_its_regressor(void)
{
    tilt_correction_matches_its_regressor(0);
    tilt_correction_matches_its_regressor(1);
}

/* The field of a world-fixed 20 uT east (NED y) disturbance added to m at truth. */
static void add_east_field(lc_quat truth, double m[3])
{
    lc_vec3 extra = lc_quat_rotate(lc_quat_conjugate(truth), (lc_vec3){0.0, 20.0, 0.0});
    m[0] += extra.x;
    m[1] += extra.y;
    m[2] += extra.z;
}

/* A level sensor turning about the vertical at 0.3 rad/s (17 deg/s: never at
 * rest) whose z gyroscope reads 3 deg/s high, with a clean field. The
 * heading correction lags the drift by about 3 deg/s x tau_magnetometer_s =
 * 27 deg, beyond heading_tolerance_rad (10 deg); the bound follows the
 * drift the correction is tracking, so the field is never rejected, the
 * heading part learns the bias (beyond the old 2 deg/s bias_max) and the
 * error falls. */
static void test_unlearned_bias_keeps_a_clean_field(void)
{
    lc_fusion_params p = lc_fusion_default_params();
    lc_fusion_state s;
    CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
    const double rate = 0.3, bias = 3.0 * DEG;
    lc_quat q = lc_quat_identity(), truth = lc_quat_identity();
    int rejected = 0;
    double worst_late = 0.0;
    for (int k = 0; k < (int)(120.0 * RATE_HZ); k++) {
        double t = (double)(k + 1) / RATE_HZ;
        truth = lc_quat_from_heading_pitch_roll(rate * t, 0.0, 0.0);
        double f[3], m[3];
        readings(truth, f, m);
        const double w[3] = {0.0, 0.0, rate + bias};
        CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, m, 1.0 / RATE_HZ, &q), LC_OK);
        rejected += s.heading_disturbance || s.magnetic_disturbance;
        CHECK_EQ_INT(s.at_rest, 0);
        if (t >= 100.0 && rotation_distance(q, truth) > worst_late) worst_late = rotation_distance(q, truth);
    }
    CHECK_EQ_INT(rejected, 0);
    CHECK_NEAR(s.bias_rad_s[2], bias, 0.2 * DEG);
    CHECK(worst_late < 2.0 * DEG);
    /* With the heading bound of the fixed tolerance and allowance alone (no
     * expected innovation: the drift rate forced to zero at every sample)
     * the same run rejects the field. */
    CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
    rejected = 0;
    for (int k = 0; k < (int)(120.0 * RATE_HZ); k++) {
        double t = (double)(k + 1) / RATE_HZ;
        truth = lc_quat_from_heading_pitch_roll(rate * t, 0.0, 0.0);
        double f[3], m[3];
        readings(truth, f, m);
        const double w[3] = {0.0, 0.0, rate + bias};
        s.heading_rate_rad_s = 0.0;
        CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, m, 1.0 / RATE_HZ, &q), LC_OK);
        rejected += s.heading_disturbance;
    }
    CHECK(rejected > 0);
}

/* The drift estimate through the heading correction's running-mean start:
 * a level sensor turning at 0.3 rad/s whose z gyroscope reads 4 deg/s high,
 * clean field. The gyroscope's heading drifts at +4 deg/s, so the
 * correction must turn at -4 deg/s. Before tau_magnetometer_s (9 s) the
 * correction is a running mean, which follows the ramp at half its rate
 * (the correction's own rate, the old drift estimate, reads about
 * -2 deg/s); the fit on the loop's lag reads -4 deg/s within 10 %, and the
 * lag is (n - 1) dt / 2 exactly (the running mean's lag behind a ramp).
 * No bias is learned in that time (the heading feeds it only once settled,
 * the sensor is level so the inclination never sees a z bias). */
static void test_drift_estimate_is_unbiased_through_the_start(void)
{
    lc_fusion_params p = lc_fusion_default_params();
    lc_fusion_state s;
    CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
    const double rate = 0.3, bias = 4.0 * DEG;
    const int n = (int)(8.0 * RATE_HZ);
    lc_quat q;
    double previous = 0.0, correction_rate = 0.0;
    for (int k = 0; k < n; k++) {
        double t = (double)(k + 1) / RATE_HZ;
        lc_quat truth = lc_quat_from_heading_pitch_roll(rate * t, 0.0, 0.0);
        double f[3], m[3];
        readings(truth, f, m);
        const double w[3] = {0.0, 0.0, rate + bias};
        previous = s.heading_correction_rad;
        CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, m, 1.0 / RATE_HZ, &q), LC_OK);
        CHECK_EQ_INT(s.heading_disturbance, 0);
        CHECK_EQ_INT(s.magnetic_disturbance, 0);
        correction_rate = (s.heading_correction_rad - previous) * RATE_HZ;
    }
    CHECK_NEAR(s.bias_rad_s[2], 0.0, 1e-12);
    CHECK_NEAR(s.heading_rate_rad_s, -bias, 0.1 * bias);
    CHECK_NEAR(correction_rate, -0.5 * bias, 0.1 * bias);
    /* The first sample sets the heading (lag 0); then running-mean steps,
     * lag <- (1 - 1/j)(lag + dt), with j the samples in the mean, which over
     * the inclination's start (tau_accelerometer_s) keeps only the latest
     * half of the samples (docs/fusion.md, "Fast motion: the full-body garment", start-up). */
    double lag = 0.0, j = 1.0;
    for (int k = 2; k <= n; k++) {
        if ((double)k <= p.tau_accelerometer_s * RATE_HZ && j > (double)(k / 2)) j = (double)(k / 2);
        j += 1.0;
        lag = (1.0 - 1.0 / j) * (lag + 1.0 / RATE_HZ);
    }
    CHECK_NEAR(s.heading_lag_s, lag, 1e-9);
    /* a pure running mean would lag (n - 1) dt / 2; the cut start lags less */
    CHECK(s.heading_lag_s < 0.5 * (double)(n - 1) / RATE_HZ);
}

static void test_horizontal_disturbance_is_bridged(void)
{
    /* A world-fixed +20 uT horizontal field (east) for 10 s from 120 s on
     * the swaying sensor (gyroscope bias 0.5, -0.4, 0.3 deg/s, learned in
     * motion): the field's heading turns by atan(20 / 21.1) = 43.5 deg, its
     * norm grows by 7.6 % and its dip falls by 9.3 deg, inside the norm/dip
     * tolerances. */
    lc_fusion_params p = lc_fusion_default_params();
    const double bias[3] = {0.5 * DEG, -0.4 * DEG, 0.3 * DEG};
    for (int gate = 1; gate >= 0; gate--) {
        if (!gate) p.heading_tolerance_rad = 4.0; /* never rejects */
        lc_fusion_state s;
        CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
        double w[3], f[3], m[3], worst_during = 0.0, worst_late = 0.0;
        int flagged = 0, used_during = 0, norm_flags = 0, false_alarms = 0;
        lc_quat truth;
        for (int k = 0; k <= (int)(170.0 * RATE_HZ); k++) {
            double t = k / RATE_HZ;
            swaying_sample(k, bias, &truth, w, f, m);
            int disturbed = t >= 120.0 && t < 130.0;
            if (disturbed) add_east_field(truth, m);
            uint8_t flags;
            double out[4];
            CHECK_EQ_INT(lc_fusion_batch(&p, &s, 1, w, f, m, 1.0 / RATE_HZ, out, &flags, NULL, NULL), LC_OK);
            lc_quat q = {out[0], out[1], out[2], out[3]};
            double h = fabs(heading_difference(q, truth));
            if (disturbed) {
                if (h > worst_during) worst_during = h;
                flagged += (flags & LC_FUSION_FLAG_HEADING_DISTURBANCE) != 0;
                used_during += (flags & LC_FUSION_FLAG_MAGNETOMETER_USED) != 0;
                norm_flags += (flags & LC_FUSION_FLAG_MAGNETIC_DISTURBANCE) != 0;
            } else {
                if (t >= 150.0 && h > worst_late) worst_late = h;
                if (t > 20.0) false_alarms += (flags & LC_FUSION_FLAG_HEADING_DISTURBANCE) != 0;
            }
        }
        CHECK_EQ_INT(norm_flags, 0); /* the norm/dip test does not see it */
        if (gate) {
            CHECK(flagged >= (int)(9.9 * RATE_HZ)); /* the heading test does, at once */
            CHECK(used_during <= (int)(0.1 * RATE_HZ));
            CHECK_EQ_INT(false_alarms, 0);
            CHECK(worst_during < 1.0 * DEG);
            CHECK(worst_late < 0.5 * DEG); /* recovered within 20 s */
        } else {
            CHECK(worst_during > 10.0 * DEG); /* without it the field pulls the heading away */
        }
    }
}

static void test_new_heading_is_accepted_after_heading_new_field_time(void)
{
    /* At rest, the field turned by a world-fixed 20 uT for good: rejected
     * until heading_new_field_time_s (90 s), then taken. */
    lc_fusion_params p = lc_fusion_default_params();
    p.heading_drift_rad_s = 1e-9; /* only the consistency rule may accept it */
    lc_fusion_state s;
    CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
    lc_quat truth = lc_quat_from_heading_pitch_roll(30.0 * DEG, 0.0, 0.0);
    double w[3] = {0.0, 0.0, 0.0}, f[3], m[3];
    readings(truth, f, m);
    lc_vec3 extra = lc_quat_rotate(lc_quat_conjugate(truth), (lc_vec3){0.0, 20.0, 0.0});
    double turned[3] = {m[0] + extra.x, m[1] + extra.y, m[2] + extra.z};
    lc_quat q;
    for (int k = 0; k < (int)(30.0 * RATE_HZ); k++) CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, m, 0.01, &q), LC_OK);
    for (int k = 0; k < (int)(89.0 * RATE_HZ); k++) {
        CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, turned, 0.01, &q), LC_OK);
        CHECK_EQ_INT(s.heading_disturbance, 1);
    }
    CHECK(rotation_distance(q, truth) < 1e-6);
    for (int k = 0; k < (int)(2.0 * RATE_HZ); k++)
        CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, turned, 0.01, &q), LC_OK);
    CHECK_EQ_INT(s.heading_disturbance, 0);
    double expected = atan2(20.0, FIELD_UT * cos(DIP)); /* the new field's heading offset */
    CHECK_NEAR(fabs(heading_difference(q, truth)), expected, 1e-3);
}

static void test_offline_beats_causal(void)
{
    /* The swaying sensor with a biased gyroscope, 60 s: the causal filter's
     * error is largest at the start (bias not yet learned); the offline
     * estimate starts converged. */
    enum { N = 6000 };
    static double gyro[3 * N], acc[3 * N], mag[3 * N], causal[4 * N], offline[4 * N], bias_out[3 * N];
    static uint8_t flags[N];
    static lc_quat truth[N];
    const double bias[3] = {0.5 * DEG, -0.4 * DEG, 0.3 * DEG};
    for (int k = 0; k < N; k++) swaying_sample(k, bias, truth + k, gyro + 3 * k, acc + 3 * k, mag + 3 * k);
    lc_fusion_params p = lc_fusion_default_params();
    lc_fusion_state s;
    CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
    CHECK_EQ_INT(lc_fusion_batch(&p, &s, N, gyro, acc, mag, 1.0 / RATE_HZ, causal, NULL, NULL, NULL), LC_OK);
    size_t processed = 0;
    CHECK_EQ_INT(lc_fusion_offline(&p, N, gyro, acc, mag, 1.0 / RATE_HZ, offline, flags, bias_out, &processed),
                 LC_OK);
    CHECK_EQ_INT(processed, N);
    double sum_causal = 0.0, sum_offline = 0.0, worst_offline = 0.0;
    for (int k = 0; k < N; k++) {
        lc_quat a = {causal[4 * k], causal[4 * k + 1], causal[4 * k + 2], causal[4 * k + 3]};
        lc_quat b = {offline[4 * k], offline[4 * k + 1], offline[4 * k + 2], offline[4 * k + 3]};
        double ea = rotation_distance(a, truth[k]), eb = rotation_distance(b, truth[k]);
        CHECK_NEAR(b.w * b.w + b.x * b.x + b.y * b.y + b.z * b.z, 1.0, 1e-12);
        sum_causal += ea * ea;
        sum_offline += eb * eb;
        if (eb > worst_offline) worst_offline = eb;
        CHECK_EQ_INT(flags[k] & LC_FUSION_FLAG_AT_REST, 0);
    }
    double rms_causal = sqrt(sum_causal / N), rms_offline = sqrt(sum_offline / N);
    CHECK(rms_offline < 0.5 * rms_causal);
    CHECK(worst_offline < 1.0 * DEG);
    /* The bias output (mean of both passes) is near the truth from sample 0. */
    for (int i = 0; i < 3; i++) CHECK_NEAR(bias_out[i], bias[i], 0.15 * DEG);

    /* A static sensor: exact from the first sample. */
    lc_quat still = truth[0];
    for (int k = 0; k < 300; k++) {
        readings(still, acc + 3 * k, mag + 3 * k);
        gyro[3 * k] = gyro[3 * k + 1] = gyro[3 * k + 2] = 0.0;
    }
    CHECK_EQ_INT(lc_fusion_offline(&p, 300, gyro, acc, mag, 0.01, offline, NULL, NULL, NULL), LC_OK);
    for (int k = 0; k < 300; k++) {
        lc_quat b = {offline[4 * k], offline[4 * k + 1], offline[4 * k + 2], offline[4 * k + 3]};
        CHECK(rotation_distance(b, still) < 1e-9);
    }
    /* One sample, no samples, errors. */
    CHECK_EQ_INT(lc_fusion_offline(&p, 1, gyro, acc, mag, 0.01, offline, NULL, NULL, NULL), LC_OK);
    CHECK(rotation_distance((lc_quat){offline[0], offline[1], offline[2], offline[3]}, still) < 1e-9);
    CHECK_EQ_INT(lc_fusion_offline(&p, 0, NULL, NULL, NULL, 0.01, NULL, NULL, NULL, &processed), LC_OK);
    CHECK_EQ_INT(processed, 0);
    gyro[3 * 7 + 1] = NAN;
    CHECK_EQ_INT(lc_fusion_offline(&p, 20, gyro, acc, mag, 0.01, offline, NULL, NULL, &processed), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(processed, 7);
    CHECK_EQ_INT(lc_fusion_offline(&p, 20, gyro, acc, mag, 0.0, offline, NULL, NULL, NULL), LC_ERR_ARGUMENT);
    lc_fusion_params broken = p;
    broken.heading_tolerance_rad = -1.0;
    CHECK_EQ_INT(lc_fusion_offline(&broken, 20, gyro, acc, mag, 0.01, offline, NULL, NULL, NULL), LC_ERR_CONFIG);
}

/* Deterministic noisy samples of a moving sensor. */
static void noisy_samples(size_t count, double *gyro, double *acc, double *mag)
{
    lc_test_seed(12345u);
    for (size_t k = 0; k < count; k++) {
        double t = (double)k / RATE_HZ;
        for (int i = 0; i < 3; i++) {
            double noise = (double)lc_test_random_range(-1000, 1000) / 1000.0;
            gyro[3 * k + (size_t)i] = 0.4 * sin(0.7 * t + i) + 0.01 * noise;
            acc[3 * k + (size_t)i] = (i == 2 ? -GRAVITY : 0.3 * cos(t + i)) + 0.05 * noise;
            mag[3 * k + (size_t)i] = (i == 0 ? 20.0 : i == 1 ? 3.0 : 45.0) + 0.5 * noise;
        }
    }
}

#define NOISY 3000

static void test_batch_equals_streaming_and_restore(void)
{
    static double gyro[3 * NOISY], acc[3 * NOISY], mag[3 * NOISY];
    static double batch[4 * NOISY], stream[4 * NOISY], resumed[4 * NOISY], bias[3 * NOISY];
    static uint8_t flags[NOISY];
    noisy_samples(NOISY, gyro, acc, mag);
    lc_fusion_params p = lc_fusion_default_params();
    for (int use_mag = 0; use_mag < 2; use_mag++) {
        const double *m = use_mag ? mag : NULL;
        lc_fusion_state a, b;
        CHECK_EQ_INT(lc_fusion_init(&a), LC_OK);
        CHECK_EQ_INT(lc_fusion_init(&b), LC_OK);
        size_t processed = 0;
        CHECK_EQ_INT(lc_fusion_batch(&p, &a, NOISY, gyro, acc, m, 1.0 / RATE_HZ, batch, flags, bias, &processed),
                     LC_OK);
        CHECK_EQ_INT(processed, NOISY);
        for (size_t k = 0; k < NOISY; k++) {
            lc_quat q;
            CHECK_EQ_INT(lc_fusion_update(&p, &b, gyro + 3 * k, acc + 3 * k, m ? m + 3 * k : NULL, 1.0 / RATE_HZ, &q),
                         LC_OK);
            stream[4 * k] = q.w;
            stream[4 * k + 1] = q.x;
            stream[4 * k + 2] = q.y;
            stream[4 * k + 3] = q.z;
        }
        CHECK(memcmp(batch, stream, sizeof batch) == 0);
        CHECK(memcmp(&a, &b, sizeof a) == 0);

        /* Save after 1234 samples, continue twice from the copy. */
        lc_fusion_state c;
        CHECK_EQ_INT(lc_fusion_init(&c), LC_OK);
        CHECK_EQ_INT(lc_fusion_batch(&p, &c, 1234, gyro, acc, m, 1.0 / RATE_HZ, resumed, NULL, NULL, NULL), LC_OK);
        lc_fusion_state saved = c;
        CHECK_EQ_INT(lc_fusion_batch(&p, &c, NOISY - 1234, gyro + 3 * 1234, acc + 3 * 1234, m ? m + 3 * 1234 : NULL,
                                     1.0 / RATE_HZ, resumed + 4 * 1234, NULL, NULL, NULL),
                     LC_OK);
        CHECK(memcmp(batch, resumed, sizeof batch) == 0);
        c = saved;
        CHECK_EQ_INT(lc_fusion_batch(&p, &c, NOISY - 1234, gyro + 3 * 1234, acc + 3 * 1234, m ? m + 3 * 1234 : NULL,
                                     1.0 / RATE_HZ, resumed + 4 * 1234, NULL, NULL, NULL),
                     LC_OK);
        CHECK(memcmp(batch, resumed, sizeof batch) == 0);
    }
}

/* A calibrated node (bias_uncertainty_start < 1): the first sample sets the
 * bias uncertainty and starts the motion estimators settled by 1 - u; the
 * default 1 leaves the state of lc_fusion_init. */
static void test_a_known_bias_starts_settled(void)
{
    lc_fusion_params p = lc_fusion_default_params();
    CHECK(p.bias_uncertainty_start == 1.0);
    double w[3] = {0.3, -0.2, 0.1}, f[3] = {1.0, 0.0, -GRAVITY}, m[3] = {20.0, 0.0, 40.0};
    lc_quat q;
    lc_fusion_state unknown, known;
    CHECK_EQ_INT(lc_fusion_init(&unknown), LC_OK);
    CHECK_EQ_INT(lc_fusion_update(&p, &unknown, w, f, m, 0.01, &q), LC_OK);
    CHECK(unknown.bias_uncertainty[0] <= 1.0 && unknown.bias_uncertainty[0] > 0.9);
    CHECK(unknown.bias_motion_time_s < 0.02);
    p.bias_uncertainty_start = LC_FUSION_CALIBRATED_BIAS_UNCERTAINTY;
    CHECK_EQ_INT(lc_fusion_check_params(&p), LC_OK);
    CHECK_EQ_INT(lc_fusion_init(&known), LC_OK);
    CHECK_EQ_INT(lc_fusion_update(&p, &known, w, f, m, 0.01, &q), LC_OK);
    for (int i = 0; i < 3; i++) CHECK(known.bias_uncertainty[i] <= LC_FUSION_CALIBRATED_BIAS_UNCERTAINTY);
    CHECK(known.bias_motion_time_s >= 2.0 * p.tau_bias_motion_s * (1.0 - LC_FUSION_CALIBRATED_BIAS_UNCERTAINTY));
    CHECK(known.bias_heading_time_s >= 2.0 * p.tau_bias_heading_s * (1.0 - LC_FUSION_CALIBRATED_BIAS_UNCERTAINTY));
}

static void test_errors(void)
{
    lc_fusion_params p = lc_fusion_default_params();
    CHECK_EQ_INT(lc_fusion_check_params(&p), LC_OK);
    lc_fusion_state s, before;
    CHECK_EQ_INT(lc_fusion_init(&s), LC_OK);
    double w[3] = {0.1, 0.0, 0.0}, f[3] = {0.0, 0.0, -GRAVITY}, m[3] = {20.0, 0.0, 40.0};
    lc_quat q;
    CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, m, 0.01, &q), LC_OK);
    before = s;
    double bad[3] = {0.0, NAN, 0.0};
    CHECK_EQ_INT(lc_fusion_update(&p, &s, bad, f, m, 0.01, &q), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_fusion_update(&p, &s, w, bad, m, 0.01, &q), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, bad, 0.01, &q), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, m, 0.0, &q), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_fusion_update(&p, &s, w, f, m, -0.01, &q), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_fusion_update(&p, &s, NULL, f, m, 0.01, &q), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_fusion_update(&p, NULL, w, f, m, 0.01, &q), LC_ERR_ARGUMENT);
    CHECK(memcmp(&s, &before, sizeof s) == 0);
    lc_fusion_params broken = p;
    broken.tau_magnetometer_s = 0.0;
    CHECK_EQ_INT(lc_fusion_check_params(&broken), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_fusion_update(&broken, &s, w, f, m, 0.01, &q), LC_ERR_CONFIG);
    broken = p;
    broken.rest_time_s = NAN;
    CHECK_EQ_INT(lc_fusion_check_params(&broken), LC_ERR_CONFIG);
    broken = p;
    broken.bias_uncertainty_start = 1.5; /* a fraction of bias_max_rad_s: at most 1 */
    CHECK_EQ_INT(lc_fusion_check_params(&broken), LC_ERR_CONFIG);
    broken.bias_uncertainty_start = 0.0;
    CHECK_EQ_INT(lc_fusion_check_params(&broken), LC_ERR_CONFIG);
    CHECK(memcmp(&s, &before, sizeof s) == 0);

    double gyro[9] = {0, 0, 0, 0, 0, 0, INFINITY, 0, 0}, acc[9] = {0, 0, -9.81, 0, 0, -9.81, 0, 0, -9.81};
    double out[12];
    size_t processed = 99;
    CHECK_EQ_INT(lc_fusion_batch(&p, &s, 3, gyro, acc, NULL, 0.01, out, NULL, NULL, &processed), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(processed, 2);
    CHECK_EQ_INT(lc_fusion_batch(&p, &s, 0, NULL, NULL, NULL, 0.01, NULL, NULL, NULL, &processed), LC_OK);
    CHECK_EQ_INT(processed, 0);
}

/* A sensor spinning at SPIN about NED down while nodding about its own x
 * axis, q(t) = Rz(SPIN t) (x) Rx(phi(t)), phi = BETA sin(NU t): body rate
 * (phi', SPIN sin phi, SPIN cos phi), a non-commutative (coning) motion.
 * Returns the largest error (rad) over 4 s of the 6-axis filter with the
 * inclination correction held off (tau 1e6 s), so only the gyroscope
 * update is seen; offline selects lc_fusion_offline. */
#define CONE_SPIN (2.0 * PI * 3.0)
#define CONE_BETA 0.6
#define CONE_NU (2.0 * PI * 2.0)
#define CONE_MAX 801
static lc_quat cone_truth(double t)
{
    lc_vec3 spin = {0.0, 0.0, CONE_SPIN * t}, nod = {CONE_BETA * sin(CONE_NU * t), 0.0, 0.0};
    return lc_quat_multiply(lc_quat_from_rotation_vector(spin), lc_quat_from_rotation_vector(nod));
}

static double cone_error(double rate_hz, double instantaneous, int offline)
{
    static double w[3 * CONE_MAX], f[3 * CONE_MAX], out[4 * CONE_MAX];
    double dt = 1.0 / rate_hz, m[3];
    size_t count = (size_t)(4.0 * rate_hz + 0.5) + 1;
    if (count > CONE_MAX) return INFINITY;
    for (size_t k = 0; k < count; k++) {
        double t = (double)k * dt, phi = CONE_BETA * sin(CONE_NU * t);
        w[3 * k] = CONE_BETA * CONE_NU * cos(CONE_NU * t);
        w[3 * k + 1] = CONE_SPIN * sin(phi);
        w[3 * k + 2] = CONE_SPIN * cos(phi);
        readings(cone_truth(t), f + 3 * k, m);
    }
    lc_fusion_params p = lc_fusion_default_params();
    p.tau_accelerometer_s = 1e6;
    p.tau_accelerometer_fast_s = 1e6;
    p.gyroscope_instantaneous = instantaneous;
    lc_fusion_state s;
    CHECK(lc_fusion_init(&s) == LC_OK);
    lc_status status = offline ? lc_fusion_offline(&p, count, w, f, NULL, dt, out, NULL, NULL, NULL)
                               : lc_fusion_batch(&p, &s, count, w, f, NULL, dt, out, NULL, NULL, NULL);
    CHECK(status == LC_OK);
    double worst = 0.0;
    for (size_t k = 0; k < count; k++) {
        lc_quat q = {out[4 * k], out[4 * k + 1], out[4 * k + 2], out[4 * k + 3]};
        double e = rotation_distance(q, cone_truth((double)k * dt));
        if (e > worst) worst = e;
    }
    return worst;
}

static void test_instantaneous_rates_use_the_second_order_update(void)
{
    double e50 = cone_error(50.0, 1.0, 0), e100 = cone_error(100.0, 1.0, 0), e200 = cone_error(200.0, 1.0, 0);
    double r50 = cone_error(50.0, 0.0, 0), r100 = cone_error(100.0, 0.0, 0);
    /* Second order: the error falls 4 times per halved interval. */
    CHECK(e50 / e100 > 3.5 && e50 / e100 < 4.5);
    CHECK(e100 / e200 > 3.5 && e100 / e200 < 4.5);
    CHECK(e50 < 5.0 * DEG);
    /* The rectangular rule on the same samples: first order. */
    CHECK(r50 / r100 > 1.7 && r50 / r100 < 2.3);
    CHECK(r100 > 5.0 * e100);
    /* The offline passes step back with the same update. */
    double o50 = cone_error(50.0, 1.0, 1);
    CHECK(o50 < 1.5 * e50);
    lc_fusion_params p = lc_fusion_default_params();
    CHECK(p.gyroscope_instantaneous == 0.0);
    p.gyroscope_instantaneous = 0.5;
    CHECK(lc_fusion_check_params(&p) == LC_ERR_CONFIG);
    p.gyroscope_instantaneous = 1.0;
    CHECK(lc_fusion_check_params(&p) == LC_OK);
}

/* A sensor on an arm of length ARM_M about a fixed pivot: q = Rz(spin t) Ry(theta),
 * theta = A sin(nu t); body rate w = (-spin sin theta, theta', spin cos theta), angular
 * acceleration (-spin theta' cos theta, theta'', -spin theta' sin theta); the specific force
 * at r = (0, 0, ARM_M) is alpha x r + w x (w x r) - R^T (0, 0, g). Returns the RMS inclination
 * error (rad) over samples 250 to 999 at 50 Hz, 6-axis, instantaneous rates. */
#define ARM_M 0.4
#define ARM_COUNT 1000
static double arm_inclination_error(int lever)
{
    static double w[3 * ARM_COUNT], f[3 * ARM_COUNT], out[4 * ARM_COUNT];
    const double dt = 1.0 / 50.0, amplitude = 60.0 * DEG, nu = 2.0 * PI * 0.9137, spin = 1.0;
    lc_quat truth[ARM_COUNT];
    for (size_t k = 0; k < ARM_COUNT; k++) {
        double t = (double)k * dt, th = amplitude * sin(nu * t), thd = amplitude * nu * cos(nu * t);
        double thdd = -amplitude * nu * nu * sin(nu * t);
        lc_vec3 about_z = {0.0, 0.0, spin * t}, about_y = {0.0, th, 0.0};
        truth[k] = lc_quat_multiply(lc_quat_from_rotation_vector(about_z), lc_quat_from_rotation_vector(about_y));
        double om[3] = {-spin * sin(th), thd, spin * cos(th)};
        double al[3] = {-spin * thd * cos(th), thdd, -spin * thd * sin(th)};
        /* r = (0, 0, L): alpha x r = L (al_y, -al_x, 0); w x r = L (om_y, -om_x, 0). */
        double v[3] = {ARM_M * om[1], -ARM_M * om[0], 0.0};
        double wv[3] = {om[1] * v[2] - om[2] * v[1], om[2] * v[0] - om[0] * v[2], om[0] * v[1] - om[1] * v[0]};
        lc_vec3 down = {0.0, 0.0, GRAVITY};
        lc_vec3 gs = lc_quat_rotate(lc_quat_conjugate(truth[k]), down);
        w[3 * k] = om[0];
        w[3 * k + 1] = om[1];
        w[3 * k + 2] = om[2];
        f[3 * k] = ARM_M * al[1] + wv[0] - gs.x;
        f[3 * k + 1] = -ARM_M * al[0] + wv[1] - gs.y;
        f[3 * k + 2] = wv[2] - gs.z;
    }
    lc_fusion_params p = lc_fusion_default_params();
    p.gyroscope_instantaneous = 1.0;
    if (lever) p.lever_arm_m[2] = ARM_M;
    lc_fusion_state s;
    CHECK(lc_fusion_init(&s) == LC_OK);
    CHECK(lc_fusion_batch(&p, &s, ARM_COUNT, w, f, NULL, dt, out, NULL, NULL, NULL) == LC_OK);
    double sum = 0.0;
    for (size_t k = 250; k < ARM_COUNT; k++) {
        lc_quat q = {out[4 * k], out[4 * k + 1], out[4 * k + 2], out[4 * k + 3]};
        lc_vec3 down = {0.0, 0.0, 1.0};
        lc_vec3 a = lc_quat_rotate(lc_quat_conjugate(q), down), b = lc_quat_rotate(lc_quat_conjugate(truth[k]), down);
        double c = a.x * b.x + a.y * b.y + a.z * b.z;
        double e = acos(c > 1.0 ? 1.0 : c);
        sum += e * e;
    }
    return sqrt(sum / (double)(ARM_COUNT - 250));
}

static void test_lever_arm_takes_the_swing_out_of_the_inclination(void)
{
    double plain = arm_inclination_error(0), lever = arm_inclination_error(1);
    CHECK(plain > 2.0 * DEG); /* measured 2.79 deg */
    CHECK(lever < 0.4 * DEG); /* measured 0.20 deg */
    lc_fusion_params p = lc_fusion_default_params();
    CHECK(p.lever_arm_m[0] == 0.0 && p.lever_arm_m[1] == 0.0 && p.lever_arm_m[2] == 0.0);
    p.lever_arm_m[1] = NAN;
    CHECK(lc_fusion_check_params(&p) == LC_ERR_CONFIG);
    p.lever_arm_m[1] = -0.3;
    CHECK(lc_fusion_check_params(&p) == LC_OK);
}

int main(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    test_at_rest_matches_gravity_and_field();
    test_constant_rate_is_tracked();
    test_bias_is_learned_at_rest();
    test_magnetic_disturbance_is_rejected();
    test_provisional_reference_gives_way();
    test_bias_is_learned_in_motion();
    test_tilt_correction_matches_its_regressor();
    test_horizontal_disturbance_is_bridged();
    test_unlearned_bias_keeps_a_clean_field();
    test_drift_estimate_is_unbiased_through_the_start();
    test_new_heading_is_accepted_after_heading_new_field_time();
    test_offline_beats_causal();
    test_batch_equals_streaming_and_restore();
    test_errors();
    test_a_known_bias_starts_settled();
    test_instantaneous_rates_use_the_second_order_update();
    test_lever_arm_takes_the_swing_out_of_the_inclination();
    return lc_test_finish("test_fusion");
}
