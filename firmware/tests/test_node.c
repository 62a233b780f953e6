/*
 * Tier 1 node and sync timer state machines on a mock HAL.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "harness.h"
#include "loomcap/node.h"
#include "loomcap/sync_timer.h"

#define MOCK_MAX_WRITES 64

typedef struct mock_board {
    int16_t accelerometer[3];
    uint16_t gyroscope[3];
    lc_compass_reading compass;
    uint64_t now_us;
    lc_i2c_result script[16]; /* results of the next writes; DONE after the script */
    size_t script_length, script_position;
    size_t writes;
    uint8_t write_address[MOCK_MAX_WRITES];
    uint8_t write_data[MOCK_MAX_WRITES][32];
    size_t write_length[MOCK_MAX_WRITES];
    lc_i2c_mode mode;
    int accel_inits, compass_inits;
    int16_t magnetometer[3]; /* raw magnetometer, 0.1 uT counts */
    int magnetometer_reads;
} mock_board;

static lc_status mock_init_accel(void *c) { ((mock_board *)c)->accel_inits++; return LC_OK; }
static lc_status mock_init_compass(void *c) { ((mock_board *)c)->compass_inits++; return LC_OK; }
static lc_status mock_read_accel(void *c, int16_t counts[3])
{
    memcpy(counts, ((mock_board *)c)->accelerometer, 3 * sizeof counts[0]);
    return LC_OK;
}
static lc_status mock_read_gyro(void *c, uint16_t counts[3])
{
    memcpy(counts, ((mock_board *)c)->gyroscope, 3 * sizeof counts[0]);
    return LC_OK;
}
static lc_status mock_read_compass(void *c, lc_compass_reading *reading)
{
    *reading = ((mock_board *)c)->compass;
    return LC_OK;
}
static lc_i2c_result mock_write(void *c, uint8_t address, const uint8_t *data, size_t length)
{
    mock_board *b = c;
    if (b->writes < MOCK_MAX_WRITES) {
        b->write_address[b->writes] = address;
        memcpy(b->write_data[b->writes], data, length);
        b->write_length[b->writes] = length;
    }
    b->writes++;
    if (b->script_position < b->script_length) return b->script[b->script_position++];
    return LC_I2C_DONE;
}
static lc_status mock_read_magnetometer(void *c, int16_t counts[3])
{
    mock_board *b = c;
    memcpy(counts, b->magnetometer, 3 * sizeof counts[0]);
    b->magnetometer_reads++;
    return LC_OK;
}
static void mock_mode(void *c, lc_i2c_mode mode) { ((mock_board *)c)->mode = mode; }
static uint64_t mock_clock(void *c) { return ((mock_board *)c)->now_us; }

static lc_node_hal mock_hal(mock_board *board)
{
    lc_node_hal hal = {board,         mock_init_accel, mock_init_compass, mock_read_accel,
                       mock_read_gyro, mock_read_compass, mock_write,   mock_mode,
                       mock_clock,    NULL};
    return hal;
}

static const uint8_t sync_bytes[2] = {0x15, 0x00}; /* timer 0x0A, sequence 0 */

