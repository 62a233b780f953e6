/*
 * motion_capture: the Tier 2 hub's orientation program (thesis section
 * 3.4.2). Reads the bridge stream, runs the thesis method per node or, with
 * --filter fusion, the fusion filter on v3 packets (on SI samples corrected
 * by --calibration, node_calibration.h), checks which nodes sent data in
 * every sync interval (section 3.5.1) and writes off-body frames v1 or v2
 * (docs/protocol.md sections 5 and 6). See docs/hub.md#motion_capture.
 */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "hub_cli.h"
#include "hub_config.h"
#include "hub_faults.h"
#include "hub_io.h"
#include "hub_presence.h"
#include "loomcap/bridge.h"
#include "loomcap/fusion.h"
#include "loomcap/node_calibration.h"
#include "loomcap/offbody.h"
#include "loomcap/quaternion.h"
#include "loomcap/thesis_orientation.h"

#define PROGRAM "motion_capture"
#define NODE_SLOTS 128
#define MAX_LINKS (LC_HUB_MAX_SINKS * LC_HUB_MAX_CLIENTS)

static const char usage_text[] =
    "usage: motion_capture [options] INPUT\n"
    "\n"
    "Reads the bridge stream from INPUT (a serial device, pty, file or - for\n"
    "stdin), estimates every node's orientation with the thesis method (or the\n"
    "fusion filter on v3 packets) and writes off-body frames. Reports the nodes that sent nothing in a sync\n"
    "interval on stderr and in the health log.\n"
    "\n"
    "options:\n"
    "  --rate HZ          sync rate, Hz (default 100): dt = samples advanced / HZ\n"
    "  --filter thesis|fusion\n"
    "                     orientation method (default thesis); fusion runs the\n"
    "                     fusion filter on v3 packets (raw magnetometer); a node\n"
    "                     sending v1 packets is then reported once and ignored\n"
    "  --declination-deg DEG\n"
    "                     fusion: magnetic declination added to the heading,\n"
    "                     degrees east positive (default 0: magnetic north)\n"
    "  --integration trapezoidal|plain\n"
    "                     how gyroscope rates are appended (default trapezoidal)\n"
    "  --scales FILE      per-node scales (see docs/hub.md); default: datasheet values\n"
    "  --calibration FILE per-node calibration (see docs/hub.md): gyroscope zero\n"
    "                     rates (both methods), accelerometer offsets and gains and\n"
    "                     the magnetometer's hard and soft iron (fusion); default: none\n"
    "  --nodes LIST       expected nodes, e.g. 0x10,0x11 (default: learned from the\n"
    "                     first second of sync intervals)\n"
    "  --health FILE      health log, one line per event\n"
    "  --frame v1|v2      off-body frame version (default v2)\n"
    "  --out FILE         write frames to FILE (- for stdout; the default when no\n"
    "                     other output is given)\n"
    "  --serial DEV       write frames to a serial device\n"
    "  --tcp HOST:PORT    write frames to a TCP peer (reconnects with backoff)\n"
    "  --listen PORT      write frames to every client accepted on PORT (0: any)\n"
    "  --bind ADDR        address --listen binds to (default 127.0.0.1)\n"
    "  --baud N           line speed of INPUT and --serial when they are terminals\n"
    "  --quiet            no per-interval reports or connection messages on stderr\n"
    "  -h, --help         this help\n"
    "\n"
    "Exit status: 0 input ended or SIGINT/SIGTERM, 1 runtime I/O error, 2 usage.\n";

typedef enum capture_filter { FILTER_THESIS = 0, FILTER_FUSION = 1 } capture_filter;

typedef struct node_state {
    lc_thesis_state thesis;
    lc_fusion_state fusion;
    double magnetometer[3];     /* fusion: the last raw magnetometer reading, uT */
    bool has_magnetometer;      /* fusion: magnetometer is valid */
    bool sends_v1;              /* fusion: the node sent a v1 full packet (reported, ignored) */
    lc_node_scales scales;
    lc_node_calibration calibration; /* applied to the SI samples (--calibration) */
    bool calibrated;                 /* a --calibration line (its own or the default) applies */
    int16_t q14[4];        /* last orientation sent, Q14 */
    bool has_orientation;  /* q14 is valid */
    bool has_sample;       /* last_sample is valid */
    uint64_t last_sample;  /* sample number of the last packet processed */
    lc_hub_sensor_watch watch; /* stuck and saturated sensors (hub_faults.h) */
} node_state;

