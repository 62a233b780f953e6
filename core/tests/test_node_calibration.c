/* Node calibration (node_calibration.h): hand-computed vectors, the
 * identity's bit-identical pass-through and every refusal of validate. */
#include <math.h>
#include <string.h>

#include "harness.h"
#include "loomcap/node_calibration.h"

static int same_bits(const double a[3], const double b[3])
{
    return memcmp(a, b, 3 * sizeof(double)) == 0;
}

static lc_node_calibration example(void)
{
    lc_node_calibration c = lc_node_calibration_identity();
    const double offset[3] = {0.5, -0.25, 1.0}, gain[3] = {2.0, 0.5, 4.0};
    const double zero[3] = {0.01, -0.02, 0.03}, iron[3] = {10.0, -5.0, 2.0};
    const double correction[9] = {1.1, 0.1, 0.0, 0.0, 0.9, 0.0, 0.05, 0.0, 1.0};
    memcpy(c.accelerometer_offset, offset, sizeof offset);
    memcpy(c.accelerometer_gain, gain, sizeof gain);
    memcpy(c.gyroscope_zero, zero, sizeof zero);
    memcpy(c.magnetometer_offset, iron, sizeof iron);
    memcpy(c.magnetometer_correction, correction, sizeof correction);
    return c;
}

