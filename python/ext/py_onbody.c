/*
 * loomcap._core bindings of the on-body packet, the sync message, the node
 * scales and the bridge stream (core/include/loomcap/onbody.h, bridge.h).
 * python/loomcap/onbody.py is the public face; everything here is private.
 *
 * Batch functions exchange arrays of lc_py_bus_record (layout from
 * onbody_record_layout(), built with offsetof) and loop in C.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "loomcap/bridge.h"
#include "loomcap/onbody.h"
#include "pyext.h"

/* Record kinds as Python sees them: the on-body kinds, plus the sync pulse. */
#define LC_PY_KIND_SYNC 4

/** One bridge record as a flat struct for numpy. */
typedef struct lc_py_bus_record {
    uint8_t kind;             /* 1, 2, 3, 5 = lc_onbody_kind; 4 = sync pulse */
    uint64_t sample;          /* sync pulses so far, gaps counted */
    uint8_t id;               /* node ID (packets) */
    uint16_t gyroscope[3];    /* raw 10-bit counts (v1) */
    int16_t accelerometer[3]; /* raw counts */
    uint16_t heading;         /* tenths of a degree (v1 full) */
    int16_t pitch;
    int16_t roll;
    int16_t quaternion[4];    /* Q14 (v2) */
    int16_t magnetometer[3];  /* HMC6343 counts of 0.1 uT (v3) */
    uint8_t sync_sequence;    /* sync pulses */
    uint8_t sync_source;      /* 7-bit address of the sync timer */
} lc_py_bus_record;

/* Number of doubles per record in onbody_to_si's output: accelerometer 3,
 * gyroscope 3, compass (heading, pitch, roll) 3, quaternion 4, magnetometer 3. */
#define LC_PY_SI_WIDTH 16
#define LC_PY_SCALE_TABLE 128

#if defined(__GNUC__) || defined(__clang__)
#define LC_PY_PRINTF(f, a) __attribute__((format(printf, f, a)))
#else
#define LC_PY_PRINTF(f, a)
#endif

/* Sets exception type with a printf-formatted message; returns NULL. */
static PyObject *raise_message(PyObject *type, const char *format, ...) LC_PY_PRINTF(2, 3);
static PyObject *raise_message(PyObject *type, const char *format, ...)
{
    char message[400];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    PyErr_SetString(type ? type : PyExc_ValueError, message);
    return NULL;
}

static PyObject *raise_config(const char *message)
{
    PyObject *errors = PyImport_ImportModule("loomcap.errors");
    PyObject *type = errors ? PyObject_GetAttrString(errors, "ConfigError") : NULL;
    Py_XDECREF(errors);
    if (!type) return NULL;
    PyErr_SetString(type, message);
    Py_DECREF(type);
    return NULL;
}

/* "<what>: <field> = <value> is out of its legal range" or the status text. */
static PyObject *raise_packet_problem(int decode, const char *what, const lc_onbody_packet *packet)
{
    lc_onbody_problem problem = lc_onbody_diagnose(packet);
    PyObject *type = decode ? lc_py_decode_error : lc_py_encode_error;
    if (problem.status == LC_ERR_RANGE && problem.field) {
        const char *rule = "";
        if (strcmp(problem.field, "id") == 0) rule = " (legal 9..119, 0x09..0x77)";
        else if (strncmp(problem.field, "gyroscope", 9) == 0) rule = " (legal 0..1023)";
        else if (strncmp(problem.field, "accelerometer", 13) == 0) rule = " (legal -4096..4095)";
        else if (strcmp(problem.field, "heading") == 0) rule = " (legal 0..3600)";
        else if (strcmp(problem.field, "pitch") == 0) rule = " (legal -900..900)";
        else if (strcmp(problem.field, "roll") == 0) rule = " (legal -1800..1800)";
        else if (strncmp(problem.field, "quaternion", 10) == 0) rule = " (legal -16384..16384)";
        else if (strncmp(problem.field, "magnetometer", 12) == 0) rule = " (legal -2000..2000)";
        raise_message(type, "%s: %s = %ld is out of its legal range%s", what, problem.field,
                     problem.value, rule);
        return NULL;
    }
    if (problem.status == LC_ERR_NORM) {
        raise_message(type, "%s: quaternion (%d, %d, %d, %d) is not of unit norm within 2%% (Q14)",
                     what, packet->quaternion[0], packet->quaternion[1], packet->quaternion[2],
                     packet->quaternion[3]);
        return NULL;
    }
    if (problem.status == LC_ERR_VERSION) {
        raise_message(type, "%s: unknown packet kind %d (1 = v1 full, 2 = v1 half, 3 = v2, 5 = v3)", what,
                     (int)packet->kind);
        return NULL;
    }
    return lc_py_raise(problem.status == LC_OK ? LC_ERR_ARGUMENT : problem.status, decode, what);
}

