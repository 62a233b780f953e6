/*
 * lc_rawlog_record_decode: status against an independent reading of
 * docs/protocol.md 7.2 (marker, kind and length, size, CRC computed bit by
 * bit here, then UTF-8 for events), record and size untouched on failure,
 * an accepted record re-encodes to exactly its bytes.
 */
#include "rawlog_check.h"

static int kind_length_legal(uint8_t kind, size_t length, lc_status *status)
{
    switch (kind) {
    case 1: *status = (length == 11 || length == 15 || length == 17 || length == 23) ? LC_OK : LC_ERR_LENGTH; break;
    case 2: *status = length == 2 ? LC_OK : LC_ERR_LENGTH; break;
    case 3:
    case 4: *status = length >= 1 ? LC_OK : LC_ERR_LENGTH; break;
    case 5: *status = (length == 11 || length == 21) ? LC_OK : LC_ERR_LENGTH; break;
    default: *status = LC_ERR_VERSION; break;
    }
    return *status == LC_OK;
}

/* Well-formed UTF-8 by decoding each code point and rejecting overlong
 * forms, surrogates and values above U+10FFFF (a different method from the
 * decoder's table of legal second bytes). */
static int utf8_decodes(const uint8_t *s, size_t n)
{
    size_t i = 0;
    while (i < n) {
        uint32_t c = s[i];
        size_t extra;
        uint32_t minimum;
        if (c < 0x80u) { extra = 0; minimum = 0; }
        else if ((c & 0xE0u) == 0xC0u) { extra = 1; minimum = 0x80u; c &= 0x1Fu; }
        else if ((c & 0xF0u) == 0xE0u) { extra = 2; minimum = 0x800u; c &= 0x0Fu; }
        else if ((c & 0xF8u) == 0xF0u) { extra = 3; minimum = 0x10000u; c &= 0x07u; }
        else return 0;
        if (n - i - 1 < extra) return 0;
        for (size_t k = 1; k <= extra; k++) {
            if ((s[i + k] & 0xC0u) != 0x80u) return 0;
            c = (c << 6) | (s[i + k] & 0x3Fu);
        }
        if (c < minimum || c > 0x10FFFFu || (c >= 0xD800u && c <= 0xDFFFu)) return 0;
        i += extra + 1;
    }
    return 1;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    lc_rawlog_record record, before;
    memset(&record, 0x77, sizeof record);
    before = record;
    size_t record_size = 12345;
    if (size == 0) data = (const uint8_t *)"";
    lc_status status = lc_rawlog_record_decode(data, size, &record, &record_size);
    lc_status expected = LC_OK;
    if (size < 1) expected = LC_ERR_LENGTH;
    else if (data[0] != 0xA7) expected = LC_ERR_RESERVED;
    else if (size < 3) expected = LC_ERR_LENGTH;
    else if (!kind_length_legal(data[1], data[2], &expected)) {
    } else if (size < 13u + data[2]) expected = LC_ERR_LENGTH;
    else if (fuzz_crc16_ccitt_false(data + 1, 10u + data[2]) != fuzz_be16(data + 11 + data[2]))
        expected = LC_ERR_CHECKSUM;
    if (expected == LC_OK && data[1] == 4 && !utf8_decodes(data + 11, data[2]))
        expected = LC_ERR_RANGE;
    FUZZ_CHECK(status == expected);
    if (status != LC_OK) {
        FUZZ_CHECK(memcmp(&record, &before, sizeof record) == 0 && record_size == 12345);
        return 0;
    }
    FUZZ_CHECK(record_size == 13u + data[2] && record_size <= size);
    FUZZ_CHECK(record.kind == data[1] && record.length == data[2]);
    fuzz_rawlog_reencode(&record, data);
    return 0;
}
