/**
 * @file fusion.h
 * @brief A filter fusing raw gyroscope (rad/s), accelerometer (m/s^2) and,
 *        optionally, magnetometer (uT) samples, all in the sensor frame,
 *        into q_sensor->earth(NED).
 *
 * The estimate is Rz(heading_correction) (x) q_inclination (x) q_strapdown:
 * the bias-corrected gyroscope integrated into an inertial frame, levelled by
 * the specific force low-pass filtered in that frame, and turned about NED
 * down towards the magnetometer's heading while the field passes the norm,
 * dip and heading-innovation tests. The gyroscope bias is learned at rest and
 * in motion. Every filter starts as a running mean, so the first sample
 * gives a complete estimate. Derivation: docs/fusion.md#design; settings and
 * defaults: docs/fusion.md#parameters.
 *
 * Settings (lc_fusion_params) are kept apart from the state; one params value
 * may drive many states. The state is plain data: copying it saves it,
 * copying it back restores it, and the filter continues bit for bit. Nothing
 * here allocates, does I/O or keeps global state.
 */
#ifndef LOOMCAP_FUSION_H
#define LOOMCAP_FUSION_H

#include <stddef.h>
#include <stdint.h>

#include "loomcap/quaternion.h"
#include "loomcap/status.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Settings of the filter; lc_fusion_default_params() gives the defaults listed. */
typedef struct lc_fusion_params {
    double tau_accelerometer_s;     /**< Delay at DC of the inertial-frame specific force's second-order Butterworth low-pass (corner sqrt(2)/tau rad/s); also the accepted time after which a norm/dip reference is confirmed, s (3.0). */
    double tau_magnetometer_s;      /**< Time constant of the heading correction, s (9.0). */
    double rest_gyroscope_rad_s;    /**< Rest: largest |omega - lowpass(omega)|, rad/s (0.035, 2 deg/s). */
    double rest_accelerometer_m_s2; /**< Rest: largest |f - lowpass(f)|, m/s^2 (0.5). */
    double rest_filter_tau_s;       /**< Time constant of the rest detector's low-pass filters, s (0.5). */
    double rest_time_s;             /**< Time the rest criteria must hold before "at rest", s (1.5). */
    double tau_bias_s;              /**< Time constant of the bias estimate at rest, s (3.0). */
    double bias_max_rad_s;          /**< Largest bias per axis, the part's zero-rate offset range; the bias uncertainty starts there, rad/s (0.1745, 10 deg/s). */
    double magnetic_norm_tolerance; /**< Largest relative deviation of |m| from the reference norm, 1 (0.1). */
    double magnetic_dip_tolerance_rad; /**< Largest deviation of the dip from the reference dip, rad (0.175, 10 deg). */
    double tau_magnetic_reference_s;   /**< Time constant of the reference norm and dip learning, s (20.0). */
    double new_field_time_s;        /**< Time a rejected but self-consistent field must persist to become the reference, s (20.0). */
    double tau_bias_motion_s;       /**< Time constant of the bias estimate in motion from the inclination correction, s (200.0). */
    double heading_tolerance_rad;   /**< Largest heading innovation accepted with no drift allowance, rad (0.1745, 10 deg). */
    double heading_drift_rad_s;     /**< Growth of the drift allowance while the heading runs on the gyroscope alone, rad/s (0.00349, 0.2 deg/s). */
    double heading_new_field_time_s; /**< Time a rejected heading must stay self-consistent to be accepted, s (90.0). */
    double tau_bias_heading_s;      /**< Time constant of the bias estimate from the heading correction, s (300.0). */
    double bias_motion_accelerometer_m_s2; /**< The inclination correction feeds the bias only while ||f| - |lowpass f|| is within this, m/s^2 (5.0). */
    double inclination_acceleration_m_s2; /**< A specific force this far from standard gravity in norm enters the inclination low-pass at half weight, weight 1 / (1 + (||f| - g| / this)^2), m/s^2 (2.0). */
    double gyroscope_range_rad_s;   /**< The gyroscope's measurement range: an axis at 99 % of it (or held at its largest value, the rail) is clipped, rad/s (34.9, 2000 deg/s). */
    double tau_accelerometer_fast_s; /**< Delay of the inclination low-pass while the bias is unknown: the delay moves from this to tau_accelerometer_s as the bias uncertainty falls from 1 to 0, s (1.0). */
    double bias_uncertainty_start;   /**< The bias's uncertainty at the first sample as a fraction of bias_max_rad_s, in (0, 1]: 1 for an unknown bias; a calibrated node's zero-rate drift since its calibration over bias_max_rad_s. Below 1 the inclination's delay starts nearer tau_accelerometer_s and the bias estimators in motion start settled by 1 - this (docs/fusion.md "Calibrated nodes"), 1 (1.0). */
    double gyroscope_instantaneous;  /**< What a gyroscope sample is: 0, the mean rate over the interval before it (rectangular update); 1, the rate at the sample's instant (second-order update from consecutive samples with the coning term, docs/fusion.md "The gyroscope update"). Only 0 or 1 (0). */
    double lever_arm_m[3];           /**< The sensor's position from a point of its rigid segment (the parent joint centre), sensor frame, m: the lever-arm acceleration about that point is taken out of the specific force before the inclination low-pass (docs/fusion.md "The lever arm"). Any finite value; (0, 0, 0), the default, is none. */
} lc_fusion_params;

