/*
 * Tier 1 node state machine: see node.h. Packets are built and encoded by
 * the core's codecs (lc_onbody_encode, lc_onbody_to_si, lc_onbody_from_si)
 * and the v2 orientation by lc_thesis_update or lc_fusion_update.
 */
#include "loomcap/node.h"

#include <math.h>
#include <string.h>

lc_node_settings lc_node_default_settings(uint8_t id)
{
    lc_node_settings settings;
    memset(&settings, 0, sizeof settings);
    settings.id = id;
    settings.version = LC_NODE_PACKET_V1;
    settings.late_policy = LC_NODE_LATE_DELAY;
    settings.max_write_attempts = 3;
    settings.sync_rate_hz = 50.0;
    settings.scales = lc_node_scales_default();
    settings.thesis = lc_thesis_default_settings();
    settings.filter = LC_NODE_FILTER_THESIS;
    settings.fusion = lc_fusion_default_params();
    settings.declination_rad = 0.0;
    settings.calibration = lc_node_calibration_identity();
    return settings;
}

lc_status lc_node_settings_validate(const lc_node_settings *settings)
{
    if (!settings) return LC_ERR_ARGUMENT;
    if (settings->id < LC_NODE_ID_MIN || settings->id > LC_NODE_ID_MAX) return LC_ERR_CONFIG;
    if (settings->version != LC_NODE_PACKET_V1 && settings->version != LC_NODE_PACKET_V2 &&
        settings->version != LC_NODE_PACKET_V3)
        return LC_ERR_CONFIG;
    if (settings->filter != LC_NODE_FILTER_THESIS && settings->filter != LC_NODE_FILTER_FUSION)
        return LC_ERR_CONFIG;
    if (settings->filter == LC_NODE_FILTER_FUSION && lc_fusion_check_params(&settings->fusion) != LC_OK)
        return LC_ERR_CONFIG;
    if (!isfinite(settings->declination_rad) || fabs(settings->declination_rad) > 3.14159265358979323846)
        return LC_ERR_CONFIG;
    if (settings->late_policy != LC_NODE_LATE_DELAY && settings->late_policy != LC_NODE_LATE_DROP)
        return LC_ERR_CONFIG;
    if (settings->max_write_attempts == 0) return LC_ERR_CONFIG;
    if (!isfinite(settings->sync_rate_hz) || !(settings->sync_rate_hz > 0.0)) return LC_ERR_CONFIG;
    if (lc_node_scales_validate(&settings->scales) != LC_OK) return LC_ERR_CONFIG;
    if (lc_node_calibration_validate(&settings->calibration) != LC_OK) return LC_ERR_CONFIG;
    if (settings->thesis.integration != LC_THESIS_TRAPEZOIDAL &&
        settings->thesis.integration != LC_THESIS_PLAIN_APPEND)
        return LC_ERR_CONFIG;
    return LC_OK;
}

/* Whether the node reads the raw magnetometer. */
static bool node_needs_magnetometer(const lc_node_settings *settings)
{
    return settings->version == LC_NODE_PACKET_V3 ||
           (settings->version == LC_NODE_PACKET_V2 && settings->filter == LC_NODE_FILTER_FUSION);
}

static bool node_hal_complete(const lc_node_hal *hal)
{
    return hal && hal->init_accelerometer && hal->init_compass && hal->read_accelerometer &&
           hal->read_gyroscope && hal->read_compass && hal->i2c_master_write && hal->i2c_set_mode &&
           hal->clock_us;
}

lc_status lc_node_init(const lc_node_settings *settings, lc_node_state *state,
                       const lc_node_hal *hal)
{
    if (!settings || !state || !node_hal_complete(hal)) return LC_ERR_ARGUMENT;
    lc_status status = lc_node_settings_validate(settings);
    if (status != LC_OK) return status;
    if (node_needs_magnetometer(settings) && !hal->read_magnetometer) return LC_ERR_ARGUMENT;
    memset(state, 0, sizeof *state);
    state->phase = LC_NODE_OFF;
    status = hal->init_accelerometer(hal->context);
    if (status != LC_OK) return status;
    status = hal->init_compass(hal->context);
    if (status != LC_OK) return status;
    status = lc_thesis_init(&state->thesis);
    if (status != LC_OK) return status;
    status = lc_fusion_init(&state->fusion);
    if (status != LC_OK) return status;
    state->orientation = lc_quat_identity();
    hal->i2c_set_mode(hal->context, LC_I2C_SLAVE);
    state->phase = LC_NODE_SLAVE_WAITING;
    return LC_OK;
}

/* Forgets the pending packet; the port goes back to listening. */
static void node_release(lc_node_state *state, const lc_node_hal *hal)
{
    state->packet_length = 0;
    state->packet_late = false;
    state->attempts = 0;
    state->phase = LC_NODE_SLAVE_WAITING;
    hal->i2c_set_mode(hal->context, LC_I2C_SLAVE);
}

