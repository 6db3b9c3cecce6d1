/* estimator._c_spectrum: RoadAhead's compiled spectrum kernels (see common.h for the conventions). */
#include "common.h"

static PyMethodDef methods[] = {
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_c_spectrum", "RoadAhead's compiled spectrum kernels.", -1, methods,
};

PyMODINIT_FUNC PyInit__c_spectrum(void)
{
    return PyModule_Create(&module);
}