/** bias_uncertainty_start for a node whose gyroscope zero rates were calibrated before the session:
 *  0.5 deg/s of zero-rate drift since (assumed: a 10 degC change at 0.05 deg/s/degC) over the default
 *  bias_max_rad_s, 10 deg/s (docs/fusion.md "Calibrated nodes"). */
#define LC_FUSION_CALIBRATED_BIAS_UNCERTAINTY 0.05

/** Bits of the per-sample flags written by lc_fusion_batch. */
#define LC_FUSION_FLAG_AT_REST 0x01u              /**< The sensor was detected at rest. */
#define LC_FUSION_FLAG_MAGNETIC_DISTURBANCE 0x02u /**< The magnetometer sample was rejected. */
#define LC_FUSION_FLAG_MAGNETOMETER_USED 0x04u    /**< The magnetometer sample corrected the heading. */
#define LC_FUSION_FLAG_HEADING_DISTURBANCE 0x08u  /**< The sample passed norm and dip but its heading was rejected. */
#define LC_FUSION_FLAG_SATURATED 0x10u            /**< A gyroscope axis was clipped (at its range or its rail). */

/** State of one sensor's filter. Plain data: save and restore by copying. */
typedef struct lc_fusion_state {
    lc_quat strapdown;                 /**< q_sensor->I from the bias-corrected gyroscope. */
    lc_quat inclination;               /**< q_I->levelled, from the filtered specific force. */
    double heading_correction_rad;     /**< Rotation about NED down applied last, rad, in (-pi, pi]. */
    double accelerometer_inertial_rate[3]; /**< Rate of change of the low-pass specific force in I (the filter's second state), m/s^3. */
    double accelerometer_inertial[3];  /**< Low-pass specific force in I, m/s^2. */
    double rest_gyroscope_lowpass[3];  /**< Low-pass sensor-frame rate of the rest detector, rad/s. */
    double rest_accelerometer_lowpass[3]; /**< Low-pass sensor-frame specific force of the rest detector, m/s^2. */
    double bias_rad_s[3];              /**< Gyroscope bias estimate, sensor frame, rad/s. */
    double rest_duration_s;            /**< How long the rest criteria have held, s. */
    double magnetic_norm_uT;           /**< Reference field norm, uT (valid when magnetic_reference_known). */
    double magnetic_dip_rad;           /**< Reference dip, rad, positive below the horizon. */
    double candidate_norm_uT;          /**< Norm of a rejected field being tracked, uT. */
    double candidate_dip_rad;          /**< Dip of a rejected field being tracked, rad. */
    double candidate_duration_s;       /**< How long the rejected field has stayed self-consistent, s. */
    uint64_t samples;                  /**< Samples processed. */
    uint64_t accelerometer_samples;    /**< Samples in the inertial low-pass filter (running-mean start). */
    uint64_t magnetometer_samples;     /**< Accepted magnetometer samples (running-mean start). */
    uint64_t rest_samples;             /**< Samples in the rest detector filters (running-mean start). */
    int magnetic_reference_known;      /**< 1 once a magnetometer sample has been seen. */
    int at_rest;                       /**< 1 when the last sample was at rest. */
    int magnetic_disturbance;          /**< 1 when the last magnetometer sample was rejected. */
    double heading_reject_duration_s;  /**< Time since the last accepted heading, s (0 while accepted). */
    double heading_allowance_rad;      /**< Drift allowance added to heading_tolerance_rad, rad. */
    double heading_candidate_rad;      /**< Innovation of a rejected heading being tracked, rad. */
    double heading_candidate_duration_s; /**< How long that innovation has stayed self-consistent, s. */
    double bias_motion_time_s;         /**< Time the inclination correction has fed the bias, s. */
    double bias_heading_time_s;        /**< Time the heading correction has fed the bias, s. */
    double tilt_regressor_rate[6];     /**< Rate of change of tilt_regressor (the filter's second state), 1/s. */
    double tilt_regressor[6];          /**< The levelled x and y axes in sensor coordinates through the specific force's low-pass: the regressor of the bias from the inclination, 1. */
    double turn_regressor[3];          /**< Low-pass levelled z axis in sensor coordinates (heading's gain), 1. */
    int heading_disturbance;           /**< 1 when the last sample's heading was rejected. */
    double bias_uncertainty[3];        /**< Uncertainty of each bias axis as a fraction of bias_max_rad_s, 1 (1 at init). */
    double heading_rate_rad_s;         /**< Heading drift the correction follows (fit of the innovations on the loop's lag), rad/s. */
    double heading_lag_s;              /**< Lag of the heading correction behind a drift: the innovation a drift d leaves is d (lag + dt), s. */
    double heading_fit_lag_error;      /**< Forgetting sum of innovation times lag of the drift fit, rad s. */
    double heading_fit_lag_squared;    /**< Forgetting sum of squared lags of the drift fit, s^2. */
    double magnetic_reference_accepted_s; /**< Time of samples the norm/dip reference has accepted since it was taken, s (provisional below tau_accelerometer_s). */
    double accelerometer_weight_sum;   /**< Sum of the weights of the samples in the inclination low-pass's running-mean start, 1. */
    double gyroscope_high_rad_s[3];    /**< Largest raw rate seen per axis, rad/s (rail detection). */
    double gyroscope_low_rad_s[3];     /**< Smallest (most negative) raw rate seen per axis, rad/s. */
    double gyroscope_high_count[3];    /**< Samples seen at exactly gyroscope_high_rad_s, 1. */
    double gyroscope_low_count[3];     /**< Samples seen at exactly gyroscope_low_rad_s, 1. */
    int saturated;                     /**< 1 while the last sample had a clipped gyroscope axis. */
    double heading_candidate_rate_rad_s; /**< Rate of the rejected innovation being tracked, rad/s. */
    double heading_ramp_duration_s;    /**< How long that rate has stayed away from the drift estimate, s. */
    double inclination_tau_s;          /**< Delay of the cached inclination low-pass step, s (0: none cached). */
    double inclination_step[4];        /**< That step's a11, a12 (s), a21 (1/s), a22. */
    double gyroscope_previous_rad_s[3]; /**< The previous sample's raw rate, rad/s (the second-order update's start of the interval). */
    int gyroscope_previous_known;      /**< 1 once a sample has been seen (gyroscope_previous_rad_s valid). */
    double lever_velocity[3];          /**< The lever arm's velocity about its point, omega x lever_arm_m, the last sample's, in I, m/s. */
    int lever_velocity_known;          /**< 1 once lever_velocity holds a sample. */
} lc_fusion_state;