static void test_sync_gives_one_packet(void)
{
    mock_board board;
    memset(&board, 0, sizeof board);
    board.accelerometer[0] = -1;
    board.accelerometer[1] = 256;
    board.accelerometer[2] = -4096;
    board.gyroscope[0] = 341;
    board.gyroscope[1] = 682;
    board.gyroscope[2] = 1023;
    lc_node_hal hal = mock_hal(&board);
    lc_node_settings settings = lc_node_default_settings(0x21);
    lc_node_state state;
    CHECK_EQ_INT(lc_node_init(&settings, &state, &hal), LC_OK);
    CHECK_EQ_INT(board.accel_inits, 1);
    CHECK_EQ_INT(board.compass_inits, 1);
    CHECK_EQ_INT(board.mode, LC_I2C_SLAVE);
    CHECK_EQ_INT(state.phase, LC_NODE_SLAVE_WAITING);

    /* Nothing is sent before a sync. */
    CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK);
    CHECK_EQ_INT(board.writes, 0);

    CHECK_EQ_INT(lc_node_on_sync(&settings, &state, &hal, sync_bytes, 2), LC_OK);
    CHECK_EQ_INT(state.phase, LC_NODE_READY);
    CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK);
    CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK);
    CHECK_EQ_INT(board.writes, 1);
    CHECK_EQ_INT(board.write_address[0], 0x08);
    /* Half update, worked by hand from protocol.md section 1: id 21, Gx..Gz
     * low bytes 55 AA FF, G = 01 10 11 = 0x1B, accel FFFF 0100 F000. */
    static const uint8_t expected[11] = {0x21, 0x55, 0xAA, 0xFF, 0x1B, 0xFF,
                                         0xFF, 0x01, 0x00, 0xF0, 0x00};
    CHECK_EQ_INT(board.write_length[0], 11);
    CHECK(memcmp(board.write_data[0], expected, 11) == 0);
    CHECK_EQ_INT(state.counters.sent, 1);
    CHECK_EQ_INT(state.counters.half_packets, 1);
    CHECK_EQ_INT(state.phase, LC_NODE_SLAVE_WAITING);
    CHECK_EQ_INT(board.mode, LC_I2C_SLAVE);

    /* A general call that is not a sync (bit 0 clear, or the 1-byte reset)
     * is counted and ignored. */
    static const uint8_t not_sync[2] = {0x14, 0x00};
    static const uint8_t reset[1] = {0x06};
    CHECK_EQ_INT(lc_node_on_sync(&settings, &state, &hal, not_sync, 2), LC_ERR_RESERVED);
    CHECK_EQ_INT(lc_node_on_sync(&settings, &state, &hal, reset, 1), LC_ERR_LENGTH);
    CHECK_EQ_INT(state.counters.bad_syncs, 2);
    CHECK_EQ_INT(state.phase, LC_NODE_SLAVE_WAITING);
    CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK);
    CHECK_EQ_INT(board.writes, 1);

    /* Bad settings are refused. */
    lc_node_settings bad = lc_node_default_settings(0x08);
    CHECK_EQ_INT(lc_node_init(&bad, &state, &hal), LC_ERR_CONFIG);
    bad = lc_node_default_settings(0x78);
    CHECK_EQ_INT(lc_node_settings_validate(&bad), LC_ERR_CONFIG);
    bad = lc_node_default_settings(0x30);
    bad.max_write_attempts = 0;
    CHECK_EQ_INT(lc_node_settings_validate(&bad), LC_ERR_CONFIG);
}

/* A 10 Hz compass under a 50 Hz sync: one full packet in five. */
static void test_full_packets_follow_the_compass(void)
{
    mock_board board;
    memset(&board, 0, sizeof board);
    lc_node_hal hal = mock_hal(&board);
    lc_node_settings settings = lc_node_default_settings(0x30);
    lc_node_state state;
    CHECK_EQ_INT(lc_node_init(&settings, &state, &hal), LC_OK);
    size_t full = 0;
    for (int pulse = 0; pulse < 50; pulse++) {
        board.now_us = (uint64_t)pulse * 20000u;
        board.compass.is_new = pulse % 5 == 0;
        board.compass.heading = (uint16_t)(70 * pulse);
        board.compass.pitch = -900;
        board.compass.roll = 1800;
        uint8_t sync[2] = {0x15, (uint8_t)pulse};
        CHECK_EQ_INT(lc_node_on_sync(&settings, &state, &hal, sync, 2), LC_OK);
        CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK);
        size_t length = board.write_length[board.writes - 1];
        CHECK_EQ_INT(length, pulse % 5 == 0 ? 17 : 11);
        if (length == 17) {
            full++;
            const uint8_t *p = board.write_data[board.writes - 1];
            CHECK_EQ_INT((p[11] << 8) | p[12], 70 * pulse);
            CHECK_EQ_INT((int16_t)((p[13] << 8) | p[14]), -900);
            CHECK_EQ_INT((int16_t)((p[15] << 8) | p[16]), 1800);
        }
    }
    CHECK_EQ_INT(full, 10); /* 50 pulses at 50 Hz = 1 s: 10 compass readings */
    CHECK_EQ_INT(state.counters.full_packets, 10);
    CHECK_EQ_INT(state.counters.half_packets, 40);
    CHECK_EQ_INT(state.counters.syncs, 50);
}

