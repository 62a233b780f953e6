/* Configuration parsers of the hub programs; see hub_config.h. */
#include "hub_config.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

void lc_hub_node_set_clear(lc_hub_node_set *set)
{
    memset(set->bits, 0, sizeof set->bits);
}

void lc_hub_node_set_add(lc_hub_node_set *set, uint8_t id)
{
    if (id < 128) set->bits[id >> 3] = (uint8_t)(set->bits[id >> 3] | (1u << (id & 7u)));
}

void lc_hub_node_set_remove(lc_hub_node_set *set, uint8_t id)
{
    if (id < 128) set->bits[id >> 3] = (uint8_t)(set->bits[id >> 3] & ~(1u << (id & 7u)));
}

bool lc_hub_node_set_contains(const lc_hub_node_set *set, uint8_t id)
{
    return id < 128 && (set->bits[id >> 3] & (1u << (id & 7u))) != 0;
}

unsigned lc_hub_node_set_count(const lc_hub_node_set *set)
{
    unsigned count = 0;
    for (unsigned id = 0; id < 128; id++) count += lc_hub_node_set_contains(set, (uint8_t)id) ? 1u : 0u;
    return count;
}

/* Parses a node ID token of exactly `length` characters: 0x.. hex or decimal. */
static lc_status parse_node_id(const char *text, size_t length, uint8_t *id)
{
    if (length == 0) return LC_ERR_CONFIG;
    unsigned base = 10;
    size_t i = 0;
    if (length > 2 && text[0] == '0' && (text[1] == 'x' || text[1] == 'X')) {
        base = 16;
        i = 2;
    }
    unsigned long value = 0;
    for (; i < length; i++) {
        char c = text[i];
        unsigned digit;
        if (c >= '0' && c <= '9') digit = (unsigned)(c - '0');
        else if (base == 16 && c >= 'a' && c <= 'f') digit = (unsigned)(c - 'a') + 10u;
        else if (base == 16 && c >= 'A' && c <= 'F') digit = (unsigned)(c - 'A') + 10u;
        else return LC_ERR_CONFIG;
        if (digit >= base) return LC_ERR_CONFIG;
        value = value * base + digit;
        if (value > 0xFFu) return LC_ERR_RANGE;
    }
    if (value < LC_NODE_ID_MIN || value > LC_NODE_ID_MAX) return LC_ERR_RANGE;
    *id = (uint8_t)value;
    return LC_OK;
}

lc_status lc_hub_parse_node_list(const char *text, lc_hub_node_set *set)
{
    if (!text || !set) return LC_ERR_ARGUMENT;
    lc_hub_node_set result;
    lc_hub_node_set_clear(&result);
    const char *item = text;
    for (;;) {
        const char *end = strchr(item, ',');
        size_t length = end ? (size_t)(end - item) : strlen(item);
        uint8_t id = 0;
        lc_status status = parse_node_id(item, length, &id);
        if (status != LC_OK) return status;
        lc_hub_node_set_add(&result, id);
        if (!end) break;
        item = end + 1;
    }
    *set = result;
    return LC_OK;
}

lc_status lc_hub_parse_unsigned(const char *text, unsigned long min, unsigned long max,
                                unsigned long *value)
{
    if (!text || !value) return LC_ERR_ARGUMENT;
    if (text[0] < '0' || text[0] > '9') return LC_ERR_CONFIG;
    unsigned long result = 0;
    for (const char *p = text; *p; p++) {
        if (*p < '0' || *p > '9') return LC_ERR_CONFIG;
        unsigned long digit = (unsigned long)(*p - '0');
        if (result > (max - digit) / 10u) return LC_ERR_CONFIG; /* above max (and no overflow) */
        result = result * 10u + digit;
    }
    if (result < min || result > max) return LC_ERR_CONFIG;
    *value = result;
    return LC_OK;
}

lc_status lc_hub_parse_host_port(const char *text, char *host, size_t host_capacity, uint16_t *port)
{
    if (!text || !host || !port || host_capacity == 0) return LC_ERR_ARGUMENT;
    const char *colon = strrchr(text, ':');
    if (!colon) return LC_ERR_CONFIG;
    const char *host_start = text;
    size_t host_length = (size_t)(colon - text);
    if (host_length >= 2 && text[0] == '[' && text[host_length - 1] == ']') {
        host_start = text + 1;
        host_length -= 2;
    }
    if (host_length == 0) return LC_ERR_CONFIG;
    unsigned long value = 0;
    if (lc_hub_parse_unsigned(colon + 1, 1, 65535, &value) != LC_OK) return LC_ERR_CONFIG;
    if (host_length + 1 > host_capacity) return LC_ERR_LENGTH;
    memcpy(host, host_start, host_length);
    host[host_length] = '\0';
    *port = (uint16_t)value;
    return LC_OK;
}

