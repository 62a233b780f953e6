/*
 * Body-model bindings: the estimator of loomcap/body.h over a whole recording
 * (K samples of N nodes, C-contiguous float64), from a fresh state. Outputs go
 * into caller buffers; loomcap.study.body_model prepares everything.
 */

#include "pyext.h"

#include "loomcap/body.h"

PyDoc_STRVAR(lc_py_body_batch_doc,
             "body_batch(params, step, nominal, hinges, signs, orientation, gyroscope, disturbance,\n"
             "           saturated, segments, mounting, heading, confidence)\n--\n\n"
             "params: (axis_time_constant_s, min_excursion_rad, max_planarity, max_correction_rad,\n"
             "carrying_angle_rad, max_disturbance, heading_time_constant_s, hyperextension_rad,\n"
             "settle_time_s, still_rate_rad_s, parent_axis, heading, joint_range). step: s. nominal: N x 4\n"
             "q_node->segment.\n"
             "hinges: 2H node indexes (parent, child); signs: H flexion signs (+1, -1). orientation: K x N x 4 q_node->G (NaN:\n"
             "unknown); gyroscope: K x N x 3 rad/s; disturbance: K x N rad or None; saturated:\n"
             "K x N uint8 (1: the node's gyroscope clipped) or None. Writes\n"
             "segments and mounting (K x N x 4), heading and confidence (K x N).");