static void test_collision_retry_and_nack(void)
{
    mock_board board;
    memset(&board, 0, sizeof board);
    board.gyroscope[0] = 500;
    lc_node_hal hal = mock_hal(&board);
    lc_node_settings settings = lc_node_default_settings(0x40);
    lc_node_state state;
    CHECK_EQ_INT(lc_node_init(&settings, &state, &hal), LC_OK);

    board.script[0] = LC_I2C_ARBITRATION_LOST;
    board.script[1] = LC_I2C_ARBITRATION_LOST;
    board.script_length = 2;
    CHECK_EQ_INT(lc_node_on_sync(&settings, &state, &hal, sync_bytes, 2), LC_OK);
    CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK);
    CHECK_EQ_INT(state.phase, LC_NODE_READY); /* lost: back to slave, retry */
    CHECK_EQ_INT(board.mode, LC_I2C_SLAVE);
    CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK);
    CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK);
    CHECK_EQ_INT(board.writes, 3);
    CHECK(memcmp(board.write_data[0], board.write_data[2], 11) == 0);
    CHECK_EQ_INT(state.counters.arbitration_lost, 2);
    CHECK_EQ_INT(state.counters.sent, 1);
    CHECK_EQ_INT(state.counters.dropped, 0);

    /* NACKed three times (max_write_attempts): dropped, never more writes. */
    board.writes = 0;
    board.script_position = 0;
    board.script[0] = board.script[1] = board.script[2] = LC_I2C_NACK;
    board.script_length = 3;
    CHECK_EQ_INT(lc_node_on_sync(&settings, &state, &hal, sync_bytes, 2), LC_OK);
    for (int i = 0; i < 5; i++) CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK);
    CHECK_EQ_INT(board.writes, 3);
    CHECK_EQ_INT(state.counters.nacks, 3);
    CHECK_EQ_INT(state.counters.dropped, 1);
    CHECK_EQ_INT(state.counters.sent, 1);
    CHECK_EQ_INT(state.phase, LC_NODE_SLAVE_WAITING);

    /* A non-blocking port: PENDING, then the outcome. */
    board.writes = 0;
    board.script_position = 0;
    board.script[0] = LC_I2C_PENDING;
    board.script_length = 1;
    CHECK_EQ_INT(lc_node_on_write_complete(&settings, &state, &hal, LC_I2C_DONE), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_node_on_sync(&settings, &state, &hal, sync_bytes, 2), LC_OK);
    CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK);
    CHECK_EQ_INT(state.phase, LC_NODE_SENDING);
    CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK); /* nothing while pending */
    CHECK_EQ_INT(board.writes, 1);
    CHECK_EQ_INT(lc_node_on_write_complete(&settings, &state, &hal, LC_I2C_PENDING), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_node_on_write_complete(&settings, &state, &hal, LC_I2C_DONE), LC_OK);
    CHECK_EQ_INT(state.counters.sent, 2);
}

static void test_late_policies(void)
{
    for (int policy = 0; policy < 2; policy++) {
        mock_board board;
        memset(&board, 0, sizeof board);
        lc_node_hal hal = mock_hal(&board);
        lc_node_settings settings = lc_node_default_settings(0x11);
        settings.late_policy = policy ? LC_NODE_LATE_DROP : LC_NODE_LATE_DELAY;
        lc_node_state state;
        CHECK_EQ_INT(lc_node_init(&settings, &state, &hal), LC_OK);
        board.script[0] = LC_I2C_ARBITRATION_LOST;
        board.script_length = 1;
        board.accelerometer[0] = 1;
        CHECK_EQ_INT(lc_node_on_sync(&settings, &state, &hal, sync_bytes, 2), LC_OK);
        CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK); /* lost, still READY */
        board.accelerometer[0] = 2;
        static const uint8_t next[2] = {0x15, 0x01};
        CHECK_EQ_INT(lc_node_on_sync(&settings, &state, &hal, next, 2), LC_OK);
        CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK);
        CHECK_EQ_INT(state.counters.sent, 1);
        CHECK_EQ_INT(state.counters.dropped, 1);
        CHECK_EQ_INT(state.counters.late, policy ? 0 : 1);
        /* DELAY sends the old sample (accel x = 1), DROP the new one (2). */
        CHECK_EQ_INT(board.write_data[1][6], policy ? 2 : 1);
    }
}