/* ---- scales file ----------------------------------------------------------- */

#define SCALES_MAX_FIELDS 10
#define SCALES_FIELD_CHARS 64

static bool is_blank(char c)
{
    return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\v' || c == '\f';
}

static lc_status refuse(lc_hub_scales_problem *problem, size_t column, const char *message,
                        lc_status status)
{
    if (problem) {
        problem->column = column;
        problem->message = message;
    }
    return status;
}

/* Splits line[0..length) into blank-separated fields up to a '#', at most
 * max_fields (starts/lengths hold max_fields entries); never reads past
 * length. LC_NEED_MORE for a line with no field (blank or comment). */
static lc_status split_fields(const char *line, size_t length, size_t *starts, size_t *lengths, size_t max_fields,
                              size_t *fields, const char *too_many, lc_hub_scales_problem *problem)
{
    size_t count = 0;
    size_t i = 0;
    while (i < length && line[i] != '#') {
        if (is_blank(line[i])) {
            i++;
            continue;
        }
        size_t start = i;
        while (i < length && line[i] != '#' && !is_blank(line[i])) i++;
        if (count == max_fields) return refuse(problem, start + 1, too_many, LC_ERR_CONFIG);
        starts[count] = start;
        lengths[count] = i - start;
        count++;
    }
    *fields = count;
    return count == 0 ? LC_NEED_MORE : LC_OK;
}

/* The NODE field of a scales or calibration line: an ID, or 'default' / '*'. */
static lc_status parse_target(const char *node, size_t length, lc_hub_scales_target *target, uint8_t *id,
                              lc_hub_scales_problem *problem)
{
    if ((length == 7 && memcmp(node, "default", 7) == 0) || (length == 1 && node[0] == '*')) {
        *target = LC_HUB_SCALES_DEFAULT;
        return LC_OK;
    }
    lc_status status = parse_node_id(node, length, id);
    if (status == LC_ERR_RANGE) return refuse(problem, 1, "node ID outside 0x09..0x77", LC_ERR_RANGE);
    if (status != LC_OK) {
        return refuse(problem, 1, "node is not an ID (0x.. or decimal), 'default' or '*'", LC_ERR_CONFIG);
    }
    *target = LC_HUB_SCALES_NODE;
    return LC_OK;
}

/* A finite double from the whole of a field. */
static bool parse_double(const char *text, size_t length, double *value)
{
    char buffer[SCALES_FIELD_CHARS];
    if (length == 0 || length >= sizeof buffer) return false;
    memcpy(buffer, text, length);
    buffer[length] = '\0';
    char *end = NULL;
    errno = 0;
    double parsed = strtod(buffer, &end);
    if (errno != 0 || end != buffer + length || !isfinite(parsed)) return false;
    *value = parsed;
    return true;
}

