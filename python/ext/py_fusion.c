/*
 * Fusion filter bindings: the filter over a whole recording or a chunk of
 * one, its default settings and the layouts of its settings and state.
 *
 * Settings and state cross the boundary as bytes holding the C structs;
 * Python reads and writes them through numpy dtypes built from the layouts
 * (offsetof), so nothing guesses the padding. Arrays arrive as C-contiguous
 * float64 (flags: uint8) buffers that loomcap.orientation prepares; outputs
 * are written into buffers the caller allocated. Errors raise ValueError
 * naming the sample; the Python layer turns them into loomcap errors.
 */
#include <string.h>

#include "pyext.h"

#include "loomcap/fusion.h"

/* Acquires obj as a C-contiguous buffer of exactly bytes bytes with items of
 * itemsize bytes. Returns 0, or -1 with an exception set. */
static int lc_fusion_buffer(PyObject *obj, Py_buffer *view, int writable, Py_ssize_t itemsize, Py_ssize_t bytes,
                            const char *name)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | (writable ? PyBUF_WRITABLE : 0)) < 0) return -1;
    if (view->itemsize != itemsize || view->len != bytes) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd bytes of %zd-byte items, got %zd bytes of %zd-byte items",
                     name, bytes, itemsize, view->len, view->itemsize);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* Copies a bytes object of exactly size bytes into dst. Returns 0 or -1. */
static int lc_fusion_struct_from_bytes(PyObject *obj, void *dst, size_t size, const char *name)
{
    char *bytes;
    Py_ssize_t length;
    if (PyBytes_AsStringAndSize(obj, &bytes, &length) < 0) return -1;
    if (length != (Py_ssize_t)size) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd bytes, got %zd", name, (Py_ssize_t)size, length);
        return -1;
    }
    memcpy(dst, bytes, size);
    return 0;
}

/* The input and output buffers of one call. */
typedef struct lc_fusion_buffers {
    Py_buffer out, gyro, acc, mag, flags, bias;
    int have_gyro, have_acc, have_mag, have_flags, have_bias;
    Py_ssize_t rows;
} lc_fusion_buffers;

static void lc_fusion_release(lc_fusion_buffers *b)
{
    if (b->have_bias) PyBuffer_Release(&b->bias);
    if (b->have_flags) PyBuffer_Release(&b->flags);
    if (b->have_mag) PyBuffer_Release(&b->mag);
    if (b->have_acc) PyBuffer_Release(&b->acc);
    if (b->have_gyro) PyBuffer_Release(&b->gyro);
    PyBuffer_Release(&b->out);
}

/* Acquires out (N x 4 float64, writable), gyroscope, accelerometer and the
 * optional magnetometer (N x 3 float64), flags (N uint8) and bias (N x 3).
 * Returns 0, or -1 with an exception set and nothing held. */