/* Explains why lc_onbody_decode rejected data. */
static PyObject *raise_decode_problem(lc_status status, const uint8_t *data, size_t length,
                                      const char *what)
{
    if (status == LC_ERR_LENGTH) {
        raise_message(lc_py_decode_error,
                     "%s: %zu bytes is not an on-body packet length (17 v1 full, 11 v1 half, "
                     "15 v2, 23 v3)",
                     what, length);
        return NULL;
    }
    if (status == LC_ERR_RESERVED && length > 4) {
        raise_message(lc_py_decode_error, "%s: G byte 0x%02X has its reserved bits 7..6 set", what,
                     data[4]);
        return NULL;
    }
    lc_onbody_packet raw;
    if (lc_onbody_unpack(data, length, &raw) == LC_OK) return raise_packet_problem(1, what, &raw);
    return lc_py_raise(status, 1, what);
}

static PyObject *raise_sync_problem(lc_status status, int decode, const uint8_t *data, size_t length,
                                    const char *what)
{
    PyObject *type = decode ? lc_py_decode_error : lc_py_encode_error;
    if (status == LC_ERR_LENGTH) {
        raise_message(type, "%s: %zu bytes, the sync message has exactly 2", what, length);
    } else if (status == LC_ERR_RESERVED) {
        raise_message(type,
                     "%s: first byte 0x%02X has bit 0 clear: not a hardware general call "
                     "naming its master",
                     what, data[0]);
    } else if (status == LC_ERR_RANGE) {
        raise_message(type, "%s: timer address 0x%02X is outside 0x09..0x77", what,
                     length > 0 ? data[0] >> 1 : 0);
    } else {
        return lc_py_raise(status, decode, what);
    }
    return NULL;
}

/* ---- Argument helpers ---------------------------------------------------------------- */

/* Reads n integers from a sequence into values, each within [low, high]. */
static int read_ints(PyObject *sequence, const char *name, long *values, Py_ssize_t n, long low,
                     long high)
{
    PyObject *fast = PySequence_Fast(sequence, "");
    if (!fast) {
        PyErr_Clear();
        raise_message(lc_py_encode_error, "%s must be a sequence of %zd integers", name, n);
        return -1;
    }
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        raise_message(lc_py_encode_error, "%s must hold %zd integers, not %zd", name, n,
                     PySequence_Fast_GET_SIZE(fast));
        Py_DECREF(fast);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *index = PyNumber_Index(PySequence_Fast_GET_ITEM(fast, i));
        if (!index) {
            PyErr_Clear();
            raise_message(lc_py_encode_error, "%s[%zd] must be an integer", name, i);
            Py_DECREF(fast);
            return -1;
        }
        int overflow = 0;
        long v = PyLong_AsLongAndOverflow(index, &overflow);
        Py_DECREF(index);
        if (overflow || v < low || v > high) {
            raise_message(lc_py_encode_error, "%s[%zd] does not fit its %ld..%ld field", name, i,
                         low, high);
            Py_DECREF(fast);
            return -1;
        }
        values[i] = v;
    }
    Py_DECREF(fast);
    return 0;
}

static int read_int(PyObject *object, const char *name, long *value, long low, long high)
{
    PyObject *index = PyNumber_Index(object);
    if (!index) {
        PyErr_Clear();
        raise_message(lc_py_encode_error, "%s must be an integer", name);
        return -1;
    }
    int overflow = 0;
    long v = PyLong_AsLongAndOverflow(index, &overflow);
    Py_DECREF(index);
    if (overflow || v < low || v > high) {
        raise_message(lc_py_encode_error, "%s does not fit its %ld..%ld field", name, low, high);
        return -1;
    }
    *value = v;
    return 0;
}

/* ---- Records <-> packets ----------------------------------------------------------------- */

static void record_from_bus(const lc_bus_record *in, lc_py_bus_record *out)
{
    memset(out, 0, sizeof *out);
    out->sample = in->sample;
    if (in->kind == LC_BUS_RECORD_SYNC) {
        out->kind = LC_PY_KIND_SYNC;
        out->sync_sequence = in->sync.sequence;
        out->sync_source = in->sync.timer_address;
        return;
    }
    const lc_onbody_packet *p = &in->packet;
    out->kind = (uint8_t)p->kind;
    out->id = p->id;
    memcpy(out->gyroscope, p->gyroscope, sizeof out->gyroscope);
    memcpy(out->accelerometer, p->accelerometer, sizeof out->accelerometer);
    out->heading = p->heading;
    out->pitch = p->pitch;
    out->roll = p->roll;
    memcpy(out->quaternion, p->quaternion, sizeof out->quaternion);
    memcpy(out->magnetometer, p->magnetometer, sizeof out->magnetometer);
}