typedef struct capture {
    lc_bridge_decoder decoder;
    lc_hub_presence presence;
    lc_hub_outputs outputs;
    lc_thesis_settings settings;
    capture_filter filter;
    lc_fusion_params fusion_params;
    lc_fusion_params calibrated_fusion_params; /* for calibrated nodes: their gyroscope bias known */
    lc_quat declination_turn; /* rotation about NED down by the declination */
    node_state nodes[NODE_SLOTS];
    double rate_hz;
    unsigned frame_version;
    bool quiet;
    int health_fd;
    const char *health_path;
    uint64_t health_bytes; /* bytes of whole lines written to the health log */
    int64_t start_ns;
    uint64_t last_missed_syncs;
    uint64_t packets, syncs, frames, stale_frames, unoriented, duplicates, filter_errors, wrong_version;
    bool failed;
} capture;

static capture the_capture;

/* Appends " 0x10,0x11" style text of @p set to @p line. */
static size_t format_nodes(char *line, size_t capacity, size_t used, const lc_hub_node_set *set)
{
    bool first = true;
    for (unsigned id = 0; id < NODE_SLOTS && used < capacity; id++) {
        if (!lc_hub_node_set_contains(set, (uint8_t)id)) continue;
        int n = snprintf(line + used, capacity - used, "%s0x%02X", first ? "" : ",", id);
        if (n < 0) break;
        used += (size_t)n;
        first = false;
    }
    if (first && used < capacity) {
        int n = snprintf(line + used, capacity - used, "none");
        if (n > 0) used += (size_t)n;
    }
    return used < capacity ? used : capacity - 1;
}

/* Appends one whole line to the health log. A write error (EFBIG, ENOSPC,
 * EIO) is reported once, naming the file; the log is cut back to its last
 * whole line and closed, and the run stops with exit status 1. */
static void health_write(capture *c, const char *line, size_t length)
{
    if (lc_hub_write_all(c->health_fd, (const uint8_t *)line, length) == 0) {
        c->health_bytes += length;
        return;
    }
    const char *why = strerror(errno);
    int cut = ftruncate(c->health_fd, (off_t)c->health_bytes);
    fprintf(stderr, "%s: cannot write health log %s: %s (%s %llu bytes, the last whole line)\n", PROGRAM,
            c->health_path, why, cut == 0 ? "cut back to" : "cannot cut it back to",
            (unsigned long long)c->health_bytes);
    close(c->health_fd);
    c->health_fd = -1;
    c->failed = true;
}

/* A frames file whose write failed: one line naming it. */
static void report_frames_failure(const capture *c, int error)
{
    const lc_hub_link *link = lc_hub_outputs_failed_file(&c->outputs);
    if (!link) {
        fprintf(stderr, "%s: cannot write frames: %s\n", PROGRAM, strerror(error));
        return;
    }
    fprintf(stderr, "%s: cannot write frames to %s: %s (cut back to %llu bytes, the last whole frame)\n",
            PROGRAM, link->peer, strerror(error), (unsigned long long)link->sent_bytes);
}

/* One health event: "<event> sample=<n> <detail>" on stderr and, with the
 * elapsed time in s first, in the health log. */
static void health(capture *c, const char *event, uint64_t sample, const lc_hub_node_set *nodes,
                   unsigned long long count)
{
    char text[640];
    int n = snprintf(text, sizeof text, "%s sample=%llu ", event, (unsigned long long)sample);
    if (n < 0) return;
    size_t used = (size_t)n;
    if (nodes) {
        int m = snprintf(text + used, sizeof text - used, "nodes=");
        if (m > 0) used += (size_t)m;
        used = format_nodes(text, sizeof text, used, nodes);
    } else {
        int m = snprintf(text + used, sizeof text - used, "count=%llu", count);
        if (m > 0) used += (size_t)m;
    }
    if (!c->quiet) fprintf(stderr, "%s: %.*s\n", PROGRAM, (int)used, text);
    if (c->health_fd >= 0) {
        char line[704];
        double elapsed = (double)(lc_hub_monotonic_ns() - c->start_ns) * 1e-9;
        int m = snprintf(line, sizeof line, "%.6f %.*s\n", elapsed, (int)used, text);
        if (m > 0) health_write(c, line, (size_t)m);
    }
}