/* v2: the packet's quaternion is lc_thesis_update on the same counts,
 * converted here by the protocol's scale formulas. */
static void test_v2_quaternion(void)
{
    mock_board board;
    memset(&board, 0, sizeof board);
    lc_node_hal hal = mock_hal(&board);
    lc_node_settings settings = lc_node_default_settings(0x31);
    settings.version = LC_NODE_PACKET_V2;
    settings.sync_rate_hz = 100.0;
    lc_node_state state;
    CHECK_EQ_INT(lc_node_init(&settings, &state, &hal), LC_OK);
    lc_thesis_state reference;
    CHECK_EQ_INT(lc_thesis_init(&reference), LC_OK);
    lc_thesis_settings thesis = lc_thesis_default_settings();
    const double pi = 3.14159265358979323846;
    lc_test_seed(2011);
    int max_error = 0;
    for (int pulse = 0; pulse < 200; pulse++) {
        for (int i = 0; i < 3; i++) {
            board.gyroscope[i] = (uint16_t)lc_test_random_range(300, 460);
            board.accelerometer[i] = (int16_t)lc_test_random_range(-300, 300);
        }
        /* The first new reading comes at pulse 3: before it, the node starts
         * from the reading the compass holds. */
        board.compass.is_new = pulse % 10 == 3;
        board.compass.heading = (uint16_t)lc_test_random_range(0, 3599);
        board.compass.pitch = (int16_t)lc_test_random_range(-800, 800);
        board.compass.roll = (int16_t)lc_test_random_range(-1700, 1700);
        uint8_t sync[2] = {0x15, (uint8_t)pulse};
        board.writes = 0;
        CHECK_EQ_INT(lc_node_on_sync(&settings, &state, &hal, sync, 2), LC_OK);
        CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK);
        CHECK_EQ_INT(board.writes, 1);
        CHECK_EQ_INT(board.write_length[0], 15);

        double rate[3], hpr[3];
        for (int i = 0; i < 3; i++)
            rate[i] = ((double)board.gyroscope[i] - 1.23 * 1024.0 / 3.3) * (3.3 / 1024.0) /
                      (3.33e-3 * 180.0 / pi);
        hpr[0] = board.compass.heading * pi / 1800.0;
        hpr[1] = board.compass.pitch * pi / 1800.0;
        hpr[2] = board.compass.roll * pi / 1800.0;
        int use = board.compass.is_new || pulse == 0;
        lc_quat q;
        CHECK_EQ_INT(lc_thesis_update(&thesis, &reference, rate, use ? hpr : NULL, 0.01, &q),
                     LC_OK);
        const uint8_t *p = board.write_data[0];
        double expected[4] = {q.w, q.x, q.y, q.z};
        for (int i = 0; i < 4; i++) {
            int sent = (int16_t)((p[1 + 2 * i] << 8) | p[2 + 2 * i]);
            int want = (int)lround(expected[i] * 16384.0);
            int error = abs(sent - want);
            if (error > max_error) max_error = error;
        }
        for (int i = 0; i < 3; i++)
            CHECK_EQ_INT((int16_t)((p[9 + 2 * i] << 8) | p[10 + 2 * i]), board.accelerometer[i]);
    }
    CHECK_EQ_INT(max_error, 0);
    CHECK_EQ_INT(state.counters.v2_packets, 200);
}