static void packet_from_record(const lc_py_bus_record *in, lc_onbody_packet *out)
{
    memset(out, 0, sizeof *out);
    out->kind = (lc_onbody_kind)in->kind;
    out->id = in->id;
    memcpy(out->gyroscope, in->gyroscope, sizeof out->gyroscope);
    memcpy(out->accelerometer, in->accelerometer, sizeof out->accelerometer);
    out->heading = in->heading;
    out->pitch = in->pitch;
    out->roll = in->roll;
    memcpy(out->quaternion, in->quaternion, sizeof out->quaternion);
    memcpy(out->magnetometer, in->magnetometer, sizeof out->magnetometer);
}

static PyObject *packet_to_tuple(const lc_onbody_packet *p)
{
    return Py_BuildValue("(ii(iii)(iii)iii(iiii)(iii))", (int)p->kind, (int)p->id, (int)p->gyroscope[0],
                         (int)p->gyroscope[1], (int)p->gyroscope[2], (int)p->accelerometer[0],
                         (int)p->accelerometer[1], (int)p->accelerometer[2], (int)p->heading,
                         (int)p->pitch, (int)p->roll, (int)p->quaternion[0], (int)p->quaternion[1],
                         (int)p->quaternion[2], (int)p->quaternion[3], (int)p->magnetometer[0],
                         (int)p->magnetometer[1], (int)p->magnetometer[2]);
}