static PyObject *lc_py_body_batch(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *nominal_obj, *hinges_obj, *signs_obj, *q_obj, *g_obj, *d_obj, *u_obj, *s_obj, *m_obj, *h_obj, *c_obj;
    lc_body_params p;
    double step;
    if (!PyArg_ParseTuple(args, "(ddddddddddiii)dOOOOOOOOOOO:body_batch", &p.axis_time_constant_s,
                          &p.min_excursion_rad, &p.max_planarity, &p.max_correction_rad, &p.carrying_angle_rad,
                          &p.max_disturbance, &p.heading_time_constant_s, &p.hyperextension_rad,
                          &p.settle_time_s, &p.still_rate_rad_s, &p.parent_axis, &p.heading, &p.joint_range, &step, &nominal_obj,
                          &hinges_obj, &signs_obj, &q_obj, &g_obj, &d_obj, &u_obj, &s_obj, &m_obj, &h_obj, &c_obj))
        return NULL;
    if (lc_body_check_params(&p) != LC_OK) return PyErr_Format(PyExc_ValueError, "body_batch: invalid params");
    PyObject *hinge_seq = PySequence_Fast(hinges_obj, "hinges: expected a sequence of node indexes");
    if (!hinge_seq) return NULL;
    Py_ssize_t hinge_count = PySequence_Fast_GET_SIZE(hinge_seq);
    if (hinge_count % 2 != 0 || hinge_count > 2 * LC_BODY_MAX_HINGES) {
        Py_DECREF(hinge_seq);
        return PyErr_Format(PyExc_ValueError, "hinges: expected pairs, at most %d", LC_BODY_MAX_HINGES);
    }
    uint32_t hinge_nodes[2 * LC_BODY_MAX_HINGES];
    for (Py_ssize_t i = 0; i < hinge_count; ++i) {
        long v = PyLong_AsLong(PySequence_Fast_GET_ITEM(hinge_seq, i));
        if (v == -1 && PyErr_Occurred()) {
            Py_DECREF(hinge_seq);
            return NULL;
        }
        if (v < 0 || v >= LC_BODY_MAX_NODES) {
            Py_DECREF(hinge_seq);
            return PyErr_Format(PyExc_ValueError, "hinges: node index %ld out of range", v);
        }
        hinge_nodes[i] = (uint32_t)v;
    }
    Py_DECREF(hinge_seq);
    double signs[LC_BODY_MAX_HINGES];
    PyObject *sign_seq = PySequence_Fast(signs_obj, "signs: expected a sequence of flexion signs");
    if (!sign_seq) return NULL;
    if (PySequence_Fast_GET_SIZE(sign_seq) != hinge_count / 2) {
        Py_DECREF(sign_seq);
        return PyErr_Format(PyExc_ValueError, "signs: expected one per hinge");
    }
    for (Py_ssize_t i = 0; i < hinge_count / 2; ++i) {
        signs[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(sign_seq, i));
        if (signs[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(sign_seq);
            return NULL;
        }
    }
    Py_DECREF(sign_seq);
    Py_buffer nominal, q, g, d, u, s, m, h, c;
    if (lc_py_doubles(nominal_obj, &nominal, 0, -1, "nominal") < 0) return NULL;
    Py_ssize_t n = nominal.len / (Py_ssize_t)(4 * sizeof(double));
    if (n < 1 || n > LC_BODY_MAX_NODES || nominal.len != n * (Py_ssize_t)(4 * sizeof(double))) {
        PyBuffer_Release(&nominal);
        return PyErr_Format(PyExc_ValueError, "nominal: expected N x 4 values, 1 <= N <= %d", LC_BODY_MAX_NODES);
    }
    if (lc_py_doubles(q_obj, &q, 0, -1, "orientation") < 0) {
        PyBuffer_Release(&nominal);
        return NULL;
    }
    Py_ssize_t k = q.len / (Py_ssize_t)(4 * sizeof(double)) / n;
    int have_d = d_obj != Py_None, have_u = 0;
    int acquired = 2;
    if (q.len != k * n * (Py_ssize_t)(4 * sizeof(double))) {
        PyErr_Format(PyExc_ValueError, "orientation: expected K x %zd x 4 values", n);
        goto fail;
    }
    if (lc_py_doubles(g_obj, &g, 0, 3 * k * n, "gyroscope") < 0) goto fail;
    acquired = 3;
    if (have_d && lc_py_doubles(d_obj, &d, 0, k * n, "disturbance") < 0) goto fail;
    acquired = 4;
    if (u_obj != Py_None) {
        if (PyObject_GetBuffer(u_obj, &u, PyBUF_C_CONTIGUOUS) < 0) goto fail;
        have_u = 1;
        if (u.itemsize != 1 || u.len != k * n) {
            PyErr_Format(PyExc_ValueError, "saturated: expected K x N uint8");
            goto fail;
        }
    }
    if (lc_py_doubles(s_obj, &s, 1, 4 * k * n, "segments") < 0) goto fail;
    acquired = 5;
    if (lc_py_doubles(m_obj, &m, 1, 4 * k * n, "mounting") < 0) goto fail;
    acquired = 6;
    if (lc_py_doubles(h_obj, &h, 1, k * n, "heading") < 0) goto fail;
    acquired = 7;
    if (lc_py_doubles(c_obj, &c, 1, k * n, "confidence") < 0) goto fail;
    acquired = 8;
    lc_body_state state;
    lc_status status = lc_body_init(&state, (uint32_t)n, nominal.buf, (uint32_t)(hinge_count / 2), hinge_nodes, signs,
                                    step);
    if (status == LC_OK) {
        Py_BEGIN_ALLOW_THREADS
        status = lc_body_batch(&p, &state, (size_t)k, q.buf, g.buf, have_d ? d.buf : NULL,
                               have_u ? (const uint8_t *)u.buf : NULL, s.buf, m.buf, h.buf,
                               c.buf);
        Py_END_ALLOW_THREADS
    }
    if (status != LC_OK) PyErr_Format(PyExc_ValueError, "body_batch: %s (nodes, hinges or step)", lc_status_string(status));
fail:
    if (acquired >= 8) PyBuffer_Release(&c);
    if (acquired >= 7) PyBuffer_Release(&h);
    if (acquired >= 6) PyBuffer_Release(&m);
    if (acquired >= 5) PyBuffer_Release(&s);
    if (have_u) PyBuffer_Release(&u);
    if (acquired >= 4 && have_d) PyBuffer_Release(&d);
    if (acquired >= 3) PyBuffer_Release(&g);
    PyBuffer_Release(&q);
    PyBuffer_Release(&nominal);
    if (PyErr_Occurred()) return NULL;
    Py_RETURN_NONE;
}

static PyMethodDef lc_body_methods[] = {
    {"body_batch", lc_py_body_batch, METH_VARARGS, lc_py_body_batch_doc},
    {NULL, NULL, 0, NULL}};

int lc_py_add_body(PyObject *module)
{
    if (PyModule_AddIntConstant(module, "BODY_MAX_NODES", LC_BODY_MAX_NODES) < 0) return -1;
    return PyModule_AddFunctions(module, lc_body_methods);
}