/** What the filter knows, for display and tests. */
typedef struct lc_fusion_diagnostics {
    double bias_rad_s[3];          /**< Gyroscope bias estimate, sensor frame, rad/s. */
    double magnetic_norm_uT;       /**< Reference field norm, uT (NaN before a magnetometer sample). */
    double magnetic_dip_rad;       /**< Reference dip, rad (NaN before a magnetometer sample). */
    double heading_correction_rad; /**< Current heading correction, rad. */
    double rest_duration_s;        /**< How long the rest criteria have held, s. */
    int at_rest;                   /**< 1 when the last sample was at rest. */
    int magnetic_disturbance;      /**< 1 when the last magnetometer sample was rejected. */
    int heading_disturbance;       /**< 1 when the last sample's heading was rejected (norm and dip passed). */
    double heading_reject_duration_s; /**< Time since the last accepted heading, s. */
} lc_fusion_diagnostics;

/** The default settings (values in lc_fusion_params's comments). */
lc_fusion_params lc_fusion_default_params(void);

/** Checks the settings: every value must be finite and > 0 (lever_arm_m finite), gyroscope_instantaneous 0 or 1,
 *  bias_uncertainty_start at most 1.
 *  @return LC_OK, LC_ERR_ARGUMENT for NULL, LC_ERR_CONFIG when a value is not. */
LC_WARN_UNUSED lc_status lc_fusion_check_params(const lc_fusion_params *params);

/** Resets state to "nothing seen": identity orientation, zero bias.
 *  @return LC_OK, or LC_ERR_ARGUMENT when state is NULL. */