/* A health event given as text: on stderr and, after the elapsed time, in the health log. */
static void health_text(capture *c, const char *text)
{
    if (!c->quiet) fprintf(stderr, "%s: %s\n", PROGRAM, text);
    if (c->health_fd >= 0) {
        char line[704];
        double elapsed = (double)(lc_hub_monotonic_ns() - c->start_ns) * 1e-9;
        int m = snprintf(line, sizeof line, "%.6f %s\n", elapsed, text);
        if (m > 0) health_write(c, line, (size_t)m);
    }
}

/* --filter fusion on one v1/v3 packet: 0 with *q14 and *flags set when an
 * orientation is to be sent, 1 when not (counted), -1 never. */
static int fusion_step(capture *c, node_state *node, const lc_onbody_packet *packet, uint64_t sample,
                       uint64_t advance, int16_t q14[4], uint8_t *flags)
{
    if (packet->kind == LC_ONBODY_V1_FULL) {
        if (!node->sends_v1) {
            char text[160];
            snprintf(text, sizeof text, "wrong-version sample=%llu node 0x%02X sends v1 packets: --filter fusion needs v3",
                     (unsigned long long)sample, packet->id);
            health_text(c, text);
            node->sends_v1 = true;
        }
    }
    if (node->sends_v1) {
        c->wrong_version++;
        return 1;
    }
    lc_imu_sample si;
    if (lc_onbody_to_si(packet, &node->scales, &si) != LC_OK) {
        c->filter_errors++;
        return 1;
    }
    lc_node_calibration_apply_gyroscope(&node->calibration, si.gyroscope, si.gyroscope);
    lc_node_calibration_apply_accelerometer(&node->calibration, si.accelerometer, si.accelerometer);
    if (si.has_magnetometer) {
        lc_node_calibration_apply_magnetometer(&node->calibration, si.magnetometer, node->magnetometer);
        node->has_magnetometer = true;
    }
    if (!node->has_magnetometer) { /* no reading yet: the heading is unknown */
        c->unoriented++;
        return 1;
    }
    lc_quat q;
    const lc_fusion_params *params = node->calibrated ? &c->calibrated_fusion_params : &c->fusion_params;
    if (lc_fusion_update(params, &node->fusion, si.gyroscope, si.accelerometer, node->magnetometer,
                         (double)advance / c->rate_hz, &q) != LC_OK ||
        lc_q14_from_quat(lc_quat_multiply(c->declination_turn, q), q14) != LC_OK) {
        c->filter_errors++;
        return 1;
    }
    *flags = 0;
    if (si.has_magnetometer) *flags |= LC_OFFBODY_FLAG_COMPASS;
    if (node->fusion.magnetic_disturbance) *flags |= LC_OFFBODY_FLAG_MAG_DISTURBANCE;
    if (node->fusion.at_rest) *flags |= LC_OFFBODY_FLAG_AT_REST;
    return 0;
}

/* Encodes one frame per link (each with that link's sequence) and sends it. */
static int emit_frame(capture *c, uint8_t id, uint64_t sample, uint8_t flags, const int16_t q14[4])
{
    lc_hub_link *links[MAX_LINKS];
    size_t count = lc_hub_outputs_links(&c->outputs, links, MAX_LINKS);
    lc_offbody_frame frame;
    memset(&frame, 0, sizeof frame);
    frame.version = (uint8_t)c->frame_version;
    frame.node_id = id;
    frame.flags = flags;
    frame.sample = (uint32_t)(sample & 0xFFFFFFFFu);
    memcpy(frame.q14, q14, sizeof frame.q14);
    for (size_t i = 0; i < count; i++) {
        uint8_t bytes[LC_OFFBODY_MAX_SIZE];
        size_t written = 0;
        frame.sequence = links[i]->sequence++;
        if (lc_offbody_encode(&frame, bytes, sizeof bytes, &written) != LC_OK) return 0; /* not encodable */
        if (lc_hub_link_write(&c->outputs, links[i], bytes, written) != 0) {
            report_frames_failure(c, errno);
            return -1;
        }
    }
    c->frames++;
    return 0;
}