int main(void)
{
    /* The identity: zero offsets, unit gains, C = I, and valid. */
    lc_node_calibration id = lc_node_calibration_identity();
    for (int i = 0; i < 3; i++) {
        CHECK(id.accelerometer_offset[i] == 0.0 && id.gyroscope_zero[i] == 0.0 && id.magnetometer_offset[i] == 0.0);
        CHECK(id.accelerometer_gain[i] == 1.0);
    }
    for (int i = 0; i < 9; i++) CHECK(id.magnetometer_correction[i] == ((i == 0 || i == 4 || i == 8) ? 1.0 : 0.0));
    CHECK_EQ_INT(lc_node_calibration_validate(&id), LC_OK);

    /* The identity leaves samples bit-identical, -0.0 and extremes included. */
    const double cases[][3] = {{-0.0, 0.0, -0.0}, {9.80665, -0.0, -1e-300}, {1e300, -4.9e-324, 3.0},
                               {-123.456, 0.1, 2000.0}};
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        double out[3];
        lc_node_calibration_apply_accelerometer(&id, cases[k], out);
        CHECK(same_bits(out, cases[k]));
        lc_node_calibration_apply_gyroscope(&id, cases[k], out);
        CHECK(same_bits(out, cases[k]));
        lc_node_calibration_apply_magnetometer(&id, cases[k], out);
        CHECK(same_bits(out, cases[k]));
    }
    lc_test_seed(61);
    for (int k = 0; k < 1000; k++) {
        double in[3], out[3];
        for (int axis = 0; axis < 3; axis++) in[axis] = (double)lc_test_random_range(-200000, 200000) * 1e-3;
        lc_node_calibration_apply_magnetometer(&id, in, out);
        CHECK(same_bits(out, in));
        lc_node_calibration_apply_accelerometer(&id, in, out);
        CHECK(same_bits(out, in));
    }

    /* Hand-computed: (a - o) / g = ((1.5 - 0.5) / 2, (0.75 + 0.25) / 0.5, (9 - 1) / 4). */
    lc_node_calibration c = example();
    CHECK_EQ_INT(lc_node_calibration_validate(&c), LC_OK);
    const double a[3] = {1.5, 0.75, 9.0};
    double out[3];
    lc_node_calibration_apply_accelerometer(&c, a, out);
    CHECK(out[0] == 0.5 && out[1] == 2.0 && out[2] == 2.0);
    /* w - z = (0.11 - 0.01, 0 + 0.02, -0.07 - 0.03). */
    const double w[3] = {0.11, 0.0, -0.07};
    lc_node_calibration_apply_gyroscope(&c, w, out);
    CHECK_NEAR(out[0], 0.1, 1e-15);
    CHECK_NEAR(out[1], 0.02, 1e-15);
    CHECK_NEAR(out[2], -0.1, 1e-15);
    /* C (m - h): m - h = (20, 20, 40); rows (1.1*20 + 0.1*20, 0.9*20, 0.05*20 + 40) = (24, 18, 41). */
    const double m[3] = {30.0, 15.0, 42.0};
    lc_node_calibration_apply_magnetometer(&c, m, out);
    CHECK_NEAR(out[0], 24.0, 1e-12);
    CHECK_NEAR(out[1], 18.0, 1e-12);
    CHECK_NEAR(out[2], 41.0, 1e-12);
    /* In place: the inputs are read before the outputs are written. */
    double inplace[3] = {30.0, 15.0, 42.0};
    lc_node_calibration_apply_magnetometer(&c, inplace, inplace);
    CHECK_NEAR(inplace[0], 24.0, 1e-12);
    CHECK_NEAR(inplace[2], 41.0, 1e-12);
    double inplace_a[3] = {1.5, 0.75, 9.0};
    lc_node_calibration_apply_accelerometer(&c, inplace_a, inplace_a);
    CHECK(inplace_a[0] == 0.5 && inplace_a[1] == 2.0 && inplace_a[2] == 2.0);
    /* A full matrix: C = [[2,1,0],[1,3,1],[0,1,4]], m - h = (1, 2, 3) -> (4, 10, 14). */
    lc_node_calibration full = lc_node_calibration_identity();
    const double dense[9] = {2, 1, 0, 1, 3, 1, 0, 1, 4};
    memcpy(full.magnetometer_correction, dense, sizeof dense);
    const double ones[3] = {1.0, 2.0, 3.0};
    lc_node_calibration_apply_magnetometer(&full, ones, out);
    CHECK(out[0] == 4.0 && out[1] == 10.0 && out[2] == 14.0);

    /* validate refuses each bad field. */
    CHECK_EQ_INT(lc_node_calibration_validate(NULL), LC_ERR_ARGUMENT);
    const double bad_values[3] = {NAN, INFINITY, -INFINITY};
    for (int v = 0; v < 3; v++) {
        for (int axis = 0; axis < 3; axis++) {
            lc_node_calibration b = example();
            b.accelerometer_offset[axis] = bad_values[v];
            CHECK_EQ_INT(lc_node_calibration_validate(&b), LC_ERR_CONFIG);
            b = example();
            b.accelerometer_gain[axis] = bad_values[v];
            CHECK_EQ_INT(lc_node_calibration_validate(&b), LC_ERR_CONFIG);
            b = example();
            b.gyroscope_zero[axis] = bad_values[v];
            CHECK_EQ_INT(lc_node_calibration_validate(&b), LC_ERR_CONFIG);
            b = example();
            b.magnetometer_offset[axis] = bad_values[v];
            CHECK_EQ_INT(lc_node_calibration_validate(&b), LC_ERR_CONFIG);
        }
        for (int i = 0; i < 9; i++) {
            lc_node_calibration b = example();
            b.magnetometer_correction[i] = bad_values[v];
            CHECK_EQ_INT(lc_node_calibration_validate(&b), LC_ERR_CONFIG);
        }
    }
    for (int axis = 0; axis < 3; axis++) {
        lc_node_calibration b = example();
        b.accelerometer_gain[axis] = 0.0;
        CHECK_EQ_INT(lc_node_calibration_validate(&b), LC_ERR_CONFIG);
        b.accelerometer_gain[axis] = -1.0;
        CHECK_EQ_INT(lc_node_calibration_validate(&b), LC_ERR_CONFIG);
        b.accelerometer_gain[axis] = 1e-9; /* tiny but positive: accepted */
        CHECK_EQ_INT(lc_node_calibration_validate(&b), LC_OK);
    }
    /* Singular C: third row = first + second (det 0). */
    lc_node_calibration singular = lc_node_calibration_identity();
    const double rank2[9] = {1, 2, 3, 0, 1, 1, 1, 3, 4};
    memcpy(singular.magnetometer_correction, rank2, sizeof rank2);
    CHECK_EQ_INT(lc_node_calibration_validate(&singular), LC_ERR_CONFIG);
    /* All zero; and 0.005 I (det 1.25e-7 < 1e-6), while 0.011 I (det 1.331e-6) passes. */
    lc_node_calibration small = lc_node_calibration_identity();
    memset(small.magnetometer_correction, 0, sizeof small.magnetometer_correction);
    CHECK_EQ_INT(lc_node_calibration_validate(&small), LC_ERR_CONFIG);
    small.magnetometer_correction[0] = small.magnetometer_correction[4] = small.magnetometer_correction[8] = 0.005;
    CHECK_EQ_INT(lc_node_calibration_validate(&small), LC_ERR_CONFIG);
    small.magnetometer_correction[0] = small.magnetometer_correction[4] = small.magnetometer_correction[8] = 0.011;
    CHECK_EQ_INT(lc_node_calibration_validate(&small), LC_OK);
    /* A reflection (det -1) is invertible: accepted. */
    lc_node_calibration mirror = lc_node_calibration_identity();
    mirror.magnetometer_correction[8] = -1.0;
    CHECK_EQ_INT(lc_node_calibration_validate(&mirror), LC_OK);
    /* Huge finite entries whose determinant overflows to inf are still invertible. */
    lc_node_calibration huge = lc_node_calibration_identity();
    huge.magnetometer_correction[0] = huge.magnetometer_correction[4] = huge.magnetometer_correction[8] = 1e200;
    CHECK_EQ_INT(lc_node_calibration_validate(&huge), LC_OK);
    return lc_test_finish("test_node_calibration");
}
