/* Parsers of the hub's configuration: scales lines, node lists, HOST:PORT. */
#include <string.h>

#include "harness.h"
#include "hub_config.h"

static lc_status scales_line(const char *text, lc_hub_scales_entry *entry, lc_hub_scales_problem *problem)
{
    return lc_hub_parse_scales_line(text, strlen(text), entry, problem);
}

static lc_status calibration_line(const char *text, lc_hub_calibration_entry *entry,
                                  lc_hub_scales_problem *problem)
{
    return lc_hub_parse_calibration_line(text, strlen(text), entry, problem);
}

int main(void)
{
    lc_hub_scales_entry e;
    lc_hub_scales_problem problem;

    /* The datasheet defaults written out reproduce lc_node_scales_default(). */
    lc_node_scales d = lc_node_scales_default();
    CHECK_EQ_INT(scales_line("0x10 0.038245935 381.67272727272729 381.67272727272729 381.67272727272729 "
                             "0.016890679 0.016890679 0.016890679\n", &e, &problem), LC_OK);
    CHECK_EQ_INT(e.target, LC_HUB_SCALES_NODE);
    CHECK_EQ_INT(e.id, 0x10);
    CHECK_NEAR(e.scales.accelerometer_scale, d.accelerometer_scale, 1e-12);
    CHECK_NEAR(e.scales.gyroscope_zero[1], d.gyroscope_zero[1], 1e-9);
    CHECK_NEAR(e.scales.gyroscope_scale[2], d.gyroscope_scale[2], 1e-9);
    CHECK_EQ_INT(e.scales.gyroscope_count_max, 1023);

    /* Per-axis values, decimal ID, tabs, a comment, COUNT_MAX. */
    CHECK_EQ_INT(scales_line("17\t0.04 380 382.5 379 0.017 0.0168 0.0169 1000 # calibrated 2011-05-04",
                             &e, &problem), LC_OK);
    CHECK_EQ_INT(e.id, 17);
    CHECK_NEAR(e.scales.gyroscope_zero[1], 382.5, 0);
    CHECK_NEAR(e.scales.gyroscope_scale[1], 0.0168, 0);
    CHECK_EQ_INT(e.scales.gyroscope_count_max, 1000);

    CHECK_EQ_INT(scales_line("default 0.04 380 380 380 0.017 0.017 0.017", &e, &problem), LC_OK);
    CHECK_EQ_INT(e.target, LC_HUB_SCALES_DEFAULT);
    CHECK_EQ_INT(scales_line("* 0.04 380 380 380 0.017 0.017 0.017", &e, &problem), LC_OK);
    CHECK_EQ_INT(e.target, LC_HUB_SCALES_DEFAULT);

    /* Blank and comment lines. */
    CHECK_EQ_INT(scales_line("", &e, &problem), LC_NEED_MORE);
    CHECK_EQ_INT(scales_line("   \t\n", &e, &problem), LC_NEED_MORE);
    CHECK_EQ_INT(scales_line("# node accel ...", &e, &problem), LC_NEED_MORE);

    /* Refusals, each with a column. */
    CHECK_EQ_INT(scales_line("0x10 0.04 380 380", &e, &problem), LC_ERR_CONFIG);
    CHECK_EQ_INT(scales_line("0x08 0.04 380 380 380 0.017 0.017 0.017", &e, &problem), LC_ERR_RANGE);
    CHECK_EQ_INT(problem.column, 1);
    CHECK_EQ_INT(scales_line("0x78 0.04 380 380 380 0.017 0.017 0.017", &e, &problem), LC_ERR_RANGE);
    CHECK_EQ_INT(scales_line("node 0.04 380 380 380 0.017 0.017 0.017", &e, &problem), LC_ERR_CONFIG);
    CHECK_EQ_INT(scales_line("0x10 0.04 380 38O 380 0.017 0.017 0.017", &e, &problem), LC_ERR_CONFIG);
    CHECK_EQ_INT(problem.column, 15);
    CHECK_EQ_INT(scales_line("0x10 nan 380 380 380 0.017 0.017 0.017", &e, &problem), LC_ERR_CONFIG);
    CHECK_EQ_INT(problem.column, 6);
    CHECK_EQ_INT(scales_line("0x10 -0.04 380 380 380 0.017 0.017 0.017", &e, &problem), LC_ERR_CONFIG);
    CHECK_EQ_INT(scales_line("0x10 0.04 1100 380 380 0.017 0.017 0.017", &e, &problem), LC_ERR_CONFIG);
    CHECK_EQ_INT(scales_line("0x10 0.04 380 380 380 0.017 0 0.017", &e, &problem), LC_ERR_CONFIG);
    CHECK_EQ_INT(scales_line("0x10 0.04 380 380 380 0.017 0.017 0.017 1024", &e, &problem), LC_ERR_CONFIG);
    CHECK_EQ_INT(scales_line("0x10 0.04 380 380 380 0.017 0.017 0.017 300", &e, &problem), LC_ERR_CONFIG);
    CHECK(problem.message != NULL);
    /* Only `length` bytes are read: the same text cut short is incomplete. */
    const char *full = "0x10 0.04 380 380 380 0.017 0.017 0.017";
    CHECK_EQ_INT(lc_hub_parse_scales_line(full, 20, &e, &problem), LC_ERR_CONFIG);

    /* Node lists. */
    lc_hub_node_set set;
    CHECK_EQ_INT(lc_hub_parse_node_list("0x10,0x11,18,0x77,9", &set), LC_OK);
    CHECK_EQ_INT(lc_hub_node_set_count(&set), 5);
    CHECK(lc_hub_node_set_contains(&set, 0x12));
    CHECK(lc_hub_node_set_contains(&set, 0x09));
    CHECK(!lc_hub_node_set_contains(&set, 0x13));
    CHECK_EQ_INT(lc_hub_parse_node_list("0x10,,0x11", &set), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_hub_parse_node_list("", &set), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_hub_parse_node_list("0x10,", &set), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_hub_parse_node_list("0x08", &set), LC_ERR_RANGE);
    CHECK_EQ_INT(lc_hub_parse_node_list("0x100", &set), LC_ERR_RANGE);
    CHECK_EQ_INT(lc_hub_parse_node_list("0x1g", &set), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_hub_parse_node_list("0x", &set), LC_ERR_CONFIG);

    /* HOST:PORT. */
    char host[16];
    uint16_t port = 0;
    CHECK_EQ_INT(lc_hub_parse_host_port("127.0.0.1:5000", host, sizeof host, &port), LC_OK);
    CHECK(strcmp(host, "127.0.0.1") == 0);
    CHECK_EQ_INT(port, 5000);
    CHECK_EQ_INT(lc_hub_parse_host_port("[::1]:65535", host, sizeof host, &port), LC_OK);
    CHECK(strcmp(host, "::1") == 0);
    CHECK_EQ_INT(port, 65535);
    CHECK_EQ_INT(lc_hub_parse_host_port("localhost:0", host, sizeof host, &port), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_hub_parse_host_port("localhost:65536", host, sizeof host, &port), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_hub_parse_host_port(":80", host, sizeof host, &port), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_hub_parse_host_port("host", host, sizeof host, &port), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_hub_parse_host_port("a-very-long-host-name:80", host, sizeof host, &port), LC_ERR_LENGTH);

    /* Calibration lines: the inertial form (10 fields) leaves the magnetometer uncorrected. */
    lc_hub_calibration_entry cal;
    CHECK_EQ_INT(calibration_line("0x10 0.12 -0.3 0.05  1.01 0.99 1.002  0.004 -0.002 0.0015\n", &cal, &problem),
                 LC_OK);
    CHECK_EQ_INT(cal.target, LC_HUB_SCALES_NODE);
    CHECK_EQ_INT(cal.id, 0x10);
    CHECK(cal.calibration.accelerometer_offset[0] == 0.12 && cal.calibration.accelerometer_offset[1] == -0.3 &&
          cal.calibration.accelerometer_offset[2] == 0.05);
    CHECK(cal.calibration.accelerometer_gain[0] == 1.01 && cal.calibration.accelerometer_gain[2] == 1.002);
    CHECK(cal.calibration.gyroscope_zero[1] == -0.002 && cal.calibration.gyroscope_zero[2] == 0.0015);
    lc_node_calibration identity = lc_node_calibration_identity();
    CHECK(memcmp(cal.calibration.magnetometer_offset, identity.magnetometer_offset,
                 sizeof identity.magnetometer_offset) == 0);
    CHECK(memcmp(cal.calibration.magnetometer_correction, identity.magnetometer_correction,
                 sizeof identity.magnetometer_correction) == 0);
    /* The full form (22 fields), tabs, a comment; the correction row by row. */
    CHECK_EQ_INT(calibration_line("default\t0 0 0 1 1 1 0 0 0\t1.5 -2 0.25  1.1 0.1 0 0 0.9 0 0.05 0 1 # lab 2011",
                                  &cal, &problem), LC_OK);
    CHECK_EQ_INT(cal.target, LC_HUB_SCALES_DEFAULT);
    CHECK(cal.calibration.magnetometer_offset[0] == 1.5 && cal.calibration.magnetometer_offset[1] == -2.0 &&
          cal.calibration.magnetometer_offset[2] == 0.25);
    CHECK(cal.calibration.magnetometer_correction[1] == 0.1 && cal.calibration.magnetometer_correction[4] == 0.9 &&
          cal.calibration.magnetometer_correction[6] == 0.05 && cal.calibration.magnetometer_correction[8] == 1.0);
    CHECK_EQ_INT(calibration_line("* 0 0 0 1 1 1 0 0 0", &cal, &problem), LC_OK);
    CHECK_EQ_INT(cal.target, LC_HUB_SCALES_DEFAULT);
    CHECK_EQ_INT(calibration_line("17 0 0 0 1 1 1 0 0 0", &cal, &problem), LC_OK);
    CHECK_EQ_INT(cal.id, 17);
    CHECK_EQ_INT(calibration_line("  # NODE AOFF_X ...", &cal, &problem), LC_NEED_MORE);
    CHECK_EQ_INT(calibration_line("", &cal, &problem), LC_NEED_MORE);
    /* Refusals, each with its column (1-based; 0 for the whole line). */
    CHECK_EQ_INT(calibration_line("0x10 0 0 0 1 1 1 0 0", &cal, &problem), LC_ERR_CONFIG); /* 9 fields */
    CHECK_EQ_INT(problem.column, 0);
    CHECK_EQ_INT(calibration_line("0x10 0 0 0 1 1 1 0 0 0 1 2 3", &cal, &problem), LC_ERR_CONFIG); /* 13 */
    CHECK_EQ_INT(problem.column, 0);
    CHECK_EQ_INT(calibration_line("0x10 0 0 0 1 1 1 0 0 0 0 0 0 1 0 0 0 1 0 0 0 1 7", &cal, &problem),
                 LC_ERR_CONFIG); /* 23 fields */
    CHECK_EQ_INT(problem.column, 48);
    CHECK_EQ_INT(calibration_line("0x78 0 0 0 1 1 1 0 0 0", &cal, &problem), LC_ERR_RANGE);
    CHECK_EQ_INT(problem.column, 1);
    CHECK_EQ_INT(calibration_line("node 0 0 0 1 1 1 0 0 0", &cal, &problem), LC_ERR_CONFIG);
    CHECK_EQ_INT(problem.column, 1);
    CHECK_EQ_INT(calibration_line("0x10 0 0 0 1 1 1 0 inf 0", &cal, &problem), LC_ERR_CONFIG);
    CHECK_EQ_INT(problem.column, 20);
    CHECK_EQ_INT(calibration_line("0x10 0 0 0 1 1 1 0 0 0x", &cal, &problem), LC_ERR_CONFIG);
    CHECK_EQ_INT(problem.column, 22);
    CHECK_EQ_INT(calibration_line("0x10 0 0 0 1 0 1 0 0 0", &cal, &problem), LC_ERR_CONFIG);
    CHECK_EQ_INT(problem.column, 14);
    CHECK_EQ_INT(calibration_line("0x10 0 0 0 1 1 -1 0 0 0", &cal, &problem), LC_ERR_CONFIG);
    CHECK_EQ_INT(problem.column, 16);
    /* A singular correction (row 3 = row 1 + row 2), reported at C11. */
    CHECK_EQ_INT(calibration_line("0x10 0 0 0 1 1 1 0 0 0 0 0 0 1 2 3 0 1 1 1 3 4", &cal, &problem),
                 LC_ERR_CONFIG);
    CHECK_EQ_INT(problem.column, 30);
    CHECK(problem.message != NULL);
    /* entry untouched on failure */
    CHECK_EQ_INT(cal.id, 17);
    /* Only `length` bytes are read: the full line cut after its 10th field is the inertial form. */
    const char *long_line = "0x10 0 0 0 1 1 1 0 0 0 9 9 9 0 0 0 0 0 0 0 0 0";
    CHECK_EQ_INT(lc_hub_parse_calibration_line(long_line, 22, &cal, &problem), LC_OK);
    CHECK(cal.calibration.magnetometer_offset[0] == 0.0 && cal.calibration.magnetometer_correction[0] == 1.0);
    CHECK_EQ_INT(lc_hub_parse_calibration_line(long_line, strlen(long_line), &cal, &problem), LC_ERR_CONFIG);

    unsigned long value = 0;
    CHECK_EQ_INT(lc_hub_parse_unsigned("921600", 50, 4000000, &value), LC_OK);
    CHECK_EQ_INT(value, 921600);
    CHECK_EQ_INT(lc_hub_parse_unsigned("-5", 0, 10, &value), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_hub_parse_unsigned("11", 0, 10, &value), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_hub_parse_unsigned("99999999999999999999999", 0, 10, &value), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_hub_parse_unsigned("12a", 0, 100, &value), LC_ERR_CONFIG);
    return lc_test_finish("test_hub_config");
}