/* Health events of a stuck or saturated sensor (hub_faults.h): "stuck-gyroscope"
 * and "unstuck-...", "saturated-accelerometer" and "unsaturated-...". The
 * sensors are watched from the end of learning (at once with --nodes), as
 * the missing-node checks. */
static void watch_sensors(capture *c, node_state *node, const lc_bus_record *record)
{
    if (c->presence.learning) return;
    lc_hub_sensor_events events = lc_hub_sensor_watch_packet(&node->watch, &record->packet, &node->scales);
    if ((events.stuck | events.unstuck | events.saturated | events.unsaturated) == 0) return;
    lc_hub_node_set one;
    lc_hub_node_set_clear(&one);
    lc_hub_node_set_add(&one, record->packet.id);
    static const char *const prefix[4] = {"stuck-", "unstuck-", "saturated-", "unsaturated-"};
    unsigned masks[4] = {events.stuck, events.unstuck, events.saturated, events.unsaturated};
    for (unsigned e = 0; e < 4; e++) {
        for (unsigned s = 0; s < LC_HUB_SENSOR_COUNT; s++) {
            if (!(masks[e] & (1u << s))) continue;
            char name[40];
            (void)snprintf(name, sizeof name, "%s%s", prefix[e], lc_hub_sensor_name((lc_hub_sensor)s));
            health(c, name, record->sample, &one, 0);
        }
    }
}

static int on_packet(capture *c, const lc_bus_record *record)
{
    const lc_onbody_packet *packet = &record->packet;
    node_state *node = &c->nodes[packet->id & 0x7F];
    c->packets++;
    if (lc_hub_presence_packet(&c->presence, packet->id, record->sample)) {
        lc_hub_node_set one;
        lc_hub_node_set_clear(&one);
        lc_hub_node_set_add(&one, packet->id);
        health(c, "new", record->sample, &one, 0);
    }
    watch_sensors(c, node, record);
    uint64_t advance = 1;
    if (node->has_sample) {
        if (record->sample == node->last_sample) {
            c->duplicates++; /* a second packet in one sync interval: time has not moved */
            return 0;
        }
        advance = record->sample - node->last_sample;
    }
    node->has_sample = true;
    node->last_sample = record->sample;

    uint8_t flags = 0;
    if (packet->kind == LC_ONBODY_V2) {
        memcpy(node->q14, packet->quaternion, sizeof node->q14);
        node->has_orientation = true;
    } else if (c->filter == FILTER_FUSION) {
        int16_t q14[4];
        if (fusion_step(c, node, packet, record->sample, advance, q14, &flags) != 0) return 0;
        memcpy(node->q14, q14, sizeof q14);
        node->has_orientation = true;
    } else {
        lc_imu_sample si;
        if (lc_onbody_to_si(packet, &node->scales, &si) != LC_OK) {
            c->filter_errors++;
            return 0;
        }
        lc_node_calibration_apply_gyroscope(&node->calibration, si.gyroscope, si.gyroscope);
        double compass[3] = {si.heading, si.pitch, si.roll};
        lc_quat q;
        lc_status status = lc_thesis_update(&c->settings, &node->thesis, si.gyroscope,
                                            si.has_compass ? compass : NULL, (double)advance / c->rate_hz, &q);
        if (status != LC_OK) {
            c->filter_errors++;
            return 0;
        }
        if (!node->thesis.orientation_known) {
            c->unoriented++;
            return 0;
        }
        int16_t q14[4];
        if (lc_q14_from_quat(q, q14) != LC_OK) {
            c->filter_errors++;
            return 0;
        }
        memcpy(node->q14, q14, sizeof q14);
        node->has_orientation = true;
        if (si.has_compass) flags |= LC_OFFBODY_FLAG_COMPASS;
    }
    return emit_frame(c, packet->id, record->sample, flags, node->q14);
}