/* Borrows a C-contiguous buffer holding whole records. */
static int get_records(PyObject *object, Py_buffer *view)
{
    if (PyObject_GetBuffer(object, view, PyBUF_C_CONTIGUOUS) < 0) return -1;
    if (view->len % (Py_ssize_t)sizeof(lc_py_bus_record) != 0) {
        raise_message(PyExc_ValueError, "record buffer of %zd bytes is not a whole number of %zu-byte records",
                     view->len, sizeof(lc_py_bus_record));
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* ---- Module functions ---------------------------------------------------------------------- */

static PyObject *py_record_layout(PyObject *self, PyObject *args)
{
    (void)self;
    (void)args;
    static const lc_py_field fields[] = {
        {"kind", "=u1", offsetof(lc_py_bus_record, kind)},
        {"sample", "=u8", offsetof(lc_py_bus_record, sample)},
        {"id", "=u1", offsetof(lc_py_bus_record, id)},
        {"gyroscope", "(3,)=u2", offsetof(lc_py_bus_record, gyroscope)},
        {"accelerometer", "(3,)=i2", offsetof(lc_py_bus_record, accelerometer)},
        {"heading", "=u2", offsetof(lc_py_bus_record, heading)},
        {"pitch", "=i2", offsetof(lc_py_bus_record, pitch)},
        {"roll", "=i2", offsetof(lc_py_bus_record, roll)},
        {"quaternion", "(4,)=i2", offsetof(lc_py_bus_record, quaternion)},
        {"magnetometer", "(3,)=i2", offsetof(lc_py_bus_record, magnetometer)},
        {"sync_sequence", "=u1", offsetof(lc_py_bus_record, sync_sequence)},
        {"sync_source", "=u1", offsetof(lc_py_bus_record, sync_source)},
    };
    return lc_py_layout(fields, sizeof fields / sizeof fields[0], sizeof(lc_py_bus_record));
}

static PyObject *scales_to_tuple(const lc_node_scales *s)
{
    return Py_BuildValue("(d(ddd)(ddd)i)", s->accelerometer_scale, s->gyroscope_zero[0],
                         s->gyroscope_zero[1], s->gyroscope_zero[2], s->gyroscope_scale[0],
                         s->gyroscope_scale[1], s->gyroscope_scale[2], (int)s->gyroscope_count_max);
}

static PyObject *py_default_scales(PyObject *self, PyObject *args)
{
    (void)self;
    (void)args;
    lc_node_scales s = lc_node_scales_default();
    return scales_to_tuple(&s);
}

static PyObject *py_scales_from_datasheet(PyObject *self, PyObject *args)
{
    (void)self;
    double reference, sensitivity, zero_volts, g_per_count;
    int bits;
    if (!PyArg_ParseTuple(args, "diddd", &reference, &bits, &sensitivity, &zero_volts, &g_per_count))
        return NULL;
    lc_node_scales s;
    if (bits < 0 || lc_node_scales_from_datasheet(reference, (unsigned)bits, sensitivity, zero_volts,
                                                  g_per_count, &s) != LC_OK) {
        char message[320];
        snprintf(message, sizeof message,
                 "node scales from datasheet: need adc_reference > 0 V (got %g), adc_bits in 1..10 "
                 "(got %d), gyroscope sensitivity > 0 V/(rad/s) (got %g), zero-rate level in "
                 "[0, adc_reference] V (got %g), accelerometer scale > 0 (got %g g per count)",
                 reference, bits, sensitivity, zero_volts, g_per_count);
        return raise_config(message);
    }
    return scales_to_tuple(&s);
}

/* Packs (accelerometer_scale, (zero x3), (scale x3), count_max) into the C struct's bytes. */
static PyObject *py_pack_scales(PyObject *self, PyObject *args)
{
    (void)self;
    lc_node_scales s;
    int count_max;
    memset(&s, 0, sizeof s);
    if (!PyArg_ParseTuple(args, "d(ddd)(ddd)i", &s.accelerometer_scale, &s.gyroscope_zero[0],
                          &s.gyroscope_zero[1], &s.gyroscope_zero[2], &s.gyroscope_scale[0],
                          &s.gyroscope_scale[1], &s.gyroscope_scale[2], &count_max))
        return NULL;
    char message[200];
    if (count_max < 1 || count_max > LC_GYRO_COUNT_MAX) {
        snprintf(message, sizeof message, "node scales: gyroscope_count_max = %d is outside 1..1023",
                 count_max);
        return raise_config(message);
    }
    s.gyroscope_count_max = (uint16_t)count_max;
    if (!(isfinite(s.accelerometer_scale) && s.accelerometer_scale > 0.0)) {
        snprintf(message, sizeof message,
                 "node scales: accelerometer_scale = %g m/s^2 per count must be finite and > 0",
                 s.accelerometer_scale);
        return raise_config(message);
    }
    for (int i = 0; i < 3; i++) {
        double z = s.gyroscope_zero[i], k = s.gyroscope_scale[i];
        if (!(isfinite(z) && z >= 0.0 && z <= (double)count_max)) {
            snprintf(message, sizeof message,
                     "node scales: gyroscope_zero[%d] = %g counts is outside [0, %d]", i, z, count_max);
            return raise_config(message);
        }
        if (!(isfinite(k) && k > 0.0)) {
            snprintf(message, sizeof message,
                     "node scales: gyroscope_scale[%d] = %g rad/s per count must be finite and > 0",
                     i, k);
            return raise_config(message);
        }
    }
    if (lc_node_scales_validate(&s) != LC_OK) return raise_config("node scales: invalid");
    return PyBytes_FromStringAndSize((const char *)&s, (Py_ssize_t)sizeof s);
}

static PyObject *py_onbody_encode(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *kind_o, *id_o, *gyro_o, *accel_o, *heading_o, *pitch_o, *roll_o, *quat_o, *mag_o = NULL;
    if (!PyArg_ParseTuple(args, "OOOOOOOO|O", &kind_o, &id_o, &gyro_o, &accel_o, &heading_o, &pitch_o,
                          &roll_o, &quat_o, &mag_o))
        return NULL;
    long kind, id, gyro[3], accel[3], heading, pitch, roll, quat[4], mag[3] = {0, 0, 0};
    if (read_int(kind_o, "kind", &kind, 1, 5) < 0 || read_int(id_o, "id", &id, 0, 255) < 0 ||
        (mag_o && read_ints(mag_o, "magnetometer", mag, 3, -32768, 32767) < 0) ||
        read_ints(gyro_o, "gyroscope", gyro, 3, 0, 65535) < 0 ||
        read_ints(accel_o, "accelerometer", accel, 3, -32768, 32767) < 0 ||
        read_int(heading_o, "heading", &heading, 0, 65535) < 0 ||
        read_int(pitch_o, "pitch", &pitch, -32768, 32767) < 0 ||
        read_int(roll_o, "roll", &roll, -32768, 32767) < 0 ||
        read_ints(quat_o, "quaternion", quat, 4, -32768, 32767) < 0)
        return NULL;
    lc_onbody_packet p;
    memset(&p, 0, sizeof p);
    p.kind = (lc_onbody_kind)kind;
    p.id = (uint8_t)id;
    for (int i = 0; i < 3; i++) {
        p.gyroscope[i] = (uint16_t)gyro[i];
        p.accelerometer[i] = (int16_t)accel[i];
    }
    p.heading = (uint16_t)heading;
    p.pitch = (int16_t)pitch;
    p.roll = (int16_t)roll;
    for (int i = 0; i < 4; i++) p.quaternion[i] = (int16_t)quat[i];
    for (int i = 0; i < 3; i++) p.magnetometer[i] = (int16_t)mag[i];
    uint8_t out[LC_ONBODY_MAX_SIZE];
    size_t written = 0;
    if (lc_onbody_encode(&p, out, sizeof out, &written) != LC_OK)
        return raise_packet_problem(0, "on-body packet", &p);
    return PyBytes_FromStringAndSize((const char *)out, (Py_ssize_t)written);
}

static PyObject *py_onbody_decode(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer view;
    if (!PyArg_ParseTuple(args, "y*", &view)) return NULL;
    lc_onbody_packet p;
    const uint8_t *data = (const uint8_t *)view.buf;
    size_t length = (size_t)view.len;
    lc_status status = lc_onbody_decode(data, length, &p);
    PyObject *result = status == LC_OK ? packet_to_tuple(&p)
                                       : raise_decode_problem(status, data, length, "on-body packet");
    PyBuffer_Release(&view);
    return result;
}

static PyObject *py_sync_encode(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *timer_o, *sequence_o;
    if (!PyArg_ParseTuple(args, "OO", &timer_o, &sequence_o)) return NULL;
    long timer, sequence;
    if (read_int(timer_o, "timer_address", &timer, 0, 127) < 0 ||
        read_int(sequence_o, "sequence", &sequence, 0, 255) < 0)
        return NULL;
    lc_sync_message m = {(uint8_t)timer, (uint8_t)sequence};
    uint8_t out[LC_SYNC_MESSAGE_SIZE];
    size_t written = 0;
    lc_status status = lc_sync_encode(&m, out, sizeof out, &written);
    if (status != LC_OK) {
        raise_message(lc_py_encode_error, "sync message: timer address 0x%02lX is outside 0x09..0x77",
                     timer);
        return NULL;
    }
    return PyBytes_FromStringAndSize((const char *)out, (Py_ssize_t)written);
}

static PyObject *py_sync_decode(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer view;
    if (!PyArg_ParseTuple(args, "y*", &view)) return NULL;
    lc_sync_message m;
    const uint8_t *data = (const uint8_t *)view.buf;
    lc_status status = lc_sync_decode(data, (size_t)view.len, &m);
    PyObject *result = status == LC_OK
                           ? Py_BuildValue("(ii)", (int)m.timer_address, (int)m.sequence)
                           : raise_sync_problem(status, 1, data, (size_t)view.len, "sync message");
    PyBuffer_Release(&view);
    return result;
}

/* ---- Streaming decoder held in a caller-owned bytearray --------------------------------------- */

static lc_bridge_decoder *decoder_of(PyObject *state)
{
    if (!PyByteArray_Check(state) || PyByteArray_GET_SIZE(state) != (Py_ssize_t)sizeof(lc_bridge_decoder)) {
        PyErr_SetString(PyExc_TypeError, "bridge decoder state must be the bytearray from bridge_decoder_new()");
        return NULL;
    }
    return (lc_bridge_decoder *)(void *)PyByteArray_AS_STRING(state);
}

static PyObject *py_bridge_decoder_new(PyObject *self, PyObject *args)
{
    (void)self;
    (void)args;
    PyObject *state = PyByteArray_FromStringAndSize(NULL, (Py_ssize_t)sizeof(lc_bridge_decoder));
    if (!state) return NULL;
    lc_bridge_decoder_init((lc_bridge_decoder *)(void *)PyByteArray_AS_STRING(state));
    return state;
}

static PyObject *py_bridge_decoder_feed(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *state;
    Py_buffer view;
    if (!PyArg_ParseTuple(args, "Oy*", &state, &view)) return NULL;
    lc_bridge_decoder *decoder = decoder_of(state);
    if (!decoder) {
        PyBuffer_Release(&view);
        return NULL;
    }
    /* A frame is at least 4 content bytes and a delimiter: an upper bound. */
    size_t capacity = (size_t)view.len / 5 + 1;
    lc_py_bus_record *records = PyMem_RawMalloc(capacity * sizeof *records);
    if (!records) {
        PyBuffer_Release(&view);
        return PyErr_NoMemory();
    }
    size_t count = 0;
    const uint8_t *data = (const uint8_t *)view.buf;
    size_t length = (size_t)view.len, at = 0;
    Py_BEGIN_ALLOW_THREADS
    while (at < length) {
        size_t consumed = 0;
        lc_bus_record record;
        lc_status status = lc_bridge_decoder_step(decoder, data + at, length - at, &consumed, &record);
        at += consumed;
        if (status != LC_OK) break;
        if (count < capacity) record_from_bus(&record, &records[count++]);
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&view);
    PyObject *result = PyByteArray_FromStringAndSize((const char *)records,
                                                     (Py_ssize_t)(count * sizeof *records));
    PyMem_RawFree(records);
    return result;
}

static PyObject *py_bridge_decoder_finish(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *state;
    if (!PyArg_ParseTuple(args, "O", &state)) return NULL;
    lc_bridge_decoder *decoder = decoder_of(state);
    if (!decoder) return NULL;
    lc_bridge_decoder_finish(decoder);
    Py_RETURN_NONE;
}

static PyObject *py_bridge_decoder_counters(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *state;
    if (!PyArg_ParseTuple(args, "O", &state)) return NULL;
    lc_bridge_decoder *d = decoder_of(state);
    if (!d) return NULL;
    /* Indexed by -lc_status. */
    static const char *const reason_names[LC_STATUS_REASONS] = {
        NULL, "argument", "length", "range", "reserved", "checksum", "version", "norm", "config"};
    PyObject *reasons = PyDict_New();
    if (!reasons) return NULL;
    for (int i = 1; i < LC_STATUS_REASONS; i++) {
        PyObject *n = PyLong_FromUnsignedLongLong(d->counters.rejected_by_reason[i]);
        if (!n || PyDict_SetItemString(reasons, reason_names[i], n) < 0) {
            Py_XDECREF(n);
            Py_DECREF(reasons);
            return NULL;
        }
        Py_DECREF(n);
    }
    return Py_BuildValue("{sKsKsKsKsNsKsKsKsKsK}", "bytes", (unsigned long long)d->counters.bytes,
                         "records", (unsigned long long)d->counters.records, "rejected",
                         (unsigned long long)d->counters.rejected, "skipped_bytes",
                         (unsigned long long)d->counters.skipped_bytes, "rejected_by_reason", reasons,
                         "accepted_bytes", (unsigned long long)d->accepted_bytes, "buffered_bytes",
                         (unsigned long long)lc_bridge_decoder_buffered(d), "syncs",
                         (unsigned long long)d->clock.syncs, "missed_syncs",
                         (unsigned long long)d->clock.missed_syncs, "sample", (unsigned long long)d->clock.sample);
}

/* ---- Batch encoding ------------------------------------------------------------------------------ */

static PyObject *py_bridge_encode_records(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *object;
    if (!PyArg_ParseTuple(args, "O", &object)) return NULL;
    Py_buffer view;
    if (get_records(object, &view) < 0) return NULL;
    size_t count = (size_t)view.len / sizeof(lc_py_bus_record);
    const lc_py_bus_record *records = (const lc_py_bus_record *)view.buf;
    PyObject *out = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)(count * LC_BRIDGE_FRAME_MAX_SIZE(LC_ONBODY_MAX_SIZE)));
    if (!out) {
        PyBuffer_Release(&view);
        return NULL;
    }
    uint8_t *buffer = (uint8_t *)PyBytes_AS_STRING(out);
    size_t at = 0;
    for (size_t i = 0; i < count; i++) {
        const lc_py_bus_record *r = &records[i];
        size_t written = 0;
        size_t capacity = LC_BRIDGE_FRAME_MAX_SIZE(LC_ONBODY_MAX_SIZE);
        char what[64];
        snprintf(what, sizeof what, "record %zu", i);
        if (r->kind == LC_PY_KIND_SYNC) {
            lc_sync_message m = {r->sync_source, r->sync_sequence};
            if (lc_bridge_encode_sync(&m, buffer + at, capacity, &written) != LC_OK) {
                raise_message(lc_py_encode_error,
                             "%s: sync_source = %d is outside the node addresses 9..119 (0x09..0x77)",
                             what, (int)r->sync_source);
                goto fail;
            }
        } else {
            lc_onbody_packet p;
            packet_from_record(r, &p);
            if (lc_bridge_encode_onbody(&p, buffer + at, capacity, &written) != LC_OK) {
                raise_packet_problem(0, what, &p);
                goto fail;
            }
        }
        at += written;
    }
    PyBuffer_Release(&view);
    if (_PyBytes_Resize(&out, (Py_ssize_t)at) < 0) return NULL;
    return out;
fail:
    PyBuffer_Release(&view);
    Py_DECREF(out);
    return NULL;
}

