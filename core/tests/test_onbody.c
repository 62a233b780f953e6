/*
 * On-body packet codec, sync message, node scales and SI conversions.
 *
 * Oracles: the golden vectors (some hand-computed, see golden_vectors.txt),
 * an independent bit-at-a-time packer written from docs/protocol.md section 1
 * below, and values hand-computed from the datasheet formulas.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "golden.h"
#include "harness.h"
#include "loomcap/onbody.h"
#include "loomcap/quaternion.h"

#define PI 3.14159265358979323846

static long long field(const golden_vector *v, const char *key)
{
    int found = 0;
    long long value = golden_int(v, key, &found);
    if (!found) {
        fprintf(stderr, "golden line %d: missing %s\n", v->line, key);
        lc_test_failures++;
    }
    return value;
}

/* ---- Independent reference packer: a big-endian bit writer ---------------- */

typedef struct bit_writer {
    uint8_t bytes[LC_ONBODY_MAX_SIZE];
    size_t bit;
} bit_writer;

static void put_bits(bit_writer *w, uint32_t value, unsigned bits)
{
    for (unsigned i = bits; i-- > 0;) {
        if ((value >> i) & 1u) w->bytes[w->bit / 8] |= (uint8_t)(0x80u >> (w->bit % 8));
        w->bit++;
    }
}

/* Lays the packet out field by field as section 1 and 2 of the protocol
 * describe it; signed values as 16-bit two's complement. */
static size_t reference_pack(const lc_onbody_packet *p, uint8_t *out)
{
    bit_writer w;
    memset(&w, 0, sizeof w);
    put_bits(&w, p->id, 8);
    if (p->kind == LC_ONBODY_V2) {
        for (int i = 0; i < 4; i++) put_bits(&w, (uint32_t)(p->quaternion[i] + 65536) % 65536u, 16);
    } else {
        for (int i = 0; i < 3; i++) put_bits(&w, p->gyroscope[i] % 256u, 8);
        put_bits(&w, 0, 2);
        for (int i = 0; i < 3; i++) put_bits(&w, p->gyroscope[i] / 256u, 2);
    }
    for (int i = 0; i < 3; i++) put_bits(&w, (uint32_t)(p->accelerometer[i] + 65536) % 65536u, 16);
    if (p->kind == LC_ONBODY_V1_FULL || p->kind == LC_ONBODY_V3) {
        put_bits(&w, p->heading, 16);
        put_bits(&w, (uint32_t)(p->pitch + 65536) % 65536u, 16);
        put_bits(&w, (uint32_t)(p->roll + 65536) % 65536u, 16);
    }
    if (p->kind == LC_ONBODY_V3)
        for (int i = 0; i < 3; i++) put_bits(&w, (uint32_t)(p->magnetometer[i] + 65536) % 65536u, 16);
    memcpy(out, w.bytes, w.bit / 8);
    return w.bit / 8;
}

static int packets_equal(const lc_onbody_packet *a, const lc_onbody_packet *b)
{
    if (a->kind != b->kind || a->id != b->id) return 0;
    for (int i = 0; i < 3; i++)
        if (a->gyroscope[i] != b->gyroscope[i] || a->accelerometer[i] != b->accelerometer[i])
            return 0;
    for (int i = 0; i < 4; i++)
        if (a->quaternion[i] != b->quaternion[i]) return 0;
    for (int i = 0; i < 3; i++)
        if (a->magnetometer[i] != b->magnetometer[i]) return 0;
    return a->heading == b->heading && a->pitch == b->pitch && a->roll == b->roll;
}

/* Encodes, checks against the reference packer, decodes, checks equality. */
static void check_round_trip(const lc_onbody_packet *p)
{
    uint8_t bytes[LC_ONBODY_MAX_SIZE + 4], reference[LC_ONBODY_MAX_SIZE];
    size_t written = 0;
    lc_status s = lc_onbody_encode(p, bytes, sizeof bytes, &written);
    CHECK_EQ_INT(s, LC_OK);
    if (s != LC_OK) return;
    size_t n = reference_pack(p, reference);
    CHECK_EQ_INT(written, n);
    CHECK(memcmp(bytes, reference, n) == 0);
    lc_onbody_packet back;
    CHECK_EQ_INT(lc_onbody_decode(bytes, written, &back), LC_OK);
    CHECK(packets_equal(p, &back));
}

/* ---- Golden vectors ------------------------------------------------------ */

static void fill_from_golden(const golden_vector *v, lc_onbody_packet *p, lc_onbody_kind kind)
{
    memset(p, 0, sizeof *p);
    p->kind = kind;
    p->id = (uint8_t)field(v, "id");
    p->accelerometer[0] = (int16_t)field(v, "ax");
    p->accelerometer[1] = (int16_t)field(v, "ay");
    p->accelerometer[2] = (int16_t)field(v, "az");
    if (kind == LC_ONBODY_V2) {
        p->quaternion[0] = (int16_t)field(v, "qw");
        p->quaternion[1] = (int16_t)field(v, "qx");
        p->quaternion[2] = (int16_t)field(v, "qy");
        p->quaternion[3] = (int16_t)field(v, "qz");
        return;
    }
    p->gyroscope[0] = (uint16_t)field(v, "gx");
    p->gyroscope[1] = (uint16_t)field(v, "gy");
    p->gyroscope[2] = (uint16_t)field(v, "gz");
    if (kind == LC_ONBODY_V1_FULL || kind == LC_ONBODY_V3) {
        p->heading = (uint16_t)field(v, "heading");
        p->pitch = (int16_t)field(v, "pitch");
        p->roll = (int16_t)field(v, "roll");
    }
    if (kind == LC_ONBODY_V3) {
        p->magnetometer[0] = (int16_t)field(v, "mx");
        p->magnetometer[1] = (int16_t)field(v, "my");
        p->magnetometer[2] = (int16_t)field(v, "mz");
    }
}

static void visit_packet(const golden_vector *v, void *context)
{
    lc_onbody_kind kind = *(const lc_onbody_kind *)context;
    lc_onbody_packet expected, decoded;
    fill_from_golden(v, &expected, kind);

    lc_status s = lc_onbody_decode(v->bytes, v->length, &decoded);
    CHECK_EQ_INT(s, LC_OK);
    if (s == LC_OK && !packets_equal(&expected, &decoded)) {
        fprintf(stderr, "golden line %d: decoded fields differ\n", v->line);
        lc_test_failures++;
    }
    uint8_t out[LC_ONBODY_MAX_SIZE];
    size_t written = 0;
    CHECK_EQ_INT(lc_onbody_encode(&expected, out, sizeof out, &written), LC_OK);
    CHECK_EQ_INT(written, v->length);
    if (written == v->length && memcmp(out, v->bytes, written) != 0) {
        fprintf(stderr, "golden line %d: encoded bytes differ\n", v->line);
        lc_test_failures++;
    }
    check_round_trip(&expected);
}

