/*
 * Binding of the on-body bus simulation (firmware/sim/bussim.h): one call
 * runs the whole simulation in C, with the GIL released, and returns the
 * bridge stream, per-node counters and the transaction log as bytes whose
 * layouts (from offsetof) let Python view them as numpy structured arrays.
 */
#include "pyext.h"

#include <string.h>

#include "bussim.h"

/** Per-node totals as numpy sees them. */
typedef struct lc_py_bus_node {
    double max_latency_s;
    uint64_t syncs, sent, full_packets, half_packets, v2_packets, v3_packets, late, dropped;
    uint64_t arbitration_lost, nacks, bad_syncs, sensor_errors;
    uint8_t id;
} lc_py_bus_node;

static const lc_py_field node_fields[] = {
    {"id", "=u1", offsetof(lc_py_bus_node, id)},
    {"syncs", "=u8", offsetof(lc_py_bus_node, syncs)},
    {"sent", "=u8", offsetof(lc_py_bus_node, sent)},
    {"full_packets", "=u8", offsetof(lc_py_bus_node, full_packets)},
    {"half_packets", "=u8", offsetof(lc_py_bus_node, half_packets)},
    {"v2_packets", "=u8", offsetof(lc_py_bus_node, v2_packets)},
    {"v3_packets", "=u8", offsetof(lc_py_bus_node, v3_packets)},
    {"late", "=u8", offsetof(lc_py_bus_node, late)},
    {"dropped", "=u8", offsetof(lc_py_bus_node, dropped)},
    {"arbitration_lost", "=u8", offsetof(lc_py_bus_node, arbitration_lost)},
    {"nacks", "=u8", offsetof(lc_py_bus_node, nacks)},
    {"bad_syncs", "=u8", offsetof(lc_py_bus_node, bad_syncs)},
    {"sensor_errors", "=u8", offsetof(lc_py_bus_node, sensor_errors)},
    {"max_latency_s", "=f8", offsetof(lc_py_bus_node, max_latency_s)},
};

static const lc_py_field transaction_fields[] = {
    {"start_s", "=f8", offsetof(lc_bussim_transaction, start_s)},
    {"stop_s", "=f8", offsetof(lc_bussim_transaction, stop_s)},
    {"free_s", "=f8", offsetof(lc_bussim_transaction, free_s)},
    {"sample", "=u8", offsetof(lc_bussim_transaction, sample)},
    {"address_byte", "=u1", offsetof(lc_bussim_transaction, address_byte)},
    {"length", "=u1", offsetof(lc_bussim_transaction, length)},
    {"id", "=u1", offsetof(lc_bussim_transaction, id)},
    {"contenders", "=u1", offsetof(lc_bussim_transaction, contenders)},
    {"acknowledged", "=u1", offsetof(lc_bussim_transaction, acknowledged)},
};

static PyObject *py_bus_layouts(PyObject *self, PyObject *args)
{
    (void)self;
    (void)args;
    PyObject *node = lc_py_layout(node_fields, sizeof node_fields / sizeof node_fields[0],
                                  sizeof(lc_py_bus_node));
    PyObject *transaction =
        lc_py_layout(transaction_fields, sizeof transaction_fields / sizeof transaction_fields[0],
                     sizeof(lc_bussim_transaction));
    PyObject *result = (node && transaction) ? Py_BuildValue("(OO)", node, transaction) : NULL;
    Py_XDECREF(node);
    Py_XDECREF(transaction);
    return result;
}

static PyObject *py_bus_transaction_time(PyObject *self, PyObject *args)
{
    (void)self;
    lc_i2c_timing t;
    Py_ssize_t bytes;
    if (!PyArg_ParseTuple(args, "(ddddddd)n:bus_transaction_time", &t.t_buf, &t.t_low, &t.t_high,
                          &t.t_su_stop, &t.t_byte_buf, &t.t_su_addr, &t.t_data_stop, &bytes))
        return NULL;
    if (bytes < 0 || lc_i2c_timing_validate(&t) != LC_OK) {
        PyErr_SetString(PyExc_ValueError, "bus timing: invalid profile or byte count");
        return NULL;
    }
    return PyFloat_FromDouble(lc_i2c_transaction_time(&t, (size_t)bytes));
}

/* Acquires a contiguous buffer of exactly @p bytes bytes. */
static int get_exact(PyObject *obj, Py_buffer *view, size_t bytes, const char *name)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS) < 0) return -1;
    if ((size_t)view->len != bytes) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zu bytes, got %zd", name, bytes, view->len);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

