#include "loomcap/rawlog.h"

#include <string.h>

#include "loomcap/crc.h"
#include "loomcap/offbody.h"
#include "loomcap/onbody.h"

/* ---- big-endian helpers ---------------------------------------------------- */

static void put_u16(uint8_t *out, uint16_t value)
{
    out[0] = (uint8_t)(value >> 8);
    out[1] = (uint8_t)(value & 0xFFu);
}

static void put_u64(uint8_t *out, uint64_t value)
{
    for (int i = 0; i < 8; i++) out[i] = (uint8_t)((value >> (56 - 8 * i)) & 0xFFu);
}

static uint16_t get_u16(const uint8_t *in)
{
    return (uint16_t)(((unsigned)in[0] << 8) | (unsigned)in[1]);
}

static uint64_t get_u64(const uint8_t *in)
{
    uint64_t value = 0;
    for (int i = 0; i < 8; i++) value = (value << 8) | in[i];
    return value;
}

/* Two's complement int64 without relying on implementation-defined conversion. */
static int64_t to_i64(uint64_t value)
{
    if (value <= (uint64_t)INT64_MAX) return (int64_t)value;
    return -(int64_t)(~value) - 1;
}

/* ---- header ------------------------------------------------------------------ */

lc_status lc_rawlog_header_encode(const lc_rawlog_header *header, uint8_t *out, size_t capacity,
                                  size_t *written)
{
    if (!header || !out || !written) return LC_ERR_ARGUMENT;
    if (capacity < LC_RAWLOG_HEADER_SIZE) return LC_ERR_LENGTH;
    if (header->version != LC_RAWLOG_VERSION) return LC_ERR_VERSION;
    if (header->header_size != LC_RAWLOG_HEADER_SIZE) return LC_ERR_LENGTH;
    memcpy(out, LC_RAWLOG_MAGIC, LC_RAWLOG_MAGIC_SIZE);
    put_u16(out + 8, header->version);
    put_u16(out + 10, header->header_size);
    put_u64(out + 12, (uint64_t)header->start_time_ns);
    put_u16(out + 20, 0);
    put_u16(out + 22, lc_crc16_ccitt(LC_CRC16_CCITT_INIT, out, 22));
    *written = LC_RAWLOG_HEADER_SIZE;
    return LC_OK;
}

lc_status lc_rawlog_header_decode(const uint8_t *data, size_t length, lc_rawlog_header *header)
{
    if (!data || !header) return LC_ERR_ARGUMENT;
    if (length < LC_RAWLOG_HEADER_SIZE) return LC_ERR_LENGTH;
    if (memcmp(data, LC_RAWLOG_MAGIC, LC_RAWLOG_MAGIC_SIZE) != 0) return LC_ERR_RESERVED;
    if (get_u16(data + 8) != LC_RAWLOG_VERSION) return LC_ERR_VERSION;
    if (lc_crc16_ccitt(LC_CRC16_CCITT_INIT, data, 22) != get_u16(data + 22)) return LC_ERR_CHECKSUM;
    if (get_u16(data + 10) != LC_RAWLOG_HEADER_SIZE) return LC_ERR_LENGTH;
    if (get_u16(data + 20) != 0) return LC_ERR_RESERVED;
    header->version = LC_RAWLOG_VERSION;
    header->header_size = LC_RAWLOG_HEADER_SIZE;
    header->start_time_ns = to_i64(get_u64(data + 12));
    return LC_OK;
}

/* ---- payload rules ---------------------------------------------------------- */

lc_status lc_rawlog_check_kind_length(uint8_t kind, size_t length)
{
    switch (kind) {
    case LC_RAWLOG_ONBODY_PACKET:
        return (length == LC_ONBODY_V1_FULL_SIZE || length == LC_ONBODY_V1_HALF_SIZE ||
                length == LC_ONBODY_V2_SIZE || length == LC_ONBODY_V3_SIZE)
                   ? LC_OK
                   : LC_ERR_LENGTH;
    case LC_RAWLOG_SYNC:
        return length == LC_SYNC_MESSAGE_SIZE ? LC_OK : LC_ERR_LENGTH;
    case LC_RAWLOG_UNDECODABLE:
    case LC_RAWLOG_EVENT:
        return (length >= 1 && length <= LC_RAWLOG_MAX_PAYLOAD) ? LC_OK : LC_ERR_LENGTH;
    case LC_RAWLOG_OFFBODY_FRAME:
        return (length == LC_OFFBODY_V1_SIZE || length == LC_OFFBODY_V2_SIZE) ? LC_OK : LC_ERR_LENGTH;
    default:
        return LC_ERR_VERSION;
    }
}

