/**
 * @file node_hal.h
 * @brief Hardware abstraction of a Tier 1 node (thesis section 3.4.1): the
 *        sensors, the on-body I2C port and a microsecond clock, as function
 *        pointers that all receive the caller's context pointer.
 *
 * The same firmware code (node.h, sync_timer.h) runs on a board (a HAL over
 * the real peripherals) and in the bus simulation (a HAL over arrays of
 * counts). Nothing here allocates; the HAL struct and its context belong to
 * the caller and must outlive every call that receives them.
 */
#ifndef LOOMCAP_NODE_HAL_H
#define LOOMCAP_NODE_HAL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "loomcap/status.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Result of an I2C master write. */
typedef enum lc_i2c_result {
    LC_I2C_DONE = 0,             /**< START, address and every data byte acknowledged, STOP sent */
    LC_I2C_PENDING = 1,          /**< started (or queued until the bus is free); the outcome is
                                      reported later to the owner's *_write_complete() */
    LC_I2C_ARBITRATION_LOST = 2, /**< another master drove a 0 where this one sent a 1 */
    LC_I2C_NACK = 3,             /**< the addressed slave (or a data byte) was not acknowledged */
    LC_I2C_BUS_ERROR = 4         /**< the port failed otherwise (misplaced START/STOP, timeout) */
} lc_i2c_result;

/** Role of the node's I2C port on the on-body bus. */
typedef enum lc_i2c_mode {
    LC_I2C_SLAVE = 0, /**< listening: receives the sync general call */
    LC_I2C_MASTER = 1 /**< driving SCL: sends its packet to the bridge */
} lc_i2c_mode;

/** The HMC6343's latest heading, pitch and roll. */
typedef struct lc_compass_reading {
    uint16_t heading; /**< tenths of a degree, 0..3600 */
    int16_t pitch;    /**< tenths of a degree, -900..900 */
    int16_t roll;     /**< tenths of a degree, -1800..1800 */
    bool is_new;      /**< a reading not reported before (the HMC6343 updates at most at 10 Hz) */
} lc_compass_reading;

/**
 * A node's hardware. Every function gets @c context as its first argument.
 * The sensor and init functions may be NULL on the sync timer node, which
 * uses only the I2C port and the clock.
 */
typedef struct lc_node_hal {
    void *context;
    /** Puts the ADXL345 into full resolution, +-16 g, measuring. */
    lc_status (*init_accelerometer)(void *context);
    /** Puts the HMC6343 into run mode at its output rate (at most 10 Hz). */
    lc_status (*init_compass)(void *context);
    /** Latest ADXL345 output x, y, z, counts (3.9 mg each), -4096..4095. */
    lc_status (*read_accelerometer)(void *context, int16_t counts[3]);
    /** 10-bit ADC counts (0..1023) of the LPR530AL outputs x, y, z. */
    lc_status (*read_gyroscope)(void *context, uint16_t counts[3]);
    /** The HMC6343's latest heading/pitch/roll and whether it is new. */
    lc_status (*read_compass)(void *context, lc_compass_reading *reading);
    /**
     * Writes @p length bytes to the 7-bit @p address (0x00 for the general
     * call) as I2C master, with bit-collision (arbitration) detection. A
     * blocking port returns DONE, ARBITRATION_LOST, NACK or BUS_ERROR; a
     * non-blocking port may return PENDING. @p data stays valid until the
     * outcome is known (it lives in the caller's state).
     */
    lc_i2c_result (*i2c_master_write)(void *context, uint8_t address, const uint8_t *data,
                                      size_t length);
    /** Switches the port between slave and master mode. */
    void (*i2c_set_mode)(void *context, lc_i2c_mode mode);
    /** Free-running time since reset, microseconds (us); never decreases. */
    uint64_t (*clock_us)(void *context);
    /**
     * The HMC6343's raw magnetometer ("post mag data", command 0x45: six
     * bytes, x, y, z MSB first) of the reading read_compass() last reported,
     * as counts of 0.1 uT (docs/protocol.md section 8), -2000..2000. Needed
     * by v3 packets and by the fusion filter; may be NULL otherwise.
     */
    lc_status (*read_magnetometer)(void *context, int16_t counts[3]);
} lc_node_hal;

#ifdef __cplusplus
}
#endif

#endif /* LOOMCAP_NODE_HAL_H */