static void visit_packet_reject(const golden_vector *v, void *context)
{
    (void)context;
    lc_onbody_packet p;
    lc_status s = lc_onbody_decode(v->bytes, v->length, &p);
    lc_status want = golden_status(golden_str(v, "status"));
    if (s != want) {
        fprintf(stderr, "golden line %d: status %d, want %d\n", v->line, (int)s, (int)want);
        lc_test_failures++;
    }
    lc_test_checks++;
    /* A rejected decode leaves nothing behind. */
    CHECK_EQ_INT(p.id, 0);
    CHECK_EQ_INT(p.kind, 0);
}

static void visit_sync(const golden_vector *v, void *context)
{
    (void)context;
    lc_sync_message m;
    CHECK_EQ_INT(lc_sync_decode(v->bytes, v->length, &m), LC_OK);
    CHECK_EQ_INT(m.timer_address, field(v, "timer"));
    CHECK_EQ_INT(m.sequence, field(v, "sequence"));
    uint8_t out[4];
    size_t written = 0;
    CHECK_EQ_INT(lc_sync_encode(&m, out, sizeof out, &written), LC_OK);
    CHECK_EQ_INT(written, v->length);
    CHECK(memcmp(out, v->bytes, v->length) == 0);
}

static void visit_sync_reject(const golden_vector *v, void *context)
{
    (void)context;
    lc_sync_message m;
    CHECK_EQ_INT(lc_sync_decode(v->bytes, v->length, &m), golden_status(golden_str(v, "status")));
}

static void test_golden(const char *path)
{
    lc_onbody_kind kinds[4] = {LC_ONBODY_V1_FULL, LC_ONBODY_V1_HALF, LC_ONBODY_V2, LC_ONBODY_V3};
    const char *names[4] = {"onbody_v1_full", "onbody_v1_half", "onbody_v2", "onbody_v3"};
    for (int k = 0; k < 4; k++) {
        int n = golden_for_each(path, names[k], visit_packet, &kinds[k]);
        CHECK(n >= 3);
    }
    CHECK(golden_for_each(path, "onbody_reject", visit_packet_reject, NULL) >= 20);
    CHECK(golden_for_each(path, "sync", visit_sync, NULL) >= 3);
    CHECK(golden_for_each(path, "sync_reject", visit_sync_reject, NULL) >= 4);
}

/* ---- Hand-computed vectors (independent of the golden file) ---------------- */

static void test_hand_computed(void)
{
    /* Section 1: ID 0x21, gyro 341/682/1023 -> 55 AA FF, G = 0b00011011. */
    lc_onbody_packet p;
    memset(&p, 0, sizeof p);
    p.kind = LC_ONBODY_V1_FULL;
    p.id = 0x21;
    p.gyroscope[0] = 341;
    p.gyroscope[1] = 682;
    p.gyroscope[2] = 1023;
    p.accelerometer[0] = -1;
    p.accelerometer[1] = 256;
    p.accelerometer[2] = -4096;
    p.heading = 3600;
    p.pitch = -900;
    p.roll = 1800;
    const uint8_t want[17] = {0x21, 0x55, 0xAA, 0xFF, 0x1B, 0xFF, 0xFF, 0x01, 0x00,
                              0xF0, 0x00, 0x0E, 0x10, 0xFC, 0x7C, 0x07, 0x08};
    uint8_t out[17];
    size_t written = 0;
    CHECK_EQ_INT(lc_onbody_encode(&p, out, sizeof out, &written), LC_OK);
    CHECK_EQ_INT(written, 17);
    CHECK(memcmp(out, want, 17) == 0);

    /* Capacity one short: nothing written, LC_ERR_LENGTH. */
    uint8_t small[17];
    memset(small, 0xEE, sizeof small);
    written = 99;
    CHECK_EQ_INT(lc_onbody_encode(&p, small, 16, &written), LC_ERR_LENGTH);
    CHECK_EQ_INT(written, 99);
    CHECK_EQ_INT(small[0], 0xEE);

    /* Half update: the same packet without compass is the first 11 bytes. */
    p.kind = LC_ONBODY_V1_HALF;
    CHECK_EQ_INT(lc_onbody_encode(&p, out, sizeof out, &written), LC_OK);
    CHECK_EQ_INT(written, 11);
    CHECK(memcmp(out, want, 11) == 0);
    /* A half update ignores out-of-range compass fields it does not carry. */
    p.heading = 9999;
    CHECK_EQ_INT(lc_onbody_encode(&p, out, sizeof out, &written), LC_OK);

    /* Sizes and kinds. */
    CHECK_EQ_INT(lc_onbody_size(LC_ONBODY_V1_FULL), 17);
    CHECK_EQ_INT(lc_onbody_size(LC_ONBODY_V1_HALF), 11);
    CHECK_EQ_INT(lc_onbody_size(LC_ONBODY_V2), 15);
    CHECK_EQ_INT(lc_onbody_size((lc_onbody_kind)0), 0);
    CHECK_EQ_INT(lc_onbody_size((lc_onbody_kind)4), 0);
    p.kind = (lc_onbody_kind)4;
    CHECK_EQ_INT(lc_onbody_encode(&p, out, sizeof out, &written), LC_ERR_VERSION);

    /* Sync: timer 0x0A, sequence 7 -> 15 07. */
    lc_sync_message m = {0x0A, 7};
    CHECK_EQ_INT(lc_sync_encode(&m, out, sizeof out, &written), LC_OK);
    CHECK_EQ_INT(written, 2);
    CHECK_EQ_INT(out[0], 0x15);
    CHECK_EQ_INT(out[1], 0x07);
    CHECK_EQ_INT(lc_sync_encode(&m, out, 1, &written), LC_ERR_LENGTH);
    m.timer_address = 0x08;
    CHECK_EQ_INT(lc_sync_encode(&m, out, sizeof out, &written), LC_ERR_RANGE);
    m.timer_address = 0x78;
    CHECK_EQ_INT(lc_sync_encode(&m, out, sizeof out, &written), LC_ERR_RANGE);

    /* NULL arguments. */
    lc_onbody_packet q;
    CHECK_EQ_INT(lc_onbody_decode(NULL, 17, &q), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_onbody_decode(want, 17, NULL), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_onbody_encode(NULL, out, 17, &written), LC_ERR_ARGUMENT);
}