static int on_sync(capture *c, const lc_bus_record *record)
{
    c->syncs++;
    if (c->decoder.clock.missed_syncs != c->last_missed_syncs) {
        health(c, "missed-sync", record->sample, NULL, c->decoder.clock.missed_syncs - c->last_missed_syncs);
        c->last_missed_syncs = c->decoder.clock.missed_syncs;
    }
    lc_hub_interval_report report;
    if (lc_hub_presence_sync(&c->presence, record->sample, &report) != LC_OK) return 0;
    if (report.learned) {
        health(c, "learned", report.next_sample, &c->presence.expected, 0);
        return 0;
    }
    if (lc_hub_node_set_count(&report.returned) > 0) health(c, "back", report.sample, &report.returned, 0);
    if (report.missing_count == 0) return 0;
    health(c, "missing", report.sample, &report.missing, 0);
    if (c->frame_version != 2) return 0; /* version 1 cannot mark a held orientation */
    for (unsigned id = 0; id < NODE_SLOTS; id++) {
        if (!lc_hub_node_set_contains(&report.missing, (uint8_t)id) || !c->nodes[id].has_orientation) continue;
        if (emit_frame(c, (uint8_t)id, report.sample, LC_OFFBODY_FLAG_STALE, c->nodes[id].q14) != 0) return -1;
        c->stale_frames++;
    }
    return 0;
}

static int on_chunk(void *context, const uint8_t *data, size_t length, int64_t receive_ns)
{
    (void)receive_ns;
    capture *c = context;
    size_t position = 0;
    while (position < length) {
        size_t used = 0;
        lc_bus_record record;
        lc_status status = lc_bridge_decoder_step(&c->decoder, data + position, length - position, &used, &record);
        position += used;
        if (status == LC_NEED_MORE) break;
        if (status != LC_OK) {
            c->failed = true;
            return -1;
        }
        int result = record.kind == LC_BUS_RECORD_SYNC ? on_sync(c, &record) : on_packet(c, &record);
        if (result != 0) {
            c->failed = true;
            return -1;
        }
    }
    if (lc_hub_outputs_flush_files(&c->outputs) != 0) {
        report_frames_failure(c, errno);
        c->failed = true;
        return -1;
    }
    return c->failed ? -1 : 0;
}

/* Reads one line of a per-node file into line[0..*length) (with its newline,
 * if any) and NUL-terminates it. 1 a line, 0 at the end of the file, -1 a NUL
 * byte (at *column), -2 a line longer than capacity - 1 bytes (the first byte
 * over at *column), -3 a read error (errno). Reads at most capacity bytes,
 * so a device that never ends (/dev/zero) stops at its first line. */
static int read_config_line(FILE *file, char *line, size_t capacity, size_t *length, size_t *column)
{
    size_t n = 0;
    int ch = EOF;
    while ((ch = getc(file)) != EOF) {
        if (ch == '\0') {
            *column = n + 1;
            return -1;
        }
        if (n + 1 >= capacity) {
            *column = n + 1;
            return -2;
        }
        line[n++] = (char)ch;
        if (ch == '\n') break;
    }
    if (ch == EOF && ferror(file)) return -3;
    if (ch == EOF && n == 0) return 0;
    line[n] = '\0';
    *length = n;
    return 1;
}

/* Reads a per-node file into the node table: the scales file, or with
 * @p calibration the calibration file (hub_config.h). One node per line, at
 * most one default line (for every node no line names); the first problem
 * is reported as "motion_capture: FILE:LINE:COLUMN: reason".
 * 0, LC_HUB_EXIT_RUNTIME or LC_HUB_EXIT_USAGE. */
