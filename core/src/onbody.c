#include "loomcap/onbody.h"

#include <math.h>
#include <string.h>

#include "loomcap/quaternion.h"

/* pi / 1800: radians per tenth of a degree (the HMC6343 output unit). */
#define TENTH_DEGREE_RAD (3.14159265358979323846 / 1800.0)

/* Bits 7..6 of the G byte carry nothing and must be zero. */
#define G_RESERVED_MASK 0xC0u

static uint16_t read_u16(const uint8_t *p)
{
    return (uint16_t)(((unsigned)p[0] << 8) | (unsigned)p[1]);
}

static int16_t read_i16(const uint8_t *p)
{
    /* Two's complement without implementation-defined conversion. */
    uint16_t u = read_u16(p);
    return u < 0x8000u ? (int16_t)u : (int16_t)(-(int32_t)(0x10000u - (uint32_t)u));
}

static void write_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v >> 8);
    p[1] = (uint8_t)(v & 0xFFu);
}

static void write_i16(uint8_t *p, int16_t v)
{
    write_u16(p, (uint16_t)((uint32_t)(int32_t)v & 0xFFFFu));
}

size_t lc_onbody_size(lc_onbody_kind kind)
{
    switch (kind) {
    case LC_ONBODY_V1_FULL: return LC_ONBODY_V1_FULL_SIZE;
    case LC_ONBODY_V1_HALF: return LC_ONBODY_V1_HALF_SIZE;
    case LC_ONBODY_V2: return LC_ONBODY_V2_SIZE;
    case LC_ONBODY_V3: return LC_ONBODY_V3_SIZE;
    }
    return 0;
}

lc_status lc_onbody_kind_from_size(size_t length, lc_onbody_kind *kind)
{
    if (!kind) return LC_ERR_ARGUMENT;
    switch (length) {
    case LC_ONBODY_V1_FULL_SIZE: *kind = LC_ONBODY_V1_FULL; return LC_OK;
    case LC_ONBODY_V1_HALF_SIZE: *kind = LC_ONBODY_V1_HALF; return LC_OK;
    case LC_ONBODY_V2_SIZE: *kind = LC_ONBODY_V2; return LC_OK;
    case LC_ONBODY_V3_SIZE: *kind = LC_ONBODY_V3; return LC_OK;
    default: return LC_ERR_LENGTH;
    }
}

static bool id_is_legal(unsigned id)
{
    return id >= LC_NODE_ID_MIN && id <= LC_NODE_ID_MAX;
}

static const char *const gyroscope_names[3] = {"gyroscope[0]", "gyroscope[1]", "gyroscope[2]"};
static const char *const accelerometer_names[3] = {"accelerometer[0]", "accelerometer[1]",
                                                   "accelerometer[2]"};
static const char *const magnetometer_names[3] = {"magnetometer[0]", "magnetometer[1]",
                                                  "magnetometer[2]"};
static const char *const quaternion_names[4] = {"quaternion[0]", "quaternion[1]", "quaternion[2]",
                                                "quaternion[3]"};

static lc_onbody_problem problem(lc_status status, const char *field, long value)
{
    lc_onbody_problem p = {status, field, value};
    return p;
}

lc_onbody_problem lc_onbody_diagnose(const lc_onbody_packet *packet)
{
    if (!packet) return problem(LC_ERR_ARGUMENT, "packet", 0);
    if (lc_onbody_size(packet->kind) == 0) return problem(LC_ERR_VERSION, "kind", (long)packet->kind);
    if (!id_is_legal(packet->id)) return problem(LC_ERR_RANGE, "id", packet->id);
    for (int i = 0; i < 3; i++) {
        int16_t a = packet->accelerometer[i];
        if (a < LC_ACCEL_COUNT_MIN || a > LC_ACCEL_COUNT_MAX)
            return problem(LC_ERR_RANGE, accelerometer_names[i], a);
    }
    if (packet->kind == LC_ONBODY_V2) {
        for (int i = 0; i < 4; i++) {
            int16_t c = packet->quaternion[i];
            if (c < -LC_Q14_ONE || c > LC_Q14_ONE) return problem(LC_ERR_RANGE, quaternion_names[i], c);
        }
        lc_status status = lc_q14_validate(packet->quaternion);
        if (status != LC_OK) return problem(status, "quaternion norm", 0);
        return problem(LC_OK, NULL, 0);
    }
    for (int i = 0; i < 3; i++)
        if (packet->gyroscope[i] > LC_GYRO_COUNT_MAX)
            return problem(LC_ERR_RANGE, gyroscope_names[i], packet->gyroscope[i]);
    if (packet->kind == LC_ONBODY_V1_FULL || packet->kind == LC_ONBODY_V3) {
        if (packet->heading > LC_HEADING_MAX) return problem(LC_ERR_RANGE, "heading", packet->heading);
        if (packet->pitch < -LC_PITCH_LIMIT || packet->pitch > LC_PITCH_LIMIT)
            return problem(LC_ERR_RANGE, "pitch", packet->pitch);
        if (packet->roll < -LC_ROLL_LIMIT || packet->roll > LC_ROLL_LIMIT)
            return problem(LC_ERR_RANGE, "roll", packet->roll);
    }
    if (packet->kind == LC_ONBODY_V3) {
        for (int i = 0; i < 3; i++) {
            int16_t m = packet->magnetometer[i];
            if (m < -LC_MAGNETOMETER_COUNT_LIMIT || m > LC_MAGNETOMETER_COUNT_LIMIT)
                return problem(LC_ERR_RANGE, magnetometer_names[i], m);
        }
    }
    return problem(LC_OK, NULL, 0);
}