/* ---- Exhaustive field ranges, both ways ---------------------------------- */

static lc_onbody_packet base_packet(lc_onbody_kind kind)
{
    lc_onbody_packet p;
    memset(&p, 0, sizeof p);
    p.kind = kind;
    p.id = 0x30;
    if (kind == LC_ONBODY_V2) p.quaternion[0] = LC_Q14_ONE;
    return p;
}

static void expect_encode(const lc_onbody_packet *p, lc_status want)
{
    uint8_t out[LC_ONBODY_MAX_SIZE];
    size_t written = 0;
    CHECK_EQ_INT(lc_onbody_encode(p, out, sizeof out, &written), want);
}

/* Encodes a legal base packet, then writes raw bytes over one field, so that
 * the decoder sees values the encoder would refuse to produce. */
static void expect_decode_patched(lc_onbody_kind kind, size_t offset, uint16_t raw, lc_status want)
{
    lc_onbody_packet p = base_packet(kind);
    uint8_t bytes[LC_ONBODY_MAX_SIZE];
    size_t written = 0;
    CHECK_EQ_INT(lc_onbody_encode(&p, bytes, sizeof bytes, &written), LC_OK);
    bytes[offset] = (uint8_t)(raw >> 8);
    bytes[offset + 1] = (uint8_t)(raw & 0xFF);
    lc_onbody_packet back;
    CHECK_EQ_INT(lc_onbody_decode(bytes, written, &back), want);
}

static void test_ranges(void)
{
    /* ID: every byte value, in all three kinds. */
    for (int kind = 1; kind <= 3; kind++) {
        for (int id = 0; id < 256; id++) {
            lc_onbody_packet p = base_packet((lc_onbody_kind)kind);
            p.id = (uint8_t)id;
            lc_status want = (id >= 0x09 && id <= 0x77) ? LC_OK : LC_ERR_RANGE;
            expect_encode(&p, want);
            if (want == LC_OK) check_round_trip(&p);
            uint8_t bytes[LC_ONBODY_MAX_SIZE];
            size_t written = 0;
            p.id = 0x30;
            CHECK_EQ_INT(lc_onbody_encode(&p, bytes, sizeof bytes, &written), LC_OK);
            bytes[0] = (uint8_t)id;
            lc_onbody_packet back;
            CHECK_EQ_INT(lc_onbody_decode(bytes, written, &back), want);
        }
    }
    /* Gyroscope: every count on every axis, and the first illegal ones. */
    for (int axis = 0; axis < 3; axis++) {
        for (int c = 0; c <= 1023; c++) {
            lc_onbody_packet p = base_packet(c % 2 ? LC_ONBODY_V1_FULL : LC_ONBODY_V1_HALF);
            p.gyroscope[axis] = (uint16_t)c;
            check_round_trip(&p);
        }
        uint16_t bad[] = {1024, 1025, 2047, 0xFFFF};
        for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
            lc_onbody_packet p = base_packet(LC_ONBODY_V1_FULL);
            p.gyroscope[axis] = bad[i];
            expect_encode(&p, LC_ERR_RANGE);
        }
    }
    /* G byte: every value; bits 7..6 reserved. */
    for (int g = 0; g < 256; g++) {
        lc_onbody_packet p = base_packet(LC_ONBODY_V1_HALF);
        uint8_t bytes[LC_ONBODY_MAX_SIZE];
        size_t written = 0;
        CHECK_EQ_INT(lc_onbody_encode(&p, bytes, sizeof bytes, &written), LC_OK);
        bytes[4] = (uint8_t)g;
        lc_onbody_packet back;
        lc_status s = lc_onbody_decode(bytes, written, &back);
        if (g & 0xC0) {
            CHECK_EQ_INT(s, LC_ERR_RESERVED);
        } else {
            CHECK_EQ_INT(s, LC_OK);
            CHECK_EQ_INT(back.gyroscope[0], (g >> 4 & 3) << 8);
            CHECK_EQ_INT(back.gyroscope[1], (g >> 2 & 3) << 8);
            CHECK_EQ_INT(back.gyroscope[2], (g & 3) << 8);
        }
    }
    /* Accelerometer: every 16-bit value on every axis, v1 and v2. */
    for (int kind = 1; kind <= 3; kind += 2) {
        size_t first = kind == LC_ONBODY_V2 ? 9 : 5;
        for (int axis = 0; axis < 3; axis++) {
            for (int32_t a = -32768; a <= 32767; a++) {
                int legal = a >= -4096 && a <= 4095;
                lc_onbody_packet p = base_packet((lc_onbody_kind)kind);
                p.accelerometer[axis] = (int16_t)a;
                if (legal && (a % 7 == 0 || a <= -4090 || a >= 4090)) check_round_trip(&p);
                if (!legal && (a % 97 == 0 || a == -4097 || a == 4096)) expect_encode(&p, LC_ERR_RANGE);
                if (a % 5 == 0 || a == -4097 || a == 4096 || a == -4096 || a == 4095)
                    expect_decode_patched((lc_onbody_kind)kind, first + 2 * (size_t)axis,
                                          (uint16_t)(a & 0xFFFF), legal ? LC_OK : LC_ERR_RANGE);
            }
        }
    }
    /* Compass: every value of each 16-bit field. */
    for (int32_t raw = 0; raw <= 0xFFFF; raw++) {
        int32_t as_signed = raw >= 0x8000 ? raw - 0x10000 : raw;
        int heading_ok = raw <= 3600;
        int pitch_ok = as_signed >= -900 && as_signed <= 900;
        int roll_ok = as_signed >= -1800 && as_signed <= 1800;
        expect_decode_patched(LC_ONBODY_V1_FULL, 11, (uint16_t)raw, heading_ok ? LC_OK : LC_ERR_RANGE);
        expect_decode_patched(LC_ONBODY_V1_FULL, 13, (uint16_t)raw, pitch_ok ? LC_OK : LC_ERR_RANGE);
        expect_decode_patched(LC_ONBODY_V1_FULL, 15, (uint16_t)raw, roll_ok ? LC_OK : LC_ERR_RANGE);
        lc_onbody_packet p = base_packet(LC_ONBODY_V1_FULL);
        p.heading = (uint16_t)raw;
        expect_encode(&p, heading_ok ? LC_OK : LC_ERR_RANGE);
        if (heading_ok) check_round_trip(&p);
        p = base_packet(LC_ONBODY_V1_FULL);
        p.pitch = (int16_t)as_signed;
        expect_encode(&p, pitch_ok ? LC_OK : LC_ERR_RANGE);
        if (pitch_ok) check_round_trip(&p);
        p = base_packet(LC_ONBODY_V1_FULL);
        p.roll = (int16_t)as_signed;
        expect_encode(&p, roll_ok ? LC_OK : LC_ERR_RANGE);
        if (roll_ok) check_round_trip(&p);
    }
    /* Quaternion: component range at the edges, norm tolerance. */
    {
        lc_onbody_packet p = base_packet(LC_ONBODY_V2);
        int16_t edges[] = {-16384, 16384};
        for (int c = 0; c < 4; c++)
            for (int e = 0; e < 2; e++) {
                memset(p.quaternion, 0, sizeof p.quaternion);
                p.quaternion[c] = edges[e];
                check_round_trip(&p);
                p.quaternion[c] = (int16_t)(edges[e] + (e ? 1 : -1));
                expect_encode(&p, LC_ERR_RANGE);
                expect_decode_patched(LC_ONBODY_V2, 1 + 2 * (size_t)c,
                                      (uint16_t)(p.quaternion[c] & 0xFFFF), LC_ERR_RANGE);
            }
        /* w alone: norm^2 = (w / 16384)^2 must lie within 1 +- 0.02. */
        for (int w = 15000; w <= 16384; w++) {
            memset(p.quaternion, 0, sizeof p.quaternion);
            p.quaternion[0] = (int16_t)w;
            double n2 = ((double)w / 16384.0) * ((double)w / 16384.0);
            expect_encode(&p, fabs(n2 - 1.0) <= 0.02 ? LC_OK : LC_ERR_NORM);
        }
    }
}

