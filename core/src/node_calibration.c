/* Calibration of one node's SI samples; see node_calibration.h. */
#include "loomcap/node_calibration.h"

#include <math.h>
#include <stdbool.h>
#include <stddef.h>

lc_node_calibration lc_node_calibration_identity(void)
{
    lc_node_calibration calibration;
    for (size_t axis = 0; axis < 3; axis++) {
        calibration.accelerometer_offset[axis] = 0.0;
        calibration.accelerometer_gain[axis] = 1.0;
        calibration.gyroscope_zero[axis] = 0.0;
        calibration.magnetometer_offset[axis] = 0.0;
    }
    for (size_t i = 0; i < 9; i++) calibration.magnetometer_correction[i] = (i % 4 == 0) ? 1.0 : 0.0;
    return calibration;
}

static bool all_finite(const double *values, size_t count)
{
    for (size_t i = 0; i < count; i++) {
        if (!isfinite(values[i])) return false;
    }
    return true;
}

lc_status lc_node_calibration_validate(const lc_node_calibration *calibration)
{
    if (!calibration) return LC_ERR_ARGUMENT;
    if (!all_finite(calibration->accelerometer_offset, 3) || !all_finite(calibration->accelerometer_gain, 3) ||
        !all_finite(calibration->gyroscope_zero, 3) || !all_finite(calibration->magnetometer_offset, 3) ||
        !all_finite(calibration->magnetometer_correction, 9))
        return LC_ERR_CONFIG;
    for (size_t axis = 0; axis < 3; axis++) {
        if (!(calibration->accelerometer_gain[axis] > 0.0)) return LC_ERR_CONFIG;
    }
    const double *c = calibration->magnetometer_correction;
    double det = c[0] * (c[4] * c[8] - c[5] * c[7]) - c[1] * (c[3] * c[8] - c[5] * c[6]) +
                 c[2] * (c[3] * c[7] - c[4] * c[6]);
    if (!(fabs(det) >= LC_NODE_CALIBRATION_MIN_DETERMINANT)) return LC_ERR_CONFIG; /* also NaN from overflow */
    return LC_OK;
}

void lc_node_calibration_apply_accelerometer(const lc_node_calibration *calibration, const double in[3],
                                             double out[3])
{
    for (size_t axis = 0; axis < 3; axis++)
        out[axis] = (in[axis] - calibration->accelerometer_offset[axis]) / calibration->accelerometer_gain[axis];
}

void lc_node_calibration_apply_gyroscope(const lc_node_calibration *calibration, const double in[3],
                                         double out[3])
{
    for (size_t axis = 0; axis < 3; axis++) out[axis] = in[axis] - calibration->gyroscope_zero[axis];
}

void lc_node_calibration_apply_magnetometer(const lc_node_calibration *calibration, const double in[3],
                                            double out[3])
{
    double centred[3];
    for (size_t axis = 0; axis < 3; axis++) centred[axis] = in[axis] - calibration->magnetometer_offset[axis];
    for (size_t row = 0; row < 3; row++) {
        const double *c = calibration->magnetometer_correction + 3 * row;
        /* Zero coefficients add no term, so that the identity keeps -0.0 (and
         * the terms added are exactly those of C (m - h)). */
        double sum = 0.0;
        bool any = false;
        for (size_t col = 0; col < 3; col++) {
            if (c[col] == 0.0) continue;
            double term = c[col] * centred[col];
            sum = any ? sum + term : term;
            any = true;
        }
        out[row] = sum;
    }
}