lc_status lc_onbody_validate(const lc_onbody_packet *packet)
{
    return lc_onbody_diagnose(packet).status;
}

lc_status lc_onbody_encode(const lc_onbody_packet *packet, uint8_t *out, size_t capacity,
                           size_t *written)
{
    if (!packet || !out || !written) return LC_ERR_ARGUMENT;
    lc_status status = lc_onbody_validate(packet);
    if (status != LC_OK) return status;
    size_t size = lc_onbody_size(packet->kind);
    if (capacity < size) return LC_ERR_LENGTH;

    out[0] = packet->id;
    if (packet->kind == LC_ONBODY_V2) {
        for (int i = 0; i < 4; i++) write_i16(out + 1 + 2 * i, packet->quaternion[i]);
        for (int i = 0; i < 3; i++) write_i16(out + 9 + 2 * i, packet->accelerometer[i]);
    } else {
        const uint16_t *g = packet->gyroscope;
        out[1] = (uint8_t)(g[0] & 0xFFu);
        out[2] = (uint8_t)(g[1] & 0xFFu);
        out[3] = (uint8_t)(g[2] & 0xFFu);
        out[4] = (uint8_t)(((g[0] >> 8) << 4) | ((g[1] >> 8) << 2) | (g[2] >> 8));
        for (int i = 0; i < 3; i++) write_i16(out + 5 + 2 * i, packet->accelerometer[i]);
        if (packet->kind == LC_ONBODY_V1_FULL || packet->kind == LC_ONBODY_V3) {
            write_u16(out + 11, packet->heading);
            write_i16(out + 13, packet->pitch);
            write_i16(out + 15, packet->roll);
        }
        if (packet->kind == LC_ONBODY_V3)
            for (int i = 0; i < 3; i++) write_i16(out + 17 + 2 * i, packet->magnetometer[i]);
    }
    *written = size;
    return LC_OK;
}

lc_status lc_onbody_unpack(const uint8_t *data, size_t length, lc_onbody_packet *packet)
{
    if (!packet) return LC_ERR_ARGUMENT;
    memset(packet, 0, sizeof *packet);
    if (!data) return LC_ERR_ARGUMENT;
    lc_onbody_kind kind;
    lc_status status = lc_onbody_kind_from_size(length, &kind);
    if (status != LC_OK) return status;
    packet->kind = kind;
    packet->id = data[0];
    if (kind == LC_ONBODY_V2) {
        for (int i = 0; i < 4; i++) packet->quaternion[i] = read_i16(data + 1 + 2 * i);
        for (int i = 0; i < 3; i++) packet->accelerometer[i] = read_i16(data + 9 + 2 * i);
        return LC_OK;
    }
    unsigned g = data[4];
    packet->gyroscope[0] = (uint16_t)(data[1] | ((g >> 4) & 3u) << 8);
    packet->gyroscope[1] = (uint16_t)(data[2] | ((g >> 2) & 3u) << 8);
    packet->gyroscope[2] = (uint16_t)(data[3] | (g & 3u) << 8);
    for (int i = 0; i < 3; i++) packet->accelerometer[i] = read_i16(data + 5 + 2 * i);
    if (kind == LC_ONBODY_V1_FULL || kind == LC_ONBODY_V3) {
        packet->heading = read_u16(data + 11);
        packet->pitch = read_i16(data + 13);
        packet->roll = read_i16(data + 15);
    }
    if (kind == LC_ONBODY_V3)
        for (int i = 0; i < 3; i++) packet->magnetometer[i] = read_i16(data + 17 + 2 * i);
    return LC_OK;
}