/* A period ended (a pulse arrived, or its watchdog fired) while the packet
 * was unsent. Returns true when the node may sample the new pulse. */
static bool node_apply_late_policy(const lc_node_settings *settings, lc_node_state *state,
                                   const lc_node_hal *hal, bool pulse)
{
    if (state->phase != LC_NODE_READY && state->phase != LC_NODE_SENDING) return true;
    if (state->phase == LC_NODE_READY && settings->late_policy == LC_NODE_LATE_DROP) {
        state->counters.dropped++;
        node_release(state, hal);
        return true;
    }
    /* Delayed (or a write already on the bus, which cannot be recalled): the
     * old packet goes out late and this pulse is not sampled. */
    state->packet_late = true;
    if (pulse) state->counters.dropped++;
    return false;
}

/* Reads every sensor and encodes the packet for this pulse into state. */
static lc_status node_build_packet(const lc_node_settings *settings, lc_node_state *state,
                                   const lc_node_hal *hal)
{
    lc_onbody_packet raw;
    memset(&raw, 0, sizeof raw);
    raw.kind = LC_ONBODY_V1_FULL;
    raw.id = settings->id;
    lc_compass_reading compass;
    memset(&compass, 0, sizeof compass);
    lc_status status = hal->read_accelerometer(hal->context, raw.accelerometer);
    if (status == LC_OK) status = hal->read_gyroscope(hal->context, raw.gyroscope);
    if (status == LC_OK) status = hal->read_compass(hal->context, &compass);
    if (status != LC_OK) return status;
    raw.heading = compass.heading;
    raw.pitch = compass.pitch;
    raw.roll = compass.roll;
    /* The magnetometer of a new reading (or of the one held at the first pulse). */
    if (node_needs_magnetometer(settings) && (compass.is_new || !state->has_magnetometer)) {
        int16_t counts[3];
        status = hal->read_magnetometer(hal->context, counts);
        if (status != LC_OK) return status;
        memcpy(state->magnetometer, counts, sizeof counts);
        state->has_magnetometer = true;
    }
    memcpy(raw.magnetometer, state->magnetometer, sizeof raw.magnetometer);

    lc_onbody_packet packet = raw;
    if (settings->version == LC_NODE_PACKET_V1 || settings->version == LC_NODE_PACKET_V3) {
        if (settings->version == LC_NODE_PACKET_V3) packet.kind = LC_ONBODY_V3;
        else memset(packet.magnetometer, 0, sizeof packet.magnetometer);
        if (!compass.is_new) {
            memset(packet.magnetometer, 0, sizeof packet.magnetometer);
            packet.kind = LC_ONBODY_V1_HALF;
            packet.heading = 0;
            packet.pitch = 0;
            packet.roll = 0;
        }
    } else {
        lc_imu_sample si;
        status = lc_onbody_to_si(&raw, &settings->scales, &si);
        if (status != LC_OK) return status;
        /* The calibrated samples feed the method only; the packet is built from si as read. */
        double rate[3];
        lc_node_calibration_apply_gyroscope(&settings->calibration, si.gyroscope, rate);
        lc_thesis_state next = state->thesis;
        lc_fusion_state next_fusion = state->fusion;
        lc_quat q;
        if (settings->filter == LC_NODE_FILTER_FUSION) {
            double field[3];
            for (int i = 0; i < 3; i++)
                field[i] = (double)state->magnetometer[i] * LC_MAGNETOMETER_UT_PER_COUNT;
            lc_node_calibration_apply_magnetometer(&settings->calibration, field, field);
            double force[3];
            lc_node_calibration_apply_accelerometer(&settings->calibration, si.accelerometer, force);
            lc_quat q_magnetic;
            status = lc_fusion_update(&settings->fusion, &next_fusion, rate, force, field,
                                      1.0 / settings->sync_rate_hz, &q_magnetic);
            if (status != LC_OK) return status;
            double half = 0.5 * settings->declination_rad;
            lc_quat turn = {cos(half), 0.0, 0.0, sin(half)};
            q = lc_quat_normalize(lc_quat_multiply(turn, q_magnetic));
        } else {
            double hpr[3] = {si.heading, si.pitch, si.roll};
            /* Before the first new reading the node starts from the one held. */
            bool use_compass = compass.is_new || !state->thesis.orientation_known;
            status = lc_thesis_update(&settings->thesis, &next, rate, use_compass ? hpr : NULL,
                                      1.0 / settings->sync_rate_hz, &q);
            if (status != LC_OK) return status;
        }
        si.quaternion[0] = q.w;
        si.quaternion[1] = q.x;
        si.quaternion[2] = q.y;
        si.quaternion[3] = q.z;
        si.has_quaternion = true;
        status = lc_onbody_from_si(&si, settings->id, LC_ONBODY_V2, &settings->scales, false,
                                   &packet);
        if (status != LC_OK) return status;
        /* The accelerometer goes out as read, not through a round trip to SI. */
        memcpy(packet.accelerometer, raw.accelerometer, sizeof packet.accelerometer);
        state->thesis = next;
        state->fusion = next_fusion;
        state->orientation = q;
    }
    size_t written = 0;
    status = lc_onbody_encode(&packet, state->packet, sizeof state->packet, &written);
    if (status != LC_OK) return status;
    state->packet_length = (uint8_t)written;
    state->packet_kind = packet.kind;
    return LC_OK;
}

