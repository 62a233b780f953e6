/**
 * @file rawlog.h
 * @brief The raw log: what tty_relay writes (thesis section 3.4.2), the
 *        unmodified on-body packets with their receive time and the sync
 *        pulses between them, readable after a crash up to the last whole
 *        record.
 *
 * Normative description: docs/protocol.md section 7. Big-endian throughout.
 *
 * Header, 24 bytes:
 *
 *     "LCRAWLOG" | version u16 = 1 | header size u16 = 24 |
 *     start time i64 (ns since the Unix epoch) | reserved u16 = 0 |
 *     CRC-16/CCITT-FALSE of bytes 0..21
 *
 * Record, 13 + length bytes:
 *
 *     0xA7 | kind u8 | length u8 | receive time u64 (ns since log start) |
 *     payload (length bytes) | CRC-16/CCITT-FALSE of kind..payload
 *
 * Allocation-free, no I/O; the caller owns all memory. Encoders never write
 * more than @p capacity bytes; decoders never read more than @p length bytes.
 */
#ifndef LOOMCAP_RAWLOG_H
#define LOOMCAP_RAWLOG_H

#include <stddef.h>
#include <stdint.h>

#include "loomcap/status.h"
#include "loomcap/stream.h"

#ifdef __cplusplus
extern "C" {
#endif

#define LC_RAWLOG_MAGIC "LCRAWLOG"      /**< Bytes 0..7 of the header (no terminator on disk). */
#define LC_RAWLOG_MAGIC_SIZE 8
#define LC_RAWLOG_VERSION 1             /**< The only version this code reads and writes. */
#define LC_RAWLOG_HEADER_SIZE 24        /**< Bytes of a version 1 header. */
#define LC_RAWLOG_RECORD_MARKER 0xA7    /**< First byte of every record. */
#define LC_RAWLOG_RECORD_OVERHEAD 13    /**< Marker, kind, length, time (8), CRC (2). */
#define LC_RAWLOG_MAX_PAYLOAD 255       /**< The length field is one byte. */
#define LC_RAWLOG_MAX_RECORD_SIZE (LC_RAWLOG_RECORD_OVERHEAD + LC_RAWLOG_MAX_PAYLOAD)

/** What a record holds. */
typedef enum lc_rawlog_kind {
    LC_RAWLOG_ONBODY_PACKET = 1, /**< An on-body packet exactly as sent on the bus: 11, 15, 17 or 23 bytes. */
    LC_RAWLOG_SYNC = 2,          /**< The 2 data bytes of a sync message. */
    LC_RAWLOG_UNDECODABLE = 3,   /**< Bytes the hub received but could not decode: 1..255 bytes. */
    LC_RAWLOG_EVENT = 4,         /**< UTF-8 text (a health note, ...): 1..255 bytes, well-formed UTF-8. */
    LC_RAWLOG_OFFBODY_FRAME = 5  /**< An off-body frame exactly as received by the PC: 11 bytes (v1) or 21 bytes (v2). */
} lc_rawlog_kind;

/** The header's variable content. */
typedef struct lc_rawlog_header {
    uint16_t version;      /**< LC_RAWLOG_VERSION. */
    uint16_t header_size;  /**< LC_RAWLOG_HEADER_SIZE (bytes). */
    int64_t start_time_ns; /**< Log start, ns since 1970-01-01T00:00:00Z (UTC, leap seconds not counted). */
} lc_rawlog_header;

/** One record. The payload is copied into the struct. */
typedef struct lc_rawlog_record {
    uint8_t kind;                            /**< lc_rawlog_kind. */
    uint8_t length;                          /**< Payload bytes. */
    uint64_t receive_time_ns;                /**< ns since the header's start time. */
    uint8_t payload[LC_RAWLOG_MAX_PAYLOAD];  /**< The first @c length bytes are the payload. */
} lc_rawlog_record;

/** A version 1 header starting at @p start_time_ns (ns since the Unix epoch). */
static inline lc_rawlog_header lc_rawlog_header_make(int64_t start_time_ns)
{
    lc_rawlog_header header = {LC_RAWLOG_VERSION, LC_RAWLOG_HEADER_SIZE, start_time_ns};
    return header;
}

/**
 * Encodes @p header: exactly LC_RAWLOG_HEADER_SIZE bytes to @p out, CRC
 * included, and sets @p *written. Fails, writing nothing, with LC_ERR_LENGTH
 * when @p capacity < 24 or header_size != 24, LC_ERR_VERSION when version != 1.
 */
LC_WARN_UNUSED lc_status lc_rawlog_header_encode(const lc_rawlog_header *header, uint8_t *out,
                                                 size_t capacity, size_t *written);

/**
 * Decodes the header at the start of @p data. Reads the first 24 bytes only
 * (the records follow); never more than @p length. Checks, in this order:
 * length >= 24 (LC_ERR_LENGTH), magic "LCRAWLOG" (LC_ERR_RESERVED: not a raw
 * log), version (LC_ERR_VERSION), CRC (LC_ERR_CHECKSUM), header size
 * (LC_ERR_LENGTH) and the reserved field (LC_ERR_RESERVED).
 * @p header is written only on success.
 */
LC_WARN_UNUSED lc_status lc_rawlog_header_decode(const uint8_t *data, size_t length,
                                                 lc_rawlog_header *header);

/** Whether @p length payload bytes are legal for @p kind: LC_ERR_VERSION for
 *  an unknown kind (not 1..5), LC_ERR_LENGTH for a length the kind does not
 *  allow (kind 1: 11, 15, 17 or 23; kind 2: 2; kinds 3 and 4: 1..255; kind 5: 11
 *  or 21). The frame inside a kind 5 record is not checked here: the
 *  off-body decoder judges it when the recording is replayed. */
LC_WARN_UNUSED lc_status lc_rawlog_check_kind_length(uint8_t kind, size_t length);

/**
 * Validates a whole payload: kind and length as lc_rawlog_check_kind_length,
 * and for LC_RAWLOG_EVENT well-formed UTF-8 (no overlong forms, no
 * surrogates, nothing above U+10FFFF; else LC_ERR_RANGE).
 * Never reads more than @p length bytes.
 */
LC_WARN_UNUSED lc_status lc_rawlog_check_payload(uint8_t kind, const uint8_t *payload,
                                                 size_t length);

/**
 * Encodes one record with @p length payload bytes: 13 + @p length bytes to
 * @p out, and sets @p *written. Fails, writing nothing, with LC_ERR_LENGTH
 * when @p capacity is too small, or as lc_rawlog_check_payload.
 */
LC_WARN_UNUSED lc_status lc_rawlog_record_encode(uint8_t kind, uint64_t receive_time_ns,
                                                 const uint8_t *payload, size_t length,
                                                 uint8_t *out, size_t capacity, size_t *written);

/**
 * Decodes one record at the start of @p data and sets @p *record_size to its
 * size in bytes (13 + payload length); bytes after it are not read. Never
 * reads more than @p length bytes. Fails with LC_ERR_RESERVED (marker),
 * LC_ERR_LENGTH (@p length shorter than the record), the errors of
 * lc_rawlog_check_kind_length, LC_ERR_CHECKSUM, or LC_ERR_RANGE (UTF-8).
 * @p record and @p record_size are written only on success.
 */
LC_WARN_UNUSED lc_status lc_rawlog_record_decode(const uint8_t *data, size_t length,
                                                 lc_rawlog_record *record, size_t *record_size);

/* ---- streaming record decoder ---------------------------------------------- */

/**
 * Streaming decoder of the records that follow the header, fed byte chunks
 * of any size.
 *
 * A candidate starts at a 0xA7 byte (other bytes are skipped). As soon as its
 * kind and length are held they are checked; once the whole record is held
 * it is checked completely. A candidate that fails is counted as a rejection
 * and hunting resumes one byte after its marker, inside the bytes already
 * held (never further back).
 *
 * At the end of the input, call lc_rawlog_decoder_finish() until it returns
 * LC_NEED_MORE: a candidate whose length runs past the end is rejected when
 * a whole valid record can still be found after its marker, and those
 * records are produced; what is left is the truncated tail,
 * lc_rawlog_decoder_pending() bytes, the partial record a crash leaves.
 *
 * Accounting: counters.bytes == the sizes of all accepted records
 * + counters.skipped_bytes + lc_rawlog_decoder_pending().
 */
typedef struct lc_rawlog_decoder {
    uint8_t window[LC_RAWLOG_MAX_RECORD_SIZE]; /**< The candidate being assembled. */
    size_t held;                               /**< Bytes in window; window[0] is 0xA7 when non-zero. */
    uint64_t last_offset;                      /**< Offset (bytes, counted from the first byte fed) of the last accepted record. */
    lc_stream_counters counters;               /**< Running totals. */
} lc_rawlog_decoder;

/** Resets @p decoder. */
LC_WARN_UNUSED lc_status lc_rawlog_decoder_init(lc_rawlog_decoder *decoder);

/**
 * Feeds up to @p length bytes. Returns LC_OK as soon as one record is
 * complete, written to @p record, with @p *consumed bytes of @p data used;
 * LC_NEED_MORE when all @p length bytes were consumed without completing one;
 * LC_ERR_ARGUMENT on a NULL pointer. Never reads more than @p length bytes.
 */
LC_WARN_UNUSED lc_status lc_rawlog_decoder_step(lc_rawlog_decoder *decoder, const uint8_t *data,
                                                size_t length, size_t *consumed,
                                                lc_rawlog_record *record);

/**
 * Declares the end of the input. Returns LC_OK with one more record
 * recovered from the held bytes (call again), or LC_NEED_MORE when nothing
 * more can be recovered; the bytes still held are then the truncated tail.
 */
LC_WARN_UNUSED lc_status lc_rawlog_decoder_finish(lc_rawlog_decoder *decoder,
                                                  lc_rawlog_record *record);

/** Bytes held: after lc_rawlog_decoder_finish(), the truncated tail. */
static inline size_t lc_rawlog_decoder_pending(const lc_rawlog_decoder *decoder)
{
    return decoder->held;
}

#ifdef __cplusplus
}
#endif

#endif /* LOOMCAP_RAWLOG_H */