/* Well-formed UTF-8 (Unicode 15, table 3-7). */
static int utf8_well_formed(const uint8_t *s, size_t n)
{
    size_t i = 0;
    while (i < n) {
        uint8_t c = s[i];
        if (c < 0x80) {
            i++;
            continue;
        }
        size_t extra;
        uint8_t lo = 0x80, hi = 0xBF; /* legal range of the second byte */
        if (c >= 0xC2 && c <= 0xDF) {
            extra = 1;
        } else if (c >= 0xE0 && c <= 0xEF) {
            extra = 2;
            if (c == 0xE0) lo = 0xA0;      /* no overlong */
            else if (c == 0xED) hi = 0x9F; /* no surrogates */
        } else if (c >= 0xF0 && c <= 0xF4) {
            extra = 3;
            if (c == 0xF0) lo = 0x90;      /* no overlong */
            else if (c == 0xF4) hi = 0x8F; /* nothing above U+10FFFF */
        } else {
            return 0;
        }
        if (n - i <= extra) return 0;
        if (s[i + 1] < lo || s[i + 1] > hi) return 0;
        for (size_t k = 2; k <= extra; k++)
            if ((s[i + k] & 0xC0) != 0x80) return 0;
        i += extra + 1;
    }
    return 1;
}

lc_status lc_rawlog_check_payload(uint8_t kind, const uint8_t *payload, size_t length)
{
    if (!payload && length > 0) return LC_ERR_ARGUMENT;
    lc_status status = lc_rawlog_check_kind_length(kind, length);
    if (status != LC_OK) return status;
    if (kind == LC_RAWLOG_EVENT && !utf8_well_formed(payload, length)) return LC_ERR_RANGE;
    return LC_OK;
}

/* ---- records ---------------------------------------------------------------- */

lc_status lc_rawlog_record_encode(uint8_t kind, uint64_t receive_time_ns, const uint8_t *payload,
                                  size_t length, uint8_t *out, size_t capacity, size_t *written)
{
    if (!out || !written) return LC_ERR_ARGUMENT;
    lc_status status = lc_rawlog_check_payload(kind, payload, length);
    if (status != LC_OK) return status;
    size_t size = LC_RAWLOG_RECORD_OVERHEAD + length;
    if (capacity < size) return LC_ERR_LENGTH;
    out[0] = LC_RAWLOG_RECORD_MARKER;
    out[1] = kind;
    out[2] = (uint8_t)length;
    put_u64(out + 3, receive_time_ns);
    if (length > 0) memcpy(out + 11, payload, length);
    put_u16(out + 11 + length, lc_crc16_ccitt(LC_CRC16_CCITT_INIT, out + 1, 10 + length));
    *written = size;
    return LC_OK;
}

lc_status lc_rawlog_record_decode(const uint8_t *data, size_t length, lc_rawlog_record *record,
                                  size_t *record_size)
{
    if (!data || !record || !record_size) return LC_ERR_ARGUMENT;
    if (length < 1) return LC_ERR_LENGTH;
    if (data[0] != LC_RAWLOG_RECORD_MARKER) return LC_ERR_RESERVED;
    if (length < 3) return LC_ERR_LENGTH;
    size_t payload_length = data[2];
    lc_status status = lc_rawlog_check_kind_length(data[1], payload_length);
    if (status != LC_OK) return status;
    size_t size = LC_RAWLOG_RECORD_OVERHEAD + payload_length;
    if (length < size) return LC_ERR_LENGTH;
    if (lc_crc16_ccitt(LC_CRC16_CCITT_INIT, data + 1, 10 + payload_length) !=
        get_u16(data + 11 + payload_length))
        return LC_ERR_CHECKSUM;
    if (data[1] == LC_RAWLOG_EVENT && !utf8_well_formed(data + 11, payload_length))
        return LC_ERR_RANGE;
    record->kind = data[1];
    record->length = (uint8_t)payload_length;
    record->receive_time_ns = get_u64(data + 3);
    memcpy(record->payload, data + 11, payload_length);
    *record_size = size;
    return LC_OK;
}

/* ---- streaming decoder ------------------------------------------------------ */