/* Version 3: the raw magnetometer on a new compass reading (protocol.md section 8). */
static void test_v3_packets(void)
{
    mock_board board;
    memset(&board, 0, sizeof board);
    lc_node_hal hal = mock_hal(&board);
    lc_node_settings settings = lc_node_default_settings(0x21);
    settings.version = LC_NODE_PACKET_V3;
    lc_node_state state;
    /* No magnetometer read in the HAL: refused. */
    CHECK_EQ_INT(lc_node_init(&settings, &state, &hal), LC_ERR_ARGUMENT);
    hal.read_magnetometer = mock_read_magnetometer;
    CHECK_EQ_INT(lc_node_init(&settings, &state, &hal), LC_OK);
    board.accelerometer[0] = -1;
    board.accelerometer[1] = 256;
    board.accelerometer[2] = -4096;
    board.gyroscope[0] = 341;
    board.gyroscope[1] = 682;
    board.gyroscope[2] = 1023;
    board.compass.heading = 3600;
    board.compass.pitch = -900;
    board.compass.roll = 1800;
    board.magnetometer[0] = 200;
    board.magnetometer[1] = -35;
    board.magnetometer[2] = 450;
    for (int pulse = 0; pulse < 10; pulse++) {
        board.compass.is_new = pulse % 5 == 0;
        uint8_t sync[2] = {0x15, (uint8_t)pulse};
        board.writes = 0;
        CHECK_EQ_INT(lc_node_on_sync(&settings, &state, &hal, sync, 2), LC_OK);
        CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK);
        CHECK_EQ_INT(board.writes, 1);
        if (board.compass.is_new) {
            /* By hand: the v1 full vector of protocol.md section 1, then
             * 200 = 00C8, -35 = FFDD, 450 = 01C2. */
            static const uint8_t expected[23] = {0x21, 0x55, 0xAA, 0xFF, 0x1B, 0xFF, 0xFF, 0x01,
                                                 0x00, 0xF0, 0x00, 0x0E, 0x10, 0xFC, 0x7C, 0x07,
                                                 0x08, 0x00, 0xC8, 0xFF, 0xDD, 0x01, 0xC2};
            CHECK_EQ_INT(board.write_length[0], 23);
            CHECK(memcmp(board.write_data[0], expected, 23) == 0);
        } else {
            CHECK_EQ_INT(board.write_length[0], 11);
        }
    }
    CHECK_EQ_INT(state.counters.v3_packets, 2);
    CHECK_EQ_INT(state.counters.half_packets, 8);
    CHECK_EQ_INT(board.magnetometer_reads, 2); /* only on the new readings */
}

/* One pulse of a node lying still, with noise: gyroscope codes in
 * [gyro_low, gyro_high], accelerometer x and y within +-accel_xy counts and z
 * near -1 g, a new compass reading (and raw magnetometer, also copied in uT
 * to held) on every tenth pulse from pulse 3 and on pulse 0. */
static void draw_still_board(mock_board *board, int pulse, int gyro_low, int gyro_high, int accel_xy, double held[3])
{
    for (int i = 0; i < 3; i++) board->gyroscope[i] = (uint16_t)lc_test_random_range(gyro_low, gyro_high);
    board->accelerometer[0] = (int16_t)lc_test_random_range(-accel_xy, accel_xy);
    board->accelerometer[1] = (int16_t)lc_test_random_range(-accel_xy, accel_xy);
    board->accelerometer[2] = (int16_t)lc_test_random_range(-266, -246);
    board->compass.is_new = pulse % 10 == 3;
    if (board->compass.is_new || pulse == 0) {
        board->magnetometer[0] = (int16_t)lc_test_random_range(190, 210);
        board->magnetometer[1] = (int16_t)lc_test_random_range(-10, 10);
        board->magnetometer[2] = (int16_t)lc_test_random_range(440, 460);
        for (int i = 0; i < 3; i++) held[i] = board->magnetometer[i] * LC_MAGNETOMETER_UT_PER_COUNT;
    }
}

