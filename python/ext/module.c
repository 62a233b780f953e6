#include <string.h>

#include "pyext.h"

PyObject *lc_py_decode_error = NULL;
PyObject *lc_py_encode_error = NULL;

PyObject *lc_py_layout(const lc_py_field *fields, size_t count, size_t itemsize)
{
    PyObject *names = PyList_New(0), *formats = PyList_New(0), *offsets = PyList_New(0);
    PyObject *result = NULL;
    if (!names || !formats || !offsets) goto done;
    for (size_t i = 0; i < count; i++) {
        PyObject *n = PyUnicode_FromString(fields[i].name);
        PyObject *f = PyUnicode_FromString(fields[i].format);
        PyObject *o = PyLong_FromSize_t(fields[i].offset);
        int bad = !n || !f || !o || PyList_Append(names, n) < 0 ||
                  PyList_Append(formats, f) < 0 || PyList_Append(offsets, o) < 0;
        Py_XDECREF(n);
        Py_XDECREF(f);
        Py_XDECREF(o);
        if (bad) goto done;
    }
    result = Py_BuildValue("{sOsOsOsn}", "names", names, "formats", formats, "offsets",
                           offsets, "itemsize", (Py_ssize_t)itemsize);
done:
    Py_XDECREF(names);
    Py_XDECREF(formats);
    Py_XDECREF(offsets);
    return result;
}

int lc_py_doubles(PyObject *obj, Py_buffer *view, int writable, Py_ssize_t expected, const char *name)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) return -1;
    const char *format = view->format ? view->format : "B";
    size_t flen = strlen(format);
    int native = flen >= 1 && format[flen - 1] == 'd' &&
                 (flen == 1 || (flen == 2 && (format[0] == '=' || format[0] == '@' ||
                                              (format[0] == '<' && PY_LITTLE_ENDIAN) ||
                                              ((format[0] == '>' || format[0] == '!') && PY_BIG_ENDIAN))));
    if (!native || view->itemsize != (Py_ssize_t)sizeof(double)) {
        PyErr_Format(PyExc_TypeError, "%s: expected a contiguous float64 buffer, got format '%s'", name,
                     format);
        PyBuffer_Release(view);
        return -1;
    }
    Py_ssize_t count = view->len / (Py_ssize_t)sizeof(double);
    if (expected >= 0 && count != expected) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd values, got %zd", name, expected, count);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

PyObject *lc_py_raise(lc_status status, int decode, const char *what)
{
    PyObject *type = decode ? lc_py_decode_error : lc_py_encode_error;
    PyErr_Format(type ? type : PyExc_ValueError, "%s: %s", what, lc_status_string(status));
    return NULL;
}

static struct PyModuleDef lc_module = {
    PyModuleDef_HEAD_INIT, "_core",
    "Compiled loomcap core: packet codecs, streaming decoders, orientation methods and numeric kernels.",
    -1, NULL, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__core(void)
{
    PyObject *errors = PyImport_ImportModule("loomcap.errors");
    if (!errors) return NULL;
    lc_py_decode_error = PyObject_GetAttrString(errors, "DecodeError");
    lc_py_encode_error = PyObject_GetAttrString(errors, "EncodeError");
    Py_DECREF(errors);
    if (!lc_py_decode_error || !lc_py_encode_error) return NULL;

    PyObject *module = PyModule_Create(&lc_module);
    if (!module) return NULL;
    if (lc_py_add_onbody(module) < 0 || lc_py_add_offbody(module) < 0 ||
        lc_py_add_rawlog(module) < 0 || lc_py_add_orientation(module) < 0 ||
        lc_py_add_bus(module) < 0 || lc_py_add_fusion(module) < 0 ||
        lc_py_add_smoother(module) < 0 || lc_py_add_field(module) < 0 ||
        lc_py_add_body(module) < 0) {
        Py_DECREF(module);
        return NULL;
    }
    return module;
}