static PyObject *py_bridge_encode_transaction(PyObject *self, PyObject *args)
{
    (void)self;
    int address;
    Py_buffer view;
    if (!PyArg_ParseTuple(args, "iy*", &address, &view)) return NULL;
    if (address < 0 || address > 255 || view.len > LC_BRIDGE_MAX_DATA) {
        raise_message(lc_py_encode_error,
                     "bus transaction: address byte %d must be in 0..255 and data at most %d bytes "
                     "(got %zd)",
                     address, LC_BRIDGE_MAX_DATA, view.len);
        PyBuffer_Release(&view);
        return NULL;
    }
    lc_bus_transaction t;
    memset(&t, 0, sizeof t);
    t.address_byte = (uint8_t)address;
    t.length = (uint8_t)view.len;
    memcpy(t.data, view.buf, (size_t)view.len);
    PyBuffer_Release(&view);
    uint8_t out[LC_BRIDGE_MAX_FRAME_SIZE];
    size_t written = 0;
    lc_status status = lc_bridge_encode(&t, out, sizeof out, &written);
    if (status != LC_OK) return lc_py_raise(status, 0, "bus transaction");
    return PyBytes_FromStringAndSize((const char *)out, (Py_ssize_t)written);
}

/* ---- SI conversion --------------------------------------------------------------------------------- */

