/*
 * Shared declarations of the loomcap._core extension. Each domain file
 * (py_onbody.c, py_offbody.c, ...) exposes one lc_py_add_*() that adds its
 * functions to the module; module.c calls them all.
 *
 * Batch functions return records as a bytes object holding an array of C
 * structs, plus a layout (names, formats, offsets, itemsize) taken from the
 * compiler's own offsetof(), so that Python views them as a numpy structured
 * array without copying and without guessing the padding.
 */
#ifndef LOOMCAP_PYEXT_H
#define LOOMCAP_PYEXT_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stddef.h>

#include "loomcap/status.h"

/** One field of a record layout: numpy format string such as "<u1", "<i2", "<f8", "(3,)<f8". */
typedef struct lc_py_field {
    const char *name;
    const char *format;
    size_t offset;
} lc_py_field;

/** Builds {'names': [...], 'formats': [...], 'offsets': [...], 'itemsize': n}. New reference or NULL. */
PyObject *lc_py_layout(const lc_py_field *fields, size_t count, size_t itemsize);

/** Raises loomcap.errors.DecodeError (decode=1) or EncodeError (decode=0)
 *  with "<what>: <status text>" and returns NULL. */
PyObject *lc_py_raise(lc_status status, int decode, const char *what);

/** The exception classes from loomcap.errors, borrowed references set at import. */
extern PyObject *lc_py_decode_error;
extern PyObject *lc_py_encode_error;

int lc_py_add_onbody(PyObject *module);
int lc_py_add_offbody(PyObject *module);
int lc_py_add_rawlog(PyObject *module);
int lc_py_add_orientation(PyObject *module);
int lc_py_add_bus(PyObject *module);
int lc_py_add_fusion(PyObject *module);
int lc_py_add_smoother(PyObject *module);
int lc_py_add_field(PyObject *module);
int lc_py_add_body(PyObject *module);

/** Acquires obj as a C-contiguous buffer of native float64 holding exactly
 *  `expected` values (any count when expected < 0), read-only or writable.
 *  Returns 0, or -1 with TypeError / ValueError naming `name` set. */
int lc_py_doubles(PyObject *obj, Py_buffer *view, int writable, Py_ssize_t expected, const char *name);

#endif