lc_status lc_rawlog_decoder_init(lc_rawlog_decoder *decoder)
{
    if (!decoder) return LC_ERR_ARGUMENT;
    memset(decoder, 0, sizeof *decoder);
    return LC_OK;
}

/* Moves the window to the first marker held at or after window[from],
 * skipping (and counting) the bytes before it; empties the window when no
 * marker is held. */
static void skip_to_marker(lc_rawlog_decoder *d, size_t from)
{
    size_t next = from;
    while (next < d->held && d->window[next] != LC_RAWLOG_RECORD_MARKER) next++;
    d->counters.skipped_bytes += next;
    memmove(d->window, d->window + next, d->held - next);
    d->held -= next;
}

/* Drops window[0] (skipped) and moves the window to the next marker held,
 * skipping the bytes in between. */
static void drop_and_rescan(lc_rawlog_decoder *d)
{
    skip_to_marker(d, 1);
}

/* Decides on the candidate at window[0] as far as the bytes held allow.
 * Returns 0 with *produced set when a record was accepted, else the number
 * of bytes the candidate still needs (0 when the window is empty). */
static size_t evaluate(lc_rawlog_decoder *d, lc_rawlog_record *record, int *produced)
{
    *produced = 0;
    for (;;) {
        if (d->held == 0) return 0;
        if (d->held < 3) return 3 - d->held;
        lc_status status = lc_rawlog_check_kind_length(d->window[1], d->window[2]);
        if (status == LC_OK) {
            size_t size = LC_RAWLOG_RECORD_OVERHEAD + d->window[2];
            if (d->held < size) return size - d->held;
            size_t used = 0;
            status = lc_rawlog_record_decode(d->window, size, record, &used);
            if (status == LC_OK) {
                d->last_offset = d->counters.bytes - d->held;
                d->counters.records++;
                memmove(d->window, d->window + size, d->held - size);
                d->held -= size;
                /* The bytes held after the record (left from a rejected
                 * candidate) are hunted like new input: window[0] must be a
                 * marker again, or the next candidate would not start at one. */
                skip_to_marker(d, 0);
                *produced = 1;
                return 0;
            }
        }
        lc_stream_count_rejection(&d->counters, status);
        drop_and_rescan(d);
    }
}

lc_status lc_rawlog_decoder_step(lc_rawlog_decoder *decoder, const uint8_t *data, size_t length,
                                 size_t *consumed, lc_rawlog_record *record)
{
    if (!decoder || !consumed || !record || (!data && length > 0)) return LC_ERR_ARGUMENT;
    lc_rawlog_decoder *d = decoder;
    size_t i = 0;
    for (;;) {
        int produced = 0;
        size_t need = evaluate(d, record, &produced);
        if (produced) {
            *consumed = i;
            return LC_OK;
        }
        if (i == length) break;
        if (d->held == 0) {
            if (!lc_stream_hunt(&d->counters, LC_RAWLOG_RECORD_MARKER, data, length, &i, d->window)) break;
            d->held = 1;
            continue;
        }
        if (need > length - i) need = length - i;
        memcpy(d->window + d->held, data + i, need);
        d->held += need;
        d->counters.bytes += need;
        i += need;
    }
    *consumed = i;
    return LC_NEED_MORE;
}

/* Whether a whole valid record starts at some marker in window[from..held). */
static int valid_record_after(const lc_rawlog_decoder *d, size_t from)
{
    lc_rawlog_record scratch;
    for (size_t p = from; p < d->held; p++) {
        if (d->window[p] != LC_RAWLOG_RECORD_MARKER) continue;
        size_t used = 0;
        if (lc_rawlog_record_decode(d->window + p, d->held - p, &scratch, &used) == LC_OK)
            return 1;
    }
    return 0;
}

lc_status lc_rawlog_decoder_finish(lc_rawlog_decoder *decoder, lc_rawlog_record *record)
{
    if (!decoder || !record) return LC_ERR_ARGUMENT;
    lc_rawlog_decoder *d = decoder;
    for (;;) {
        int produced = 0;
        (void)evaluate(d, record, &produced);
        if (produced) return LC_OK;
        if (d->held == 0 || !valid_record_after(d, 1)) return LC_NEED_MORE;
        /* The candidate cannot be a truncated last record: a whole record
         * follows its marker, so its length field was corrupt. */
        lc_stream_count_rejection(&d->counters, LC_ERR_LENGTH);
        drop_and_rescan(d);
    }
}