/* ---- Lengths, truncation, bit flips -------------------------------------- */


static lc_onbody_packet random_packet(void)
{
    lc_onbody_packet p;
    memset(&p, 0, sizeof p);
    long pick = lc_test_random_range(1, 4);
    p.kind = pick == 4 ? LC_ONBODY_V3 : (lc_onbody_kind)pick;
    p.id = (uint8_t)lc_test_random_range(LC_NODE_ID_MIN, LC_NODE_ID_MAX);
    for (int i = 0; i < 3; i++) p.accelerometer[i] = (int16_t)lc_test_random_range(-4096, 4095);
    if (p.kind == LC_ONBODY_V2) {
        lc_vec3 r = {(double)lc_test_random_range(-3000, 3000) / 1000.0, (double)lc_test_random_range(-3000, 3000) / 1000.0,
                     (double)lc_test_random_range(-3000, 3000) / 1000.0};
        lc_status s = lc_q14_from_quat(lc_quat_from_rotation_vector(r), p.quaternion);
        CHECK_EQ_INT(s, LC_OK);
    } else {
        for (int i = 0; i < 3; i++) p.gyroscope[i] = (uint16_t)lc_test_random_range(0, 1023);
        if (p.kind == LC_ONBODY_V1_FULL || p.kind == LC_ONBODY_V3) {
            p.heading = (uint16_t)lc_test_random_range(0, 3600);
            p.pitch = (int16_t)lc_test_random_range(-900, 900);
            p.roll = (int16_t)lc_test_random_range(-1800, 1800);
        }
        if (p.kind == LC_ONBODY_V3)
            for (int i = 0; i < 3; i++) p.magnetometer[i] = (int16_t)lc_test_random_range(-2000, 2000);
    }
    return p;
}

static void test_random_and_corrupted(void)
{
    for (int iteration = 0; iteration < 20000; iteration++) {
        lc_onbody_packet p = random_packet();
        check_round_trip(&p);
        uint8_t bytes[LC_ONBODY_MAX_SIZE + 8];
        size_t n = 0;
        if (lc_onbody_encode(&p, bytes, sizeof bytes, &n) != LC_OK) continue;
        lc_onbody_packet back;
        /* Every other length is rejected: truncated or oversized. */
        if (iteration < 200) {
            memset(bytes + n, 0, 8);
            for (size_t len = 0; len <= n + 8; len++) {
                int legal = len == 11 || len == 15 || len == 17 || len == 23;
                if (!legal) CHECK_EQ_INT(lc_onbody_decode(bytes, len, &back), LC_ERR_LENGTH);
            }
        }
        /* One flipped bit: either rejected, or a legal packet that re-encodes
         * to exactly the flipped bytes. */
        size_t bit = (size_t)lc_test_random() % (n * 8);
        bytes[bit / 8] ^= (uint8_t)(1u << (bit % 8));
        lc_status s = lc_onbody_decode(bytes, n, &back);
        if (s == LC_OK) {
            uint8_t again[LC_ONBODY_MAX_SIZE];
            size_t m = 0;
            CHECK_EQ_INT(lc_onbody_encode(&back, again, sizeof again, &m), LC_OK);
            CHECK_EQ_INT(m, n);
            CHECK(memcmp(again, bytes, n) == 0);
        } else {
            CHECK(s == LC_ERR_RANGE || s == LC_ERR_RESERVED || s == LC_ERR_NORM);
        }
    }
    /* Random bytes of each legal length: same property. */
    for (int iteration = 0; iteration < 30000; iteration++) {
        size_t lengths[3] = {11, 15, 17};
        size_t n = lengths[iteration % 3];
        uint8_t bytes[17];
        for (size_t i = 0; i < n; i++) bytes[i] = (uint8_t)lc_test_random();
        if (iteration % 2) bytes[0] = (uint8_t)lc_test_random_range(9, 0x77);
        lc_onbody_packet back;
        if (lc_onbody_decode(bytes, n, &back) == LC_OK) {
            uint8_t again[17];
            size_t m = 0;
            CHECK_EQ_INT(lc_onbody_encode(&back, again, sizeof again, &m), LC_OK);
            CHECK(m == n && memcmp(again, bytes, n) == 0);
        }
    }
}

/* ---- Sync message, exhaustively ------------------------------------------ */

static void test_sync_exhaustive(void)
{
    for (int b0 = 0; b0 < 256; b0++) {
        for (int b1 = 0; b1 < 256; b1 += 51) {
            uint8_t bytes[2] = {(uint8_t)b0, (uint8_t)b1};
            lc_sync_message m;
            lc_status s = lc_sync_decode(bytes, 2, &m);
            int address = b0 >> 1;
            lc_status want = !(b0 & 1) ? LC_ERR_RESERVED
                             : (address < 9 || address > 0x77) ? LC_ERR_RANGE
                                                                : LC_OK;
            CHECK_EQ_INT(s, want);
            if (s == LC_OK) {
                CHECK_EQ_INT(m.timer_address, address);
                CHECK_EQ_INT(m.sequence, b1);
            }
        }
    }
    uint8_t three[3] = {0x15, 0, 0};
    lc_sync_message m;
    CHECK_EQ_INT(lc_sync_decode(three, 3, &m), LC_ERR_LENGTH);
    CHECK_EQ_INT(lc_sync_decode(three, 1, &m), LC_ERR_LENGTH);
    CHECK_EQ_INT(lc_sync_decode(three, 0, &m), LC_ERR_LENGTH);
}