LC_WARN_UNUSED static int load_node_file(capture *c, const char *path, bool calibration)
{
    const char *what = calibration ? "calibration" : "scales";
    FILE *file = fopen(path, "r");
    if (!file) {
        fprintf(stderr, "%s: cannot open %s file %s: %s\n", PROGRAM, what, path, strerror(errno));
        return LC_HUB_EXIT_RUNTIME;
    }
    char line[1024];
    unsigned line_number = 0;
    bool named[NODE_SLOTS] = {false};
    bool have_default = false;
    lc_node_scales fallback_scales = lc_node_scales_default();
    lc_node_calibration fallback_calibration = lc_node_calibration_identity();
    int result = 0;
    for (;;) {
        size_t length = 0;
        size_t column = 0;
        int got = read_config_line(file, line, sizeof line, &length, &column);
        if (got == 0 || got == -3) break; /* -3: ferror(), reported below */
        line_number++;
        if (got == -1 || got == -2) {
            fprintf(stderr, "%s: %s:%u:%zu: %s\n", PROGRAM, path, line_number, column,
                    got == -1 ? "NUL byte (not a text file)" : "line too long (at most 1023 bytes)");
            result = LC_HUB_EXIT_USAGE;
            break;
        }
        lc_hub_scales_entry scales_entry;
        lc_hub_calibration_entry calibration_entry;
        memset(&scales_entry, 0, sizeof scales_entry);
        memset(&calibration_entry, 0, sizeof calibration_entry);
        lc_hub_scales_problem problem = {0, NULL};
        lc_status status = calibration
                               ? lc_hub_parse_calibration_line(line, length, &calibration_entry, &problem)
                               : lc_hub_parse_scales_line(line, length, &scales_entry, &problem);
        if (status == LC_NEED_MORE) continue;
        if (status != LC_OK) {
            fprintf(stderr, "%s: %s:%u:%zu: %s\n", PROGRAM, path, line_number, problem.column,
                    problem.message ? problem.message : lc_status_string(status));
            result = LC_HUB_EXIT_USAGE;
            break;
        }
        lc_hub_scales_target target = calibration ? calibration_entry.target : scales_entry.target;
        uint8_t id = calibration ? calibration_entry.id : scales_entry.id;
        if (target == LC_HUB_SCALES_DEFAULT) {
            if (have_default) {
                fprintf(stderr, "%s: %s:%u: a second default line\n", PROGRAM, path, line_number);
                result = LC_HUB_EXIT_USAGE;
                break;
            }
            have_default = true;
            if (calibration) fallback_calibration = calibration_entry.calibration;
            else fallback_scales = scales_entry.scales;
            continue;
        }
        if (named[id]) {
            fprintf(stderr, "%s: %s:%u: node 0x%02X given twice\n", PROGRAM, path, line_number, id);
            result = LC_HUB_EXIT_USAGE;
            break;
        }
        named[id] = true;
        if (calibration) {
            c->nodes[id].calibration = calibration_entry.calibration;
            c->nodes[id].calibrated = true;
        } else {
            c->nodes[id].scales = scales_entry.scales;
        }
    }
    if (result == 0 && ferror(file)) {
        fprintf(stderr, "%s: reading %s: %s\n", PROGRAM, path, strerror(errno));
        result = LC_HUB_EXIT_RUNTIME;
    }
    fclose(file);
    for (unsigned id = 0; id < NODE_SLOTS; id++) {
        if (named[id]) continue;
        if (calibration) {
            c->nodes[id].calibration = fallback_calibration;
            c->nodes[id].calibrated = have_default;
        } else {
            c->nodes[id].scales = fallback_scales;
        }
    }
    return result;
}

/* motion_capture's own options; the shared ones are read by hub_cli.h. */
typedef enum capture_option {
    CAPTURE_RATE,
    CAPTURE_FILTER,
    CAPTURE_DECLINATION,
    CAPTURE_INTEGRATION,
    CAPTURE_FRAME,
    CAPTURE_SCALES,
    CAPTURE_CALIBRATION,
    CAPTURE_NODES,
    CAPTURE_HEALTH,
    CAPTURE_OUT,
    CAPTURE_OPTION_COUNT
} capture_option;

static const lc_hub_option capture_options[CAPTURE_OPTION_COUNT] = {
    [CAPTURE_RATE] = {"--rate", true},
    [CAPTURE_FILTER] = {"--filter", true},
    [CAPTURE_DECLINATION] = {"--declination-deg", true},
    [CAPTURE_INTEGRATION] = {"--integration", true},
    [CAPTURE_FRAME] = {"--frame", true},
    [CAPTURE_SCALES] = {"--scales", true},
    [CAPTURE_CALIBRATION] = {"--calibration", true},
    [CAPTURE_NODES] = {"--nodes", true},
    [CAPTURE_HEALTH] = {"--health", true},
    [CAPTURE_OUT] = {"--out", true},
};