static PyObject *py_onbody_to_si(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *object;
    Py_buffer table;
    if (!PyArg_ParseTuple(args, "Oy*", &object, &table)) return NULL;
    if (table.len != (Py_ssize_t)(LC_PY_SCALE_TABLE * sizeof(lc_node_scales))) {
        PyBuffer_Release(&table);
        PyErr_SetString(PyExc_ValueError, "scale table must hold 128 packed node scales");
        return NULL;
    }
    Py_buffer view;
    if (get_records(object, &view) < 0) {
        PyBuffer_Release(&table);
        return NULL;
    }
    size_t count = (size_t)view.len / sizeof(lc_py_bus_record);
    const lc_py_bus_record *records = (const lc_py_bus_record *)view.buf;
    lc_node_scales scales[LC_PY_SCALE_TABLE];
    memcpy(scales, table.buf, sizeof scales);
    PyBuffer_Release(&table);
    PyObject *out = PyByteArray_FromStringAndSize(NULL, (Py_ssize_t)(count * LC_PY_SI_WIDTH * sizeof(double)));
    if (!out) {
        PyBuffer_Release(&view);
        return NULL;
    }
    double *si = (double *)(void *)PyByteArray_AS_STRING(out);
    for (size_t i = 0; i < count; i++) {
        const lc_py_bus_record *r = &records[i];
        double *row = si + i * LC_PY_SI_WIDTH;
        if (r->kind == LC_PY_KIND_SYNC) {
            for (int k = 0; k < LC_PY_SI_WIDTH; k++) row[k] = (double)NAN;
            continue;
        }
        lc_onbody_packet p;
        packet_from_record(r, &p);
        lc_imu_sample x;
        lc_status status = lc_onbody_to_si(&p, &scales[r->id & 0x7F], &x);
        if (status != LC_OK) {
            char what[64];
            snprintf(what, sizeof what, "record %zu", i);
            if (status == LC_ERR_CONFIG)
                lc_py_raise(status, 1, what);
            else
                raise_packet_problem(1, what, &p);
            PyBuffer_Release(&view);
            Py_DECREF(out);
            return NULL;
        }
        for (int k = 0; k < 3; k++) {
            row[k] = x.accelerometer[k];
            row[3 + k] = x.gyroscope[k];
        }
        row[6] = x.heading;
        row[7] = x.pitch;
        row[8] = x.roll;
        for (int k = 0; k < 4; k++) row[9 + k] = x.quaternion[k];
        for (int k = 0; k < 3; k++) row[13 + k] = x.magnetometer[k];
    }
    PyBuffer_Release(&view);
    return out;
}