/* ---- Node scales and SI conversions -------------------------------------- */

static void test_scales(void)
{
    lc_node_scales s = lc_node_scales_default();
    CHECK_EQ_INT(lc_node_scales_validate(&s), LC_OK);
    /* Hand-computed from the datasheet figures (onbody.h). */
    CHECK_NEAR(s.accelerometer_scale, 0.0039 * 9.80665, 1e-15);
    CHECK_NEAR(s.accelerometer_scale, 0.038245935, 1e-9);
    CHECK_EQ_INT(s.gyroscope_count_max, 1023);
    for (int i = 0; i < 3; i++) {
        CHECK_NEAR(s.gyroscope_zero[i], 381.67272727, 1e-7);   /* 1.23 V * 1024 / 3.3 V */
        CHECK_NEAR(s.gyroscope_scale[i], 0.0168906793, 1e-10); /* 3.3/1024 V / 0.190795 V/(rad/s) */
    }
    /* One LSB of the ADC in deg/s: (3.3 / 1024) / 3.33e-3 = 0.96776 deg/s. */
    CHECK_NEAR(s.gyroscope_scale[0] * 180.0 / PI, 0.9677646396, 1e-9);
    /* The 4x output's +-300 deg/s lies inside the ADC: 1.23 V +- 0.999 V. */
    CHECK(s.gyroscope_zero[0] - 300.0 * PI / 180.0 / s.gyroscope_scale[0] > 0.0);
    CHECK(s.gyroscope_zero[0] + 300.0 * PI / 180.0 / s.gyroscope_scale[0] < 1023.0);

    lc_node_scales t;
    double v = LC_LPR530AL_VOLTS_PER_RAD_S;
    CHECK_NEAR(v, 0.19079494577856, 1e-12);
    CHECK_EQ_INT(lc_node_scales_from_datasheet(5.0, 8, v, 2.5, 0.004, &t), LC_OK);
    CHECK_EQ_INT(t.gyroscope_count_max, 255);
    CHECK_NEAR(t.gyroscope_zero[1], 128.0, 1e-12);
    CHECK_NEAR(t.gyroscope_scale[2], 5.0 / 256.0 / v, 1e-15);
    CHECK_NEAR(t.accelerometer_scale, 0.004 * 9.80665, 1e-15);

    /* Every parameter outside its range: LC_ERR_CONFIG, output untouched. */
    lc_node_scales keep = s;
    const double inf = (double)INFINITY, nan = (double)NAN;
    CHECK_EQ_INT(lc_node_scales_from_datasheet(0.0, 10, v, 1.23, 0.0039, &s), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_node_scales_from_datasheet(-3.3, 10, v, 1.23, 0.0039, &s), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_node_scales_from_datasheet(inf, 10, v, 1.23, 0.0039, &s), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_node_scales_from_datasheet(3.3, 0, v, 1.23, 0.0039, &s), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_node_scales_from_datasheet(3.3, 11, v, 1.23, 0.0039, &s), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_node_scales_from_datasheet(3.3, 10, 0.0, 1.23, 0.0039, &s), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_node_scales_from_datasheet(3.3, 10, nan, 1.23, 0.0039, &s), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_node_scales_from_datasheet(3.3, 10, v, -0.1, 0.0039, &s), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_node_scales_from_datasheet(3.3, 10, v, 3.4, 0.0039, &s), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_node_scales_from_datasheet(3.3, 10, v, nan, 0.0039, &s), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_node_scales_from_datasheet(3.3, 10, v, 1.23, 0.0, &s), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_node_scales_from_datasheet(3.3, 10, v, 1.23, -0.0039, &s), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_node_scales_from_datasheet(3.3, 10, v, 1.23, 0.0039, NULL), LC_ERR_ARGUMENT);
    CHECK(memcmp(&keep, &s, sizeof s) == 0);

    /* Validation of a hand-made (calibrated) struct. */
    t = lc_node_scales_default();
    t.gyroscope_zero[1] = 1023.5;
    CHECK_EQ_INT(lc_node_scales_validate(&t), LC_ERR_CONFIG);
    t = lc_node_scales_default();
    t.gyroscope_zero[2] = -0.5;
    CHECK_EQ_INT(lc_node_scales_validate(&t), LC_ERR_CONFIG);
    t = lc_node_scales_default();
    t.gyroscope_scale[0] = 0.0;
    CHECK_EQ_INT(lc_node_scales_validate(&t), LC_ERR_CONFIG);
    t = lc_node_scales_default();
    t.accelerometer_scale = nan;
    CHECK_EQ_INT(lc_node_scales_validate(&t), LC_ERR_CONFIG);
    t = lc_node_scales_default();
    t.gyroscope_count_max = 1024;
    CHECK_EQ_INT(lc_node_scales_validate(&t), LC_ERR_CONFIG);
    t = lc_node_scales_default();
    t.gyroscope_count_max = 0;
    CHECK_EQ_INT(lc_node_scales_validate(&t), LC_ERR_CONFIG);
}

