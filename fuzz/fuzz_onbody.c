/*
 * lc_onbody_decode (v1 full, v1 half, v2, v3): status against an independent
 * reading of docs/protocol.md sections 1-2 and 8, a zeroed packet on failure, and
 * for an accepted packet fields in their legal ranges and a re-encoding that
 * is byte for byte the input (the layouts have no free bits).
 */
#include <math.h>
#include <string.h>

#include "fuzz_common.h"
#include "loomcap/onbody.h"

static int same_packet(const lc_onbody_packet *a, const lc_onbody_packet *b)
{
    if (a->kind != b->kind || a->id != b->id || a->heading != b->heading || a->pitch != b->pitch ||
        a->roll != b->roll)
        return 0;
    for (int i = 0; i < 3; i++)
        if (a->gyroscope[i] != b->gyroscope[i] || a->accelerometer[i] != b->accelerometer[i])
            return 0;
    for (int i = 0; i < 4; i++)
        if (a->quaternion[i] != b->quaternion[i]) return 0;
    for (int i = 0; i < 3; i++)
        if (a->magnetometer[i] != b->magnetometer[i]) return 0;
    return 1;
}

static int16_t be_i16(const uint8_t *p)
{
    long v = (long)fuzz_be16(p);
    return (int16_t)(v >= 32768 ? v - 65536 : v);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    lc_onbody_packet packet;
    memset(&packet, 0xA5, sizeof packet);
    lc_status status = lc_onbody_decode(data, size, &packet);

    if (size != LC_ONBODY_V1_FULL_SIZE && size != LC_ONBODY_V1_HALF_SIZE &&
        size != LC_ONBODY_V2_SIZE && size != LC_ONBODY_V3_SIZE) {
        FUZZ_CHECK(status == LC_ERR_LENGTH);
    } else {
        FUZZ_CHECK(status == LC_OK || status == LC_ERR_RESERVED || status == LC_ERR_RANGE ||
                   status == LC_ERR_NORM);
    }
    if (status != LC_OK) {
        lc_onbody_packet zero;
        memset(&zero, 0, sizeof zero);
        FUZZ_CHECK(memcmp(&packet, &zero, sizeof packet) == 0);
        if (status == LC_ERR_RESERVED) FUZZ_CHECK(size != LC_ONBODY_V2_SIZE && (data[4] & 0xC0u));
        if (size == 0) return 0;
    }

    /* Independent legality from the raw bytes. */
    int legal = 0;
    if (size == LC_ONBODY_V1_FULL_SIZE || size == LC_ONBODY_V1_HALF_SIZE ||
        size == LC_ONBODY_V3_SIZE) {
        legal = data[0] >= LC_NODE_ID_MIN && data[0] <= LC_NODE_ID_MAX && (data[4] & 0xC0u) == 0;
        for (int i = 0; i < 3; i++) {
            int16_t a = be_i16(data + 5 + 2 * i);
            legal = legal && a >= LC_ACCEL_COUNT_MIN && a <= LC_ACCEL_COUNT_MAX;
        }
        if (size == LC_ONBODY_V3_SIZE) {
            for (int i = 0; i < 3; i++) {
                int16_t m = be_i16(data + 17 + 2 * i);
                legal = legal && m >= -2000 && m <= 2000;
            }
        }
        if (size == LC_ONBODY_V1_FULL_SIZE || size == LC_ONBODY_V3_SIZE) {
            uint16_t heading = fuzz_be16(data + 11);
            int16_t pitch = be_i16(data + 13), roll = be_i16(data + 15);
            legal = legal && heading <= LC_HEADING_MAX && pitch >= -LC_PITCH_LIMIT &&
                    pitch <= LC_PITCH_LIMIT && roll >= -LC_ROLL_LIMIT && roll <= LC_ROLL_LIMIT;
        }
    } else if (size == LC_ONBODY_V2_SIZE) {
        legal = data[0] >= LC_NODE_ID_MIN && data[0] <= LC_NODE_ID_MAX;
        double n2 = 0.0;
        for (int i = 0; i < 4; i++) {
            int16_t q = be_i16(data + 1 + 2 * i);
            legal = legal && q >= -16384 && q <= 16384;
            n2 += ((double)q / 16384.0) * ((double)q / 16384.0);
        }
        for (int i = 0; i < 3; i++) {
            int16_t a = be_i16(data + 9 + 2 * i);
            legal = legal && a >= LC_ACCEL_COUNT_MIN && a <= LC_ACCEL_COUNT_MAX;
        }
        legal = legal && fabs(n2 - 1.0) <= 0.02;
    }
    FUZZ_CHECK(legal == (status == LC_OK));

    lc_onbody_packet unpacked;
    lc_status unpack_status = lc_onbody_unpack(data, size, &unpacked);
    FUZZ_CHECK(unpack_status == (status == LC_ERR_LENGTH ? LC_ERR_LENGTH : LC_OK));
    if (unpack_status == LC_OK && status != LC_ERR_RESERVED) {
        lc_onbody_problem problem = lc_onbody_diagnose(&unpacked);
        FUZZ_CHECK(problem.status == lc_onbody_validate(&unpacked));
        FUZZ_CHECK((problem.field == NULL) == (problem.status == LC_OK));
        FUZZ_CHECK(problem.status == status);
    }
    if (status != LC_OK) return 0;

    FUZZ_CHECK(same_packet(&packet, &unpacked));
    FUZZ_CHECK(lc_onbody_size(packet.kind) == size);
    for (int i = 0; i < 3; i++) FUZZ_CHECK(packet.gyroscope[i] <= LC_GYRO_COUNT_MAX);
    if (packet.kind != LC_ONBODY_V1_FULL && packet.kind != LC_ONBODY_V3)
        FUZZ_CHECK(packet.heading == 0 && packet.pitch == 0 && packet.roll == 0);
    if (packet.kind != LC_ONBODY_V3)
        for (int i = 0; i < 3; i++) FUZZ_CHECK(packet.magnetometer[i] == 0);
    if (packet.kind == LC_ONBODY_V2)
        for (int i = 0; i < 3; i++) FUZZ_CHECK(packet.gyroscope[i] == 0);
    else
        for (int i = 0; i < 4; i++) FUZZ_CHECK(packet.quaternion[i] == 0);

    uint8_t out[LC_ONBODY_MAX_SIZE + 4];
    size_t written = 0;
    FUZZ_CHECK(lc_onbody_encode(&packet, out, sizeof out, &written) == LC_OK);
    FUZZ_CHECK(written == size && memcmp(out, data, size) == 0);
    FUZZ_CHECK(lc_onbody_encode(&packet, out, size - 1, &written) == LC_ERR_LENGTH);

    lc_node_scales scales = lc_node_scales_default();
    lc_imu_sample sample;
    FUZZ_CHECK(lc_onbody_to_si(&packet, &scales, &sample) == LC_OK);
    FUZZ_CHECK(sample.has_compass == (packet.kind == LC_ONBODY_V1_FULL || packet.kind == LC_ONBODY_V3));
    FUZZ_CHECK(sample.has_quaternion == (packet.kind == LC_ONBODY_V2));
    FUZZ_CHECK(sample.has_magnetometer == (packet.kind == LC_ONBODY_V3));
    if (sample.has_magnetometer)
        for (int i = 0; i < 3; i++) FUZZ_CHECK(fabs(sample.magnetometer[i]) <= 200.0);
    if (sample.has_compass) FUZZ_CHECK(sample.heading >= 0.0 && sample.heading < 6.283185307179586);
    return 0;
}
