/* estimator._c_windows: RoadAhead's compiled windows kernels (see common.h for the conventions). */
#include "common.h"

static PyMethodDef methods[] = {
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_c_windows", "RoadAhead's compiled windows kernels.", -1, methods,
};

PyMODINIT_FUNC PyInit__c_windows(void)
{
    return PyModule_Create(&module);
}