lc_status lc_onbody_decode(const uint8_t *data, size_t length, lc_onbody_packet *packet)
{
    if (!packet) return LC_ERR_ARGUMENT;
    lc_onbody_packet p;
    lc_status status = lc_onbody_unpack(data, length, &p);
    memset(packet, 0, sizeof *packet);
    if (status != LC_OK) return status;
    if (p.kind != LC_ONBODY_V2 && (data[4] & G_RESERVED_MASK)) return LC_ERR_RESERVED;
    status = lc_onbody_validate(&p);
    if (status != LC_OK) return status;
    *packet = p;
    return LC_OK;
}

/* ---- Sync message -------------------------------------------------------- */

lc_status lc_sync_encode(const lc_sync_message *message, uint8_t *out, size_t capacity,
                         size_t *written)
{
    if (!message || !out || !written) return LC_ERR_ARGUMENT;
    if (!id_is_legal(message->timer_address)) return LC_ERR_RANGE;
    if (capacity < LC_SYNC_MESSAGE_SIZE) return LC_ERR_LENGTH;
    out[0] = (uint8_t)(((unsigned)message->timer_address << 1) | 1u);
    out[1] = message->sequence;
    *written = LC_SYNC_MESSAGE_SIZE;
    return LC_OK;
}

lc_status lc_sync_decode(const uint8_t *data, size_t length, lc_sync_message *message)
{
    if (!message) return LC_ERR_ARGUMENT;
    memset(message, 0, sizeof *message);
    if (!data) return LC_ERR_ARGUMENT;
    if (length != LC_SYNC_MESSAGE_SIZE) return LC_ERR_LENGTH;
    if ((data[0] & 1u) == 0) return LC_ERR_RESERVED;
    uint8_t address = (uint8_t)(data[0] >> 1);
    if (!id_is_legal(address)) return LC_ERR_RANGE;
    message->timer_address = address;
    message->sequence = data[1];
    return LC_OK;
}

/* ---- Node scales --------------------------------------------------------- */

static bool positive_finite(double x)
{
    return isfinite(x) && x > 0.0;
}

lc_node_scales lc_node_scales_default(void)
{
    lc_node_scales s;
    lc_status status = lc_node_scales_from_datasheet(
        LC_NODE_ADC_REFERENCE_VOLTS, LC_NODE_ADC_BITS, LC_LPR530AL_VOLTS_PER_RAD_S,
        LC_LPR530AL_ZERO_RATE_VOLTS, LC_ADXL345_G_PER_COUNT, &s);
    (void)status; /* the constants are legal: covered by test_onbody */
    return s;
}

lc_status lc_node_scales_from_datasheet(double adc_reference_volts, unsigned adc_bits,
                                        double gyroscope_volts_per_rad_s,
                                        double gyroscope_zero_rate_volts,
                                        double accelerometer_g_per_count,
                                        lc_node_scales *scales)
{
    if (!scales) return LC_ERR_ARGUMENT;
    if (!positive_finite(adc_reference_volts) || adc_bits < 1 || adc_bits > 10 ||
        !positive_finite(gyroscope_volts_per_rad_s) || !isfinite(gyroscope_zero_rate_volts) ||
        gyroscope_zero_rate_volts < 0.0 || gyroscope_zero_rate_volts > adc_reference_volts ||
        !positive_finite(accelerometer_g_per_count))
        return LC_ERR_CONFIG;
    double codes = (double)(1u << adc_bits);       /* 1 LSB = reference / 2^bits */
    double volts_per_count = adc_reference_volts / codes;
    lc_node_scales s;
    s.accelerometer_scale = accelerometer_g_per_count * LC_STANDARD_GRAVITY;
    s.gyroscope_count_max = (uint16_t)((1u << adc_bits) - 1u);
    for (int i = 0; i < 3; i++) {
        s.gyroscope_zero[i] = gyroscope_zero_rate_volts / volts_per_count;
        s.gyroscope_scale[i] = volts_per_count / gyroscope_volts_per_rad_s;
    }
    /* A zero-rate level at the reference itself maps just above the top code. */
    for (int i = 0; i < 3; i++)
        if (s.gyroscope_zero[i] > (double)s.gyroscope_count_max)
            s.gyroscope_zero[i] = (double)s.gyroscope_count_max;
    if (lc_node_scales_validate(&s) != LC_OK) return LC_ERR_CONFIG;
    *scales = s;
    return LC_OK;
}

