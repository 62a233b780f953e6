/**
 * @file bridge.h
 * @brief The bridge stream: every completed I2C write transaction seen on the
 *        on-body bus, forwarded to the Tier 2 hub as one SLIP frame
 *        (docs/protocol.md section 4).
 *
 *     0xC0, SLIP-escaped( address byte, data bytes..., PEC ), 0xC0
 *
 * PEC is CRC-8/SMBUS over the address byte and the data bytes. The encoder
 * never writes past its capacity; the streaming decoder never reads past the
 * length it is given, never allocates, keeps all of its state in the
 * caller-owned lc_bridge_decoder, and so produces the same records and
 * counters however the stream is cut into chunks.
 */
#ifndef LOOMCAP_BRIDGE_H
#define LOOMCAP_BRIDGE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "loomcap/onbody.h"
#include "loomcap/status.h"
#include "loomcap/stream.h"

#ifdef __cplusplus
extern "C" {
#endif

#define LC_BRIDGE_MAX_DATA 32 /**< data bytes of the longest transaction the bridge frames */

#define LC_SLIP_END 0xC0     /**< frame delimiter */
#define LC_SLIP_ESC 0xDB     /**< escape introducer */
#define LC_SLIP_ESC_END 0xDC /**< ESC ESC_END stands for a data 0xC0 */
#define LC_SLIP_ESC_ESC 0xDD /**< ESC ESC_ESC stands for a data 0xDB */

/** Address byte of a write to the bridge (7-bit 0x08, R/W = 0): on-body packets. */
#define LC_BRIDGE_ONBODY_ADDRESS_BYTE ((uint8_t)(LC_BRIDGE_I2C_ADDRESS << 1))
/** Address byte of the I2C general call: the sync message. */
#define LC_BRIDGE_GENERAL_CALL_ADDRESS_BYTE ((uint8_t)0x00)

/** Unescaped frame content: address byte, data, PEC. */
#define LC_BRIDGE_MAX_CONTENT (LC_BRIDGE_MAX_DATA + 2)

/** Worst-case encoded size in bytes of a frame with @p data_length data bytes:
 *  two delimiters and every content byte escaped to two. */
#define LC_BRIDGE_FRAME_MAX_SIZE(data_length) ((size_t)2 + (size_t)2 * ((size_t)(data_length) + 2))

/** Worst-case encoded size of any frame (70 bytes). */
#define LC_BRIDGE_MAX_FRAME_SIZE LC_BRIDGE_FRAME_MAX_SIZE(LC_BRIDGE_MAX_DATA)

/** One completed write transaction on the on-body bus. */
typedef struct lc_bus_transaction {
    uint8_t address_byte;              /**< 7-bit address << 1 | R/W */
    uint8_t length;                    /**< data bytes, 0..LC_BRIDGE_MAX_DATA */
    uint8_t data[LC_BRIDGE_MAX_DATA];
} lc_bus_transaction;

/**
 * Frames @p transaction: delimiter, escaped address/data/PEC, delimiter. Any
 * address byte and any length up to LC_BRIDGE_MAX_DATA are framed (so that
 * tests can build frames the decoder must reject); LC_ERR_LENGTH for a longer
 * transaction or when @p capacity is too small, in which case nothing is
 * written. Never writes more than @p capacity bytes;
 * LC_BRIDGE_FRAME_MAX_SIZE(length) always suffices.
 */
LC_WARN_UNUSED lc_status lc_bridge_encode(const lc_bus_transaction *transaction, uint8_t *out,
                                          size_t capacity, size_t *written);

/** Encodes @p packet (validated as lc_onbody_encode does) as a bridge frame addressed 0x10. */
LC_WARN_UNUSED lc_status lc_bridge_encode_onbody(const lc_onbody_packet *packet, uint8_t *out,
                                                 size_t capacity, size_t *written);

/** Encodes @p message (validated as lc_sync_encode does) as a general-call bridge frame. */
LC_WARN_UNUSED lc_status lc_bridge_encode_sync(const lc_sync_message *message, uint8_t *out,
                                               size_t capacity, size_t *written);

/**
 * Decodes exactly one frame of @p length bytes that starts and ends with
 * 0xC0 (and has no 0xC0 in between) into @p transaction. Never reads more
 * than @p length bytes. LC_ERR_RESERVED for a missing delimiter or a bad
 * escape, LC_ERR_LENGTH for content shorter than address + PEC or longer
 * than LC_BRIDGE_MAX_CONTENT, LC_ERR_CHECKSUM for a PEC mismatch. Checks
 * the framing only; what the transaction means is lc_bridge_interpret()'s.
 */
LC_WARN_UNUSED lc_status lc_bridge_decode_frame(const uint8_t *data, size_t length,
                                                lc_bus_transaction *transaction);

/** What a bridge record holds. */
typedef enum lc_bus_record_kind {
    LC_BUS_RECORD_ONBODY = 1, /**< an on-body packet written to the bridge (address byte 0x10) */
    LC_BUS_RECORD_SYNC = 2    /**< a sync pulse (general call, address byte 0x00) */
} lc_bus_record_kind;

/** One accepted bridge frame. */
typedef struct lc_bus_record {
    lc_bus_record_kind kind;
    /** Sync pulses seen so far by the decoder, counting pulses missing from
     *  gaps in the sequence: 0 before the first sync; a sync record carries
     *  the count that includes itself. */
    uint64_t sample;
    lc_onbody_packet packet; /**< valid when kind == LC_BUS_RECORD_ONBODY, else zero */
    lc_sync_message sync;    /**< valid when kind == LC_BUS_RECORD_SYNC, else zero */
} lc_bus_record;

/**
 * Interprets a transaction as the protocol defines: address byte 0x10 with
 * 17, 11, 15 or 23 data bytes is an on-body packet; 0x00 with 2 is the sync
 * message. LC_ERR_RESERVED for a read address byte (bit 0 set),
 * LC_ERR_VERSION for any other write address, LC_ERR_LENGTH for a length
 * that does not fit the address, and the decoders' statuses for the rest.
 * Sets every member of @p record but sample (left 0).
 */
LC_WARN_UNUSED lc_status lc_bridge_interpret(const lc_bus_transaction *transaction,
                                             lc_bus_record *record);

/**
 * Streaming bridge decoder. Initialise with lc_bridge_decoder_init(); feed
 * with lc_bridge_decoder_step(). All members are readable; none may be
 * written by the caller.
 *
 * Byte accounting: counters.bytes == accepted_bytes + counters.skipped_bytes
 * + lc_bridge_decoder_buffered(decoder) at every return. A frame's bytes are
 * its escaped content, its closing 0xC0 and its opening 0xC0 when that is not
 * also the previous frame's closing one; extra delimiters, garbage and the
 * bytes of rejected frames are skipped bytes.
 */
typedef struct lc_bridge_decoder {
    lc_stream_counters counters;
    uint64_t accepted_bytes;  /**< bytes of accepted frames */
    lc_sync_clock clock;      /**< sample accounting from the sync pulses */
    uint8_t content[LC_BRIDGE_MAX_CONTENT]; /**< unescaped content of the current frame */
    size_t content_length;
    size_t pending_bytes;     /**< wire bytes of the current candidate frame */
    uint8_t state;            /**< internal: hunting, in a frame, or discarding */
    bool escape;              /**< the previous byte was LC_SLIP_ESC */
} lc_bridge_decoder;

/** Resets @p decoder to the start of a stream: hunting for the first 0xC0. */
void lc_bridge_decoder_init(lc_bridge_decoder *decoder);

/**
 * Consumes bytes of @p data until one record is complete or the input ends.
 * @param decoder  state, carried across calls
 * @param data     the next chunk of the stream (may be NULL when @p length is 0)
 * @param length   bytes available at @p data; never read beyond
 * @param consumed receives the number of bytes consumed from @p data
 * @param record   receives the record when LC_OK is returned
 * @return LC_OK when a record was produced (the rest of @p data from
 *         *consumed on is still to be fed); LC_NEED_MORE when all @p length
 *         bytes were consumed without completing a record; LC_ERR_ARGUMENT
 *         for NULL pointers. Rejected frames are counted in
 *         decoder->counters (lc_stream_count_rejection) and skipped.
 */
LC_WARN_UNUSED lc_status lc_bridge_decoder_step(lc_bridge_decoder *decoder, const uint8_t *data,
                                                size_t length, size_t *consumed,
                                                lc_bus_record *record);

/** Bytes of the stream held in the decoder as part of an unfinished frame. */
uint64_t lc_bridge_decoder_buffered(const lc_bridge_decoder *decoder);

/**
 * Ends the stream: an unfinished frame with content is rejected as
 * LC_ERR_LENGTH (truncated), and every buffered byte becomes a skipped byte.
 * The decoder then hunts for a 0xC0 again; sample numbering carries on.
 */
void lc_bridge_decoder_finish(lc_bridge_decoder *decoder);

#ifdef __cplusplus
}
#endif

#endif /* LOOMCAP_BRIDGE_H */