/* The files and node list named on the command line. */
typedef struct given_names {
    const char *out;        /* --out FILE, "-" for stdout, or NULL */
    const char *scales;     /* --scales FILE, or NULL */
    const char *calibration; /* --calibration FILE, or NULL */
    const char *health;     /* --health FILE, or NULL */
    const char *nodes_text; /* --nodes LIST as given, or NULL */
} given_names;

/* Applies one of motion_capture's own options. @return NULL, or the usage
 * problem's message (its detail is @p value). */
LC_WARN_UNUSED static const char *apply_option(capture *c, given_names *given, capture_option option,
                                               const char *value)
{
    switch (option) {
    case CAPTURE_RATE: {
        char *end = NULL;
        errno = 0;
        c->rate_hz = strtod(value, &end);
        if (errno != 0 || end == value || *end != '\0' || !isfinite(c->rate_hz) || c->rate_hz <= 0.0 ||
            c->rate_hz > 100000.0) {
            return "--rate: not a rate in Hz in (0, 100000]: ";
        }
        return NULL;
    }
    case CAPTURE_FILTER:
        if (strcmp(value, "thesis") == 0) c->filter = FILTER_THESIS;
        else if (strcmp(value, "fusion") == 0) c->filter = FILTER_FUSION;
        else return "--filter: expected thesis or fusion, got ";
        return NULL;
    case CAPTURE_DECLINATION: {
        char *end = NULL;
        errno = 0;
        double degrees = strtod(value, &end);
        if (errno != 0 || end == value || *end != '\0' || !isfinite(degrees) || fabs(degrees) > 180.0)
            return "--declination-deg: not an angle in degrees within +-180: ";
        double half = degrees * 3.14159265358979323846 / 360.0; /* half the angle, rad */
        c->declination_turn.w = cos(half);
        c->declination_turn.x = 0.0;
        c->declination_turn.y = 0.0;
        c->declination_turn.z = sin(half);
        return NULL;
    }
    case CAPTURE_INTEGRATION:
        if (strcmp(value, "trapezoidal") == 0) c->settings.integration = LC_THESIS_TRAPEZOIDAL;
        else if (strcmp(value, "plain") == 0) c->settings.integration = LC_THESIS_PLAIN_APPEND;
        else return "--integration: expected trapezoidal or plain, got ";
        return NULL;
    case CAPTURE_FRAME:
        if (strcmp(value, "v1") == 0) c->frame_version = 1;
        else if (strcmp(value, "v2") == 0) c->frame_version = 2;
        else return "--frame: expected v1 or v2, got ";
        return NULL;
    case CAPTURE_SCALES: given->scales = value; return NULL;
    case CAPTURE_CALIBRATION: given->calibration = value; return NULL;
    case CAPTURE_NODES: given->nodes_text = value; return NULL;
    case CAPTURE_HEALTH: given->health = value; return NULL;
    case CAPTURE_OUT: given->out = value; return NULL;
    case CAPTURE_OPTION_COUNT: return NULL;
    }
    return NULL;
}