PyDoc_STRVAR(py_bus_simulate_doc,
             "bus_simulate(ids, gyroscope, accelerometer, compass, new_reading, samples, timing,\n"
             "             rate_hz, drift_ppm, wander_ppm, wander_period_s, timer_address,\n"
             "             first_sequence, version, late_policy, max_write_attempts, scales,\n"
             "             plain_append, read_time_s, bridge_acknowledges, log_capacity\n"
             "             [, magnetometer, fusion_filter, declination_rad])\n--\n\n"
             "version 1, 2 or 3; magnetometer None or int16 K x N x 3 (0.1 uT counts);\n"
             "fusion_filter true: v2 nodes run the fusion filter.\n"
             "Runs the on-body bus simulation. Arrays are raw native buffers: uint16 K x N x 3,\n"
             "int16 K x N x 3, int16 K x N x 3, uint8 K x N. Returns (bridge bytes, node records,\n"
             "transaction records, summary dict).");

static PyObject *py_bus_simulate(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *ids_obj, *gyro_obj, *accel_obj, *compass_obj, *new_obj, *scales_obj, *mag_obj = Py_None;
    Py_ssize_t samples, log_capacity;
    int timer_address, first_sequence, version, policy, attempts, plain, acknowledges, fusion = 0;
    lc_bussim_config c = lc_bussim_default_config();
    if (!PyArg_ParseTuple(args, "OOOOOn(ddddddd)ddddiiiiiOpdpn|Opd:bus_simulate", &ids_obj, &gyro_obj,
                          &accel_obj, &compass_obj, &new_obj, &samples, &c.timing.t_buf,
                          &c.timing.t_low, &c.timing.t_high, &c.timing.t_su_stop,
                          &c.timing.t_byte_buf, &c.timing.t_su_addr, &c.timing.t_data_stop,
                          &c.sync_rate_hz, &c.drift_ppm, &c.wander_ppm, &c.wander_period_s,
                          &timer_address, &first_sequence, &version, &policy, &attempts,
                          &scales_obj, &plain, &c.node_read_time_s, &acknowledges, &log_capacity,
                          &mag_obj, &fusion, &c.declination_rad))
        return NULL;
    if (samples < 0 || log_capacity < 0 || timer_address < 0 || timer_address > 127 ||
        first_sequence < 0 || first_sequence > 255 || attempts < 1 || attempts > 255) {
        PyErr_SetString(PyExc_ValueError, "bus simulation: argument out of range");
        return NULL;
    }
    c.timer_address = (uint8_t)timer_address;
    c.first_sequence = (uint8_t)first_sequence;
    c.version = version == 2 ? LC_NODE_PACKET_V2 : version == 3 ? LC_NODE_PACKET_V3 : LC_NODE_PACKET_V1;
    c.filter = fusion ? LC_NODE_FILTER_FUSION : LC_NODE_FILTER_THESIS;
    c.late_policy = policy ? LC_NODE_LATE_DROP : LC_NODE_LATE_DELAY;
    c.max_write_attempts = (uint8_t)attempts;
    c.thesis.integration = plain ? LC_THESIS_PLAIN_APPEND : LC_THESIS_TRAPEZOIDAL;
    c.bridge_acknowledges = acknowledges != 0;
    c.sample_count = (size_t)samples;

    Py_buffer ids, gyro, accel, compass, fresh, scales, mag;
    if (PyObject_GetBuffer(ids_obj, &ids, PyBUF_C_CONTIGUOUS) < 0) return NULL;
    size_t n = (size_t)ids.len, rows = (size_t)samples * n;
    PyObject *result = NULL;
    int have_gyro = 0, have_accel = 0, have_compass = 0, have_new = 0, have_scales = 0, have_mag = 0;
    lc_bussim_node *nodes = NULL;
    uint8_t *bridge = NULL;
    lc_bussim_transaction *log = NULL;
    if (get_exact(gyro_obj, &gyro, rows * 3 * sizeof(uint16_t), "gyroscope") < 0) goto done;
    have_gyro = 1;
    if (get_exact(accel_obj, &accel, rows * 3 * sizeof(int16_t), "accelerometer") < 0) goto done;
    have_accel = 1;
    if (get_exact(compass_obj, &compass, rows * 3 * sizeof(int16_t), "compass") < 0) goto done;
    have_compass = 1;
    if (get_exact(new_obj, &fresh, rows, "new_reading") < 0) goto done;
    have_new = 1;
    if (mag_obj != Py_None) {
        if (get_exact(mag_obj, &mag, rows * 3 * sizeof(int16_t), "magnetometer") < 0) goto done;
        have_mag = 1;
        c.magnetometer = mag.buf;
    }
    if (get_exact(scales_obj, &scales, sizeof(lc_node_scales), "scales") < 0) goto done;
    have_scales = 1;
    memcpy(&c.scales, scales.buf, sizeof c.scales);
    c.node_count = n;
    c.node_ids = ids.buf;
    c.gyroscope = gyro.buf;
    c.accelerometer = accel.buf;
    c.compass = compass.buf;
    c.new_reading = fresh.buf;

    size_t capacity = lc_bussim_bridge_capacity(c.sample_count, n);
    nodes = PyMem_Calloc(n ? n : 1, sizeof *nodes);
    bridge = PyMem_Malloc(capacity ? capacity : 1);
    log = PyMem_Calloc(log_capacity ? (size_t)log_capacity : 1, sizeof *log);
    if (!nodes || !bridge || !log) {
        PyErr_NoMemory();
        goto done;
    }
    lc_bussim_summary summary;
    lc_status status;
    Py_BEGIN_ALLOW_THREADS
    status = lc_bussim_run(&c, nodes, bridge, capacity, log, (size_t)log_capacity, &summary);
    Py_END_ALLOW_THREADS
    if (status != LC_OK) {
        PyErr_Format(PyExc_ValueError, "bus simulation: %s", lc_status_string(status));
        goto done;
    }
    PyObject *node_bytes = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)(n * sizeof(lc_py_bus_node)));
    if (!node_bytes) goto done;
    lc_py_bus_node *out = (lc_py_bus_node *)PyBytes_AS_STRING(node_bytes);
    memset(out, 0, n * sizeof *out);
    for (size_t i = 0; i < n; i++) {
        const lc_node_counters *k = &nodes[i].state.counters;
        out[i].id = nodes[i].settings.id;
        out[i].syncs = k->syncs;
        out[i].sent = k->sent;
        out[i].full_packets = k->full_packets;
        out[i].half_packets = k->half_packets;
        out[i].v2_packets = k->v2_packets;
        out[i].v3_packets = k->v3_packets;
        out[i].late = k->late;
        out[i].dropped = k->dropped;
        out[i].arbitration_lost = k->arbitration_lost;
        out[i].nacks = k->nacks;
        out[i].bad_syncs = k->bad_syncs;
        out[i].sensor_errors = k->sensor_errors;
        out[i].max_latency_s = (double)k->max_latency_us * 1e-6;
    }
    result = Py_BuildValue(
        "(y#Ny#{sKsKsKsKsKsKsdsdsdsdsd})", (const char *)bridge, (Py_ssize_t)summary.bridge_bytes,
        node_bytes, (const char *)log,
        (Py_ssize_t)(summary.log_entries * sizeof(lc_bussim_transaction)), "syncs_sent",
        (unsigned long long)summary.syncs_sent, "ticks_skipped",
        (unsigned long long)summary.ticks_skipped, "packets", (unsigned long long)summary.packets,
        "transactions", (unsigned long long)summary.transactions, "arbitration_losses",
        (unsigned long long)summary.arbitration_losses, "log_entries",
        (unsigned long long)summary.log_entries, "busy_s", summary.busy_s, "end_s", summary.end_s,
        "utilisation", summary.utilisation, "max_sync_delay_s", summary.max_sync_delay_s,
        "max_latency_s", summary.max_latency_s);
done:
    PyMem_Free(nodes);
    PyMem_Free(bridge);
    PyMem_Free(log);
    if (have_scales) PyBuffer_Release(&scales);
    if (have_mag) PyBuffer_Release(&mag);
    if (have_new) PyBuffer_Release(&fresh);
    if (have_compass) PyBuffer_Release(&compass);
    if (have_accel) PyBuffer_Release(&accel);
    if (have_gyro) PyBuffer_Release(&gyro);
    PyBuffer_Release(&ids);
    return result;
}

static PyMethodDef lc_bus_methods[] = {
    {"bus_layouts", py_bus_layouts, METH_NOARGS,
     "() -> (node record layout, transaction record layout)."},
    {"bus_transaction_time", py_bus_transaction_time, METH_VARARGS,
     "(timing 7-tuple in s, data bytes) -> eq. 4.1b transaction time, s."},
    {"bus_simulate", py_bus_simulate, METH_VARARGS, py_bus_simulate_doc},
    {NULL, NULL, 0, NULL}};

int lc_py_add_bus(PyObject *module)
{
    return PyModule_AddFunctions(module, lc_bus_methods);
}
