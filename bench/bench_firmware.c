/*
 * Cost of the Tier 1 node firmware per packet on the host build.
 *
 * Nine nodes (IDs 0x10..0x18) run the real firmware (firmware/src/node.c,
 * loomcap_firmware) on a minimal mock HAL: sensor reads copy a precomputed
 * sample, every write completes at once (LC_I2C_DONE) and the clock is the
 * sync period's start. Each sync period hands every node the same sync
 * general call (lc_node_on_sync: decode, read the sensors, build and encode
 * the packet) and polls it once (lc_node_poll: write, count, release):
 *
 * - v1 at 100 Hz with the compass new every 10th period: one full packet
 *   (17 B) in ten, half packets (11 B) otherwise;
 * - v2: the thesis method on the node (dt = 1/100 s), 15-byte packets.
 *
 * Reported per packet: host CPU time in ns (clock_gettime, best of the runs)
 * and, on x86, time-stamp-counter cycles (__rdtsc; the TSC counts at its
 * reference rate, not the core clock). Every run checks that every packet
 * was written with the right length and counted, so the loop cannot be
 * optimised away. Prints one JSON object.
 *
 * Usage: bench_firmware [periods [runs [v1|v2|all]]]   (default 20000 5 all)
 * A run with 0 periods does everything but the periods (callgrind baseline).
 */
#define _POSIX_C_SOURCE 200809L
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#if defined(__x86_64__) || defined(__i386__)
#include <x86intrin.h>
#define HAVE_TSC 1
#else
#define HAVE_TSC 0
#endif

#include "loomcap/node.h"
#include "loomcap/node_hal.h"
#include "loomcap/onbody.h"

#define NODES 9
#define RATE_HZ 100.0
#define PERIOD_US 10000u
#define COMPASS_EVERY 10u /* HMC6343 at 10 Hz under a 100 Hz sync */
#define TABLE 256u        /* precomputed samples and sync messages, indexed by period mod 256 */
#define TIMER_ADDRESS 0x09

typedef struct sample {
    int16_t accelerometer[3];
    uint16_t gyroscope[3];
    lc_compass_reading compass;
} sample;

/* The mock board all nodes share: what the sensors hold this period, and
 * what the bridge has received. */
typedef struct mock_board {
    const sample *current;
    bool compass_new;
    uint64_t now_us;
    lc_i2c_mode mode;
    uint64_t writes, bytes, checksum;
    uint64_t bad_address, bad_length;
    size_t expected_length; /* 0: 11 or 17 (v1), else exact */
} mock_board;

static lc_status mock_init(void *context)
{
    (void)context;
    return LC_OK;
}

static lc_status mock_read_accelerometer(void *context, int16_t counts[3])
{
    const mock_board *b = context;
    memcpy(counts, b->current->accelerometer, sizeof b->current->accelerometer);
    return LC_OK;
}

static lc_status mock_read_gyroscope(void *context, uint16_t counts[3])
{
    const mock_board *b = context;
    memcpy(counts, b->current->gyroscope, sizeof b->current->gyroscope);
    return LC_OK;
}

static lc_status mock_read_compass(void *context, lc_compass_reading *reading)
{
    const mock_board *b = context;
    *reading = b->current->compass;
    reading->is_new = b->compass_new;
    return LC_OK;
}

/* The bridge: acknowledges every byte at once. */
static lc_i2c_result mock_write(void *context, uint8_t address, const uint8_t *data, size_t length)
{
    mock_board *b = context;
    b->writes++;
    b->bytes += length;
    b->checksum += (uint64_t)data[0] + data[length - 1];
    if (address != LC_BRIDGE_I2C_ADDRESS) b->bad_address++;
    if (b->expected_length ? length != b->expected_length
                           : (length != LC_ONBODY_V1_FULL_SIZE && length != LC_ONBODY_V1_HALF_SIZE))
        b->bad_length++;
    return LC_I2C_DONE;
}

static void mock_set_mode(void *context, lc_i2c_mode mode) { ((mock_board *)context)->mode = mode; }

static uint64_t mock_clock(void *context) { return ((const mock_board *)context)->now_us; }

static sample samples[TABLE];
static uint8_t syncs[TABLE][2];

/* Deterministic, plausible counts: gyroscopes about the zero-rate level
 * (1.23 V = 381.7 counts), the accelerometer about 1 g down (256 counts). */