lc_status lc_node_scales_validate(const lc_node_scales *scales)
{
    if (!scales) return LC_ERR_ARGUMENT;
    if (!positive_finite(scales->accelerometer_scale)) return LC_ERR_CONFIG;
    if (scales->gyroscope_count_max < 1 || scales->gyroscope_count_max > LC_GYRO_COUNT_MAX)
        return LC_ERR_CONFIG;
    for (int i = 0; i < 3; i++) {
        double z = scales->gyroscope_zero[i];
        if (!isfinite(z) || z < 0.0 || z > (double)scales->gyroscope_count_max) return LC_ERR_CONFIG;
        if (!positive_finite(scales->gyroscope_scale[i])) return LC_ERR_CONFIG;
    }
    return LC_OK;
}

/* ---- Conversions --------------------------------------------------------- */

static void sample_clear(lc_imu_sample *sample)
{
    const double nan = (double)NAN;
    for (int i = 0; i < 3; i++)
        sample->accelerometer[i] = sample->gyroscope[i] = sample->magnetometer[i] = nan;
    sample->heading = sample->pitch = sample->roll = nan;
    for (int i = 0; i < 4; i++) sample->quaternion[i] = nan;
    sample->has_gyroscope = sample->has_compass = sample->has_quaternion = false;
    sample->has_magnetometer = false;
}

lc_status lc_onbody_to_si(const lc_onbody_packet *packet, const lc_node_scales *scales,
                          lc_imu_sample *sample)
{
    if (!sample) return LC_ERR_ARGUMENT;
    sample_clear(sample);
    if (!packet || !scales) return LC_ERR_ARGUMENT;
    lc_status status = lc_onbody_validate(packet);
    if (status != LC_OK) return status;
    status = lc_node_scales_validate(scales);
    if (status != LC_OK) return status;

    for (int i = 0; i < 3; i++)
        sample->accelerometer[i] = (double)packet->accelerometer[i] * scales->accelerometer_scale;
    if (packet->kind == LC_ONBODY_V2) {
        for (int i = 0; i < 4; i++)
            sample->quaternion[i] = (double)packet->quaternion[i] / (double)LC_Q14_ONE;
        sample->has_quaternion = true;
        return LC_OK;
    }
    for (int i = 0; i < 3; i++)
        sample->gyroscope[i] =
            ((double)packet->gyroscope[i] - scales->gyroscope_zero[i]) * scales->gyroscope_scale[i];
    sample->has_gyroscope = true;
    if (packet->kind == LC_ONBODY_V3) {
        for (int i = 0; i < 3; i++)
            sample->magnetometer[i] = (double)packet->magnetometer[i] * LC_MAGNETOMETER_UT_PER_COUNT;
        sample->has_magnetometer = true;
    }
    if (packet->kind == LC_ONBODY_V1_FULL || packet->kind == LC_ONBODY_V3) {
        unsigned heading = packet->heading % (unsigned)LC_HEADING_MAX; /* 3600 is 0 */
        sample->heading = (double)heading * TENTH_DEGREE_RAD;
        sample->pitch = (double)packet->pitch * TENTH_DEGREE_RAD;
        sample->roll = (double)packet->roll * TENTH_DEGREE_RAD;
        sample->has_compass = true;
    }
    return LC_OK;
}

/* Rounds value to the nearest integer and places it in [low, high]: clamped
 * when saturating, else LC_ERR_RANGE. NaN is always LC_ERR_RANGE. */
static lc_status quantise(double value, long low, long high, bool saturate, long *out)
{
    if (isnan(value)) return LC_ERR_RANGE;
    double r = round(value);
    if (r < (double)low) {
        if (!saturate) return LC_ERR_RANGE;
        r = (double)low;
    } else if (r > (double)high) {
        if (!saturate) return LC_ERR_RANGE;
        r = (double)high;
    }
    *out = (long)r;
    return LC_OK;
}