/* (payloads, kinds, lengths) -> (records, statuses, clock tuple): decodes a
 * sequence of unframed bus payloads, as a raw log stores them (kind 1: an
 * on-body packet, kind 2: a sync message; other kinds are passed over),
 * keeping the sample count with the same sync clock as the bridge decoder.
 * statuses holds one int8 per input: 0 decoded, 1 not a bus payload, or the
 * negative lc_status of the rejection. */
static PyObject *py_onbody_decode_payloads(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer payloads, kinds, lengths;
    if (!PyArg_ParseTuple(args, "y*y*y*", &payloads, &kinds, &lengths)) return NULL;
    PyObject *result = NULL;
    lc_py_bus_record *records = NULL;
    PyObject *statuses = NULL;
    size_t n = (size_t)kinds.len;
    if ((size_t)lengths.len != n) {
        raise_message(PyExc_ValueError, "kinds (%zd) and lengths (%zd) differ in count", kinds.len,
                      lengths.len);
        goto done;
    }
    records = PyMem_RawMalloc((n ? n : 1) * sizeof *records);
    statuses = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)n);
    if (!records || !statuses) {
        PyErr_NoMemory();
        goto done;
    }
    const uint8_t *data = (const uint8_t *)payloads.buf;
    const uint8_t *kind = (const uint8_t *)kinds.buf;
    const uint8_t *length = (const uint8_t *)lengths.buf;
    int8_t *status_out = (int8_t *)PyBytes_AS_STRING(statuses);
    size_t total = (size_t)payloads.len, at = 0, count = 0;
    int overrun = 0;
    lc_sync_clock clock;
    lc_sync_clock_init(&clock);
    Py_BEGIN_ALLOW_THREADS
    for (size_t i = 0; i < n; i++) {
        if (length[i] > total - at) { /* never read past the payload buffer */
            overrun = 1;
            break;
        }
        const uint8_t *payload = data + at;
        at += length[i];
        lc_bus_record record;
        memset(&record, 0, sizeof record);
        lc_status status;
        if (kind[i] == 1) {
            record.kind = LC_BUS_RECORD_ONBODY;
            status = lc_onbody_decode(payload, length[i], &record.packet);
        } else if (kind[i] == 2) {
            record.kind = LC_BUS_RECORD_SYNC;
            status = lc_sync_decode(payload, length[i], &record.sync);
            if (status == LC_OK) lc_sync_clock_pulse(&clock, record.sync.sequence);
        } else {
            status_out[i] = 1;
            continue;
        }
        status_out[i] = (int8_t)status;
        if (status != LC_OK) continue;
        record.sample = clock.sample;
        record_from_bus(&record, &records[count++]);
    }
    Py_END_ALLOW_THREADS
    if (overrun) {
        raise_message(PyExc_ValueError, "lengths add up to more than the %zd payload bytes", payloads.len);
        goto done;
    }
    PyObject *out = PyByteArray_FromStringAndSize((const char *)records,
                                                  (Py_ssize_t)(count * sizeof *records));
    if (!out) goto done;
    result = Py_BuildValue("(NO(KKK))", out, statuses, (unsigned long long)clock.syncs,
                           (unsigned long long)clock.missed_syncs, (unsigned long long)clock.sample);