static int fill_tables(void)
{
    uint32_t x = 2011u;
    for (unsigned i = 0; i < TABLE; i++) {
        sample *s = &samples[i];
        for (int a = 0; a < 3; a++) {
            x = x * 1664525u + 1013904223u;
            s->gyroscope[a] = (uint16_t)(362u + (x >> 16) % 40u);
            x = x * 1664525u + 1013904223u;
            s->accelerometer[a] = (int16_t)((int)((x >> 16) % 41u) - 20 - (a == 2 ? 256 : 0));
        }
        s->compass.heading = (uint16_t)((1200u + 7u * i) % 3600u);
        s->compass.pitch = (int16_t)((int)(i % 101u) - 50);
        s->compass.roll = (int16_t)(789 - (int)(i % 61u));
        s->compass.is_new = false;
        lc_sync_message m = {TIMER_ADDRESS, (uint8_t)i};
        size_t written = 0;
        if (lc_sync_encode(&m, syncs[i], sizeof syncs[i], &written) != LC_OK || written != 2) return 1;
    }
    return 0;
}

static double now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

typedef struct result {
    uint64_t packets, full, half, v2, bytes, checksum;
    double best_ns;     /* best run, ns for all packets */
    double best_cycles; /* best run, TSC cycles for all packets */
    double tsc_per_ns;  /* TSC rate seen in the best run */
} result;

/* Runs `periods` sync periods on NODES nodes, `runs` times from power-on.
 * Returns 0 when every run wrote and counted every packet. */
static int run(lc_node_packet_version version, uint32_t periods, unsigned runs, result *out)
{
    mock_board board;
    lc_node_hal hal = {&board,          mock_init,         mock_init,  mock_read_accelerometer,
                       mock_read_gyroscope, mock_read_compass, mock_write, mock_set_mode,
                       mock_clock, NULL};
    lc_node_settings settings[NODES];
    lc_node_state states[NODES];
    memset(out, 0, sizeof *out);
    out->best_ns = -1.0;
    out->best_cycles = -1.0;
    uint64_t expected_full = ((uint64_t)periods + COMPASS_EVERY - 1u) / COMPASS_EVERY * NODES;
    uint64_t expected_packets = (uint64_t)periods * NODES;

    for (unsigned r = 0; r < runs; r++) {
        memset(&board, 0, sizeof board);
        board.current = &samples[0];
        board.expected_length = version == LC_NODE_PACKET_V2 ? LC_ONBODY_V2_SIZE : 0;
        for (unsigned n = 0; n < NODES; n++) {
            settings[n] = lc_node_default_settings((uint8_t)(0x10 + n));
            settings[n].version = version;
            settings[n].sync_rate_hz = RATE_HZ;
            lc_status status = lc_node_init(&settings[n], &states[n], &hal);
            if (status != LC_OK) {
                fprintf(stderr, "bench_firmware: lc_node_init failed with status %d\n", (int)status);
                return 1;
            }
        }
        unsigned errors = 0;
        double start = now_ns();
#if HAVE_TSC
        uint64_t tsc_start = __rdtsc();
#endif
        for (uint32_t p = 0; p < periods; p++) {
            board.current = &samples[p % TABLE];
            board.compass_new = p % COMPASS_EVERY == 0;
            board.now_us = (uint64_t)p * PERIOD_US;
            const uint8_t *sync = syncs[p % TABLE];
            for (unsigned n = 0; n < NODES; n++) {
                errors += lc_node_on_sync(&settings[n], &states[n], &hal, sync, 2) != LC_OK;
                errors += lc_node_poll(&settings[n], &states[n], &hal) != LC_OK;
            }
        }
#if HAVE_TSC
        uint64_t tsc_end = __rdtsc();
#endif
        double elapsed = now_ns() - start;

        uint64_t sent = 0, full = 0, half = 0, v2 = 0, dropped = 0;
        for (unsigned n = 0; n < NODES; n++) {
            const lc_node_counters *c = &states[n].counters;
            sent += c->sent;
            full += c->full_packets;
            half += c->half_packets;
            v2 += c->v2_packets;
            dropped += c->dropped + c->late + c->nacks + c->arbitration_lost;
        }
        int wrong = errors != 0 || board.writes != expected_packets || sent != expected_packets ||
                    dropped != 0 || board.bad_address != 0 || board.bad_length != 0;
        if (version == LC_NODE_PACKET_V1)
            wrong = wrong || full != expected_full || half != expected_packets - expected_full;
        else
            wrong = wrong || v2 != expected_packets;
        if (wrong) {
            fprintf(stderr,
                    "bench_firmware: v%d run %u: %llu writes, %llu sent (%llu full, %llu half, %llu v2) "
                    "of %llu packets, %u errors, %llu bad addresses, %llu bad lengths\n",
                    (int)version, r, (unsigned long long)board.writes, (unsigned long long)sent,
                    (unsigned long long)full, (unsigned long long)half, (unsigned long long)v2,
                    (unsigned long long)expected_packets, errors,
                    (unsigned long long)board.bad_address, (unsigned long long)board.bad_length);
            return 1;
        }
        if (r > 0 && board.checksum != out->checksum) {
            fprintf(stderr, "bench_firmware: v%d run %u wrote other bytes than run 0\n", (int)version, r);
            return 1;
        }
        out->packets = expected_packets;
        out->full = full;
        out->half = half;
        out->v2 = v2;
        out->bytes = board.bytes;
        out->checksum = board.checksum;
        if (out->best_ns < 0.0 || elapsed < out->best_ns) {
            out->best_ns = elapsed;
#if HAVE_TSC
            out->tsc_per_ns = elapsed > 0.0 ? (double)(tsc_end - tsc_start) / elapsed : 0.0;
#endif
        }
#if HAVE_TSC
        double cycles = (double)(tsc_end - tsc_start);
        if (out->best_cycles < 0.0 || cycles < out->best_cycles) out->best_cycles = cycles;
#endif
    }
    return 0;
}

