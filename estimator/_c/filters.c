/* estimator._c_filters: RoadAhead's compiled filters kernels (see common.h for the conventions). */
#include "common.h"

static PyMethodDef methods[] = {
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_c_filters", "RoadAhead's compiled filters kernels.", -1, methods,
};

PyMODINIT_FUNC PyInit__c_filters(void)
{
    return PyModule_Create(&module);
}