/* Version 2 with the fusion filter: exactly lc_fusion_update on the counts in SI. */
static void test_v2_fusion(void)
{
    mock_board board;
    memset(&board, 0, sizeof board);
    lc_node_hal hal = mock_hal(&board);
    hal.read_magnetometer = mock_read_magnetometer;
    lc_node_settings settings = lc_node_default_settings(0x31);
    settings.version = LC_NODE_PACKET_V2;
    settings.filter = LC_NODE_FILTER_FUSION;
    settings.sync_rate_hz = 100.0;
    settings.declination_rad = 0.25;
    lc_node_state state;
    CHECK_EQ_INT(lc_node_init(&settings, &state, &hal), LC_OK);
    lc_fusion_state reference;
    CHECK_EQ_INT(lc_fusion_init(&reference), LC_OK);
    lc_fusion_params params = lc_fusion_default_params();
    const double pi = 3.14159265358979323846;
    lc_test_seed(77);
    int max_error = 0;
    double held[3] = {0.0, 0.0, 0.0};
    for (int pulse = 0; pulse < 300; pulse++) {
        draw_still_board(&board, pulse, 370, 394, 20, held);
        uint8_t sync[2] = {0x15, (uint8_t)pulse};
        board.writes = 0;
        CHECK_EQ_INT(lc_node_on_sync(&settings, &state, &hal, sync, 2), LC_OK);
        CHECK_EQ_INT(lc_node_poll(&settings, &state, &hal), LC_OK);
        CHECK_EQ_INT(board.write_length[0], 15);
        double rate[3], force[3];
        for (int i = 0; i < 3; i++) {
            rate[i] = ((double)board.gyroscope[i] - 1.23 * 1024.0 / 3.3) * (3.3 / 1024.0) /
                      (3.33e-3 * 180.0 / pi);
            force[i] = board.accelerometer[i] * 0.0039 * 9.80665;
        }
        lc_quat q;
        CHECK_EQ_INT(lc_fusion_update(&params, &reference, rate, force, held, 0.01, &q), LC_OK);
        lc_quat turn = {cos(0.125), 0.0, 0.0, sin(0.125)};
        q = lc_quat_multiply(turn, q);
        const uint8_t *p = board.write_data[0];
        double expected[4] = {q.w, q.x, q.y, q.z};
        for (int i = 0; i < 4; i++) {
            int sent = (int16_t)((p[1 + 2 * i] << 8) | p[2 + 2 * i]);
            int error = abs(sent - (int)lround(expected[i] * 16384.0));
            if (error > max_error) max_error = error;
        }
    }
    CHECK(max_error <= 1);
    CHECK_EQ_INT(state.counters.v2_packets, 300);
    CHECK_EQ_INT(board.magnetometer_reads, 31); /* the first pulse, then the 30 new readings */
    /* Fusion without a magnetometer read, or an unknown filter: refused. */
    hal.read_magnetometer = NULL;
    CHECK_EQ_INT(lc_node_init(&settings, &state, &hal), LC_ERR_ARGUMENT);
    settings.filter = (lc_node_filter)7;
    CHECK_EQ_INT(lc_node_settings_validate(&settings), LC_ERR_CONFIG);
}

/* A node calibration (node_calibration.h) held in the settings changes the v2
 * quaternion exactly as the core's apply functions and filter on the host do;
 * the identity (the default) changes nothing. Both filters. */
static lc_node_calibration lab_calibration(void)
{
    lc_node_calibration c = lc_node_calibration_identity();
    const double offset[3] = {0.35, -0.4, 0.6}, gain[3] = {1.02, 0.97, 1.01};
    const double zero[3] = {0.015, -0.01, 0.02}, iron[3] = {4.0, -3.0, 2.5};
    const double correction[9] = {1.05, 0.02, 0.0, 0.02, 0.96, 0.01, 0.0, 0.01, 1.0};
    memcpy(c.accelerometer_offset, offset, sizeof offset);
    memcpy(c.accelerometer_gain, gain, sizeof gain);
    memcpy(c.gyroscope_zero, zero, sizeof zero);
    memcpy(c.magnetometer_offset, iron, sizeof iron);
    memcpy(c.magnetometer_correction, correction, sizeof correction);
    return c;
}