static void test_to_si(void)
{
    lc_node_scales s = lc_node_scales_default();
    lc_onbody_packet p = base_packet(LC_ONBODY_V1_FULL);
    p.gyroscope[0] = 382;
    p.gyroscope[1] = 0;
    p.gyroscope[2] = 1023;
    p.accelerometer[0] = 256;
    p.accelerometer[1] = -4096;
    p.accelerometer[2] = 1;
    p.heading = 900;
    p.pitch = -450;
    p.roll = 1800;
    lc_imu_sample x;
    CHECK_EQ_INT(lc_onbody_to_si(&p, &s, &x), LC_OK);
    /* ADXL345: 256 counts * 3.9 mg = 0.9984 g = 9.79096 m/s^2. */
    CHECK_NEAR(x.accelerometer[0], 0.9984 * 9.80665, 1e-12);
    CHECK_NEAR(x.accelerometer[1], -15.9744 * 9.80665, 1e-10);
    CHECK_NEAR(x.accelerometer[2], 0.038245935, 1e-9);
    /* Gyroscope: count -> V = c * 3.3/1024; minus 1.23 V; / 3.33 mV/(deg/s). */
    for (int i = 0; i < 3; i++) {
        double volts = (double)p.gyroscope[i] * 3.3 / 1024.0;
        double dps = (volts - 1.23) / 3.33e-3;
        CHECK_NEAR(x.gyroscope[i], dps * PI / 180.0, 1e-12);
    }
    CHECK_NEAR(x.gyroscope[0], 0.005527859, 1e-9); /* (382 - 381.6727) * 0.0168907 */
    CHECK_NEAR(x.heading, PI / 2.0, 1e-15);
    CHECK_NEAR(x.pitch, -PI / 4.0, 1e-15);
    CHECK_NEAR(x.roll, PI, 1e-15);
    CHECK(x.has_gyroscope && x.has_compass && !x.has_quaternion);
    CHECK(isnan(x.quaternion[0]) && isnan(x.quaternion[3]));

    p.heading = 3600; /* the direction of 0 */
    CHECK_EQ_INT(lc_onbody_to_si(&p, &s, &x), LC_OK);
    CHECK_NEAR(x.heading, 0.0, 0.0);

    p.kind = LC_ONBODY_V1_HALF;
    CHECK_EQ_INT(lc_onbody_to_si(&p, &s, &x), LC_OK);
    CHECK(x.has_gyroscope && !x.has_compass && isnan(x.heading) && isnan(x.roll));

    lc_onbody_packet q = base_packet(LC_ONBODY_V2);
    q.quaternion[0] = 11585;
    q.quaternion[3] = -11585;
    CHECK_EQ_INT(lc_onbody_to_si(&q, &s, &x), LC_OK);
    CHECK(x.has_quaternion && !x.has_gyroscope && !x.has_compass && isnan(x.gyroscope[1]));
    CHECK_NEAR(x.quaternion[0], 11585.0 / 16384.0, 0.0);
    CHECK_NEAR(x.quaternion[3], -11585.0 / 16384.0, 0.0);

    /* Invalid packet or scales: an error and an all-NaN sample. */
    p.heading = 3601;
    p.kind = LC_ONBODY_V1_FULL;
    CHECK_EQ_INT(lc_onbody_to_si(&p, &s, &x), LC_ERR_RANGE);
    CHECK(isnan(x.accelerometer[0]) && !x.has_gyroscope);
    p.heading = 0;
    s.accelerometer_scale = -1.0;
    CHECK_EQ_INT(lc_onbody_to_si(&p, &s, &x), LC_ERR_CONFIG);
}

static lc_imu_sample sample_of(double a, double g, double heading, double pitch, double roll)
{
    lc_imu_sample x;
    memset(&x, 0, sizeof x);
    for (int i = 0; i < 3; i++) {
        x.accelerometer[i] = a;
        x.gyroscope[i] = g;
    }
    x.heading = heading;
    x.pitch = pitch;
    x.roll = roll;
    x.quaternion[0] = 1.0;
    x.has_gyroscope = x.has_compass = x.has_quaternion = true;
    return x;
}