static int lc_fusion_acquire(lc_fusion_buffers *b, PyObject *gyro_obj, PyObject *acc_obj, PyObject *mag_obj,
                             PyObject *out_obj, PyObject *flags_obj, PyObject *bias_obj)
{
    memset(b, 0, sizeof *b);
    if (PyObject_GetBuffer(out_obj, &b->out, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) return -1;
    Py_ssize_t row_bytes = (Py_ssize_t)(4 * sizeof(double));
    b->rows = b->out.len / row_bytes;
    if (b->out.itemsize != (Py_ssize_t)sizeof(double) || b->out.len != b->rows * row_bytes) {
        PyErr_Format(PyExc_ValueError, "out: expected N x 4 float64");
        goto fail;
    }
    Py_ssize_t vec_bytes = b->rows * (Py_ssize_t)(3 * sizeof(double));
    if (lc_fusion_buffer(gyro_obj, &b->gyro, 0, (Py_ssize_t)sizeof(double), vec_bytes, "gyroscope") < 0) goto fail;
    b->have_gyro = 1;
    if (lc_fusion_buffer(acc_obj, &b->acc, 0, (Py_ssize_t)sizeof(double), vec_bytes, "accelerometer") < 0) goto fail;
    b->have_acc = 1;
    if (mag_obj != Py_None) {
        if (lc_fusion_buffer(mag_obj, &b->mag, 0, (Py_ssize_t)sizeof(double), vec_bytes, "magnetometer") < 0)
            goto fail;
        b->have_mag = 1;
    }
    if (flags_obj != Py_None) {
        if (lc_fusion_buffer(flags_obj, &b->flags, 1, 1, b->rows, "flags") < 0) goto fail;
        b->have_flags = 1;
    }
    if (bias_obj != Py_None) {
        if (lc_fusion_buffer(bias_obj, &b->bias, 1, (Py_ssize_t)sizeof(double), vec_bytes, "bias") < 0) goto fail;
        b->have_bias = 1;
    }
    return 0;
fail:
    lc_fusion_release(b);
    return -1;
}

PyDoc_STRVAR(lc_py_fusion_batch_doc,
             "fusion_batch(gyroscope, accelerometer, magnetometer, dt, params, out, flags, bias, state)\n--\n\n"
             "Runs the fusion filter over N samples. gyroscope (rad/s), accelerometer (m/s^2),\n"
             "magnetometer (uT, or None for 6-axis): N x 3 float64, sensor frame. dt: sample\n"
             "interval, s. params: bytes of the settings (fusion_default_params()). out: N x 4\n"
             "float64 written with q_sensor->NED (w x y z). flags: N uint8 written with the\n"
             "per-sample flags, or None. bias: N x 3 float64 written with the bias estimate\n"
             "(rad/s), or None. state: bytes from an earlier call, or None to start afresh.\n"
             "Returns the state after the last sample as bytes. Raises ValueError naming the\n"
             "first failing sample.");

static PyObject *lc_py_fusion_batch(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *gyro_obj, *acc_obj, *mag_obj, *params_obj, *out_obj, *flags_obj, *bias_obj, *state_obj;
    double dt;
    if (!PyArg_ParseTuple(args, "OOOdOOOOO:fusion_batch", &gyro_obj, &acc_obj, &mag_obj, &dt, &params_obj, &out_obj,
                          &flags_obj, &bias_obj, &state_obj))
        return NULL;

    lc_fusion_params params;
    if (lc_fusion_struct_from_bytes(params_obj, &params, sizeof params, "params") < 0) return NULL;
    lc_fusion_state state;
    if (state_obj == Py_None) {
        if (lc_fusion_init(&state) != LC_OK) return PyErr_Format(PyExc_RuntimeError, "state init failed");
    } else if (lc_fusion_struct_from_bytes(state_obj, &state, sizeof state, "state") < 0) {
        return NULL;
    }

    lc_fusion_buffers b;
    if (lc_fusion_acquire(&b, gyro_obj, acc_obj, mag_obj, out_obj, flags_obj, bias_obj) < 0) return NULL;
    PyObject *result = NULL;
    size_t processed = 0;
    lc_status status;
    Py_BEGIN_ALLOW_THREADS
    status = lc_fusion_batch(&params, &state, (size_t)b.rows, (const double *)b.gyro.buf, (const double *)b.acc.buf,
                             b.have_mag ? (const double *)b.mag.buf : NULL, dt, (double *)b.out.buf,
                             b.have_flags ? (uint8_t *)b.flags.buf : NULL, b.have_bias ? (double *)b.bias.buf : NULL,
                             &processed);
    Py_END_ALLOW_THREADS
    if (status == LC_ERR_CONFIG)
        PyErr_Format(PyExc_ValueError, "params: %s", lc_status_string(status));
    else if (status != LC_OK)
        PyErr_Format(PyExc_ValueError, "sample %zu: %s", processed, lc_status_string(status));
    else
        result = PyBytes_FromStringAndSize((const char *)&state, (Py_ssize_t)sizeof state);
    lc_fusion_release(&b);
    return result;
}

PyDoc_STRVAR(lc_py_fusion_offline_doc,
             "fusion_offline(gyroscope, accelerometer, magnetometer, dt, params, out, flags, bias)\n--\n\n"
             "The non-causal forward-backward estimate (lc_fusion_offline) of a whole recording.\n"
             "Arguments as fusion_batch without a state; returns None. Raises ValueError naming\n"
             "the first failing sample.");

static PyObject *lc_py_fusion_offline(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *gyro_obj, *acc_obj, *mag_obj, *params_obj, *out_obj, *flags_obj, *bias_obj;
    double dt;
    if (!PyArg_ParseTuple(args, "OOOdOOOO:fusion_offline", &gyro_obj, &acc_obj, &mag_obj, &dt, &params_obj, &out_obj,
                          &flags_obj, &bias_obj))
        return NULL;
    lc_fusion_params params;
    if (lc_fusion_struct_from_bytes(params_obj, &params, sizeof params, "params") < 0) return NULL;
    lc_fusion_buffers b;
    if (lc_fusion_acquire(&b, gyro_obj, acc_obj, mag_obj, out_obj, flags_obj, bias_obj) < 0) return NULL;
    size_t processed = 0;
    lc_status status;
    Py_BEGIN_ALLOW_THREADS
    status = lc_fusion_offline(&params, (size_t)b.rows, (const double *)b.gyro.buf, (const double *)b.acc.buf,
                               b.have_mag ? (const double *)b.mag.buf : NULL, dt, (double *)b.out.buf,
                               b.have_flags ? (uint8_t *)b.flags.buf : NULL,
                               b.have_bias ? (double *)b.bias.buf : NULL, &processed);
    Py_END_ALLOW_THREADS
    lc_fusion_release(&b);
    if (status == LC_ERR_CONFIG) return PyErr_Format(PyExc_ValueError, "params: %s", lc_status_string(status));
    if (status != LC_OK) return PyErr_Format(PyExc_ValueError, "sample %zu: %s", processed, lc_status_string(status));
    Py_RETURN_NONE;
}

PyDoc_STRVAR(lc_py_fusion_default_params_doc,
             "fusion_default_params()\n--\n\nThe default settings as bytes (see fusion_params_layout()).");

static PyObject *lc_py_fusion_default_params(PyObject *self, PyObject *args)
{
    (void)self;
    (void)args;
    lc_fusion_params params = lc_fusion_default_params();
    return PyBytes_FromStringAndSize((const char *)&params, (Py_ssize_t)sizeof params);
}

PyDoc_STRVAR(lc_py_fusion_params_layout_doc,
             "fusion_params_layout()\n--\n\nThe layout of the settings bytes: a dict for numpy.dtype.");

static PyObject *lc_py_fusion_params_layout(PyObject *self, PyObject *args)
{
    (void)self;
    (void)args;
    lc_py_field fields[] = {
        {"tau_accelerometer_s", "f8", offsetof(lc_fusion_params, tau_accelerometer_s)},
        {"tau_magnetometer_s", "f8", offsetof(lc_fusion_params, tau_magnetometer_s)},
        {"rest_gyroscope_rad_s", "f8", offsetof(lc_fusion_params, rest_gyroscope_rad_s)},
        {"rest_accelerometer_m_s2", "f8", offsetof(lc_fusion_params, rest_accelerometer_m_s2)},
        {"rest_filter_tau_s", "f8", offsetof(lc_fusion_params, rest_filter_tau_s)},
        {"rest_time_s", "f8", offsetof(lc_fusion_params, rest_time_s)},
        {"tau_bias_s", "f8", offsetof(lc_fusion_params, tau_bias_s)},
        {"bias_max_rad_s", "f8", offsetof(lc_fusion_params, bias_max_rad_s)},
        {"magnetic_norm_tolerance", "f8", offsetof(lc_fusion_params, magnetic_norm_tolerance)},
        {"magnetic_dip_tolerance_rad", "f8", offsetof(lc_fusion_params, magnetic_dip_tolerance_rad)},
        {"tau_magnetic_reference_s", "f8", offsetof(lc_fusion_params, tau_magnetic_reference_s)},
        {"new_field_time_s", "f8", offsetof(lc_fusion_params, new_field_time_s)},
        {"tau_bias_motion_s", "f8", offsetof(lc_fusion_params, tau_bias_motion_s)},
        {"heading_tolerance_rad", "f8", offsetof(lc_fusion_params, heading_tolerance_rad)},
        {"heading_drift_rad_s", "f8", offsetof(lc_fusion_params, heading_drift_rad_s)},
        {"heading_new_field_time_s", "f8", offsetof(lc_fusion_params, heading_new_field_time_s)},
        {"tau_bias_heading_s", "f8", offsetof(lc_fusion_params, tau_bias_heading_s)},
        {"bias_motion_accelerometer_m_s2", "f8", offsetof(lc_fusion_params, bias_motion_accelerometer_m_s2)},
        {"inclination_acceleration_m_s2", "f8", offsetof(lc_fusion_params, inclination_acceleration_m_s2)},
        {"gyroscope_range_rad_s", "f8", offsetof(lc_fusion_params, gyroscope_range_rad_s)},
        {"tau_accelerometer_fast_s", "f8", offsetof(lc_fusion_params, tau_accelerometer_fast_s)},
        {"bias_uncertainty_start", "f8", offsetof(lc_fusion_params, bias_uncertainty_start)},
        {"gyroscope_instantaneous", "f8", offsetof(lc_fusion_params, gyroscope_instantaneous)},
        {"lever_arm_m", "(3,)f8", offsetof(lc_fusion_params, lever_arm_m)},
    };
    return lc_py_layout(fields, sizeof fields / sizeof fields[0], sizeof(lc_fusion_params));
}

PyDoc_STRVAR(lc_py_fusion_state_layout_doc,
             "fusion_state_layout()\n--\n\nThe layout of the fusion state bytes: a dict for numpy.dtype.");

static PyObject *lc_py_fusion_state_layout(PyObject *self, PyObject *args)
{
    (void)self;
    (void)args;
    const char *int_format = sizeof(int) == 4 ? "i4" : "i8"; /* native order: this host's struct */
    lc_py_field fields[] = {
        {"strapdown", "(4,)f8", offsetof(lc_fusion_state, strapdown)},
        {"inclination", "(4,)f8", offsetof(lc_fusion_state, inclination)},
        {"heading_correction_rad", "f8", offsetof(lc_fusion_state, heading_correction_rad)},
        {"accelerometer_inertial_rate", "(3,)f8", offsetof(lc_fusion_state, accelerometer_inertial_rate)},
        {"accelerometer_inertial", "(3,)f8", offsetof(lc_fusion_state, accelerometer_inertial)},
        {"rest_gyroscope_lowpass", "(3,)f8", offsetof(lc_fusion_state, rest_gyroscope_lowpass)},
        {"rest_accelerometer_lowpass", "(3,)f8", offsetof(lc_fusion_state, rest_accelerometer_lowpass)},
        {"bias_rad_s", "(3,)f8", offsetof(lc_fusion_state, bias_rad_s)},
        {"rest_duration_s", "f8", offsetof(lc_fusion_state, rest_duration_s)},
        {"magnetic_norm_uT", "f8", offsetof(lc_fusion_state, magnetic_norm_uT)},
        {"magnetic_dip_rad", "f8", offsetof(lc_fusion_state, magnetic_dip_rad)},
        {"candidate_norm_uT", "f8", offsetof(lc_fusion_state, candidate_norm_uT)},
        {"candidate_dip_rad", "f8", offsetof(lc_fusion_state, candidate_dip_rad)},
        {"candidate_duration_s", "f8", offsetof(lc_fusion_state, candidate_duration_s)},
        {"samples", "u8", offsetof(lc_fusion_state, samples)},
        {"accelerometer_samples", "u8", offsetof(lc_fusion_state, accelerometer_samples)},
        {"magnetometer_samples", "u8", offsetof(lc_fusion_state, magnetometer_samples)},
        {"rest_samples", "u8", offsetof(lc_fusion_state, rest_samples)},
        {"magnetic_reference_known", int_format, offsetof(lc_fusion_state, magnetic_reference_known)},
        {"at_rest", int_format, offsetof(lc_fusion_state, at_rest)},
        {"magnetic_disturbance", int_format, offsetof(lc_fusion_state, magnetic_disturbance)},
        {"heading_reject_duration_s", "f8", offsetof(lc_fusion_state, heading_reject_duration_s)},
        {"heading_allowance_rad", "f8", offsetof(lc_fusion_state, heading_allowance_rad)},
        {"heading_candidate_rad", "f8", offsetof(lc_fusion_state, heading_candidate_rad)},
        {"heading_candidate_duration_s", "f8", offsetof(lc_fusion_state, heading_candidate_duration_s)},
        {"bias_motion_time_s", "f8", offsetof(lc_fusion_state, bias_motion_time_s)},
        {"bias_heading_time_s", "f8", offsetof(lc_fusion_state, bias_heading_time_s)},
        {"tilt_regressor_rate", "(6,)f8", offsetof(lc_fusion_state, tilt_regressor_rate)},
        {"tilt_regressor", "(6,)f8", offsetof(lc_fusion_state, tilt_regressor)},
        {"turn_regressor", "(3,)f8", offsetof(lc_fusion_state, turn_regressor)},
        {"heading_disturbance", int_format, offsetof(lc_fusion_state, heading_disturbance)},
        {"bias_uncertainty", "(3,)f8", offsetof(lc_fusion_state, bias_uncertainty)},
        {"heading_rate_rad_s", "f8", offsetof(lc_fusion_state, heading_rate_rad_s)},
        {"heading_lag_s", "f8", offsetof(lc_fusion_state, heading_lag_s)},
        {"heading_fit_lag_error", "f8", offsetof(lc_fusion_state, heading_fit_lag_error)},
        {"heading_fit_lag_squared", "f8", offsetof(lc_fusion_state, heading_fit_lag_squared)},
        {"magnetic_reference_accepted_s", "f8", offsetof(lc_fusion_state, magnetic_reference_accepted_s)},
        {"accelerometer_weight_sum", "f8", offsetof(lc_fusion_state, accelerometer_weight_sum)},
        {"gyroscope_high_rad_s", "(3,)f8", offsetof(lc_fusion_state, gyroscope_high_rad_s)},
        {"gyroscope_low_rad_s", "(3,)f8", offsetof(lc_fusion_state, gyroscope_low_rad_s)},
        {"gyroscope_high_count", "(3,)f8", offsetof(lc_fusion_state, gyroscope_high_count)},
        {"gyroscope_low_count", "(3,)f8", offsetof(lc_fusion_state, gyroscope_low_count)},
        {"saturated", int_format, offsetof(lc_fusion_state, saturated)},
        {"heading_candidate_rate_rad_s", "f8", offsetof(lc_fusion_state, heading_candidate_rate_rad_s)},
        {"heading_ramp_duration_s", "f8", offsetof(lc_fusion_state, heading_ramp_duration_s)},
        {"inclination_tau_s", "f8", offsetof(lc_fusion_state, inclination_tau_s)},
        {"inclination_step", "(4,)f8", offsetof(lc_fusion_state, inclination_step)},
        {"gyroscope_previous_rad_s", "(3,)f8", offsetof(lc_fusion_state, gyroscope_previous_rad_s)},
        {"gyroscope_previous_known", int_format, offsetof(lc_fusion_state, gyroscope_previous_known)},
        {"lever_velocity", "(3,)f8", offsetof(lc_fusion_state, lever_velocity)},
        {"lever_velocity_known", int_format, offsetof(lc_fusion_state, lever_velocity_known)},
    };
    return lc_py_layout(fields, sizeof fields / sizeof fields[0], sizeof(lc_fusion_state));
}

static PyMethodDef lc_fusion_methods[] = {
    {"fusion_batch", lc_py_fusion_batch, METH_VARARGS, lc_py_fusion_batch_doc},
    {"fusion_offline", lc_py_fusion_offline, METH_VARARGS, lc_py_fusion_offline_doc},
    {"fusion_default_params", lc_py_fusion_default_params, METH_NOARGS, lc_py_fusion_default_params_doc},
    {"fusion_params_layout", lc_py_fusion_params_layout, METH_NOARGS, lc_py_fusion_params_layout_doc},
    {"fusion_state_layout", lc_py_fusion_state_layout, METH_NOARGS, lc_py_fusion_state_layout_doc},
    {NULL, NULL, 0, NULL}};

int lc_py_add_fusion(PyObject *module)
{
    PyObject *calibrated = PyFloat_FromDouble(LC_FUSION_CALIBRATED_BIAS_UNCERTAINTY);
    if (!calibrated || PyModule_AddObject(module, "FUSION_CALIBRATED_BIAS_UNCERTAINTY", calibrated) < 0) {
        Py_XDECREF(calibrated);
        return -1;
    }
    return PyModule_AddFunctions(module, lc_fusion_methods);
}
