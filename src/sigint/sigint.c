/* Ctrl-C for the pinmpc command, also while C code (a solver, gcc's wait) holds the GIL.
 *
 * SIGINT asks Python for a KeyboardInterrupt (PyErr_SetInterruptEx is async-signal-safe)
 * and arms an alarm: if the command has not ended on its own when it rings (it is disarmed
 * by disarm()), the process writes one line and exits with code 130. Without SA_RESTART,
 * a blocking wait (e.g. for gcc) returns EINTR, so Python notices the interrupt at once.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <signal.h>
#include <string.h>
#include <unistd.h>

static unsigned grace_s = 2;
static volatile sig_atomic_t armed = 0;
static volatile sig_atomic_t received = 0;

static void on_alarm(int sig) {
    static const char msg[] = "pinmpc: interrupted\n";
    (void)sig;
    if (write(2, msg, sizeof msg - 1) < 0) { /* nothing else can be done here */ }
    _exit(130);
}

static void on_sigint(int sig) {
    received = 1;
    PyErr_SetInterruptEx(sig);
    if (!armed) {
        armed = 1;
        alarm(grace_s);
    }
}

static PyObject *install(PyObject *self, PyObject *args) {
    unsigned grace;
    struct sigaction sa;
    (void)self;
    if (!PyArg_ParseTuple(args, "I", &grace)) return NULL;
    grace_s = grace > 0 ? grace : 1;
    memset(&sa, 0, sizeof sa);
    sigemptyset(&sa.sa_mask);
    sa.sa_handler = on_alarm;
    if (sigaction(SIGALRM, &sa, NULL) != 0) return PyErr_SetFromErrno(PyExc_OSError);
    sa.sa_handler = on_sigint;
    if (sigaction(SIGINT, &sa, NULL) != 0) return PyErr_SetFromErrno(PyExc_OSError);
    Py_RETURN_NONE;
}

static PyObject *disarm(PyObject *self, PyObject *unused) {
    (void)self;
    (void)unused;
    alarm(0);
    armed = 0;
    Py_RETURN_NONE;
}

static PyObject *interrupted(PyObject *self, PyObject *unused) {
    (void)self;
    (void)unused;
    return PyBool_FromLong(received);
}

static PyMethodDef methods[] = {
    {"interrupted", interrupted, METH_NOARGS, "interrupted(): whether SIGINT arrived since install()"},
    {"install", install, METH_VARARGS, "install(grace_s): take over SIGINT (see the module's source)"},
    {"disarm", disarm, METH_NOARGS, "disarm(): the command ended on its own, cancel the forced exit"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_sigint", "Ctrl-C that always stops the command.", -1,
                                    methods};

PyMODINIT_FUNC PyInit__sigint(void) { return PyModule_Create(&module); }