static void test_v2_calibration(lc_node_filter filter)
{
    mock_board board;
    memset(&board, 0, sizeof board);
    board.compass.heading = 450;
    board.compass.pitch = 20;
    board.compass.roll = -35;
    lc_node_hal hal = mock_hal(&board);
    hal.read_magnetometer = mock_read_magnetometer;
    lc_node_settings plain = lc_node_default_settings(0x32);
    plain.version = LC_NODE_PACKET_V2;
    plain.filter = filter;
    plain.sync_rate_hz = 100.0;
    lc_node_calibration identity = lc_node_calibration_identity();
    CHECK(memcmp(&plain.calibration, &identity, sizeof identity) == 0); /* the default */
    lc_node_settings calibrated = plain;
    calibrated.calibration = lab_calibration();
    lc_node_state plain_state, calibrated_state;
    CHECK_EQ_INT(lc_node_init(&plain, &plain_state, &hal), LC_OK);
    CHECK_EQ_INT(lc_node_init(&calibrated, &calibrated_state, &hal), LC_OK);
    lc_fusion_state fusion;
    CHECK_EQ_INT(lc_fusion_init(&fusion), LC_OK);
    lc_thesis_state thesis;
    CHECK_EQ_INT(lc_thesis_init(&thesis), LC_OK);
    lc_fusion_params params = lc_fusion_default_params();
    lc_thesis_settings thesis_settings = lc_thesis_default_settings();
    lc_node_scales scales = lc_node_scales_default();
    lc_test_seed(91);
    int max_error = 0, max_change = 0;
    double held[3] = {0.0, 0.0, 0.0};
    for (int pulse = 0; pulse < 300; pulse++) {
        draw_still_board(&board, pulse, 372, 392, 30, held);
        uint8_t sync[2] = {0x15, (uint8_t)pulse};
        board.writes = 0;
        CHECK_EQ_INT(lc_node_on_sync(&plain, &plain_state, &hal, sync, 2), LC_OK);
        CHECK_EQ_INT(lc_node_poll(&plain, &plain_state, &hal), LC_OK);
        CHECK_EQ_INT(lc_node_on_sync(&calibrated, &calibrated_state, &hal, sync, 2), LC_OK);
        CHECK_EQ_INT(lc_node_poll(&calibrated, &calibrated_state, &hal), LC_OK);
        CHECK_EQ_INT(board.writes, 2);
        /* The host: the packet's counts to SI, the core's calibration, the filter. */
        lc_onbody_packet raw;
        memset(&raw, 0, sizeof raw);
        raw.kind = LC_ONBODY_V1_FULL;
        raw.id = 0x32;
        memcpy(raw.accelerometer, board.accelerometer, sizeof raw.accelerometer);
        memcpy(raw.gyroscope, board.gyroscope, sizeof raw.gyroscope);
        raw.heading = board.compass.heading;
        raw.pitch = board.compass.pitch;
        raw.roll = board.compass.roll;
        lc_imu_sample si;
        CHECK_EQ_INT(lc_onbody_to_si(&raw, &scales, &si), LC_OK);
        lc_node_calibration c = lab_calibration();
        double rate[3], force[3], field[3];
        lc_node_calibration_apply_gyroscope(&c, si.gyroscope, rate);
        lc_node_calibration_apply_accelerometer(&c, si.accelerometer, force);
        lc_node_calibration_apply_magnetometer(&c, held, field);
        lc_quat q;
        if (filter == LC_NODE_FILTER_FUSION) {
            CHECK_EQ_INT(lc_fusion_update(&params, &fusion, rate, force, field, 0.01, &q), LC_OK);
        } else {
            double hpr[3] = {si.heading, si.pitch, si.roll};
            bool use = board.compass.is_new || !thesis.orientation_known;
            CHECK_EQ_INT(lc_thesis_update(&thesis_settings, &thesis, rate, use ? hpr : NULL, 0.01, &q), LC_OK);
        }
        double expected[4] = {q.w, q.x, q.y, q.z};
        for (int i = 0; i < 4; i++) {
            const uint8_t *a = board.write_data[0], *b = board.write_data[1];
            int sent_plain = (int16_t)((a[1 + 2 * i] << 8) | a[2 + 2 * i]);
            int sent = (int16_t)((b[1 + 2 * i] << 8) | b[2 + 2 * i]);
            int error = abs(sent - (int)lround(expected[i] * 16384.0));
            if (error > max_error) max_error = error;
            if (abs(sent - sent_plain) > max_change) max_change = abs(sent - sent_plain);
        }
        /* The accelerometer goes out as read by both nodes. */
        CHECK(memcmp(board.write_data[0] + 9, board.write_data[1] + 9, 6) == 0);
    }
    CHECK(max_error <= 1);
    /* The calibration moved the orientation by more than the Q14 resolution (measured: 3029
     * counts with the fusion filter; 14 with the thesis method, whose compass resets the
     * heading, pitch and roll every 10 pulses, leaving the gyroscope zero rates 9 pulses). */
    CHECK(max_change > (filter == LC_NODE_FILTER_FUSION ? 500 : 5));
    CHECK_EQ_INT(calibrated_state.counters.v2_packets, 300);
    /* A calibration validate refuses is refused by the settings. */
    calibrated.calibration.accelerometer_gain[1] = 0.0;
    CHECK_EQ_INT(lc_node_settings_validate(&calibrated), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_node_init(&calibrated, &calibrated_state, &hal), LC_ERR_CONFIG);
    calibrated.calibration = lab_calibration();
    calibrated.calibration.magnetometer_correction[4] = NAN;
    CHECK_EQ_INT(lc_node_settings_validate(&calibrated), LC_ERR_CONFIG);
}