done:
    PyMem_RawFree(records);
    Py_XDECREF(statuses);
    PyBuffer_Release(&payloads);
    PyBuffer_Release(&kinds);
    PyBuffer_Release(&lengths);
    return result;
}

static PyMethodDef lc_onbody_methods[] = {
    {"onbody_record_layout", py_record_layout, METH_NOARGS,
     "Layout (names, formats, offsets, itemsize) of one bridge record."},
    {"onbody_default_scales", py_default_scales, METH_NOARGS,
     "Datasheet default node scales as (accelerometer_scale, zero[3], scale[3], count_max)."},
    {"onbody_scales_from_datasheet", py_scales_from_datasheet, METH_VARARGS,
     "(adc_reference V, adc_bits, gyroscope V/(rad/s), zero-rate V, accelerometer g/count) -> scales tuple."},
    {"onbody_pack_scales", py_pack_scales, METH_VARARGS,
     "Validates a scales tuple and packs it into the C struct's bytes."},
    {"onbody_encode", py_onbody_encode, METH_VARARGS,
     "(kind, id, gyroscope, accelerometer, heading, pitch, roll, quaternion[, magnetometer]) -> packet bytes."},
    {"onbody_decode", py_onbody_decode, METH_VARARGS, "packet bytes -> fields tuple."},
    {"sync_encode", py_sync_encode, METH_VARARGS, "(timer_address, sequence) -> 2 bytes."},
    {"sync_decode", py_sync_decode, METH_VARARGS, "2 bytes -> (timer_address, sequence)."},
    {"bridge_decoder_new", py_bridge_decoder_new, METH_NOARGS, "A fresh decoder state (bytearray)."},
    {"bridge_decoder_feed", py_bridge_decoder_feed, METH_VARARGS,
     "(state, bytes) -> bytearray of records."},
    {"bridge_decoder_finish", py_bridge_decoder_finish, METH_VARARGS, "Signals the end of the stream."},
    {"bridge_decoder_counters", py_bridge_decoder_counters, METH_VARARGS, "state -> counters dict."},
    {"bridge_encode_records", py_bridge_encode_records, METH_VARARGS, "records -> bridge stream bytes."},
    {"bridge_encode_transaction", py_bridge_encode_transaction, METH_VARARGS,
     "(address_byte, data) -> one bridge frame, unvalidated."},
    {"onbody_decode_payloads", py_onbody_decode_payloads, METH_VARARGS,
     "(payloads, kinds, lengths) -> (records, statuses, (syncs, missed_syncs, sample))."},
    {"onbody_to_si", py_onbody_to_si, METH_VARARGS,
     "(records, scale table) -> bytearray of N x 13 doubles."},
    {NULL, NULL, 0, NULL}};

int lc_py_add_onbody(PyObject *module)
{
    if (PyModule_AddIntConstant(module, "ONBODY_SI_WIDTH", LC_PY_SI_WIDTH) < 0) return -1;
    if (PyModule_AddIntConstant(module, "ONBODY_SCALES_SIZE", (long)sizeof(lc_node_scales)) < 0)
        return -1;
    return PyModule_AddFunctions(module, lc_onbody_methods);
}