LC_WARN_UNUSED lc_status lc_fusion_init(lc_fusion_state *state);

/**
 * Processes one sample.
 *
 * @param params              settings (checked: LC_ERR_CONFIG when invalid).
 * @param state               updated in place; untouched on any error.
 * @param gyroscope_rad_s     sensor-frame angular rate, rad/s; finite.
 * @param accelerometer_m_s2  sensor-frame specific force, m/s^2; finite. A zero
 *                            vector leaves the inclination as it is.
 * @param magnetometer_uT     sensor-frame field, uT, finite; NULL for 6-axis
 *                            (the heading is then that of the gyroscope alone).
 * @param dt_s                time since the previous sample, s; finite and > 0.
 * @param orientation_out     q_sensor->NED after this sample (unit norm).
 * @return LC_OK; LC_ERR_ARGUMENT for a NULL pointer (other than the
 *         magnetometer), a non-finite value or a dt that is not positive;
 *         LC_ERR_CONFIG for invalid params.
 */
LC_WARN_UNUSED lc_status lc_fusion_update(const lc_fusion_params *params, lc_fusion_state *state,
                                          const double gyroscope_rad_s[3], const double accelerometer_m_s2[3],
                                          const double *magnetometer_uT, double dt_s, lc_quat *orientation_out);

/**
 * Processes count samples at a fixed interval dt_s, exactly (bit for bit) as
 * count calls of lc_fusion_update would.
 *
 * @param gyroscope_rad_s     count x 3, row-major, rad/s.
 * @param accelerometer_m_s2  count x 3, row-major, m/s^2.
 * @param magnetometer_uT     count x 3, row-major, uT, or NULL for 6-axis.
 * @param orientation_wxyz    count x 4 output (w, x, y, z), q_sensor->NED.
 * @param flags_out           NULL, or count bytes of LC_FUSION_FLAG_* per sample.
 * @param bias_out            NULL, or count x 3 bias estimates after each sample, rad/s.
 * @param processed_out       NULL, or receives count on success, else the
 *                            index of the failing sample (earlier rows are
 *                            written and in the state).
 * Never reads more than 3 count doubles from each input nor writes more than
 * 4 count doubles, count bytes and 3 count doubles to the outputs.
 * @return LC_OK or the status of the first failing sample.
 */
LC_WARN_UNUSED lc_status lc_fusion_batch(const lc_fusion_params *params, lc_fusion_state *state, size_t count,
                                         const double *gyroscope_rad_s, const double *accelerometer_m_s2,
                                         const double *magnetometer_uT, double dt_s, double *orientation_wxyz,
                                         uint8_t *flags_out, double *bias_out, size_t *processed_out);

/**
 * Non-causal (offline) estimate of a whole recording, without allocation: a
 * forward pass from lc_fusion_init, a backward pass from its final state and
 * a forward pass from that one; the output is the normalised mean (signs
 * aligned) of the last two, converged from the first sample to the last and
 * with opposite lags (docs/fusion.md#design, item 7).
 *
 * Arguments as lc_fusion_batch, without a state. orientation_wxyz holds the
 * backward pass between passes (no work buffer needed). flags_out (NULL or
 * count bytes) receives the union of both passes' flags; bias_out (NULL or
 * count x 3, rad/s) the mean of both passes' bias estimates.
 * @return LC_OK; LC_ERR_ARGUMENT / LC_ERR_CONFIG as lc_fusion_batch, with
 *         processed_out the failing sample (then the outputs are undefined).
 */
LC_WARN_UNUSED lc_status lc_fusion_offline(const lc_fusion_params *params, size_t count,
                                           const double *gyroscope_rad_s, const double *accelerometer_m_s2,
                                           const double *magnetometer_uT, double dt_s, double *orientation_wxyz,
                                           uint8_t *flags_out, double *bias_out, size_t *processed_out);

/** The current orientation q_sensor->NED of a state (identity before any sample).
 *  @return LC_OK, or LC_ERR_ARGUMENT for NULL. */
LC_WARN_UNUSED lc_status lc_fusion_orientation(const lc_fusion_state *state, lc_quat *orientation_out);

/** Fills diagnostics from state. @return LC_OK, or LC_ERR_ARGUMENT for NULL. */
LC_WARN_UNUSED lc_status lc_fusion_get_diagnostics(const lc_fusion_state *state, lc_fusion_diagnostics *out);

#ifdef __cplusplus
}
#endif

#endif /* LOOMCAP_FUSION_H */