lc_status lc_node_on_sync(const lc_node_settings *settings, lc_node_state *state,
                          const lc_node_hal *hal, const uint8_t *data, size_t length)
{
    if (!settings || !state || !hal || (!data && length > 0)) return LC_ERR_ARGUMENT;
    if (state->phase == LC_NODE_OFF) return LC_ERR_ARGUMENT;
    lc_sync_message message;
    lc_status status = lc_sync_decode(data, length, &message);
    if (status != LC_OK) {
        state->counters.bad_syncs++;
        return status;
    }
    state->counters.syncs++;
    state->last_sequence = message.sequence;
    if (!node_apply_late_policy(settings, state, hal, true)) return LC_OK;
    state->sync_time_us = hal->clock_us(hal->context);
    status = node_build_packet(settings, state, hal);
    if (status != LC_OK) {
        state->counters.sensor_errors++;
        state->counters.dropped++;
        state->packet_length = 0;
        state->phase = LC_NODE_SLAVE_WAITING;
        return status;
    }
    state->packet_late = false;
    state->attempts = 0;
    state->phase = LC_NODE_READY;
    return LC_OK;
}

/* Acts on the outcome of a write of the current packet. */
static void node_handle_result(const lc_node_settings *settings, lc_node_state *state,
                               const lc_node_hal *hal, lc_i2c_result result)
{
    switch (result) {
    case LC_I2C_PENDING:
        state->phase = LC_NODE_SENDING;
        return;
    case LC_I2C_DONE: {
        lc_node_counters *c = &state->counters;
        c->sent++;
        if (state->packet_kind == LC_ONBODY_V1_FULL) c->full_packets++;
        else if (state->packet_kind == LC_ONBODY_V1_HALF) c->half_packets++;
        else if (state->packet_kind == LC_ONBODY_V3) c->v3_packets++;
        else c->v2_packets++;
        if (state->packet_late) c->late++;
        uint64_t now = hal->clock_us(hal->context);
        uint64_t latency = now >= state->sync_time_us ? now - state->sync_time_us : 0;
        if (latency > c->max_latency_us) c->max_latency_us = latency;
        node_release(state, hal);
        return;
    }
    case LC_I2C_ARBITRATION_LOST:
        state->counters.arbitration_lost++;
        hal->i2c_set_mode(hal->context, LC_I2C_SLAVE);
        state->phase = LC_NODE_READY;
        return;
    case LC_I2C_NACK:
    case LC_I2C_BUS_ERROR:
    default:
        state->counters.nacks++;
        state->attempts++;
        if (state->attempts >= settings->max_write_attempts) {
            state->counters.dropped++;
            node_release(state, hal);
            return;
        }
        hal->i2c_set_mode(hal->context, LC_I2C_SLAVE);
        state->phase = LC_NODE_READY;
        return;
    }
}

lc_status lc_node_poll(const lc_node_settings *settings, lc_node_state *state,
                       const lc_node_hal *hal)
{
    if (!settings || !state || !hal) return LC_ERR_ARGUMENT;
    if (state->phase != LC_NODE_READY) return LC_OK;
    hal->i2c_set_mode(hal->context, LC_I2C_MASTER);
    lc_i2c_result result =
        hal->i2c_master_write(hal->context, LC_BRIDGE_I2C_ADDRESS, state->packet,
                              state->packet_length);
    node_handle_result(settings, state, hal, result);
    return LC_OK;
}

lc_status lc_node_on_write_complete(const lc_node_settings *settings, lc_node_state *state,
                                    const lc_node_hal *hal, lc_i2c_result result)
{
    if (!settings || !state || !hal) return LC_ERR_ARGUMENT;
    if (state->phase != LC_NODE_SENDING || result == LC_I2C_PENDING) return LC_ERR_ARGUMENT;
    node_handle_result(settings, state, hal, result);
    return LC_OK;
}

lc_status lc_node_period_boundary(const lc_node_settings *settings, lc_node_state *state,
                                  const lc_node_hal *hal)
{
    if (!settings || !state || !hal) return LC_ERR_ARGUMENT;
    /* No pulse to sample: a delayed packet only becomes late. */
    (void)node_apply_late_policy(settings, state, hal, false);
    return LC_OK;
}