static void print_result(const char *name, const result *r, int comma)
{
    /* No packets (a 0-period baseline run): per-packet figures are 0. */
    double packets = (double)r->packets;
    double ns = r->packets > 0 ? r->best_ns / packets : 0.0;
    printf("\"%s\": {\"packets\": %llu, \"full_packets\": %llu, \"half_packets\": %llu, "
           "\"v2_packets\": %llu, \"bytes\": %llu, \"checksum\": %llu, \"ns_per_packet\": %.3f",
           name, (unsigned long long)r->packets, (unsigned long long)r->full,
           (unsigned long long)r->half, (unsigned long long)r->v2, (unsigned long long)r->bytes,
           (unsigned long long)r->checksum, ns);
#if HAVE_TSC
    printf(", \"tsc_cycles_per_packet\": %.1f, \"tsc_ghz\": %.3f",
           r->packets > 0 ? r->best_cycles / packets : 0.0, r->tsc_per_ns);
#endif
    printf("}%s", comma ? ", " : "");
}

int main(int argc, char **argv)
{
    uint32_t periods = argc > 1 ? (uint32_t)strtoul(argv[1], NULL, 10) : 20000u;
    unsigned runs = argc > 2 ? (unsigned)strtoul(argv[2], NULL, 10) : 5u;
    const char *which = argc > 3 ? argv[3] : "all";
    int do_v1 = strcmp(which, "v1") == 0 || strcmp(which, "all") == 0;
    int do_v2 = strcmp(which, "v2") == 0 || strcmp(which, "all") == 0;
    if (runs == 0 || (!do_v1 && !do_v2)) {
        fprintf(stderr, "usage: bench_firmware [periods [runs [v1|v2|all]]]\n");
        return 2;
    }
    if (fill_tables() != 0) {
        fprintf(stderr, "bench_firmware: lc_sync_encode failed\n");
        return 1;
    }
    result v1, v2;
    if (do_v1 && run(LC_NODE_PACKET_V1, periods, runs, &v1) != 0) return 1;
    if (do_v2 && run(LC_NODE_PACKET_V2, periods, runs, &v2) != 0) return 1;
    printf("{\"nodes\": %d, \"periods\": %lu, \"runs\": %u, \"rate_hz\": %.0f, \"compass_every\": %u, "
           "\"cycles\": \"%s\", ",
           NODES, (unsigned long)periods, runs, RATE_HZ, COMPASS_EVERY, HAVE_TSC ? "rdtsc" : "none");
    if (do_v1) print_result("v1", &v1, do_v2);
    if (do_v2) print_result("v2", &v2, 0);
    printf("}\n");
    return 0;
}