lc_status lc_onbody_from_si(const lc_imu_sample *sample, uint8_t id, lc_onbody_kind kind,
                            const lc_node_scales *scales, bool saturate, lc_onbody_packet *packet)
{
    if (!packet) return LC_ERR_ARGUMENT;
    memset(packet, 0, sizeof *packet);
    if (!sample || !scales) return LC_ERR_ARGUMENT;
    if (lc_onbody_size(kind) == 0) return LC_ERR_VERSION;
    lc_status status = lc_node_scales_validate(scales);
    if (status != LC_OK) return status;
    if (!id_is_legal(id)) return LC_ERR_RANGE;
    bool compass_kind = kind == LC_ONBODY_V1_FULL || kind == LC_ONBODY_V3;
    if (kind == LC_ONBODY_V2 ? !sample->has_quaternion
                             : !sample->has_gyroscope || (compass_kind && !sample->has_compass) ||
                                   (kind == LC_ONBODY_V3 && !sample->has_magnetometer))
        return LC_ERR_ARGUMENT;

    lc_onbody_packet p;
    memset(&p, 0, sizeof p);
    p.kind = kind;
    p.id = id;
    long v;
    for (int i = 0; i < 3; i++) {
        status = quantise(sample->accelerometer[i] / scales->accelerometer_scale,
                          LC_ACCEL_COUNT_MIN, LC_ACCEL_COUNT_MAX, saturate, &v);
        if (status != LC_OK) return status;
        p.accelerometer[i] = (int16_t)v;
    }
    if (kind == LC_ONBODY_V2) {
        lc_quat q = {sample->quaternion[0], sample->quaternion[1], sample->quaternion[2],
                     sample->quaternion[3]};
        status = lc_q14_from_quat(q, p.quaternion);
        if (status != LC_OK) return status;
    } else {
        for (int i = 0; i < 3; i++) {
            double count = scales->gyroscope_zero[i] + sample->gyroscope[i] / scales->gyroscope_scale[i];
            status = quantise(count, 0, scales->gyroscope_count_max, saturate, &v);
            if (status != LC_OK) return status;
            p.gyroscope[i] = (uint16_t)v;
        }
        if (kind == LC_ONBODY_V3) {
            for (int i = 0; i < 3; i++) {
                status = quantise(sample->magnetometer[i] / LC_MAGNETOMETER_UT_PER_COUNT,
                                  -LC_MAGNETOMETER_COUNT_LIMIT, LC_MAGNETOMETER_COUNT_LIMIT,
                                  saturate, &v);
                if (status != LC_OK) return status;
                p.magnetometer[i] = (int16_t)v;
            }
        }
        if (compass_kind) {
            if (!isfinite(sample->heading)) return LC_ERR_RANGE;
            /* Wrap in radians first so that huge angles keep their precision. */
            double turn = 2.0 * 3.14159265358979323846;
            double h = fmod(sample->heading, turn);
            if (h < 0.0) h += turn;
            long tenths = (long)round(h / TENTH_DEGREE_RAD) % LC_HEADING_MAX;
            p.heading = (uint16_t)tenths;
            status = quantise(sample->pitch / TENTH_DEGREE_RAD, -LC_PITCH_LIMIT, LC_PITCH_LIMIT,
                              saturate, &v);
            if (status != LC_OK) return status;
            p.pitch = (int16_t)v;
            status = quantise(sample->roll / TENTH_DEGREE_RAD, -LC_ROLL_LIMIT, LC_ROLL_LIMIT,
                              saturate, &v);
            if (status != LC_OK) return status;
            p.roll = (int16_t)v;
        }
    }
    status = lc_onbody_validate(&p);
    if (status != LC_OK) return status;
    *packet = p;
    return LC_OK;
}

/* ---- The sync clock -------------------------------------------------------------------------- */

void lc_sync_clock_init(lc_sync_clock *clock)
{
    if (!clock) return;
    clock->sample = 0;
    clock->syncs = 0;
    clock->missed_syncs = 0;
    clock->last_sequence = 0;
    clock->have_sequence = false;
}

void lc_sync_clock_pulse(lc_sync_clock *clock, uint8_t sequence)
{
    if (!clock) return;
    uint64_t advance = 1;
    if (clock->have_sequence) {
        /* The sequence increments by one per pulse modulo 256: a difference
         * of k means k - 1 pulses were missed; 0 means a whole lap of 256. */
        unsigned gap = (unsigned)(uint8_t)(sequence - clock->last_sequence);
        advance = gap == 0 ? 256u : gap;
    }
    clock->missed_syncs += advance - 1;
    clock->sample += advance;
    clock->syncs++;
    clock->have_sequence = true;
    clock->last_sequence = sequence;
}