static void test_from_si(void)
{
    lc_node_scales s = lc_node_scales_default();
    /* Round trip of every legal count through SI, default and odd scales. */
    lc_node_scales odd = s;
    odd.gyroscope_zero[0] = 500.25;
    odd.gyroscope_scale[1] = 0.0123;
    odd.accelerometer_scale = 0.0372;
    const lc_node_scales *all[2] = {&s, &odd};
    for (int k = 0; k < 2; k++) {
        for (int c = -4096; c <= 4095; c++) {
            lc_onbody_packet p = base_packet(LC_ONBODY_V1_FULL), back;
            p.accelerometer[(c + 4096) % 3] = (int16_t)c;
            p.gyroscope[0] = p.gyroscope[1] = p.gyroscope[2] = (uint16_t)((c + 4096) % 1024);
            p.heading = (uint16_t)((c + 4096) % 3600);
            p.pitch = (int16_t)(c % 901);
            p.roll = (int16_t)(c % 1801);
            lc_imu_sample x;
            CHECK_EQ_INT(lc_onbody_to_si(&p, all[k], &x), LC_OK);
            CHECK_EQ_INT(lc_onbody_from_si(&x, p.id, p.kind, all[k], false, &back), LC_OK);
            CHECK(packets_equal(&p, &back));
        }
    }

    lc_onbody_packet p;
    double a1 = s.accelerometer_scale;
    /* Nearest count: 2.4 and 2.6 LSB. */
    lc_imu_sample x = sample_of(2.4 * a1, 0.0, 0.0, 0.0, 0.0);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_FULL, &s, false, &p), LC_OK);
    CHECK_EQ_INT(p.accelerometer[0], 2);
    CHECK_EQ_INT(p.gyroscope[0], 382); /* 381.67 rounds up */
    x.accelerometer[1] = -2.6 * a1;
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_FULL, &s, false, &p), LC_OK);
    CHECK_EQ_INT(p.accelerometer[1], -3);

    /* Accelerometer range edges: 4095.4 rounds in, 4095.6 is out. */
    x = sample_of(4095.4 * a1, 0.0, 0.0, 0.0, 0.0);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_HALF, &s, false, &p), LC_OK);
    CHECK_EQ_INT(p.accelerometer[2], 4095);
    x = sample_of(4095.6 * a1, 0.0, 0.0, 0.0, 0.0);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_HALF, &s, false, &p), LC_ERR_RANGE);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_HALF, &s, true, &p), LC_OK);
    CHECK_EQ_INT(p.accelerometer[0], 4095);
    /* +-16 g full scale: 20 g clamps to the rails. */
    x = sample_of(-20.0 * 9.80665, 0.0, 0.0, 0.0, 0.0);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V2, &s, false, &p), LC_ERR_RANGE);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V2, &s, true, &p), LC_OK);
    CHECK_EQ_INT(p.accelerometer[1], -4096);
    x = sample_of((double)INFINITY, 0.0, 0.0, 0.0, 0.0);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V2, &s, true, &p), LC_OK);
    CHECK_EQ_INT(p.accelerometer[1], 4095);
    x = sample_of((double)NAN, 0.0, 0.0, 0.0, 0.0);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V2, &s, true, &p), LC_ERR_RANGE);
    CHECK_EQ_INT(p.id, 0); /* zeroed on failure */

    /* Gyroscope: 400 deg/s is beyond the 1023 code (the ADC rails at 3.3 V,
     * (1023 - 381.67) * 0.96776 = 620.7 deg/s), -400 deg/s below code 0. */
    double top = (1023.0 - s.gyroscope_zero[0]) * s.gyroscope_scale[0];
    x = sample_of(0.0, top, 0.0, 0.0, 0.0);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_HALF, &s, false, &p), LC_OK);
    CHECK_EQ_INT(p.gyroscope[0], 1023);
    x = sample_of(0.0, top + s.gyroscope_scale[0], 0.0, 0.0, 0.0);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_HALF, &s, false, &p), LC_ERR_RANGE);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_HALF, &s, true, &p), LC_OK);
    CHECK_EQ_INT(p.gyroscope[2], 1023);
    x = sample_of(0.0, -400.0 * PI / 180.0, 0.0, 0.0, 0.0);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_HALF, &s, false, &p), LC_ERR_RANGE);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_HALF, &s, true, &p), LC_OK);
    CHECK_EQ_INT(p.gyroscope[1], 0);
    /* An 8-bit ADC rails at 255. */
    lc_node_scales eight;
    CHECK_EQ_INT(lc_node_scales_from_datasheet(3.3, 8, LC_LPR530AL_VOLTS_PER_RAD_S, 1.23, 0.0039,
                                               &eight),
                 LC_OK);
    x = sample_of(0.0, 20.0, 0.0, 0.0, 0.0);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_HALF, &eight, false, &p), LC_ERR_RANGE);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_HALF, &eight, true, &p), LC_OK);
    CHECK_EQ_INT(p.gyroscope[0], 255);

    /* Heading wraps into 0..3599 (tenths of a degree). */
    struct {
        double degrees;
        int tenths;
    } wraps[] = {{0.0, 0},      {-90.0, 2700},   {360.0, 0},     {359.96, 0}, {359.94, 3599},
                 {720.1, 1},    {-0.04, 0},      {-0.06, 3599},  {45.06, 451}, {-3600.0, 0},
                 {1e6, 2800}};
    for (size_t i = 0; i < sizeof wraps / sizeof wraps[0]; i++) {
        x = sample_of(0.0, 0.0, wraps[i].degrees * PI / 180.0, 0.0, 0.0);
        CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_FULL, &s, false, &p), LC_OK);
        CHECK_EQ_INT(p.heading, wraps[i].tenths);
    }
    x = sample_of(0.0, 0.0, (double)INFINITY, 0.0, 0.0);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_FULL, &s, true, &p), LC_ERR_RANGE);

    /* Pitch +-90 deg and roll +-180 deg are the edges; beyond clamps. */
    x = sample_of(0.0, 0.0, 0.0, 90.04 * PI / 180.0, -180.04 * PI / 180.0);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_FULL, &s, false, &p), LC_OK);
    CHECK_EQ_INT(p.pitch, 900);
    CHECK_EQ_INT(p.roll, -1800);
    x = sample_of(0.0, 0.0, 0.0, -91.0 * PI / 180.0, 0.0);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_FULL, &s, false, &p), LC_ERR_RANGE);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_FULL, &s, true, &p), LC_OK);
    CHECK_EQ_INT(p.pitch, -900);
    x = sample_of(0.0, 0.0, 0.0, 0.0, 181.0 * PI / 180.0);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_FULL, &s, false, &p), LC_ERR_RANGE);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_FULL, &s, true, &p), LC_OK);
    CHECK_EQ_INT(p.roll, 1800);

    /* Quaternion: unit within tolerance, else LC_ERR_NORM even when saturating. */
    x = sample_of(0.0, 0.0, 0.0, 0.0, 0.0);
    x.quaternion[0] = 0.5;
    x.quaternion[1] = -0.5;
    x.quaternion[2] = 0.5;
    x.quaternion[3] = 0.5;
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V2, &s, false, &p), LC_OK);
    CHECK_EQ_INT(p.quaternion[1], -8192);
    x.quaternion[0] = 2.0;
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V2, &s, true, &p), LC_ERR_NORM);

    /* Kinds needing parts the sample lacks; bad id, kind or scales. */
    x = sample_of(0.0, 0.0, 0.0, 0.0, 0.0);
    x.has_compass = false;
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_FULL, &s, false, &p), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_HALF, &s, false, &p), LC_OK);
    x.has_quaternion = false;
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V2, &s, false, &p), LC_ERR_ARGUMENT);
    x = sample_of(0.0, 0.0, 0.0, 0.0, 0.0);
    x.has_gyroscope = false;
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_HALF, &s, false, &p), LC_ERR_ARGUMENT);
    x = sample_of(0.0, 0.0, 0.0, 0.0, 0.0);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x08, LC_ONBODY_V1_HALF, &s, false, &p), LC_ERR_RANGE);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x78, LC_ONBODY_V1_HALF, &s, false, &p), LC_ERR_RANGE);
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, (lc_onbody_kind)0, &s, false, &p), LC_ERR_VERSION);
    lc_node_scales bad = s;
    bad.gyroscope_scale[1] = -1.0;
    CHECK_EQ_INT(lc_onbody_from_si(&x, 0x30, LC_ONBODY_V1_HALF, &bad, false, &p), LC_ERR_CONFIG);
}

static void test_diagnose(void)
{
    lc_onbody_packet p = base_packet(LC_ONBODY_V1_FULL);
    lc_onbody_problem d = lc_onbody_diagnose(&p);
    CHECK_EQ_INT(d.status, LC_OK);
    CHECK(d.field == NULL);
    p.heading = 3601;
    d = lc_onbody_diagnose(&p);
    CHECK_EQ_INT(d.status, LC_ERR_RANGE);
    CHECK(d.field && strcmp(d.field, "heading") == 0);
    CHECK_EQ_INT(d.value, 3601);
    p = base_packet(LC_ONBODY_V1_HALF);
    p.accelerometer[2] = -4097;
    d = lc_onbody_diagnose(&p);
    CHECK(d.field && strcmp(d.field, "accelerometer[2]") == 0);
    CHECK_EQ_INT(d.value, -4097);
    p = base_packet(LC_ONBODY_V1_HALF);
    p.gyroscope[1] = 1024;
    d = lc_onbody_diagnose(&p);
    CHECK(d.field && strcmp(d.field, "gyroscope[1]") == 0);
    p = base_packet(LC_ONBODY_V2);
    p.quaternion[0] = 100;
    d = lc_onbody_diagnose(&p);
    CHECK_EQ_INT(d.status, LC_ERR_NORM);
    CHECK(d.field && strcmp(d.field, "quaternion norm") == 0);
    p.quaternion[3] = -16385;
    d = lc_onbody_diagnose(&p);
    CHECK_EQ_INT(d.status, LC_ERR_RANGE);
    CHECK(d.field && strcmp(d.field, "quaternion[3]") == 0);
    p = base_packet(LC_ONBODY_V1_FULL);
    p.id = 0x78;
    d = lc_onbody_diagnose(&p);
    CHECK(d.field && strcmp(d.field, "id") == 0);
    CHECK_EQ_INT(d.value, 0x78);
    /* Unpack shows what decode rejects. */
    const uint8_t bytes[11] = {0x08, 0xFF, 0x00, 0x01, 0xF2, 0x10, 0x00, 0x00, 0x00, 0x00, 0x00};
    lc_onbody_packet raw;
    CHECK_EQ_INT(lc_onbody_decode(bytes, 11, &raw), LC_ERR_RESERVED);
    CHECK_EQ_INT(lc_onbody_unpack(bytes, 11, &raw), LC_OK);
    CHECK_EQ_INT(raw.id, 0x08);
    CHECK_EQ_INT(raw.gyroscope[0], 0x3FF);
    CHECK_EQ_INT(raw.gyroscope[2], 0x201);
    CHECK_EQ_INT(raw.accelerometer[0], 4096);
    CHECK_EQ_INT(lc_onbody_unpack(bytes, 10, &raw), LC_ERR_LENGTH);
}

