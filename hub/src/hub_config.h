/**
 * @file hub_config.h
 * @brief Parsers for the Tier 2 hub programs' configuration: the per-node
 *        scales and calibration files, node lists, HOST:PORT and plain numbers.
 *
 * Pure functions on caller-owned memory: no allocation, no I/O. Every parser
 * reads at most the length it is given (or up to the terminating NUL of a C
 * string) and writes its outputs only on success.
 */
#ifndef LOOMCAP_HUB_CONFIG_H
#define LOOMCAP_HUB_CONFIG_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "loomcap/node_calibration.h"
#include "loomcap/onbody.h"
#include "loomcap/status.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Node IDs 0..127 as a bit set (only 0x09..0x77 are legal node IDs). */
typedef struct lc_hub_node_set {
    uint8_t bits[16];
} lc_hub_node_set;

/** Empties @p set. */
void lc_hub_node_set_clear(lc_hub_node_set *set);
/** Adds node @p id (0..127; larger values are ignored). */
void lc_hub_node_set_add(lc_hub_node_set *set, uint8_t id);
/** Removes node @p id. */
void lc_hub_node_set_remove(lc_hub_node_set *set, uint8_t id);
/** Whether @p id is in @p set. */
bool lc_hub_node_set_contains(const lc_hub_node_set *set, uint8_t id);
/** Number of IDs in @p set. */
unsigned lc_hub_node_set_count(const lc_hub_node_set *set);

/**
 * Parses a comma-separated list of node IDs such as "0x10,0x11,18" (hex with
 * 0x, else decimal) into @p set. Every ID must lie in 0x09..0x77
 * (LC_ERR_RANGE); an empty list, an empty item or trailing characters are
 * LC_ERR_CONFIG. Reads up to the NUL of @p text.
 */
LC_WARN_UNUSED lc_status lc_hub_parse_node_list(const char *text, lc_hub_node_set *set);

/**
 * Parses an unsigned decimal integer in [@p min, @p max] from the whole of
 * @p text (no sign, no trailing characters): LC_ERR_CONFIG otherwise.
 */
LC_WARN_UNUSED lc_status lc_hub_parse_unsigned(const char *text, unsigned long min,
                                               unsigned long max, unsigned long *value);

/**
 * Splits "HOST:PORT" (the last ':' separates; "[v6addr]:PORT" is accepted
 * with the brackets removed) into @p host (NUL-terminated, at most
 * @p host_capacity bytes including the NUL) and @p port (1..65535).
 * LC_ERR_CONFIG for a missing or empty part or a bad port, LC_ERR_LENGTH
 * when the host does not fit.
 */
LC_WARN_UNUSED lc_status lc_hub_parse_host_port(const char *text, char *host, size_t host_capacity,
                                                uint16_t *port);

/* ---- scales file ----------------------------------------------------------- */

/** Where a scales line applies. */
typedef enum lc_hub_scales_target {
    LC_HUB_SCALES_NODE = 1,   /**< one node, entry.id */
    LC_HUB_SCALES_DEFAULT = 2 /**< every node no line names ("default" or "*") */
} lc_hub_scales_target;

/** One line of a scales file. */
typedef struct lc_hub_scales_entry {
    lc_hub_scales_target target;
    uint8_t id;            /**< node ID 0x09..0x77 when target is LC_HUB_SCALES_NODE */
    lc_node_scales scales; /**< validated by lc_node_scales_validate() */
} lc_hub_scales_entry;

/** Why a scales line was refused (for the error message). */
typedef struct lc_hub_scales_problem {
    size_t column;       /**< 1-based column of the offending field (0 for the whole line) */
    const char *message; /**< static text, never NULL after a failure */
} lc_hub_scales_problem;

/**
 * Parses one line (without or with its '\n') of a scales file:
 *
 *     NODE  ACCEL  ZERO_X ZERO_Y ZERO_Z  SCALE_X SCALE_Y SCALE_Z  [COUNT_MAX]
 *
 * NODE is a node ID (0x.. hex or decimal, 0x09..0x77) or "default" / "*";
 * ACCEL the accelerometer scale in m/s^2 per count; ZERO_* the gyroscope
 * zero-rate counts per axis; SCALE_* the gyroscope scale in rad/s per count
 * per axis; COUNT_MAX the ADC's top code (1..1023, default 1023). Fields are
 * separated by spaces or tabs; '#' starts a comment.
 * @return LC_OK with @p entry set; LC_NEED_MORE for a blank or comment-only
 *         line (@p entry untouched); LC_ERR_CONFIG for a malformed line or
 *         scales that lc_node_scales_validate() refuses, LC_ERR_RANGE for a
 *         node ID out of range, with @p problem (if not NULL) saying why.
 * Never reads more than @p length bytes of @p line.
 */
LC_WARN_UNUSED lc_status lc_hub_parse_scales_line(const char *line, size_t length,
                                                  lc_hub_scales_entry *entry,
                                                  lc_hub_scales_problem *problem);

/* ---- calibration file ------------------------------------------------------ */

/** One line of a calibration file. */
typedef struct lc_hub_calibration_entry {
    lc_hub_scales_target target;     /**< one node (id) or the default, as for scales lines */
    uint8_t id;                      /**< node ID 0x09..0x77 when target is LC_HUB_SCALES_NODE */
    lc_node_calibration calibration; /**< validated by lc_node_calibration_validate() */
} lc_hub_calibration_entry;

/** Fields of a calibration line without and with the magnetometer part. */
#define LC_HUB_CALIBRATION_INERTIAL_FIELDS 10
#define LC_HUB_CALIBRATION_FULL_FIELDS 22

/**
 * Parses one line (without or with its '\n') of a calibration file, the
 * node calibration of node_calibration.h in the house style of the scales
 * file:
 *
 *     NODE  AOFF_X AOFF_Y AOFF_Z  AGAIN_X AGAIN_Y AGAIN_Z  GZERO_X GZERO_Y GZERO_Z
 *           [MOFF_X MOFF_Y MOFF_Z  C11 C12 C13 C21 C22 C23 C31 C32 C33]
 *
 * NODE as in a scales line (an ID, "default" or "*"); AOFF_* the
 * accelerometer's 0 g offsets, m/s^2; AGAIN_* its gains (> 0,
 * dimensionless); GZERO_* the gyroscope's zero rates, rad/s; MOFF_* the raw
 * magnetometer's hard iron, uT; C11..C33 its soft-iron correction, row by
 * row (invertible). Without the magnetometer part (10 fields) the
 * magnetometer is left uncorrected (zero offset, C the identity). Fields are
 * separated by spaces or tabs; '#' starts a comment.
 * @return LC_OK with @p entry set; LC_NEED_MORE for a blank or comment-only
 *         line (@p entry untouched); LC_ERR_CONFIG for a malformed line or
 *         a calibration lc_node_calibration_validate() refuses, LC_ERR_RANGE
 *         for a node ID out of range, with @p problem (if not NULL) saying
 *         why and at which column (1-based; 0 for the whole line).
 * Never reads more than @p length bytes of @p line.
 */
LC_WARN_UNUSED lc_status lc_hub_parse_calibration_line(const char *line, size_t length,
                                                       lc_hub_calibration_entry *entry,
                                                       lc_hub_scales_problem *problem);

#ifdef __cplusplus
}
#endif

#endif /* LOOMCAP_HUB_CONFIG_H */
