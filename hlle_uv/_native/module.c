/* hlle_uv._native._loops: the extension module that holds hlle-uv's compiled loops.
 *
 * The loops are plain C over raw arrays (common.h); Python calls them
 * through ctypes, which checks every argument's dtype and memory order
 * (numpy's ndpointer) and releases the interpreter lock around the call.
 * This module is how they get into the process: importing it loads the one
 * shared library, and its attribute `loops` maps each C file to its table,
 * {loop name: address}, from which hlle_uv.native makes ctypes functions.
 * No symbol but PyInit__loops is exported (meson.build hides the rest).
 *
 * Only the limited API (3.11) is used, so one wheel serves CPython 3.11 on.
 */
#include <Python.h>

#include "common.h"

/* Every C file of the loops, in meson.build's order. */
#define FILES(X) X(checks) X(hessian) X(interpolate) X(io) X(kernels) X(metrics) \
    X(normalize) X(raster) X(sampling) X(topology)

#define DECLARE(file) extern LOOPS(file);
FILES(DECLARE)
#undef DECLARE

/* {name: address} of one table. */
static PyObject *table_dict(const loop_entry *table) {
    PyObject *dict = PyDict_New();
    if (dict == NULL) return NULL;
    for (const loop_entry *entry = table; entry->name != NULL; entry++) {
        PyObject *address = PyLong_FromVoidPtr((void *)(uintptr_t)entry->address);
        if (address == NULL || PyDict_SetItemString(dict, entry->name, address) < 0) {
            Py_XDECREF(address);
            Py_DECREF(dict);
            return NULL;
        }
        Py_DECREF(address);
    }
    return dict;
}

static int exec_module(PyObject *module) {
    PyObject *loops = PyDict_New();
    if (loops == NULL) return -1;
#define ADD(file)                                                                    \
    {                                                                                \
        PyObject *table = table_dict(hlle_uv_loops_##file);                          \
        if (table == NULL || PyDict_SetItemString(loops, #file, table) < 0) {       \
            Py_XDECREF(table);                                                       \
            Py_DECREF(loops);                                                        \
            return -1;                                                               \
        }                                                                            \
        Py_DECREF(table);                                                            \
    }
    FILES(ADD)
#undef ADD
    int status = PyModule_AddObjectRef(module, "loops", loops);
    Py_DECREF(loops);
    return status;
}

static PyModuleDef_Slot slots[] = {
    {Py_mod_exec, (void *)exec_module},
    {0, NULL},
};

static struct PyModuleDef definition = {
    PyModuleDef_HEAD_INIT,
    .m_name = "hlle_uv._native._loops",
    .m_doc = "hlle-uv's compiled loops: `loops` maps each C file of hlle_uv/native/ to "
             "{loop name: address}, which hlle_uv.native calls through ctypes.",
    .m_size = 0,
    .m_slots = slots,
};

PyMODINIT_FUNC PyInit__loops(void) { return PyModuleDef_Init(&definition); }