/* ---- Version 3: raw magnetometer (docs/protocol.md section 8) -------------- */

static void test_v3(void)
{
    lc_node_scales s = lc_node_scales_default();
    lc_onbody_packet p = base_packet(LC_ONBODY_V3);
    p.gyroscope[0] = 382;
    p.accelerometer[2] = 256;
    p.heading = 1234;
    p.magnetometer[0] = 223;
    p.magnetometer[1] = -2000;
    p.magnetometer[2] = 2000;
    CHECK_EQ_INT(lc_onbody_size(LC_ONBODY_V3), 23);
    lc_onbody_kind kind;
    CHECK_EQ_INT(lc_onbody_kind_from_size(23, &kind), LC_OK);
    CHECK_EQ_INT(kind, LC_ONBODY_V3);
    check_round_trip(&p);

    /* The first 17 bytes are the v1 full packet of the same fields. */
    uint8_t v3[LC_ONBODY_MAX_SIZE], v1[LC_ONBODY_MAX_SIZE];
    size_t n3 = 0, n1 = 0;
    CHECK_EQ_INT(lc_onbody_encode(&p, v3, sizeof v3, &n3), LC_OK);
    lc_onbody_packet full = p;
    full.kind = LC_ONBODY_V1_FULL;
    CHECK_EQ_INT(lc_onbody_encode(&full, v1, sizeof v1, &n1), LC_OK);
    CHECK_EQ_INT(n3, 23);
    CHECK(memcmp(v3, v1, 17) == 0);
    CHECK_EQ_INT(v3[17], 0x00);
    CHECK_EQ_INT(v3[18], 0xDF);
    CHECK_EQ_INT(v3[19], 0xF8); /* -2000 = 0xF830 */
    CHECK_EQ_INT(v3[20], 0x30);

    /* SI: 0.1 uT per count; the compass as v1 full. */
    lc_imu_sample x;
    CHECK_EQ_INT(lc_onbody_to_si(&p, &s, &x), LC_OK);
    CHECK(x.has_gyroscope && x.has_compass && x.has_magnetometer && !x.has_quaternion);
    CHECK_NEAR(x.magnetometer[0], 22.3, 1e-12);
    CHECK_NEAR(x.magnetometer[1], -200.0, 1e-12);
    CHECK_NEAR(x.magnetometer[2], 200.0, 1e-12);
    CHECK_NEAR(x.heading, 123.4 * PI / 180.0, 1e-12);
    /* Other kinds have no magnetometer. */
    CHECK_EQ_INT(lc_onbody_to_si(&full, &s, &x), LC_OK);
    CHECK(!x.has_magnetometer && isnan(x.magnetometer[0]) && isnan(x.magnetometer[2]));

    /* Range: +-2000 legal, one beyond rejected with the field named. */
    p.magnetometer[1] = -2001;
    expect_encode(&p, LC_ERR_RANGE);
    lc_onbody_problem problem = lc_onbody_diagnose(&p);
    CHECK_EQ_INT(problem.status, LC_ERR_RANGE);
    CHECK(problem.field && strcmp(problem.field, "magnetometer[1]") == 0);
    CHECK_EQ_INT(problem.value, -2001);
    /* A v1 full packet ignores the magnetometer it does not carry. */
    full.magnetometer[0] = 32767;
    expect_encode(&full, LC_OK);

    /* From SI: quantised at 0.1 uT, halves away from zero, saturating at +-2000. */
    lc_imu_sample y;
    CHECK_EQ_INT(lc_onbody_to_si(&full, &s, &y), LC_OK);
    y.magnetometer[0] = 22.35;
    y.magnetometer[1] = -0.05;
    y.magnetometer[2] = 250.0;
    y.has_magnetometer = true;
    lc_onbody_packet q;
    CHECK_EQ_INT(lc_onbody_from_si(&y, 0x30, LC_ONBODY_V3, &s, false, &q), LC_ERR_RANGE);
    CHECK_EQ_INT(lc_onbody_from_si(&y, 0x30, LC_ONBODY_V3, &s, true, &q), LC_OK);
    CHECK_EQ_INT(q.magnetometer[0], 224); /* 22.35 / 0.1 = 223.50000000000003 */
    CHECK_EQ_INT(q.magnetometer[1], -1);
    CHECK_EQ_INT(q.magnetometer[2], 2000);
    y.magnetometer[1] = (double)NAN;
    CHECK_EQ_INT(lc_onbody_from_si(&y, 0x30, LC_ONBODY_V3, &s, true, &q), LC_ERR_RANGE);
    y.magnetometer[1] = 0.0;
    y.has_magnetometer = false;
    CHECK_EQ_INT(lc_onbody_from_si(&y, 0x30, LC_ONBODY_V3, &s, true, &q), LC_ERR_ARGUMENT);
}

int main(int argc, char **argv)
{
    lc_test_seed(0x2545F491u);
    if (argc < 2) {
        fprintf(stderr, "usage: test_onbody golden_vectors.txt\n");
        return 2;
    }
    test_golden(argv[1]);
    test_hand_computed();
    test_ranges();
    test_random_and_corrupted();
    test_sync_exhaustive();
    test_scales();
    test_to_si();
    test_from_si();
    test_diagnose();
    test_v3();
    return lc_test_finish("test_onbody");
}