int main(int argc, char **argv)
{
    given_names given = {NULL, NULL, NULL, NULL, NULL};
    capture *c = &the_capture;
    c->rate_hz = 100.0;
    c->frame_version = 2;
    c->health_fd = -1;
    c->settings = lc_thesis_default_settings();
    c->filter = FILTER_THESIS;
    c->fusion_params = lc_fusion_default_params();
    /* a node's gyroscope sample is its chip's latest output, the rate at the sync pulse (docs/fusion.md, "The gyroscope update") */
    c->fusion_params.gyroscope_instantaneous = 1.0;
    c->calibrated_fusion_params = c->fusion_params;
    c->calibrated_fusion_params.bias_uncertainty_start = LC_FUSION_CALIBRATED_BIAS_UNCERTAINTY;
    c->declination_turn = lc_quat_identity();

    lc_hub_link_options links;
    lc_hub_link_options_init(&links);
    lc_hub_arguments arguments;
    lc_hub_arguments_init(&arguments, argc, argv, capture_options, CAPTURE_OPTION_COUNT);
    lc_hub_argument argument;
    lc_hub_argument_kind kind;
    while ((kind = lc_hub_arguments_next(&arguments, &links, &argument)) == LC_HUB_ARGUMENT_OWN) {
        const char *problem = apply_option(c, &given, (capture_option)argument.own_option, argument.value);
        if (problem) return lc_hub_usage_error(PROGRAM, problem, argument.value);
    }
    int status = 0;
    if (lc_hub_arguments_finish(PROGRAM, usage_text, kind, &argument, &links, &status)) return status;
    c->quiet = links.quiet;
    lc_hub_node_set expected;
    if (given.nodes_text) {
        lc_status parsed = lc_hub_parse_node_list(given.nodes_text, &expected);
        if (parsed != LC_OK) {
            return lc_hub_usage_error(PROGRAM,
                                      parsed == LC_ERR_RANGE ? "--nodes: an ID outside 0x09..0x77: "
                                                             : "--nodes: expected IDs such as 0x10,0x11: ",
                                      given.nodes_text);
        }
    }
    uint64_t learn_samples = (uint64_t)ceil(c->rate_hz);
    if (lc_hub_presence_init(&c->presence, given.nodes_text ? &expected : NULL, learn_samples) != LC_OK) {
        return lc_hub_usage_error(PROGRAM, "--nodes: empty", NULL);
    }
    for (unsigned id = 0; id < NODE_SLOTS; id++) {
        c->nodes[id].scales = lc_node_scales_default();
        c->nodes[id].calibration = lc_node_calibration_identity();
        c->nodes[id].calibrated = false;
        if (lc_thesis_init(&c->nodes[id].thesis) != LC_OK) return LC_HUB_EXIT_RUNTIME;
        if (lc_fusion_init(&c->nodes[id].fusion) != LC_OK) return LC_HUB_EXIT_RUNTIME;
        lc_hub_sensor_watch_init(&c->nodes[id].watch, (uint32_t)learn_samples); /* one second of readings */
    }
    if (given.scales) {
        int result = load_node_file(c, given.scales, false);
        if (result != 0) return result;
    }
    if (given.calibration) {
        int result = load_node_file(c, given.calibration, true);
        if (result != 0) return result;
    }

    if (!given.out && !lc_hub_link_options_any_output(&links)) given.out = "-";
    lc_hub_session session;
    status = lc_hub_session_open(&session, PROGRAM, &links, given.out, &c->outputs);
    if (status != 0) return status;
    if (given.health) {
        c->health_path = given.health;
        c->health_fd = open(given.health, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
        if (c->health_fd < 0) {
            fprintf(stderr, "%s: cannot create health log %s: %s\n", PROGRAM, given.health, strerror(errno));
            return LC_HUB_EXIT_RUNTIME;
        }
    }
    c->start_ns = lc_hub_monotonic_ns();
    lc_bridge_decoder_init(&c->decoder);

    status = lc_hub_session_run(&session, on_chunk, c, &c->failed);
    lc_bridge_decoder_finish(&c->decoder);
    if (!c->failed && lc_hub_outputs_flush_files(&c->outputs) != 0) {
        report_frames_failure(c, errno);
        status = LC_HUB_EXIT_RUNTIME;
    }
    if (lc_hub_session_close(&session, "cannot write frames") != 0) status = LC_HUB_EXIT_RUNTIME;
    if (c->health_fd >= 0 && close(c->health_fd) != 0) status = LC_HUB_EXIT_RUNTIME;
    if (c->failed) status = LC_HUB_EXIT_RUNTIME;

    char counters[512];
    snprintf(counters, sizeof counters,
             "frames=%llu stale_frames=%llu unoriented=%llu duplicates=%llu missing_intervals=%llu "
             "missing_node_intervals=%llu sent=%llu dropped=%llu wrong_version=%llu",
             (unsigned long long)c->frames, (unsigned long long)c->stale_frames, (unsigned long long)c->unoriented,
             (unsigned long long)c->duplicates, (unsigned long long)c->presence.missing_intervals,
             (unsigned long long)c->presence.missing_node_intervals, (unsigned long long)session.sent_bytes,
             (unsigned long long)session.dropped_bytes, (unsigned long long)c->wrong_version);
    lc_hub_session_report(&session, &c->decoder, c->packets, c->syncs, counters);
    return status;
}
