/*
 * Bridge stream: SLIP framing with SMBus PEC, the streaming decoder, its
 * counters and its sample (sync pulse) accounting.
 *
 * Oracles: the golden vectors, and a reference framer written here from
 * docs/protocol.md section 4 with a bit-at-a-time CRC-8 (x^8 + x^2 + x + 1).
 * Chunks are fed from heap buffers of exactly their size, so that
 * AddressSanitizer sees any read past the length given.
 */
#include <stdlib.h>
#include <string.h>

#include "golden.h"
#include "harness.h"
#include "loomcap/bridge.h"

static int hex_nibble(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static size_t parse_hex(const char *text, uint8_t *out, size_t capacity)
{
    if (!text || strcmp(text, "-") == 0) return 0;
    size_t n = strlen(text) / 2;
    if (n > capacity) n = capacity;
    for (size_t i = 0; i < n; i++)
        out[i] = (uint8_t)(hex_nibble(text[2 * i]) * 16 + hex_nibble(text[2 * i + 1]));
    return n;
}

/* ---- Reference framer ------------------------------------------------------ */

static uint8_t crc8_bitwise(const uint8_t *d, size_t n)
{
    uint8_t crc = 0;
    for (size_t i = 0; i < n; i++) {
        crc ^= d[i];
        for (int b = 0; b < 8; b++)
            crc = (uint8_t)((crc & 0x80) ? ((crc << 1) ^ 0x07) : (crc << 1));
    }
    return crc;
}

/* SLIP-frames n content bytes as they are (no PEC added). */
static size_t slip_content(const uint8_t *content, size_t n, uint8_t *out)
{
    size_t at = 0;
    out[at++] = 0xC0;
    for (size_t i = 0; i < n; i++) {
        if (content[i] == 0xC0) {
            out[at++] = 0xDB;
            out[at++] = 0xDC;
        } else if (content[i] == 0xDB) {
            out[at++] = 0xDB;
            out[at++] = 0xDD;
        } else {
            out[at++] = content[i];
        }
    }
    out[at++] = 0xC0;
    return at;
}

/* Frame of address + data with the PEC computed here. */
static size_t reference_frame(uint8_t address, const uint8_t *data, size_t n, uint8_t *out)
{
    uint8_t content[80];
    content[0] = address;
    memcpy(content + 1, data, n);
    content[n + 1] = crc8_bitwise(content, n + 1);
    return slip_content(content, n + 2, out);
}

/* ---- Helpers ---------------------------------------------------------------- */

static int records_equal(const lc_bus_record *a, const lc_bus_record *b)
{
    if (a->kind != b->kind || a->sample != b->sample) return 0;
    if (a->kind == LC_BUS_RECORD_SYNC)
        return a->sync.timer_address == b->sync.timer_address && a->sync.sequence == b->sync.sequence;
    const lc_onbody_packet *p = &a->packet, *q = &b->packet;
    if (p->kind != q->kind || p->id != q->id || p->heading != q->heading || p->pitch != q->pitch ||
        p->roll != q->roll)
        return 0;
    for (int i = 0; i < 3; i++)
        if (p->gyroscope[i] != q->gyroscope[i] || p->accelerometer[i] != q->accelerometer[i]) return 0;
    for (int i = 0; i < 4; i++)
        if (p->quaternion[i] != q->quaternion[i]) return 0;
    for (int i = 0; i < 3; i++)
        if (p->magnetometer[i] != q->magnetometer[i]) return 0;
    return 1;
}

static void check_accounting(const lc_bridge_decoder *d)
{
    CHECK_EQ_INT(d->counters.bytes,
                 d->accepted_bytes + d->counters.skipped_bytes + lc_bridge_decoder_buffered(d));
}

#define MAX_RECORDS 8192

typedef struct run_result {
    lc_bus_record records[MAX_RECORDS];
    size_t count;
    lc_bridge_decoder decoder;
} run_result;

/* Decodes stream in chunks of chunk bytes (each copied to its own heap block
 * of exactly that size), then signals the end of the stream. */
static void run_decoder(const uint8_t *stream, size_t length, size_t chunk, run_result *out)
{
    lc_bridge_decoder_init(&out->decoder);
    out->count = 0;
    for (size_t start = 0; start < length; start += chunk) {
        size_t n = length - start < chunk ? length - start : chunk;
        uint8_t *block = malloc(n);
        if (!block) abort();
        memcpy(block, stream + start, n);
        size_t at = 0;
        for (;;) {
            size_t consumed = 0;
            lc_bus_record record;
            lc_status s = lc_bridge_decoder_step(&out->decoder, block + at, n - at, &consumed, &record);
            CHECK(consumed <= n - at);
            at += consumed;
            check_accounting(&out->decoder);
            if (s == LC_OK) {
                if (out->count < MAX_RECORDS) out->records[out->count++] = record;
                continue;
            }
            CHECK_EQ_INT(s, LC_NEED_MORE);
            CHECK_EQ_INT(at, n);
            break;
        }
        free(block);
    }
    lc_bridge_decoder_finish(&out->decoder);
    CHECK_EQ_INT(lc_bridge_decoder_buffered(&out->decoder), 0);
    check_accounting(&out->decoder);
}


static lc_onbody_packet random_packet(void)
{
    lc_onbody_packet p;
    memset(&p, 0, sizeof p);
    long pick = lc_test_random_range(1, 4);
    p.kind = pick == 4 ? LC_ONBODY_V3 : (lc_onbody_kind)pick;
    p.id = (uint8_t)lc_test_random_range(LC_NODE_ID_MIN, LC_NODE_ID_MAX);
    for (int i = 0; i < 3; i++) p.accelerometer[i] = (int16_t)lc_test_random_range(-4096, 4095);
    if (p.kind == LC_ONBODY_V2) {
        int16_t unit[4][4] = {{16384, 0, 0, 0}, {0, 0, 0, -16384}, {8192, 8192, -8192, 8192},
                              {11585, 0, 11585, 0}};
        memcpy(p.quaternion, unit[lc_test_random() % 4], sizeof p.quaternion);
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

/* ---- Golden vectors ------------------------------------------------------------ */

static void visit_frame(const golden_vector *v, void *context)
{
    (void)context;
    lc_bus_transaction t;
    memset(&t, 0, sizeof t);
    int found = 0;
    t.address_byte = (uint8_t)golden_int(v, "address", &found);
    CHECK(found);
    t.length = (uint8_t)parse_hex(golden_str(v, "data"), t.data, sizeof t.data);

    uint8_t out[LC_BRIDGE_MAX_FRAME_SIZE], ref[LC_BRIDGE_MAX_FRAME_SIZE];
    size_t written = 0;
    CHECK_EQ_INT(lc_bridge_encode(&t, out, sizeof out, &written), LC_OK);
    CHECK_EQ_INT(written, v->length);
    CHECK(written == v->length && memcmp(out, v->bytes, written) == 0);
    CHECK(written <= LC_BRIDGE_FRAME_MAX_SIZE(t.length));
    size_t n = reference_frame(t.address_byte, t.data, t.length, ref);
    CHECK(n == v->length && memcmp(ref, v->bytes, n) == 0);

    lc_bus_transaction back;
    CHECK_EQ_INT(lc_bridge_decode_frame(v->bytes, v->length, &back), LC_OK);
    CHECK_EQ_INT(back.address_byte, t.address_byte);
    CHECK_EQ_INT(back.length, t.length);
    CHECK(memcmp(back.data, t.data, t.length) == 0);

    /* Through the stream decoder: accepted unless it is not ours. */
    static run_result r;
    run_decoder(v->bytes, v->length, v->length, &r);
    int ours = t.address_byte == 0x10 || t.address_byte == 0x00;
    CHECK_EQ_INT(r.count, ours ? 1 : 0);
    CHECK_EQ_INT(r.decoder.counters.rejected, ours ? 0 : 1);
    if (ours) CHECK_EQ_INT(r.decoder.accepted_bytes, v->length);
}

static void visit_reject(const golden_vector *v, void *context)
{
    (void)context;
    lc_status want = golden_status(golden_str(v, "status"));
    static run_result r;
    for (size_t chunk = 1; chunk <= v->length; chunk += (chunk < 4 ? 1 : 5)) {
        run_decoder(v->bytes, v->length, chunk, &r);
        CHECK_EQ_INT(r.count, 0);
        CHECK_EQ_INT(r.decoder.counters.records, 0);
        CHECK_EQ_INT(r.decoder.counters.rejected, 1);
        int index = -(int)want;
        if (index > 0 && index < LC_STATUS_REASONS &&
            r.decoder.counters.rejected_by_reason[index] != 1) {
            fprintf(stderr, "golden line %d: not rejected for %s\n", v->line, golden_str(v, "status"));
            lc_test_failures++;
        }
        lc_test_checks++;
        CHECK_EQ_INT(r.decoder.counters.skipped_bytes, v->length);
    }
}

static void visit_stream(const golden_vector *v, void *context)
{
    (void)context;
    static run_result whole, part;
    run_decoder(v->bytes, v->length, v->length, &whole);
    const lc_bridge_decoder *d = &whole.decoder;
    CHECK_EQ_INT(d->counters.bytes, golden_int(v, "bytes", NULL));
    CHECK_EQ_INT(d->counters.records, golden_int(v, "records", NULL));
    CHECK_EQ_INT(d->counters.rejected, golden_int(v, "rejected", NULL));
    CHECK_EQ_INT(d->counters.skipped_bytes, golden_int(v, "skipped", NULL));
    CHECK_EQ_INT(d->counters.rejected_by_reason[-LC_ERR_CHECKSUM],
                 golden_int(v, "checksum_rejected", NULL));
    CHECK_EQ_INT(d->clock.sample, golden_int(v, "final_sample", NULL));
    CHECK_EQ_INT(d->clock.missed_syncs, golden_int(v, "missed_syncs", NULL));
    for (size_t chunk = 1; chunk <= 64; chunk++) {
        run_decoder(v->bytes, v->length, chunk, &part);
        CHECK_EQ_INT(part.count, whole.count);
        for (size_t i = 0; i < whole.count && i < part.count; i++)
            CHECK(records_equal(&whole.records[i], &part.records[i]));
        CHECK(memcmp(&part.decoder.counters, &whole.decoder.counters, sizeof(lc_stream_counters)) == 0);
    }
}

static void test_golden(const char *path)
{
    CHECK(golden_for_each(path, "bridge_frame", visit_frame, NULL) >= 5);
    CHECK(golden_for_each(path, "bridge_reject", visit_reject, NULL) >= 15);
    CHECK(golden_for_each(path, "bridge_stream", visit_stream, NULL) >= 1);
}

/* ---- Encoder --------------------------------------------------------------------- */

static void test_encoder(void)
{
    lc_bus_transaction t;
    memset(&t, 0, sizeof t);
    uint8_t out[LC_BRIDGE_MAX_FRAME_SIZE + 8], ref[LC_BRIDGE_MAX_FRAME_SIZE + 8];
    size_t written = 0;
    CHECK_EQ_INT(LC_BRIDGE_MAX_FRAME_SIZE, 70);

    /* Random transactions of every length against the reference framer;
     * escape-heavy data included. */
    for (int iteration = 0; iteration < 5000; iteration++) {
        t.address_byte = (uint8_t)lc_test_random();
        t.length = (uint8_t)(iteration % (LC_BRIDGE_MAX_DATA + 1));
        for (size_t i = 0; i < t.length; i++) {
            uint32_t r = lc_test_random();
            t.data[i] = (r & 3) == 0 ? 0xC0 : (r & 3) == 1 ? 0xDB : (uint8_t)(r >> 8);
        }
        CHECK_EQ_INT(lc_bridge_encode(&t, out, sizeof out, &written), LC_OK);
        size_t n = reference_frame(t.address_byte, t.data, t.length, ref);
        CHECK(written == n && memcmp(out, ref, n) == 0);
        CHECK(written <= LC_BRIDGE_FRAME_MAX_SIZE(t.length));
        /* Exact capacity is enough; one less writes nothing. */
        uint8_t *exact = malloc(n);
        if (!exact) abort();
        CHECK_EQ_INT(lc_bridge_encode(&t, exact, n, &written), LC_OK);
        memset(exact, 0x5A, n);
        size_t untouched = 12345;
        CHECK_EQ_INT(lc_bridge_encode(&t, exact, n - 1, &untouched), LC_ERR_LENGTH);
        CHECK_EQ_INT(untouched, 12345);
        CHECK_EQ_INT(exact[0], 0x5A);
        free(exact);
        /* And it decodes back. */
        lc_bus_transaction back;
        CHECK_EQ_INT(lc_bridge_decode_frame(ref, n, &back), LC_OK);
        CHECK(back.address_byte == t.address_byte && back.length == t.length &&
              memcmp(back.data, t.data, t.length) == 0);
    }
    /* The worst case is reached: every content byte escaped. */
    memset(&t, 0, sizeof t);
    t.address_byte = 0xC0;
    t.length = LC_BRIDGE_MAX_DATA;
    int reached = 0;
    for (int last = 0; last < 256 && !reached; last++) {
        memset(t.data, 0xDB, sizeof t.data);
        t.data[LC_BRIDGE_MAX_DATA - 1] = (uint8_t)last;
        if (last != 0xC0 && last != 0xDB) continue;
        CHECK_EQ_INT(lc_bridge_encode(&t, out, sizeof out, &written), LC_OK);
        if (written == LC_BRIDGE_MAX_FRAME_SIZE) reached = 1;
        CHECK(written <= LC_BRIDGE_MAX_FRAME_SIZE);
    }
    memset(t.data, 0xDB, sizeof t.data);
    for (uint8_t a = 0; !reached && a < 2; a++) {
        /* Vary the address over the two escaped values as well. */
        t.address_byte = a ? 0xDB : 0xC0;
        for (int mask = 0; mask < 1 << 12 && !reached; mask++) {
            for (int i = 0; i < 12; i++) t.data[i] = (mask >> i & 1) ? 0xC0 : 0xDB;
            CHECK_EQ_INT(lc_bridge_encode(&t, out, sizeof out, &written), LC_OK);
            if (written == LC_BRIDGE_MAX_FRAME_SIZE) reached = 1;
        }
    }
    CHECK(reached);

    t.length = LC_BRIDGE_MAX_DATA + 1;
    CHECK_EQ_INT(lc_bridge_encode(&t, out, sizeof out, &written), LC_ERR_LENGTH);
    CHECK_EQ_INT(lc_bridge_encode(NULL, out, sizeof out, &written), LC_ERR_ARGUMENT);

    /* Helpers validate what they frame. */
    lc_onbody_packet p = random_packet();
    p.kind = LC_ONBODY_V1_FULL;
    p.heading = 3601;
    CHECK_EQ_INT(lc_bridge_encode_onbody(&p, out, sizeof out, &written), LC_ERR_RANGE);
    p.heading = 3600;
    CHECK_EQ_INT(lc_bridge_encode_onbody(&p, out, sizeof out, &written), LC_OK);
    uint8_t packet_bytes[LC_ONBODY_MAX_SIZE];
    size_t pn = 0;
    CHECK_EQ_INT(lc_onbody_encode(&p, packet_bytes, sizeof packet_bytes, &pn), LC_OK);
    size_t n = reference_frame(0x10, packet_bytes, pn, ref);
    CHECK(written == n && memcmp(out, ref, n) == 0);
    lc_sync_message m = {0x0A, 0xC0};
    CHECK_EQ_INT(lc_bridge_encode_sync(&m, out, sizeof out, &written), LC_OK);
    const uint8_t sync_frame[] = {0xC0, 0x00, 0x15, 0xDB, 0xDC, 0x58, 0xC0}; /* hand-computed */
    CHECK(written == sizeof sync_frame && memcmp(out, sync_frame, written) == 0);
    m.timer_address = 0x78;
    CHECK_EQ_INT(lc_bridge_encode_sync(&m, out, sizeof out, &written), LC_ERR_RANGE);

    /* decode_frame's own framing errors. */
    lc_bus_transaction back;
    const uint8_t no_open[] = {0x00, 0x15, 0x00, 0x00, 0xC0};
    const uint8_t inner_end[] = {0xC0, 0x00, 0xC0, 0x15, 0x00, 0xC0};
    const uint8_t esc_last[] = {0xC0, 0x00, 0x15, 0xDB, 0xC0};
    const uint8_t bad_esc[] = {0xC0, 0x00, 0x15, 0xDB, 0x01, 0x00, 0xC0};
    const uint8_t only_address[] = {0xC0, 0x10, 0xC0};
    CHECK_EQ_INT(lc_bridge_decode_frame(no_open, sizeof no_open, &back), LC_ERR_RESERVED);
    CHECK_EQ_INT(lc_bridge_decode_frame(inner_end, sizeof inner_end, &back), LC_ERR_RESERVED);
    CHECK_EQ_INT(lc_bridge_decode_frame(esc_last, sizeof esc_last, &back), LC_ERR_RESERVED);
    CHECK_EQ_INT(lc_bridge_decode_frame(bad_esc, sizeof bad_esc, &back), LC_ERR_RESERVED);
    CHECK_EQ_INT(lc_bridge_decode_frame(only_address, sizeof only_address, &back), LC_ERR_LENGTH);
    CHECK_EQ_INT(lc_bridge_decode_frame(sync_frame, 1, &back), LC_ERR_RESERVED);
    uint8_t bad_pec[sizeof sync_frame];
    memcpy(bad_pec, sync_frame, sizeof bad_pec);
    bad_pec[5] ^= 0x10;
    CHECK_EQ_INT(lc_bridge_decode_frame(bad_pec, sizeof bad_pec, &back), LC_ERR_CHECKSUM);
}

/* ---- A long stream with every kind of fault, in every chunk size ------------------ */

#define STREAM_CAPACITY 200000

typedef struct expectation {
    lc_bus_record records[MAX_RECORDS];
    size_t count;
    uint64_t rejected_by_reason[LC_STATUS_REASONS];
    uint64_t rejected;
    uint64_t truncated; /* rejected as LC_ERR_CHECKSUM or LC_ERR_LENGTH */
    uint64_t sample, missed;
} expectation;

static size_t append(uint8_t *stream, size_t at, const uint8_t *bytes, size_t n)
{
    if (at + n > STREAM_CAPACITY) abort();
    memcpy(stream + at, bytes, n);
    return at + n;
}

static void expect_reject(expectation *e, lc_status reason)
{
    e->rejected++;
    e->rejected_by_reason[-(int)reason]++;
}

static size_t build_stream(uint8_t *stream, expectation *e)
{
    memset(e, 0, sizeof *e);
    size_t at = 0;
    uint8_t frame[LC_BRIDGE_MAX_FRAME_SIZE * 2];
    size_t n;
    /* Garbage before the first delimiter. */
    for (int i = 0; i < 37; i++) {
        uint8_t g = (uint8_t)(lc_test_random() % 0xC0);
        at = append(stream, at, &g, 1);
    }
    uint8_t sequence = 200;
    int have_sequence = 0;
    while (e->count < 3000) {
        uint32_t choice = lc_test_random() % 100;
        if (choice < 55) { /* a valid packet */
            lc_onbody_packet p = random_packet();
            CHECK_EQ_INT(lc_bridge_encode_onbody(&p, frame, sizeof frame, &n), LC_OK);
            at = append(stream, at, frame, n);
            lc_bus_record r;
            memset(&r, 0, sizeof r);
            r.kind = LC_BUS_RECORD_ONBODY;
            r.packet = p;
            r.sample = e->sample;
            e->records[e->count++] = r;
        } else if (choice < 70) { /* a sync pulse, sometimes after missed ones */
            unsigned skip = lc_test_random() % 8 == 0 ? 1u + lc_test_random() % 5u : 0u;
            sequence = (uint8_t)(sequence + 1u + skip);
            lc_sync_message m = {0x0A, sequence};
            CHECK_EQ_INT(lc_bridge_encode_sync(&m, frame, sizeof frame, &n), LC_OK);
            at = append(stream, at, frame, n);
            uint64_t advance = have_sequence ? 1u + skip : 1u;
            e->missed += advance - 1;
            e->sample += advance;
            have_sequence = 1;
            lc_bus_record r;
            memset(&r, 0, sizeof r);
            r.kind = LC_BUS_RECORD_SYNC;
            r.sync = m;
            r.sample = e->sample;
            e->records[e->count++] = r;
        } else if (choice < 73) { /* bad PEC */
            lc_onbody_packet p = random_packet();
            uint8_t content[40];
            size_t pn = 0;
            content[0] = 0x10;
            CHECK_EQ_INT(lc_onbody_encode(&p, content + 1, sizeof content - 1, &pn), LC_OK);
            content[pn + 1] = (uint8_t)(crc8_bitwise(content, pn + 1) ^ (1u << (lc_test_random() % 8)));
            n = slip_content(content, pn + 2, frame);
            at = append(stream, at, frame, n);
            expect_reject(e, LC_ERR_CHECKSUM);
        } else if (choice < 76) { /* bad escape inside the frame */
            lc_onbody_packet p = random_packet();
            CHECK_EQ_INT(lc_bridge_encode_onbody(&p, frame, sizeof frame, &n), LC_OK);
            size_t cut = 2 + lc_test_random() % (n - 3);
            uint8_t bad[2] = {0xDB, (uint8_t)(lc_test_random() % 0xC0)};
            at = append(stream, at, frame, cut);
            at = append(stream, at, bad, 2);
            at = append(stream, at, frame + cut, n - cut);
            expect_reject(e, LC_ERR_RESERVED);
        } else if (choice < 78) { /* oversize */
            uint8_t data[40];
            for (size_t i = 0; i < sizeof data; i++) data[i] = (uint8_t)lc_test_random();
            n = reference_frame(0x10, data, sizeof data, frame);
            at = append(stream, at, frame, n);
            expect_reject(e, LC_ERR_LENGTH);
        } else if (choice < 81) { /* a length that fits no packet */
            uint8_t data[LC_BRIDGE_MAX_DATA];
            size_t len = (size_t)lc_test_random_range(0, LC_BRIDGE_MAX_DATA);
            if (len == 11 || len == 15 || len == 17 || len == 23) len = 12;
            for (size_t i = 0; i < len; i++) data[i] = (uint8_t)lc_test_random();
            n = reference_frame(0x10, data, len, frame);
            at = append(stream, at, frame, n);
            expect_reject(e, LC_ERR_LENGTH);
        } else if (choice < 83) { /* someone else's write, or a read */
            uint8_t data[2] = {0x50, 0x00};
            int read = lc_test_random() % 2;
            uint8_t address = read ? (uint8_t)(lc_test_random_range(1, 127) * 2 + 1) : 0x32;
            n = reference_frame(address, data, 1 + lc_test_random() % 2, frame);
            at = append(stream, at, frame, n);
            expect_reject(e, read ? LC_ERR_RESERVED : LC_ERR_VERSION);
        } else if (choice < 86) { /* out-of-range field with a good PEC */
            uint8_t packet[LC_ONBODY_MAX_SIZE];
            lc_onbody_packet p = random_packet();
            p.kind = LC_ONBODY_V1_FULL;
            p.heading = 0;
            size_t pn = 0;
            CHECK_EQ_INT(lc_onbody_encode(&p, packet, sizeof packet, &pn), LC_OK);
            lc_status reason = LC_ERR_RANGE;
            switch (lc_test_random() % 4) {
            case 0: packet[0] = (uint8_t)(lc_test_random() % 9); break;         /* ID below 0x09 */
            case 1: packet[11] = 0x0E; packet[12] = 0x11; break;     /* heading 3601 */
            case 2: packet[5] = 0x10; break;                         /* ax >= 4096 */
            default: packet[4] |= 0x80; reason = LC_ERR_RESERVED; break; /* G bit 7 */
            }
            n = reference_frame(0x10, packet, pn, frame);
            at = append(stream, at, frame, n);
            expect_reject(e, reason);
        } else if (choice < 89) { /* a frame cut short by the next one's delimiter */
            lc_onbody_packet p = random_packet();
            CHECK_EQ_INT(lc_bridge_encode_onbody(&p, frame, sizeof frame, &n), LC_OK);
            size_t keep = 3 + lc_test_random() % (n - 5);
            if (frame[keep - 1] == 0xDB) keep--; /* do not end on an escape */
            at = append(stream, at, frame, keep);
            e->truncated++;
            e->rejected++;
        } else if (choice < 94) { /* extra delimiters */
            uint8_t ends[3] = {0xC0, 0xC0, 0xC0};
            at = append(stream, at, ends, 1 + lc_test_random() % 3);
        } else { /* a valid frame sharing its opening delimiter with the last one */
            if (at > 0 && stream[at - 1] == 0xC0) {
                lc_sync_message m = {0x0B, (uint8_t)(sequence + 1u)};
                sequence++;
                CHECK_EQ_INT(lc_bridge_encode_sync(&m, frame, sizeof frame, &n), LC_OK);
                at = append(stream, at, frame + 1, n - 1);
                e->sample += 1u;
                have_sequence = 1;
                lc_bus_record r;
                memset(&r, 0, sizeof r);
                r.kind = LC_BUS_RECORD_SYNC;
                r.sync = m;
                r.sample = e->sample;
                e->records[e->count++] = r;
            }
        }
    }
    return at;
}

static void test_long_stream(void)
{
    static uint8_t stream[STREAM_CAPACITY];
    static expectation e;
    static run_result whole, part;
    size_t length = build_stream(stream, &e);

    run_decoder(stream, length, length, &whole);
    const lc_bridge_decoder *d = &whole.decoder;
    CHECK_EQ_INT(whole.count, e.count);
    size_t mismatches = 0;
    for (size_t i = 0; i < e.count && i < whole.count; i++)
        if (!records_equal(&whole.records[i], &e.records[i])) mismatches++;
    CHECK_EQ_INT(mismatches, 0);
    CHECK_EQ_INT(d->counters.records, e.count);
    CHECK_EQ_INT(d->counters.bytes, length);
    CHECK_EQ_INT(d->counters.rejected, e.rejected);
    CHECK_EQ_INT(d->counters.rejected_by_reason[-LC_ERR_RESERVED], e.rejected_by_reason[-LC_ERR_RESERVED]);
    CHECK_EQ_INT(d->counters.rejected_by_reason[-LC_ERR_VERSION], e.rejected_by_reason[-LC_ERR_VERSION]);
    CHECK_EQ_INT(d->counters.rejected_by_reason[-LC_ERR_RANGE], e.rejected_by_reason[-LC_ERR_RANGE]);
    CHECK_EQ_INT(d->counters.rejected_by_reason[-LC_ERR_CHECKSUM] +
                     d->counters.rejected_by_reason[-LC_ERR_LENGTH],
                 e.rejected_by_reason[-LC_ERR_CHECKSUM] + e.rejected_by_reason[-LC_ERR_LENGTH] +
                     e.truncated);
    CHECK(d->counters.rejected_by_reason[-LC_ERR_CHECKSUM] >= e.rejected_by_reason[-LC_ERR_CHECKSUM]);
    CHECK_EQ_INT(d->clock.sample, e.sample);
    CHECK(e.missed > 0);
    CHECK(e.rejected > 100);

    for (size_t chunk = 1; chunk <= 64; chunk++) {
        run_decoder(stream, length, chunk, &part);
        CHECK_EQ_INT(part.count, whole.count);
        size_t differ = 0;
        for (size_t i = 0; i < whole.count && i < part.count; i++)
            if (!records_equal(&whole.records[i], &part.records[i])) differ++;
        CHECK_EQ_INT(differ, 0);
        CHECK(memcmp(&part.decoder.counters, &d->counters, sizeof d->counters) == 0);
        CHECK_EQ_INT(part.decoder.accepted_bytes, d->accepted_bytes);
        CHECK_EQ_INT(part.decoder.clock.missed_syncs, d->clock.missed_syncs);
    }
    /* Uneven chunks too. */
    lc_bridge_decoder_init(&part.decoder);
    size_t count = 0;
    for (size_t at = 0; at < length;) {
        size_t n = 1 + lc_test_random() % 300;
        if (n > length - at) n = length - at;
        size_t used = 0;
        while (used < n) {
            size_t consumed;
            lc_bus_record r;
            lc_status s = lc_bridge_decoder_step(&part.decoder, stream + at + used, n - used, &consumed, &r);
            used += consumed;
            if (s == LC_OK) {
                if (count < whole.count) CHECK(records_equal(&r, &whole.records[count]));
                count++;
            }
        }
        at += n;
    }
    lc_bridge_decoder_finish(&part.decoder);
    CHECK_EQ_INT(count, whole.count);
    CHECK(memcmp(&part.decoder.counters, &d->counters, sizeof d->counters) == 0);
}

/* ---- Sample accounting ------------------------------------------------------------------ */

static void test_samples(void)
{
    uint8_t stream[1024];
    size_t at = 0, n = 0;
    lc_onbody_packet p = random_packet();
    /* sequence: (packet) 250 (packet) 251 253 (packet) 253 254 0 (packet) */
    const int plan[] = {-1, 250, -1, 251, 253, -1, 253, 254, 0, -1};
    const uint64_t want_sample[] = {0, 1, 1, 2, 4, 4, 260, 261, 263, 263};
    for (size_t i = 0; i < sizeof plan / sizeof plan[0]; i++) {
        if (plan[i] < 0) {
            CHECK_EQ_INT(lc_bridge_encode_onbody(&p, stream + at, sizeof stream - at, &n), LC_OK);
        } else {
            lc_sync_message m = {0x0A, (uint8_t)plan[i]};
            CHECK_EQ_INT(lc_bridge_encode_sync(&m, stream + at, sizeof stream - at, &n), LC_OK);
        }
        at += n;
    }
    static run_result r;
    run_decoder(stream, at, 3, &r);
    CHECK_EQ_INT(r.count, sizeof plan / sizeof plan[0]);
    for (size_t i = 0; i < r.count; i++) {
        CHECK_EQ_INT(r.records[i].sample, want_sample[i]);
        CHECK_EQ_INT(r.records[i].kind, plan[i] < 0 ? LC_BUS_RECORD_ONBODY : LC_BUS_RECORD_SYNC);
        if (plan[i] >= 0) CHECK_EQ_INT(r.records[i].sync.sequence, plan[i]);
    }
    CHECK_EQ_INT(r.decoder.clock.syncs, 6);
    CHECK_EQ_INT(r.decoder.clock.missed_syncs, 1 + 255 + 1);
    CHECK_EQ_INT(r.decoder.clock.sample, 263);
    /* A rejected sync does not advance time. */
    lc_bridge_decoder d;
    lc_bridge_decoder_init(&d);
    lc_sync_message m = {0x0A, 9};
    CHECK_EQ_INT(lc_bridge_encode_sync(&m, stream, sizeof stream, &n), LC_OK);
    stream[n - 2] ^= 0xFF; /* PEC */
    size_t consumed;
    lc_bus_record rec;
    CHECK_EQ_INT(lc_bridge_decoder_step(&d, stream, n, &consumed, &rec), LC_NEED_MORE);
    CHECK_EQ_INT(d.clock.sample, 0);
    CHECK_EQ_INT(d.counters.rejected_by_reason[-LC_ERR_CHECKSUM], 1);
}

/* ---- Edge cases of the decoder ------------------------------------------------------------------ */

static void test_decoder_edges(void)
{
    lc_bridge_decoder d;
    lc_bus_record rec;
    size_t consumed = 99;
    lc_bridge_decoder_init(&d);
    CHECK_EQ_INT(lc_bridge_decoder_step(&d, NULL, 0, &consumed, &rec), LC_NEED_MORE);
    CHECK_EQ_INT(consumed, 0);
    CHECK_EQ_INT(lc_bridge_decoder_step(&d, NULL, 5, &consumed, &rec), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_bridge_decoder_step(NULL, (const uint8_t *)"", 0, &consumed, &rec), LC_ERR_ARGUMENT);

    /* Garbage only: all skipped, nothing rejected. */
    uint8_t garbage[500];
    for (size_t i = 0; i < sizeof garbage; i++) garbage[i] = (uint8_t)(lc_test_random() % 0xC0);
    static run_result r;
    run_decoder(garbage, sizeof garbage, 7, &r);
    CHECK_EQ_INT(r.count, 0);
    CHECK_EQ_INT(r.decoder.counters.rejected, 0);
    CHECK_EQ_INT(r.decoder.counters.skipped_bytes, sizeof garbage);

    /* Delimiters only: skipped, nothing rejected; the last one stays buffered
     * until the end of the stream. */
    uint8_t ends[10];
    memset(ends, 0xC0, sizeof ends);
    lc_bridge_decoder_init(&d);
    CHECK_EQ_INT(lc_bridge_decoder_step(&d, ends, sizeof ends, &consumed, &rec), LC_NEED_MORE);
    CHECK_EQ_INT(d.counters.skipped_bytes, 9);
    CHECK_EQ_INT(lc_bridge_decoder_buffered(&d), 1);
    CHECK_EQ_INT(d.counters.rejected, 0);
    lc_bridge_decoder_finish(&d);
    CHECK_EQ_INT(d.counters.skipped_bytes, 10);
    CHECK_EQ_INT(d.counters.rejected, 0);

    /* A frame truncated by the end of the stream: buffered, then rejected on finish. */
    uint8_t frame[LC_BRIDGE_MAX_FRAME_SIZE];
    size_t n = 0;
    lc_onbody_packet p = random_packet();
    CHECK_EQ_INT(lc_bridge_encode_onbody(&p, frame, sizeof frame, &n), LC_OK);
    lc_bridge_decoder_init(&d);
    CHECK_EQ_INT(lc_bridge_decoder_step(&d, frame, n - 1, &consumed, &rec), LC_NEED_MORE);
    CHECK_EQ_INT(consumed, n - 1);
    CHECK_EQ_INT(lc_bridge_decoder_buffered(&d), n - 1);
    CHECK_EQ_INT(d.counters.rejected, 0);
    check_accounting(&d);
    /* The closing delimiter arrives after all: the record completes. */
    CHECK_EQ_INT(lc_bridge_decoder_step(&d, frame + n - 1, 1, &consumed, &rec), LC_OK);
    CHECK_EQ_INT(d.accepted_bytes, n);
    lc_bridge_decoder_init(&d);
    CHECK_EQ_INT(lc_bridge_decoder_step(&d, frame, n - 1, &consumed, &rec), LC_NEED_MORE);
    lc_bridge_decoder_finish(&d);
    CHECK_EQ_INT(d.counters.rejected_by_reason[-LC_ERR_LENGTH], 1);
    CHECK_EQ_INT(d.counters.skipped_bytes, n - 1);
    check_accounting(&d);

    /* Two records in one chunk: the first return stops right after it. */
    uint8_t two[2 * LC_BRIDGE_MAX_FRAME_SIZE];
    size_t n1 = 0, n2 = 0;
    CHECK_EQ_INT(lc_bridge_encode_onbody(&p, two, sizeof two, &n1), LC_OK);
    lc_sync_message m = {0x0A, 1};
    CHECK_EQ_INT(lc_bridge_encode_sync(&m, two + n1, sizeof two - n1, &n2), LC_OK);
    lc_bridge_decoder_init(&d);
    CHECK_EQ_INT(lc_bridge_decoder_step(&d, two, n1 + n2, &consumed, &rec), LC_OK);
    CHECK_EQ_INT(consumed, n1);
    CHECK_EQ_INT(rec.kind, LC_BUS_RECORD_ONBODY);
    CHECK_EQ_INT(rec.sample, 0);
    CHECK_EQ_INT(lc_bridge_decoder_step(&d, two + n1, n2, &consumed, &rec), LC_OK);
    CHECK_EQ_INT(consumed, n2);
    CHECK_EQ_INT(rec.kind, LC_BUS_RECORD_SYNC);
    CHECK_EQ_INT(rec.sample, 1);
    CHECK_EQ_INT(d.accepted_bytes, n1 + n2);
    CHECK_EQ_INT(d.counters.skipped_bytes, 0);

    /* After an oversize frame the decoder resynchronises on the next delimiter. */
    uint8_t big[200];
    size_t at = 0;
    big[at++] = 0xC0;
    for (int i = 0; i < 100; i++) big[at++] = (uint8_t)(i % 0xC0);
    memcpy(big + at, two, n1);
    at += n1;
    run_decoder(big, at, 5, &r);
    CHECK_EQ_INT(r.count, 1);
    CHECK_EQ_INT(r.decoder.counters.rejected_by_reason[-LC_ERR_LENGTH], 1);
    CHECK_EQ_INT(r.decoder.counters.skipped_bytes, 101);
}

/* ---- Noise: random bytes and bit flips never break the invariants ------------------------------------- */

static void test_noise(void)
{
    static uint8_t stream[60000];
    static run_result r;
    for (int round = 0; round < 4; round++) {
        for (size_t i = 0; i < sizeof stream; i++) {
            uint32_t x = lc_test_random();
            stream[i] = (x & 15) == 0 ? 0xC0 : (x & 15) == 1 ? 0xDB : (uint8_t)(x >> 8);
        }
        run_decoder(stream, sizeof stream, 1 + (size_t)round * 13, &r);
        for (size_t i = 0; i < r.count; i++) {
            if (r.records[i].kind == LC_BUS_RECORD_ONBODY)
                CHECK_EQ_INT(lc_onbody_validate(&r.records[i].packet), LC_OK);
        }
        CHECK(r.decoder.counters.rejected > 100);
    }
    /* A valid stream with flipped bits: accepted records are all legal and
     * no more than were sent. */
    size_t at = 0;
    size_t sent = 0;
    while (at + LC_BRIDGE_MAX_FRAME_SIZE < sizeof stream) {
        size_t n = 0;
        lc_onbody_packet p = random_packet();
        CHECK_EQ_INT(lc_bridge_encode_onbody(&p, stream + at, sizeof stream - at, &n), LC_OK);
        at += n;
        sent++;
    }
    for (int flips = 0; flips < 300; flips++) {
        size_t bit = lc_test_random() % (at * 8);
        stream[bit / 8] ^= (uint8_t)(1u << (bit % 8));
    }
    run_decoder(stream, at, 17, &r);
    CHECK(r.count <= sent);
    CHECK(r.count > sent / 2);
    for (size_t i = 0; i < r.count; i++)
        if (r.records[i].kind == LC_BUS_RECORD_ONBODY)
            CHECK_EQ_INT(lc_onbody_validate(&r.records[i].packet), LC_OK);
}

int main(int argc, char **argv)
{
    lc_test_seed(0x9E3779B9u);
    if (argc < 2) {
        fprintf(stderr, "usage: test_bridge golden_vectors.txt\n");
        return 2;
    }
    test_golden(argv[1]);
    test_encoder();
    test_long_stream();
    test_samples();
    test_decoder_edges();
    test_noise();
    return lc_test_finish("test_bridge");
}