lc_status lc_hub_parse_scales_line(const char *line, size_t length, lc_hub_scales_entry *entry,
                                   lc_hub_scales_problem *problem)
{
    if (!line || !entry) return LC_ERR_ARGUMENT;
    size_t starts[SCALES_MAX_FIELDS];
    size_t lengths[SCALES_MAX_FIELDS];
    size_t fields = 0;
    lc_status split = split_fields(line, length, starts, lengths, SCALES_MAX_FIELDS, &fields,
                                   "too many fields (at most 9: node and 8 numbers)", problem);
    if (split != LC_OK) return split;
    if (fields != 8 && fields != 9) {
        return refuse(problem, 0,
                      "expected NODE ACCEL ZERO_X ZERO_Y ZERO_Z SCALE_X SCALE_Y SCALE_Z [COUNT_MAX]",
                      LC_ERR_CONFIG);
    }

    lc_hub_scales_entry result;
    memset(&result, 0, sizeof result);
    lc_status target = parse_target(line + starts[0], lengths[0], &result.target, &result.id, problem);
    if (target != LC_OK) return target;

    double numbers[8];
    for (size_t f = 1; f < 8; f++) {
        if (!parse_double(line + starts[f], lengths[f], &numbers[f])) {
            return refuse(problem, starts[f] + 1, "not a finite number", LC_ERR_CONFIG);
        }
    }
    result.scales.accelerometer_scale = numbers[1];
    for (size_t axis = 0; axis < 3; axis++) {
        result.scales.gyroscope_zero[axis] = numbers[2 + axis];
        result.scales.gyroscope_scale[axis] = numbers[5 + axis];
    }
    result.scales.gyroscope_count_max = LC_GYRO_COUNT_MAX;
    if (fields == 9) {
        char buffer[SCALES_FIELD_CHARS];
        unsigned long count_max = 0;
        if (lengths[8] >= sizeof buffer) {
            return refuse(problem, starts[8] + 1, "COUNT_MAX is not an integer in 1..1023",
                          LC_ERR_CONFIG);
        }
        memcpy(buffer, line + starts[8], lengths[8]);
        buffer[lengths[8]] = '\0';
        if (lc_hub_parse_unsigned(buffer, 1, LC_GYRO_COUNT_MAX, &count_max) != LC_OK) {
            return refuse(problem, starts[8] + 1, "COUNT_MAX is not an integer in 1..1023",
                          LC_ERR_CONFIG);
        }
        result.scales.gyroscope_count_max = (uint16_t)count_max;
    }
    if (lc_node_scales_validate(&result.scales) != LC_OK) {
        return refuse(problem, 0,
                      "scales out of range (ACCEL > 0, 0 <= ZERO <= COUNT_MAX, SCALE > 0)",
                      LC_ERR_CONFIG);
    }
    *entry = result;
    return LC_OK;
}

/* ---- calibration file ------------------------------------------------------ */

lc_status lc_hub_parse_calibration_line(const char *line, size_t length, lc_hub_calibration_entry *entry,
                                        lc_hub_scales_problem *problem)
{
    if (!line || !entry) return LC_ERR_ARGUMENT;
    size_t starts[LC_HUB_CALIBRATION_FULL_FIELDS];
    size_t lengths[LC_HUB_CALIBRATION_FULL_FIELDS];
    size_t fields = 0;
    lc_status split = split_fields(line, length, starts, lengths, LC_HUB_CALIBRATION_FULL_FIELDS, &fields,
                                   "too many fields (at most 22: node and 21 numbers)", problem);
    if (split != LC_OK) return split;
    if (fields != LC_HUB_CALIBRATION_INERTIAL_FIELDS && fields != LC_HUB_CALIBRATION_FULL_FIELDS) {
        return refuse(problem, 0,
                      "expected NODE, 3 accelerometer offsets, 3 gains, 3 gyroscope zero rates "
                      "[, 3 magnetometer offsets and 9 correction entries]",
                      LC_ERR_CONFIG);
    }

    lc_hub_calibration_entry result;
    memset(&result, 0, sizeof result);
    lc_status target = parse_target(line + starts[0], lengths[0], &result.target, &result.id, problem);
    if (target != LC_OK) return target;

    double numbers[LC_HUB_CALIBRATION_FULL_FIELDS];
    for (size_t f = 1; f < fields; f++) {
        if (!parse_double(line + starts[f], lengths[f], &numbers[f])) {
            return refuse(problem, starts[f] + 1, "not a finite number", LC_ERR_CONFIG);
        }
    }
    result.calibration = lc_node_calibration_identity();
    for (size_t axis = 0; axis < 3; axis++) {
        result.calibration.accelerometer_offset[axis] = numbers[1 + axis];
        result.calibration.accelerometer_gain[axis] = numbers[4 + axis];
        result.calibration.gyroscope_zero[axis] = numbers[7 + axis];
        if (!(numbers[4 + axis] > 0.0)) {
            return refuse(problem, starts[4 + axis] + 1, "accelerometer gain must be > 0", LC_ERR_CONFIG);
        }
    }
    if (fields == LC_HUB_CALIBRATION_FULL_FIELDS) {
        for (size_t axis = 0; axis < 3; axis++) result.calibration.magnetometer_offset[axis] = numbers[10 + axis];
        for (size_t k = 0; k < 9; k++) result.calibration.magnetometer_correction[k] = numbers[13 + k];
    }
    if (lc_node_calibration_validate(&result.calibration) != LC_OK) {
        /* every number is finite and every gain positive here: C is singular */
        size_t column = fields == LC_HUB_CALIBRATION_FULL_FIELDS ? starts[13] + 1 : 0;
        return refuse(problem, column, "magnetometer correction is not invertible (|det| < 1e-6)",
                      LC_ERR_CONFIG);
    }
    *entry = result;
    return LC_OK;
}