typedef struct mock_timer_board {
    uint64_t now_us;
    size_t writes;
    uint8_t data[8][2];
    uint8_t address[8];
    lc_i2c_result next;
} mock_timer_board;

static lc_i2c_result timer_write(void *c, uint8_t address, const uint8_t *data, size_t length)
{
    mock_timer_board *b = c;
    if (b->writes < 8 && length == 2) {
        b->address[b->writes] = address;
        memcpy(b->data[b->writes], data, 2);
    }
    b->writes++;
    lc_i2c_result r = b->next;
    b->next = LC_I2C_DONE;
    return r;
}
static uint64_t timer_clock(void *c) { return ((mock_timer_board *)c)->now_us; }

static void test_sync_timer(void)
{
    mock_timer_board board;
    memset(&board, 0, sizeof board);
    lc_node_hal hal = {&board, NULL, NULL, NULL, NULL, NULL, timer_write, mock_mode, timer_clock, NULL};
    lc_sync_timer_settings settings = {0x0A, 25.0, 254};
    lc_sync_timer_state state;
    CHECK_EQ_INT(lc_sync_timer_init(&settings, &state, &hal), LC_OK);
    CHECK_EQ_INT(lc_sync_timer_poll(&settings, &state, &hal), LC_OK); /* tick 0 due at 0 */
    CHECK_EQ_INT(board.writes, 1);
    CHECK_EQ_INT(board.address[0], 0x00);
    CHECK_EQ_INT(board.data[0][0], 0x15);
    CHECK_EQ_INT(board.data[0][1], 254);
    board.now_us = 39999;
    CHECK_EQ_INT(lc_sync_timer_poll(&settings, &state, &hal), LC_OK);
    CHECK_EQ_INT(board.writes, 1); /* 40 ms period not over */
    board.now_us = 40000;
    board.next = LC_I2C_ARBITRATION_LOST;
    CHECK_EQ_INT(lc_sync_timer_poll(&settings, &state, &hal), LC_OK);
    CHECK_EQ_INT(lc_sync_timer_poll(&settings, &state, &hal), LC_OK); /* retried */
    CHECK_EQ_INT(board.writes, 3);
    CHECK_EQ_INT(board.data[2][1], 255);
    CHECK_EQ_INT(state.retries, 1);
    /* Three periods later: ticks 2 and 3 are skipped, tick 4 goes out. */
    board.now_us = 160500;
    CHECK_EQ_INT(lc_sync_timer_poll(&settings, &state, &hal), LC_OK);
    CHECK_EQ_INT(board.writes, 4);
    CHECK_EQ_INT(board.data[3][1], (254 + 4) % 256);
    CHECK_EQ_INT(state.ticks_skipped, 2);
    CHECK_EQ_INT(state.pulses_sent, 3);
    CHECK_EQ_INT(state.max_delay_us, 500);
    lc_sync_timer_settings bad = {0x08, 25.0, 0};
    CHECK_EQ_INT(lc_sync_timer_settings_validate(&bad), LC_ERR_CONFIG);
    bad.address = 0x0A;
    bad.rate_hz = 0.0;
    CHECK_EQ_INT(lc_sync_timer_settings_validate(&bad), LC_ERR_CONFIG);
}

int main(void)
{
    test_sync_gives_one_packet();
    test_full_packets_follow_the_compass();
    test_collision_retry_and_nack();
    test_late_policies();
    test_v2_quaternion();
    test_v3_packets();
    test_v2_fusion();
    test_v2_calibration(LC_NODE_FILTER_FUSION);
    test_v2_calibration(LC_NODE_FILTER_THESIS);
    test_sync_timer();
    return lc_test_finish("test_node");
}
