/* CPython binding of the real-time core: actuator_rt._rtcore.
 *
 * One object, Core, owns every struct of the tick (no allocation happens inside a batch).  Its
 * batch methods take contiguous buffers (float64 'd', or uint32 'I' where noted) of one length
 * n and run n ticks in C, writing into caller-provided output buffers: there is no Python call
 * per tick.  actuator_rt/rt.py wraps this with NumPy and named arrays.
 *
 * Loop (when the full tick is built) owns one pt_rt (tracker, player, supervisor, controller)
 * and a plant simulator; its batches run the full tick, closed around the plant (run_sil) or on
 * given sensor readings (run_tick).  Its state persists between calls, so a dry run can call it
 * chunk by chunk.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <string.h>

#include "cut.h"
#include "dry_run.h"
#include "encoder_sim.h"
#include "player.h"
#include "plant.h"
#include "replay.h"
#include "rt_ctrl.h"
#include "rt_sil.h"
#include "rt_tick.h"
#include "spindle_drive.h"
#include "cnc_motion.h"

typedef struct {
    PyObject_HEAD
    rt_ctrl ctrl;
    rt_plant plant;
    int plant_loaded;
} CoreObject;

/* ---- buffers ----------------------------------------------------------------------------- */

typedef struct {
    Py_buffer view;
    int held;
} buf_t;

static void release_all(buf_t *b, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (b[i].held) {
            PyBuffer_Release(&b[i].view);
            b[i].held = 0;
        }
    }
}

/* Borrows obj as a C-contiguous buffer of `code` items ('d' float64, 'I' uint32, 'q' int64);
 * n < 0 sets the length, otherwise it must match. */
static int get_buffer(PyObject *obj, buf_t *b, char code, int writable, Py_ssize_t *n,
                      const char *name)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    Py_ssize_t itemsize = code == 'I' ? 4 : 8;
    const char *what = code == 'd' ? "float64" : code == 'q' ? "int64" : "uint32";
    Py_ssize_t len;
    const char *fmt;
    int format_ok;
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0) {
        PyErr_Format(PyExc_TypeError, "%s: expected a contiguous %s%s buffer", name, what,
                     writable ? " writable" : "");
        return -1;
    }
    b->held = 1;
    fmt = b->view.format ? b->view.format : "B";
    if (fmt[0] == '<' || fmt[0] == '=' || fmt[0] == '@') {
        ++fmt;
    }
    /* int64 is 'l' or 'q' depending on the platform's long */
    format_ok = fmt[1] == '\0' && (fmt[0] == code || (code == 'q' && fmt[0] == 'l'));
    if (b->view.itemsize != itemsize || !format_ok) {
        PyErr_Format(PyExc_TypeError, "%s: expected %s items, got format '%s'", name, what,
                     b->view.format ? b->view.format : "B");
        return -1;
    }
    len = b->view.len / itemsize;
    if (*n < 0) {
        *n = len;
    } else if (len != *n) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd items, got %zd", name, *n, len);
        return -1;
    }
    return 0;
}

static int check_status(rt_status s, const char *what)
{
    switch (s) {
    case RT_OK:
        return 0;
    case RT_ERR_SIZE:
        PyErr_Format(PyExc_ValueError, "%s: block has the wrong length or an order beyond the core's maxima", what);
        return -1;
    case RT_ERR_VALUE:
        PyErr_Format(PyExc_ValueError, "%s: a coefficient is not finite or out of its range", what);
        return -1;
    default:
        PyErr_Format(PyExc_ValueError, "%s: unknown controller kind", what);
        return -1;
    }
}

/* ---- Core -------------------------------------------------------------------------------- */

static int Core_init(CoreObject *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"u_min_v", "u_max_v", NULL};
    double u_min, u_max;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "dd", kwlist, &u_min, &u_max)) {
        return -1;
    }
    if (!(u_min < u_max)) {
        PyErr_SetString(PyExc_ValueError, "u_min_v must be below u_max_v");
        return -1;
    }
    memset(&self->ctrl, 0, sizeof(self->ctrl));
    rt_ctrl_init(&self->ctrl, u_min, u_max);
    memset(&self->plant, 0, sizeof(self->plant));
    self->plant_loaded = 0;
    return 0;
}

static PyObject *load_block(CoreObject *self, PyObject *obj, int which, int kind)
{
    buf_t b = {0};
    Py_ssize_t n = -1;
    rt_status s;
    const char *what = which == 0 ? "feedback" : which == 1 ? "zpetc" : "repetitive";
    if (get_buffer(obj, &b, 'd', 0, &n, what) < 0) {
        release_all(&b, 1);
        return NULL;
    }
    if (which == 0) {
        s = rt_ctrl_load_feedback(&self->ctrl, kind, (const double *)b.view.buf, (size_t)n);
    } else if (which == 1) {
        s = rt_ctrl_load_zpetc(&self->ctrl, (const double *)b.view.buf, (size_t)n);
    } else {
        s = rt_ctrl_load_repetitive(&self->ctrl, (const double *)b.view.buf, (size_t)n);
    }
    release_all(&b, 1);
    if (check_status(s, what) < 0) {
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyObject *Core_load_feedback(CoreObject *self, PyObject *args)
{
    int kind;
    PyObject *obj;
    if (!PyArg_ParseTuple(args, "iO", &kind, &obj)) {
        return NULL;
    }
    return load_block(self, obj, 0, kind);
}

static PyObject *Core_load_zpetc(CoreObject *self, PyObject *obj)
{
    return load_block(self, obj, 1, 0);
}

static PyObject *Core_load_repetitive(CoreObject *self, PyObject *obj)
{
    return load_block(self, obj, 2, 0);
}

static PyObject *Core_set_learning(CoreObject *self, PyObject *obj)
{
    int on = PyObject_IsTrue(obj);
    if (on < 0) {
        return NULL;
    }
    self->ctrl.rep_learning = on;
    Py_RETURN_NONE;
}

static PyObject *Core_reset(CoreObject *self, PyObject *Py_UNUSED(ignored))
{
    rt_ctrl_reset(&self->ctrl);
    if (self->plant_loaded) {
        rt_plant_reset(&self->plant);
    }
    Py_RETURN_NONE;
}

static PyObject *Core_repetitive_table(CoreObject *self, PyObject *Py_UNUSED(ignored))
{
    if (!self->ctrl.rep_on) {
        return PyBytes_FromStringAndSize(NULL, 0);
    }
    return PyBytes_FromStringAndSize((const char *)self->ctrl.rep.table,
                                     (Py_ssize_t)(self->ctrl.rep.n * (int)sizeof(double)));
}

static PyObject *Core_get_info(CoreObject *self, void *Py_UNUSED(closure))
{
    return Py_BuildValue("{s:i,s:i,s:i,s:i,s:d,s:d}", "kind", self->ctrl.kind,
                         "zpetc", self->ctrl.zpetc_on, "repetitive", self->ctrl.rep_on,
                         "preview_ticks", rt_ctrl_preview(&self->ctrl),
                         "u_min_v", self->ctrl.u_min, "u_max_v", self->ctrl.u_max);
}

/* run_controller(r_now, r_ahead, y, phase_rev, rev_per_tick, phase_valid(uint32),
 *                u, r_loop, correction, error): the controller stage over n ticks, open loop. */
static PyObject *Core_run_controller(CoreObject *self, PyObject *args)
{
    PyObject *o[10];
    buf_t b[10];
    Py_ssize_t n = -1, k;
    static const char *names[10] = {"r_now", "r_ahead", "y", "phase_rev", "rev_per_tick",
                                    "phase_valid", "u", "r_loop", "correction", "error"};
    int i;
    const double *r_now, *r_ahead, *y, *ph, *rpt;
    const uint32_t *pv;
    double *u, *rl, *corr, *err;
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "OOOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                          &o[7], &o[8], &o[9])) {
        return NULL;
    }
    for (i = 0; i < 10; ++i) {
        if (get_buffer(o[i], &b[i], i == 5 ? 'I' : 'd', i >= 6, &n, names[i]) < 0) {
            release_all(b, 10);
            return NULL;
        }
    }
    r_now = b[0].view.buf;
    r_ahead = b[1].view.buf;
    y = b[2].view.buf;
    ph = b[3].view.buf;
    rpt = b[4].view.buf;
    pv = b[5].view.buf;
    u = b[6].view.buf;
    rl = b[7].view.buf;
    corr = b[8].view.buf;
    err = b[9].view.buf;
    Py_BEGIN_ALLOW_THREADS
    for (k = 0; k < n; ++k) {
        rt_ctrl_out out;
        rt_ctrl_step(&self->ctrl, r_now[k], r_ahead[k], y[k], ph[k], rpt[k], pv[k] != 0, &out);
        u[k] = out.u;
        rl[k] = out.r_loop;
        corr[k] = out.correction;
        err[k] = out.error;
    }
    Py_END_ALLOW_THREADS
    release_all(b, 10);
    Py_RETURN_NONE;
}

static PyObject *Core_load_plant(CoreObject *self, PyObject *args)
{
    PyObject *obj;
    unsigned long long seed;
    buf_t b = {0};
    Py_ssize_t n = -1;
    rt_status s;
    if (!PyArg_ParseTuple(args, "OK", &obj, &seed)) {
        return NULL;
    }
    if (get_buffer(obj, &b, 'd', 0, &n, "plant") < 0) {
        release_all(&b, 1);
        return NULL;
    }
    s = rt_plant_load(&self->plant, (const double *)b.view.buf, (size_t)n, (uint64_t)seed);
    release_all(&b, 1);
    if (check_status(s, "plant") < 0) {
        return NULL;
    }
    self->plant_loaded = 1;
    Py_RETURN_NONE;
}

/* run_sil(r_now, r_ahead, force_n, phase_rev, rev_per_tick, phase_valid(uint32),
 *         sensor_um, position_um, u, correction, error): controller stage + plant, closed loop. */
static PyObject *Core_run_sil(CoreObject *self, PyObject *args)
{
    enum { NB = 11 };
    PyObject *o[NB];
    buf_t b[NB];
    Py_ssize_t n = -1;
    static const char *names[NB] = {"r_now", "r_ahead", "force_n", "phase_rev", "rev_per_tick",
                                    "phase_valid", "sensor_um", "position_um", "u", "correction",
                                    "error"};
    int i;
    rt_sil_io io;
    memset(b, 0, sizeof(b));
    if (!self->plant_loaded) {
        PyErr_SetString(PyExc_RuntimeError, "run_sil: no plant loaded");
        return NULL;
    }
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                          &o[7], &o[8], &o[9], &o[10])) {
        return NULL;
    }
    for (i = 0; i < NB; ++i) {
        if (get_buffer(o[i], &b[i], i == 5 ? 'I' : 'd', i >= 6, &n, names[i]) < 0) {
            release_all(b, NB);
            return NULL;
        }
    }
    io.r_now = b[0].view.buf;
    io.r_ahead = b[1].view.buf;
    io.force_n = b[2].view.buf;
    io.phase_rev = b[3].view.buf;
    io.rev_per_tick = b[4].view.buf;
    io.phase_valid = b[5].view.buf;
    io.sensor_um = b[6].view.buf;
    io.position_um = b[7].view.buf;
    io.u = b[8].view.buf;
    io.correction = b[9].view.buf;
    io.error = b[10].view.buf;
    Py_BEGIN_ALLOW_THREADS
    rt_sil_run(&self->ctrl, &self->plant, (size_t)n, &io);
    Py_END_ALLOW_THREADS
    release_all(b, NB);
    Py_RETURN_NONE;
}

static PyMethodDef Core_methods[] = {
    {"load_feedback", (PyCFunction)Core_load_feedback, METH_VARARGS,
     "load_feedback(kind, block): install PID (1), RST (2) or state feedback (3) coefficients."},
    {"load_zpetc", (PyCFunction)Core_load_zpetc, METH_O, "load_zpetc(block): install the ZPETC prefilter."},
    {"load_repetitive", (PyCFunction)Core_load_repetitive, METH_O,
     "load_repetitive(block): install the repetitive feedforward (table cleared)."},
    {"set_learning", (PyCFunction)Core_set_learning, METH_O,
     "set_learning(on): let the repetitive table learn (True) or freeze it (False)."},
    {"reset", (PyCFunction)Core_reset, METH_NOARGS, "reset(): zero every state (and the plant)."},
    {"repetitive_table", (PyCFunction)Core_repetitive_table, METH_NOARGS,
     "repetitive_table() -> bytes: the learning table as native float64."},
    {"run_controller", (PyCFunction)Core_run_controller, METH_VARARGS,
     "run_controller(r_now, r_ahead, y, phase_rev, rev_per_tick, phase_valid, u, r_loop, correction, error)"},
    {"load_plant", (PyCFunction)Core_load_plant, METH_VARARGS,
     "load_plant(block, seed): install the plant simulator, noise seeded with seed."},
    {"run_sil", (PyCFunction)Core_run_sil, METH_VARARGS,
     "run_sil(r_now, r_ahead, force_n, phase_rev, rev_per_tick, phase_valid, sensor_um, position_um, u, correction, error)"},
    {NULL, NULL, 0, NULL}
};

static PyGetSetDef Core_getset[] = {
    {"info", (getter)Core_get_info, NULL, "dict: loaded parts and limits", NULL},
    {NULL, NULL, NULL, NULL, NULL}
};

static PyTypeObject CoreType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "actuator_rt._rtcore.Core",
    .tp_basicsize = sizeof(CoreObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Core(u_min_v, u_max_v): the real-time core's state (controllers, plant, tick).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Core_init,
    .tp_methods = Core_methods,
    .tp_getset = Core_getset,
};


/* ---- Loop: the full tick ---------------------------------------------------------------- */

typedef struct {
    PyObject_HEAD
    pt_rt rt;
    rt_plant plant;
    int plant_loaded;
} LoopObject;

/* Borrows every object of args as a buffer: codes[i] 'd' or 'I', those from n_in on writable;
 * all of one length, returned in *n. */
static int get_buffers(PyObject *args, const char *codes, int n_in, const char *const *names,
                       buf_t *b, Py_ssize_t *n)
{
    Py_ssize_t i, count = (Py_ssize_t)strlen(codes);
    if (!PyTuple_Check(args) || PyTuple_GET_SIZE(args) != count) {
        PyErr_Format(PyExc_TypeError, "expected %zd buffers", count);
        return -1;
    }
    *n = -1;
    for (i = 0; i < count; ++i) {
        if (get_buffer(PyTuple_GET_ITEM(args, i), &b[i], codes[i], i >= n_in, n, names[i]) < 0) {
            release_all(b, (int)count);
            return -1;
        }
    }
    return 0;
}

static int Loop_init(LoopObject *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {NULL};
    static const double none[PT_RT_CFG_BLOCK_LEN] = {0};
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "", kwlist)) {
        return -1;
    }
    /* Unconfigured: faulted (config) and safe until configure() succeeds. */
    (void)pt_rt_configure(&self->rt, none, PT_RT_CFG_BLOCK_LEN);
    memset(&self->plant, 0, sizeof(self->plant));
    self->plant_loaded = 0;
    return 0;
}

static PyObject *Loop_configure(LoopObject *self, PyObject *obj)
{
    buf_t b = {0};
    Py_ssize_t n = -1;
    rt_status s;
    if (get_buffer(obj, &b, 'd', 0, &n, "configure") < 0) {
        release_all(&b, 1);
        return NULL;
    }
    s = pt_rt_configure(&self->rt, (const double *)b.view.buf, (size_t)n);
    release_all(&b, 1);
    if (check_status(s, "configure") < 0) {
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyObject *Loop_configure_at(LoopObject *self, PyObject *args)
{
    PyObject *obj;
    double initial_um;
    buf_t b = {0};
    Py_ssize_t n = -1;
    rt_status s;
    if (!PyArg_ParseTuple(args, "Od", &obj, &initial_um)) {
        return NULL;
    }
    if (get_buffer(obj, &b, 'd', 0, &n, "configure") < 0) {
        release_all(&b, 1);
        return NULL;
    }
    s = pt_rt_configure_at(&self->rt, (const double *)b.view.buf, (size_t)n, initial_um);
    release_all(&b, 1);
    if (check_status(s, "configure") < 0) {
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyObject *Loop_set_repetitive_mode(LoopObject *self, PyObject *obj)
{
    long mode = PyLong_AsLong(obj);
    if (PyErr_Occurred()) {
        return NULL;
    }
    if (check_status(pt_rt_set_repetitive_mode(&self->rt, (int)mode), "repetitive mode") < 0) {
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyObject *Loop_set_link_timeout_ticks(LoopObject *self, PyObject *obj)
{
    unsigned long v = PyLong_AsUnsignedLong(obj);
    if (PyErr_Occurred()) {
        return NULL;
    }
    if (v > 0xFFFFFFFFul) {
        PyErr_SetString(PyExc_ValueError, "link timeout: at most 2**32 - 1 ticks");
        return NULL;
    }
    pt_rt_set_link_timeout_ticks(&self->rt, (uint32_t)v);
    Py_RETURN_NONE;
}

static PyObject *Loop_load(LoopObject *self, PyObject *obj, int which, int kind)
{
    buf_t b = {0};
    Py_ssize_t n = -1;
    rt_status s;
    const char *what = which == 0 ? "feedback" : which == 1 ? "zpetc" : "repetitive";
    if (get_buffer(obj, &b, 'd', 0, &n, what) < 0) {
        release_all(&b, 1);
        return NULL;
    }
    if (which == 0) {
        s = pt_rt_load_feedback(&self->rt, kind, (const double *)b.view.buf, (size_t)n);
    } else if (which == 1) {
        s = pt_rt_load_zpetc(&self->rt, (const double *)b.view.buf, (size_t)n);
    } else {
        s = pt_rt_load_repetitive(&self->rt, (const double *)b.view.buf, (size_t)n);
    }
    release_all(&b, 1);
    if (check_status(s, what) < 0) {
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyObject *Loop_load_feedback(LoopObject *self, PyObject *args)
{
    int kind;
    PyObject *obj;
    if (!PyArg_ParseTuple(args, "iO", &kind, &obj)) {
        return NULL;
    }
    return Loop_load(self, obj, 0, kind);
}

static PyObject *Loop_load_zpetc(LoopObject *self, PyObject *obj)
{
    return Loop_load(self, obj, 1, 0);
}

static PyObject *Loop_load_repetitive(LoopObject *self, PyObject *obj)
{
    return Loop_load(self, obj, 2, 0);
}

static PyObject *Loop_set_learning(LoopObject *self, PyObject *obj)
{
    int on = PyObject_IsTrue(obj);
    if (on < 0) {
        return NULL;
    }
    self->rt.ctrl.rep_learning = on;
    Py_RETURN_NONE;
}

static PyObject *Loop_load_plant(LoopObject *self, PyObject *args)
{
    PyObject *obj;
    unsigned long long seed;
    buf_t b = {0};
    Py_ssize_t n = -1;
    rt_status s;
    if (!PyArg_ParseTuple(args, "OK", &obj, &seed)) {
        return NULL;
    }
    if (get_buffer(obj, &b, 'd', 0, &n, "plant") < 0) {
        release_all(&b, 1);
        return NULL;
    }
    s = rt_plant_load(&self->plant, (const double *)b.view.buf, (size_t)n, (uint64_t)seed);
    release_all(&b, 1);
    if (check_status(s, "plant") < 0) {
        return NULL;
    }
    self->plant_loaded = 1;
    Py_RETURN_NONE;
}

static PyObject *Loop_load_schedule(LoopObject *self, PyObject *obj)
{
    Py_buffer v;
    int st;
    if (PyObject_GetBuffer(obj, &v, PyBUF_SIMPLE) < 0) {
        return NULL;
    }
    st = pt_rt_load_schedule(&self->rt, (const uint8_t *)v.buf, (size_t)v.len);
    PyBuffer_Release(&v);
    return PyLong_FromLong(st);
}

static PyObject *Loop_clear_faults(LoopObject *self, PyObject *Py_UNUSED(ignored))
{
    pt_rt_clear_faults(&self->rt);
    Py_RETURN_NONE;
}

static PyObject *Loop_repetitive_table(LoopObject *self, PyObject *Py_UNUSED(ignored))
{
    if (!self->rt.ctrl.rep_on) {
        return PyBytes_FromStringAndSize(NULL, 0);
    }
    return PyBytes_FromStringAndSize((const char *)self->rt.ctrl.rep.table,
                                     (Py_ssize_t)(self->rt.ctrl.rep.n * (int)sizeof(double)));
}

enum { LOOP_NOUT_D = 10, LOOP_NOUT_I = 6 };
static const char *const loop_out_names[LOOP_NOUT_D + LOOP_NOUT_I] = {
    "u_v", "position_um", "sensor_um", "setpoint_um", "request_um", "phase_rev", "speed_rps",
    "current_a", "correction", "error_um", "fault", "fault_mask", "done", "op_index",
    "op_state", "safe_state"};

static void loop_outputs(buf_t *b, pt_rt_io *io)
{
    io->u_v = b[0].view.buf;
    io->position_um = b[1].view.buf;
    io->sensor_out_um = b[2].view.buf;
    io->setpoint_um = b[3].view.buf;
    io->request_um = b[4].view.buf;
    io->phase_rev = b[5].view.buf;
    io->speed_rps = b[6].view.buf;
    io->current_a = b[7].view.buf;
    io->correction = b[8].view.buf;
    io->error_um = b[9].view.buf;
    io->fault = b[10].view.buf;
    io->fault_mask = b[11].view.buf;
    io->done = b[12].view.buf;
    io->op_index = b[13].view.buf;
    io->op_state = b[14].view.buf;
    io->safe_state = b[15].view.buf;
}

/* run_sil / run_tick: 10 inputs, then the 16 outputs of loop_out_names. */
static PyObject *Loop_run(LoopObject *self, PyObject *args, int sil)
{
    enum { NIN = 10, NB = NIN + LOOP_NOUT_D + LOOP_NOUT_I };
    static const char *names_sil[NB], *names_tick[NB];
    static const char *const in_sil[NIN] = {"encoder_count", "index_latch", "index_serial",
        "cnc_sync_index", "estop", "ticks_since_host_msg", "deadline_overrun", "host_abort",
        "sensor_fault", "force_n"};
    static const char *const in_tick[NIN] = {"encoder_count", "index_latch", "index_serial",
        "cnc_sync_index", "estop", "ticks_since_host_msg", "deadline_overrun", "host_abort",
        "sensor_in_range", "sensor_um"};
    const char *codes = "IIIIIIIIId" "dddddddddd" "IIIIII";
    buf_t b[NB];
    Py_ssize_t n;
    pt_rt_io io;
    int i;
    const char **names = sil ? names_sil : names_tick;
    for (i = 0; i < NB; ++i) {
        names[i] = i < NIN ? (sil ? in_sil[i] : in_tick[i]) : loop_out_names[i - NIN];
    }
    memset(b, 0, sizeof(b));
    memset(&io, 0, sizeof(io));
    if (sil && !self->plant_loaded) {
        PyErr_SetString(PyExc_RuntimeError, "run_sil: no plant loaded");
        return NULL;
    }
    if (get_buffers(args, codes, NIN, names, b, &n) < 0) {
        return NULL;
    }
    io.encoder_count = b[0].view.buf;
    io.index_latch = b[1].view.buf;
    io.index_serial = b[2].view.buf;
    io.cnc_sync_index = b[3].view.buf;
    io.estop = b[4].view.buf;
    io.ticks_since_host_msg = b[5].view.buf;
    io.deadline_overrun = b[6].view.buf;
    io.host_abort = b[7].view.buf;
    if (sil) {
        io.sensor_fault = b[8].view.buf;
        io.force_n = b[9].view.buf;
    } else {
        io.sensor_in_range = b[8].view.buf;
        io.sensor_um = b[9].view.buf;
    }
    loop_outputs(b + NIN, &io);
    if (!sil) {
        io.position_um = NULL;
    }
    Py_BEGIN_ALLOW_THREADS
    if (sil) {
        pt_rt_sil_run(&self->rt, &self->plant, (size_t)n, &io);
    } else {
        pt_rt_run(&self->rt, (size_t)n, &io);
    }
    Py_END_ALLOW_THREADS
    release_all(b, NB);
    Py_RETURN_NONE;
}

static PyObject *Loop_run_sil(LoopObject *self, PyObject *args)
{
    return Loop_run(self, args, 1);
}

static PyObject *Loop_run_tick(LoopObject *self, PyObject *args)
{
    return Loop_run(self, args, 0);
}

/* ---- named buffers ------------------------------------------------------------------------
 * The batch functions over arrays (Loop.run_dry, Player.run, Cut.run) take one dict of named
 * buffers; the names, types and the io-struct member of each are declared once, in the tables
 * below.  An unknown name is an error, a missing optional one is NULL (not recorded). */

typedef struct {
    const char *name;
    char code;        /* 'd' float64, 'I' uint32 */
    int output;       /* written by the batch */
    int required;
    size_t offset;    /* of the pointer member in the io struct */
} field_t;

static int bind_fields(PyObject *arrays, const field_t *f, int nf, buf_t *b, void *io,
                       Py_ssize_t *n, const char *what)
{
    PyObject *key, *value;
    Py_ssize_t pos = 0;
    int i;
    if (!PyDict_Check(arrays)) {
        PyErr_Format(PyExc_TypeError, "%s: expected a dict of named arrays", what);
        return -1;
    }
    while (PyDict_Next(arrays, &pos, &key, &value)) {
        const char *k = PyUnicode_Check(key) ? PyUnicode_AsUTF8(key) : NULL;
        int known = 0;
        for (i = 0; k != NULL && i < nf; ++i) {
            known |= strcmp(k, f[i].name) == 0;
        }
        if (!known) {
            PyErr_Format(PyExc_TypeError, "%s: unknown array %R", what, key);
            return -1;
        }
    }
    for (i = 0; i < nf; ++i) {
        PyObject *obj = PyDict_GetItemString(arrays, f[i].name);
        void *ptr = NULL;
        if (obj == NULL || obj == Py_None) {
            if (f[i].required) {
                PyErr_Format(PyExc_TypeError, "%s: the array '%s' is required", what, f[i].name);
                release_all(b, nf);
                return -1;
            }
        } else {
            if (get_buffer(obj, &b[i], f[i].code, f[i].output, n, f[i].name) < 0) {
                release_all(b, nf);
                return -1;
            }
            ptr = b[i].view.buf;
        }
        memcpy((char *)io + f[i].offset, &ptr, sizeof ptr);
    }
    if (*n < 0) {
        *n = 0;
    }
    return 0;
}

/* A tuple of names from a table of field_t (the layouts exported to Python). */
static PyObject *field_names(const field_t *f, int nf)
{
    PyObject *t = PyTuple_New(nf);
    int i;
    for (i = 0; t != NULL && i < nf; ++i) {
        PyObject *s = PyUnicode_FromString(f[i].name);
        if (s == NULL) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, i, s);
    }
    return t;
}

#define IN_D(st, m, req) {#m, 'd', 0, req, offsetof(st, m)}
#define IN_I(st, m, req) {#m, 'I', 0, req, offsetof(st, m)}
#define OUT_D(st, m) {#m, 'd', 1, 0, offsetof(st, m)}
#define OUT_I(st, m) {#m, 'I', 1, 0, offsetof(st, m)}

static const field_t dry_fields[] = {
    IN_I(pt_dry_io, encoder_count, 1), IN_I(pt_dry_io, index_latch, 1),
    IN_I(pt_dry_io, index_serial, 1), IN_I(pt_dry_io, cnc_sync_index, 1),
    IN_I(pt_dry_io, estop, 0), IN_D(pt_dry_io, angle_rev, 1), IN_D(pt_dry_io, x_mm, 1),
    IN_D(pt_dry_io, z_mm, 1), IN_D(pt_dry_io, lon_feed_mm_per_rev, 1),
    OUT_D(pt_dry_io, u_v), OUT_D(pt_dry_io, position_um), OUT_D(pt_dry_io, sensor_um),
    OUT_D(pt_dry_io, request_um), OUT_D(pt_dry_io, setpoint_um), OUT_D(pt_dry_io, phase_rev),
    OUT_D(pt_dry_io, speed_rps), OUT_D(pt_dry_io, current_a), OUT_D(pt_dry_io, correction),
    OUT_D(pt_dry_io, error_um), OUT_D(pt_dry_io, force_n), OUT_D(pt_dry_io, tangential_n),
    OUT_D(pt_dry_io, chip_um), OUT_D(pt_dry_io, gain),
    OUT_I(pt_dry_io, fault), OUT_I(pt_dry_io, fault_mask), OUT_I(pt_dry_io, done),
    OUT_I(pt_dry_io, op_index), OUT_I(pt_dry_io, op_state), OUT_I(pt_dry_io, active),
    OUT_I(pt_dry_io, limited)};
#define N_DRY ((int)(sizeof dry_fields / sizeof dry_fields[0]))

static const field_t player_fields[] = {
    IN_D(pt_player_io, phase_rev, 1), IN_D(pt_player_io, speed_rps, 1), IN_D(pt_player_io, t_s, 1),
    IN_I(pt_player_io, cnc_sync_index, 1), IN_I(pt_player_io, phase_valid, 1),
    IN_D(pt_player_io, z_mm, 0),
    OUT_D(pt_player_io, setpoint_um), OUT_D(pt_player_io, base_um),
    OUT_D(pt_player_io, profile_um), OUT_D(pt_player_io, gain), OUT_I(pt_player_io, op_index),
    OUT_I(pt_player_io, op_state), OUT_I(pt_player_io, done), OUT_I(pt_player_io, active)};
#define N_PLAYER ((int)(sizeof player_fields / sizeof player_fields[0]))

/* Per-tick arrays of Cut.run (the surface model on its own: spindle_sync.surface). */
typedef struct {
    const double *angle_rev, *tool_radius_mm, *z_mm, *lon_feed_mm_per_rev;
    double *chip_um, *width_mm, *depth_um, *feed_n, *tangential_n;
} cut_io;

static const field_t cut_fields[] = {
    IN_D(cut_io, angle_rev, 1), IN_D(cut_io, tool_radius_mm, 1), IN_D(cut_io, z_mm, 1),
    IN_D(cut_io, lon_feed_mm_per_rev, 0), OUT_D(cut_io, chip_um), OUT_D(cut_io, width_mm),
    OUT_D(cut_io, depth_um), OUT_D(cut_io, feed_n), OUT_D(cut_io, tangential_n)};
#define N_CUT ((int)(sizeof cut_fields / sizeof cut_fields[0]))

/* ---- Cut: the workpiece grid and the force model ----------------------------------------- */

typedef struct {
    PyObject_HEAD
    pt_cut cut;
    buf_t grid[4];     /* r_mm, before_pass_mm, last_pass, lead_top_mm: held for the Cut's life */
    int ready;
} CutObject;

static void Cut_dealloc(CutObject *self)
{
    release_all(self->grid, 4);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int Cut_init(CutObject *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"block", "r_mm", "before_pass_mm", "last_pass", "lead_top_mm", NULL};
    PyObject *obj[5];
    buf_t blk = {0};
    Py_ssize_t n = -1, cells = -1, bins = -1;
    rt_status s;
    release_all(self->grid, 4);
    self->ready = 0;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOOO", kwlist, &obj[0], &obj[1], &obj[2],
                                     &obj[3], &obj[4])) {
        return -1;
    }
    if (get_buffer(obj[0], &blk, 'd', 0, &n, "block") < 0
        || get_buffer(obj[1], &self->grid[0], 'd', 1, &cells, "r_mm") < 0
        || get_buffer(obj[2], &self->grid[1], 'd', 1, &cells, "before_pass_mm") < 0
        || get_buffer(obj[3], &self->grid[2], 'q', 1, &cells, "last_pass") < 0
        || get_buffer(obj[4], &self->grid[3], 'd', 1, &bins, "lead_top_mm") < 0) {
        release_all(&blk, 1);
        release_all(self->grid, 4);
        return -1;
    }
    s = pt_cut_init(&self->cut, (const double *)blk.view.buf, (size_t)n,
                    self->grid[0].view.buf, self->grid[1].view.buf, self->grid[2].view.buf,
                    self->grid[3].view.buf);
    release_all(&blk, 1);
    if (s == RT_OK && ((Py_ssize_t)self->cut.bins * (Py_ssize_t)self->cut.stations != cells
                       || (Py_ssize_t)self->cut.bins != bins)) {
        PyErr_SetString(PyExc_ValueError, "cut: the grid arrays do not match bins_per_rev x n_stations");
        release_all(self->grid, 4);
        return -1;
    }
    if (check_status(s, "cut") < 0) {
        release_all(self->grid, 4);
        return -1;
    }
    self->ready = 1;
    return 0;
}

static int cut_ready(CutObject *self)
{
    if (!self->ready) {
        PyErr_SetString(PyExc_RuntimeError, "cut: not initialised");
        return 0;
    }
    return 1;
}

static PyObject *Cut_run(CutObject *self, PyObject *arrays)
{
    buf_t b[N_CUT];
    cut_io io;
    Py_ssize_t n = -1, k;
    if (!cut_ready(self)) {
        return NULL;
    }
    memset(b, 0, sizeof b);
    if (bind_fields(arrays, cut_fields, N_CUT, b, &io, &n, "Cut.run") < 0) {
        return NULL;
    }
    Py_BEGIN_ALLOW_THREADS
    for (k = 0; k < n; ++k) {
        pt_cut_out o;
        const double f = io.lon_feed_mm_per_rev ? io.lon_feed_mm_per_rev[k] : 0.0;
        pt_cut_tick(&self->cut, io.angle_rev[k], io.tool_radius_mm[k], io.z_mm[k],
                    f > 0.0 ? 1 : (f < 0.0 ? -1 : 0), f < 0.0 ? -f : f, &o);
        if (io.chip_um) io.chip_um[k] = o.chip_um;
        if (io.width_mm) io.width_mm[k] = o.width_mm;
        if (io.depth_um) io.depth_um[k] = o.depth_um;
        if (io.feed_n) io.feed_n[k] = o.feed_n;
        if (io.tangential_n) io.tangential_n[k] = o.tangential_n;
    }
    Py_END_ALLOW_THREADS
    release_all(b, N_CUT);
    Py_RETURN_NONE;
}

static PyObject *Cut_break_path(CutObject *self, PyObject *Py_UNUSED(ignored))
{
    if (!cut_ready(self)) {
        return NULL;
    }
    pt_cut_break_path(&self->cut);
    Py_RETURN_NONE;
}

/* (lo, hi) stations cut since the last call, and the range restarts. */
static PyObject *Cut_take_touched(CutObject *self, PyObject *Py_UNUSED(ignored))
{
    PyObject *r;
    if (!cut_ready(self)) {
        return NULL;
    }
    r = Py_BuildValue("(II)", self->cut.touched_lo, self->cut.touched_hi);
    pt_cut_touched_reset(&self->cut);
    return r;
}

static PyMethodDef Cut_methods[] = {
    {"run", (PyCFunction)Cut_run, METH_O,
     "run(arrays): cut tick by tick; inputs angle_rev, tool_radius_mm, z_mm "
     "[, lon_feed_mm_per_rev], outputs chip_um, width_mm, depth_um, feed_n, tangential_n."},
    {"break_path", (PyCFunction)Cut_break_path, METH_NOARGS,
     "break_path(): the next tick starts a new path (nothing swept before it)."},
    {"take_touched", (PyCFunction)Cut_take_touched, METH_NOARGS,
     "take_touched() -> (lo, hi): stations cut since the last call."},
    {NULL, NULL, 0, NULL}
};

static PyTypeObject CutType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "actuator_rt._rtcore.Cut",
    .tp_basicsize = sizeof(CutObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Cut(block, r_mm, before_pass_mm, last_pass, lead_top_mm): the workpiece grid "
              "(arrays held, cut in place) and the cutting force (csrc/cut.h).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Cut_init,
    .tp_dealloc = (destructor)Cut_dealloc,
    .tp_methods = Cut_methods,
};

/* ---- Player: the schedule player on its own (csrc/player.h) ------------------------------ */

typedef struct {
    PyObject_HEAD
    pt_schedule schedule;
    pt_player player;
} PlayerObject;

static int Player_init(PlayerObject *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "", kwlist)) {
        return -1;
    }
    self->schedule.n_ops = 0u;
    (void)pt_player_init(&self->player, &self->schedule, 0.0);
    return 0;
}

static PyObject *Player_load(PlayerObject *self, PyObject *args)
{
    Py_buffer v;
    double initial_um;
    int st;
    if (!PyArg_ParseTuple(args, "y*d", &v, &initial_um)) {
        return NULL;
    }
    st = pt_schedule_unpack(&self->schedule, (const uint8_t *)v.buf, (size_t)v.len);
    PyBuffer_Release(&v);
    if (st != PT_SCHED_OK) {
        self->schedule.n_ops = 0u;
        (void)pt_player_init(&self->player, &self->schedule, 0.0);
        return PyLong_FromLong(st);
    }
    return PyLong_FromLong(pt_player_init(&self->player, &self->schedule, initial_um));
}

static PyObject *Player_run(PlayerObject *self, PyObject *arrays)
{
    buf_t b[N_PLAYER];
    pt_player_io io;
    Py_ssize_t n = -1;
    memset(b, 0, sizeof b);
    if (bind_fields(arrays, player_fields, N_PLAYER, b, &io, &n, "Player.run") < 0) {
        return NULL;
    }
    Py_BEGIN_ALLOW_THREADS
    pt_player_run(&self->player, &self->schedule, (size_t)n, &io);
    Py_END_ALLOW_THREADS
    release_all(b, N_PLAYER);
    Py_RETURN_NONE;
}

static PyObject *Player_copy(PlayerObject *self, PyObject *Py_UNUSED(ignored))
{
    PlayerObject *c = PyObject_New(PlayerObject, Py_TYPE(self));
    if (c == NULL) {
        return NULL;
    }
    memcpy(&c->schedule, &self->schedule, sizeof c->schedule);
    memcpy(&c->player, &self->player, sizeof c->player);
    return (PyObject *)c;
}

static PyObject *Player_get_state(PlayerObject *self, void *Py_UNUSED(closure))
{
    const pt_player *p = &self->player;
    return Py_BuildValue("{s:I,s:i,s:d,s:d,s:i,s:I,s:i}", "op_index", (unsigned int)p->op,
                         "op_state", p->state, "base_um", p->base_um, "gain", p->gain,
                         "profile_on", p->profile_on, "n_ops", (unsigned int)self->schedule.n_ops,
                         "status", p->status);
}

static PyMethodDef Player_methods[] = {
    {"load", (PyCFunction)Player_load, METH_VARARGS,
     "load(packed, initial_um) -> status: a packed PhaseSchedule, the player at op 0."},
    {"run", (PyCFunction)Player_run, METH_O,
     "run(arrays): inputs phase_rev, speed_rps, t_s, cnc_sync_index, phase_valid, z_mm (optional); outputs "
     "setpoint_um, base_um, profile_um, gain, op_index, op_state, done, active."},
    {"copy", (PyCFunction)Player_copy, METH_NOARGS, "copy() -> Player: the same state (memcpy)."},
    {NULL, NULL, 0, NULL}
};

static PyGetSetDef Player_getset[] = {
    {"state", (getter)Player_get_state, NULL, "dict: the player's present state", NULL},
    {NULL, NULL, NULL, NULL, NULL}
};

static PyTypeObject PlayerType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "actuator_rt._rtcore.Player",
    .tp_basicsize = sizeof(PlayerObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Player(): the C schedule player (pt_player) with its schedule.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Player_init,
    .tp_methods = Player_methods,
    .tp_getset = Player_getset,
};

/* ---- Loop: copy and the dry-run batch ----------------------------------------------------- */

static PyObject *Loop_copy(LoopObject *self, PyObject *Py_UNUSED(ignored))
{
    LoopObject *c = PyObject_New(LoopObject, Py_TYPE(self));
    if (c == NULL) {
        return NULL;
    }
    memcpy(&c->rt, &self->rt, sizeof c->rt);
    memcpy(&c->plant, &self->plant, sizeof c->plant);
    c->plant_loaded = self->plant_loaded;
    return (PyObject *)c;
}

static PyObject *Loop_run_dry(LoopObject *self, PyObject *args)
{
    PyObject *cut_obj, *arrays;
    unsigned int stop = 0u;
    buf_t b[N_DRY];
    pt_dry_io io;
    Py_ssize_t n = -1;
    size_t ran;
    pt_cut *cut = NULL;
    if (!PyArg_ParseTuple(args, "OO|I", &cut_obj, &arrays, &stop)) {
        return NULL;
    }
    if (!self->plant_loaded) {
        PyErr_SetString(PyExc_RuntimeError, "run_dry: no plant loaded");
        return NULL;
    }
    if (cut_obj != Py_None) {
        if (!PyObject_TypeCheck(cut_obj, &CutType)) {
            PyErr_SetString(PyExc_TypeError, "run_dry: cut must be a Cut or None");
            return NULL;
        }
        if (!cut_ready((CutObject *)cut_obj)) {
            return NULL;
        }
        cut = &((CutObject *)cut_obj)->cut;
    }
    memset(b, 0, sizeof b);
    if (bind_fields(arrays, dry_fields, N_DRY, b, &io, &n, "Loop.run_dry") < 0) {
        return NULL;
    }
    Py_BEGIN_ALLOW_THREADS
    ran = pt_dry_run(&self->rt, &self->plant, cut, (size_t)n, &io, stop);
    Py_END_ALLOW_THREADS
    release_all(b, N_DRY);
    return PyLong_FromSize_t(ran);
}

/* ---- layouts: the names of every C layout Python builds or reads ---------------------------- */

static int add_names(PyObject *d, const char *key, const char *const *names, int n)
{
    PyObject *t = PyTuple_New(n);
    int i;
    if (t == NULL) {
        return -1;
    }
    for (i = 0; i < n; ++i) {
        PyObject *s = PyUnicode_FromString(names[i]);
        if (s == NULL) {
            Py_DECREF(t);
            return -1;
        }
        PyTuple_SET_ITEM(t, i, s);
    }
    i = PyDict_SetItemString(d, key, t);
    Py_DECREF(t);
    return i;
}

static int add_field_names(PyObject *d, const char *key, const field_t *f, int nf)
{
    PyObject *t = field_names(f, nf);
    int r;
    if (t == NULL) {
        return -1;
    }
    r = PyDict_SetItemString(d, key, t);
    Py_DECREF(t);
    return r;
}

/* LAYOUT["telemetry_flags"] lists the bits in order: a compile error if they move */
typedef char pt_telemetry_flags_in_bit_order[(PT_TLM_FLAG_HOMED == 1u
    && PT_TLM_FLAG_SENSOR_IN_RANGE == 2u && PT_TLM_FLAG_DONE == 4u) ? 1 : -1];

static PyObject *make_layout(void)
{
#define NAME_OF(id, name) #name,
    static const char *const cfg[] = {PT_RT_CFG_FIELDS(NAME_OF)};
    static const char *const plant[] = {RT_PLANT_FIELDS(NAME_OF)};
    static const char *const cut[] = {PT_CUT_CFG_FIELDS(NAME_OF)};
#undef NAME_OF
    static const char *const op_fields[] = {"kind", "sync_index", "align_index", "lobes",
        "target_um", "ramp_revs", "amplitude_pp_um", "phase_deg", "rate_um_per_s", "timeout_s"};
    static const char *const op_states[] = {"pending", "armed", "running"};
    static const char *const safe_states[] = {"run", "hold", "retract", "safe"};
    static const char *const limit_bits[] = {"voltage", "current"};
    /* bit k of the flags byte is 1u << k: the names in bit order (checked above) */
    static const char *const telemetry_flags[] = {"homed", "sensor_in_range", "done"};
    /* the replay files of the daemon's sim backend (replay.h): field names and types */
#define REPLAY_NAME(name, type) #name,
#define REPLAY_TYPE(name, type) #type,
    static const char *const replay_in[] = {PT_REPLAY_IN_FIELDS(REPLAY_NAME)};
    static const char *const replay_in_types[] = {PT_REPLAY_IN_FIELDS(REPLAY_TYPE)};
    static const char *const replay_out[] = {PT_REPLAY_OUT_FIELDS(REPLAY_NAME)};
    static const char *const replay_out_types[] = {PT_REPLAY_OUT_FIELDS(REPLAY_TYPE)};
#undef REPLAY_NAME
#undef REPLAY_TYPE
#define N_REPLAY_IN ((int)(sizeof replay_in / sizeof replay_in[0]))
#define N_REPLAY_OUT ((int)(sizeof replay_out / sizeof replay_out[0]))
    const char *faults[PT_RT_FAULT_COUNT];
    int n_chunk = 0;
    PyObject *d;
    while (pt_dry_chunk_outputs[n_chunk] != NULL) {
        ++n_chunk;
    }
    d = PyDict_New();
    int i;
    for (i = 0; i < PT_RT_FAULT_COUNT; ++i) {
        faults[i] = pt_rt_fault_name(i);
    }
    if (d == NULL || add_names(d, "config", cfg, PT_RT_CFG_BLOCK_LEN) < 0
        || add_names(d, "plant", plant, RT_PLANT_BLOCK_LEN) < 0
        || add_names(d, "cut", cut, PT_CUT_CFG_BLOCK_LEN) < 0
        || add_names(d, "op_record", op_fields, (int)(sizeof op_fields / sizeof op_fields[0])) < 0
        || add_names(d, "op_states", op_states, 3) < 0
        || add_names(d, "safe_states", safe_states, 4) < 0
        || add_names(d, "limit_bits", limit_bits, 2) < 0
        || add_names(d, "telemetry_flags", telemetry_flags, 3) < 0
        || add_names(d, "faults", faults, PT_RT_FAULT_COUNT) < 0
        || add_field_names(d, "dry_arrays", dry_fields, N_DRY) < 0
        || add_names(d, "dry_chunk_outputs", pt_dry_chunk_outputs, n_chunk) < 0
        || add_field_names(d, "player_arrays", player_fields, N_PLAYER) < 0
        || add_field_names(d, "cut_arrays", cut_fields, N_CUT) < 0
        || add_names(d, "replay_in", replay_in, N_REPLAY_IN) < 0
        || add_names(d, "replay_in_types", replay_in_types, N_REPLAY_IN) < 0
        || add_names(d, "replay_out", replay_out, N_REPLAY_OUT) < 0
        || add_names(d, "replay_out_types", replay_out_types, N_REPLAY_OUT) < 0) {
        Py_XDECREF(d);
        return NULL;
    }
    return d;
}

static PyObject *Loop_get_status(LoopObject *self, void *Py_UNUSED(closure))
{
    const pt_rt *r = &self->rt;
    return Py_BuildValue(
        "{s:i,s:K,s:i,s:s,s:I,s:i,s:i,s:i,s:d,s:d,s:I,s:I,s:i,s:d,s:d,s:K,s:K,s:I,s:i,s:i,s:i,s:I,s:i}",
        "configured", r->configured, "tick", (unsigned long long)r->tick,
        "fault", pt_rt_fault(r), "fault_name", pt_rt_fault_name(pt_rt_fault(r)),
        "fault_mask", (unsigned int)r->supervisor.fault_mask, "safe_state", r->supervisor.state,
        "homed", r->tracker.homed, "tracker_fault", r->tracker.fault,
        "phase_rev", pt_tracker_phase_rev(&r->tracker), "speed_rps", pt_tracker_speed_rps(&r->tracker),
        "index_count", (unsigned int)r->tracker.index_count,
        "op_index", (unsigned int)r->player.op, "op_state", r->player.state,
        "setpoint_um", pt_supervisor_setpoint_um(&r->supervisor), "last_u_v", r->last_u_v,
        "faulted_ticks", (unsigned long long)r->faulted_ticks,
        "overruns", (unsigned long long)r->overruns, "fault_trips", (unsigned int)r->fault_trips,
        "kind", r->ctrl.kind, "zpetc", r->ctrl.zpetc_on, "repetitive", r->ctrl.rep_on,
        "n_ops", (unsigned int)r->schedule.n_ops, "schedule_error", r->player.status);
}

static PyMethodDef Loop_methods[] = {
    {"configure", (PyCFunction)Loop_configure, METH_O,
     "configure(block): the whole loop from its configuration block (controllers unloaded)."},
    {"configure_at", (PyCFunction)Loop_configure_at, METH_VARARGS,
     "configure_at(block, initial_um): as configure, the set-point starting at initial_um."},
    {"set_repetitive_mode", (PyCFunction)Loop_set_repetitive_mode, METH_O,
     "set_repetitive_mode(mode): 0 learn always, 1 only while a profile is on."},
    {"set_link_timeout_ticks", (PyCFunction)Loop_set_link_timeout_ticks, METH_O,
     "set_link_timeout_ticks(n): host silence that trips link_silence, ticks (0 = off)."},
    {"load_feedback", (PyCFunction)Loop_load_feedback, METH_VARARGS,
     "load_feedback(kind, block): PID (1), RST (2) or state feedback (3) coefficients."},
    {"load_zpetc", (PyCFunction)Loop_load_zpetc, METH_O, "load_zpetc(block)"},
    {"load_repetitive", (PyCFunction)Loop_load_repetitive, METH_O, "load_repetitive(block)"},
    {"set_learning", (PyCFunction)Loop_set_learning, METH_O, "set_learning(on)"},
    {"load_plant", (PyCFunction)Loop_load_plant, METH_VARARGS, "load_plant(block, seed)"},
    {"load_schedule", (PyCFunction)Loop_load_schedule, METH_O,
     "load_schedule(packed) -> status: a packed PhaseSchedule (0 = accepted)."},
    {"clear_faults", (PyCFunction)Loop_clear_faults, METH_NOARGS,
     "clear_faults(): clear the latches, hold the present set-point on an empty schedule."},
    {"repetitive_table", (PyCFunction)Loop_repetitive_table, METH_NOARGS,
     "repetitive_table() -> bytes"},
    {"run_sil", (PyCFunction)Loop_run_sil, METH_VARARGS,
     "run_sil(encoder_count, index_latch, index_serial, cnc_sync_index, estop, "
     "ticks_since_host_msg, deadline_overrun, host_abort, sensor_fault, force_n, <16 outputs>)"},
    {"copy", (PyCFunction)Loop_copy, METH_NOARGS,
     "copy() -> Loop: the same loop and plant state (memcpy), to look ahead without touching it."},
    {"run_dry", (PyCFunction)Loop_run_dry, METH_VARARGS,
     "run_dry(cut, arrays, stop=0) -> ticks run: the dry run's batch (csrc/dry_run.h); arrays "
     "named as in LAYOUT['dry_arrays'], stop a mask of DRY_STOP_NEW_OP, DRY_STOP_DONE."},
    {"run_tick", (PyCFunction)Loop_run_tick, METH_VARARGS,
     "run_tick(encoder_count, index_latch, index_serial, cnc_sync_index, estop, "
     "ticks_since_host_msg, deadline_overrun, host_abort, sensor_in_range, sensor_um, "
     "<16 outputs>)"},
    {NULL, NULL, 0, NULL}
};

static PyGetSetDef Loop_getset[] = {
    {"status", (getter)Loop_get_status, NULL, "dict: the loop's state and counters", NULL},
    {NULL, NULL, NULL, NULL, NULL}
};

static PyTypeObject LoopType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "actuator_rt._rtcore.Loop",
    .tp_basicsize = sizeof(LoopObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Loop(): the full real-time tick (tracker, player, supervisor, controller) and a plant.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Loop_init,
    .tp_methods = Loop_methods,
    .tp_getset = Loop_getset,
};

/* ---- profile series: the player's evaluator over arrays (csrc/player.h) ------------------ */

static PyObject *profile_series_eval(PyObject *Py_UNUSED(module), PyObject *args)
{
    buf_t b[4];
    Py_ssize_t n_blk = -1, n = -1;
    PyObject *blk, *theta, *z, *out;
    const double *block, *th, *zz;
    double *o;
    Py_ssize_t k;
    memset(b, 0, sizeof b);
    if (!PyArg_ParseTuple(args, "OOOO", &blk, &theta, &z, &out)) {
        return NULL;
    }
    if (get_buffer(blk, &b[0], 'd', 0, &n_blk, "block") < 0 || get_buffer(theta, &b[1], 'd', 0, &n, "theta_rev") < 0
        || get_buffer(z, &b[2], 'd', 0, &n, "z_mm") < 0 || get_buffer(out, &b[3], 'd', 1, &n, "out") < 0) {
        release_all(b, 4);
        return NULL;
    }
    block = b[0].view.buf;
    if (n_blk > (Py_ssize_t)UINT32_MAX || !pt_profile_block_check(block, (uint32_t)n_blk, 0u)) {
        release_all(b, 4);
        PyErr_SetString(PyExc_ValueError, "profile_series_eval: not a valid series block");
        return NULL;
    }
    th = b[1].view.buf;
    zz = b[2].view.buf;
    o = b[3].view.buf;
    Py_BEGIN_ALLOW_THREADS
    for (k = 0; k < n; ++k) {
        o[k] = pt_profile_series_eval(block, th[k], zz[k]);
    }
    Py_END_ALLOW_THREADS
    release_all(b, 4);
    Py_RETURN_NONE;
}

static PyObject *cut_blank_ring(PyObject *Py_UNUSED(module), PyObject *args)
{
    buf_t b[1];
    Py_ssize_t n = -1;
    PyObject *out;
    double r, e, ph;
    memset(b, 0, sizeof b);
    if (!PyArg_ParseTuple(args, "dddO", &r, &e, &ph, &out)) {
        return NULL;
    }
    if (get_buffer(out, &b[0], 'd', 1, &n, "out") < 0) {
        release_all(b, 1);
        return NULL;
    }
    if (!(r > 0.0) || !(e >= 0.0 && e < r) || !rt_finite(ph) || n > (Py_ssize_t)UINT32_MAX) {
        release_all(b, 1);
        PyErr_SetString(PyExc_ValueError, "cut_blank_ring: need radius > 0, 0 <= eccentricity < "
                                          "radius, a finite phase");
        return NULL;
    }
    pt_cut_blank_ring((uint32_t)n, r, e, ph, b[0].view.buf);
    release_all(b, 1);
    Py_RETURN_NONE;
}

/* lon_feed(dx_mm, dz_mm, speed_mm_per_s, rpm, out) and lon_feed_trace(x_mm, z_mm,
 * speed_mm_per_s, rpm, out): csrc/dry_run.h's longitudinal feed rule */
static PyObject *lon_feed_arrays(PyObject *args, int trace)
{
    buf_t b[5];
    Py_ssize_t n = -1, k;
    PyObject *o[5];
    const char *names[5] = {"dx_mm", "dz_mm", "speed_mm_per_s", "rpm", "out"};
    double *v[5];
    int i;
    memset(b, 0, sizeof b);
    if (!PyArg_ParseTuple(args, "OOOOO", &o[0], &o[1], &o[2], &o[3], &o[4])) {
        return NULL;
    }
    if (trace) {
        names[0] = "x_mm";
        names[1] = "z_mm";
    }
    for (i = 0; i < 5; ++i) {
        if (get_buffer(o[i], &b[i], 'd', i == 4, &n, names[i]) < 0) {
            release_all(b, 5);
            return NULL;
        }
        v[i] = b[i].view.buf;
    }
    Py_BEGIN_ALLOW_THREADS
    if (trace) {
        pt_dry_lon_feed_trace((size_t)n, v[0], v[1], v[2], v[3], v[4]);
    } else {
        for (k = 0; k < n; ++k) {
            v[4][k] = pt_dry_lon_feed(v[0][k], v[1][k], v[2][k], v[3][k]);
        }
    }
    Py_END_ALLOW_THREADS
    release_all(b, 5);
    Py_RETURN_NONE;
}

static PyObject *lon_feed(PyObject *Py_UNUSED(module), PyObject *args)
{
    return lon_feed_arrays(args, 0);
}

static PyObject *lon_feed_trace(PyObject *Py_UNUSED(module), PyObject *args)
{
    return lon_feed_arrays(args, 1);
}

/* true_phase(cpr, state, angle_rev, dt_s, phase_rev, speed_rps, valid) -> state:
 * csrc/dry_run.h's pt_dry_true_phase; state = (have_rev0, rev0, have_origin, origin_rev, homed) */
static PyObject *true_phase(PyObject *Py_UNUSED(module), PyObject *args)
{
    buf_t b[4];
    Py_ssize_t n = -1;
    PyObject *o[4];
    long long cpr, rev0;
    int have_rev0, have_origin, homed;
    double origin, dt;
    pt_true_phase t;
    memset(b, 0, sizeof b);
    if (!PyArg_ParseTuple(args, "L(pLpdp)OdOOO", &cpr, &have_rev0, &rev0, &have_origin, &origin,
                          &homed, &o[0], &dt, &o[1], &o[2], &o[3])) {
        return NULL;
    }
    if (get_buffer(o[0], &b[0], 'd', 0, &n, "angle_rev") < 0
        || get_buffer(o[1], &b[1], 'd', 1, &n, "phase_rev") < 0
        || get_buffer(o[2], &b[2], 'd', 1, &n, "speed_rps") < 0
        || get_buffer(o[3], &b[3], 'I', 1, &n, "valid") < 0) {
        release_all(b, 4);
        return NULL;
    }
    if (cpr <= 0 || !(dt > 0.0)) {
        release_all(b, 4);
        PyErr_SetString(PyExc_ValueError, "true_phase: need counts per revolution > 0, dt_s > 0");
        return NULL;
    }
    t.cpr = (int64_t)cpr;
    t.have_rev0 = have_rev0;
    t.rev0 = (int64_t)rev0;
    t.have_origin = have_origin;
    t.origin_rev = origin;
    t.homed = homed;
    Py_BEGIN_ALLOW_THREADS
    pt_dry_true_phase(&t, (size_t)n, b[0].view.buf, dt, b[1].view.buf, b[2].view.buf,
                      b[3].view.buf);
    Py_END_ALLOW_THREADS
    release_all(b, 4);
    return Py_BuildValue("(OLOdO)", t.have_rev0 ? Py_True : Py_False, (long long)t.rev0,
                         t.have_origin ? Py_True : Py_False, t.origin_rev,
                         t.homed ? Py_True : Py_False);
}

/* encoder_run(spec, state, angle_rev, count, index_latch, index_serial) -> state */
static PyObject *encoder_run(PyObject *Py_UNUSED(module), PyObject *args)
{
    buf_t b[7];
    Py_ssize_t n = -1, n_drop = -1, n_shift = -1, n_shift_c = -1;
    PyObject *drop, *shift_revs, *shift_counts, *angle, *outs[3];
    long long cpr, offset, cell;
    int have_cell;
    unsigned int latch, serial;
    pt_encoder_spec sp;
    pt_encoder e;
    const double *a;
    uint32_t *count, *lat, *ser;
    memset(b, 0, sizeof b);
    if (!PyArg_ParseTuple(args, "(LLOOO)(pLII)OOOO", &cpr, &offset, &drop, &shift_revs,
                          &shift_counts, &have_cell, &cell, &latch, &serial, &angle, &outs[0],
                          &outs[1], &outs[2])) {
        return NULL;
    }
    if (get_buffer(angle, &b[0], 'd', 0, &n, "angle_rev") < 0
        || get_buffer(outs[0], &b[1], 'I', 1, &n, "count") < 0
        || get_buffer(outs[1], &b[2], 'I', 1, &n, "index_latch") < 0
        || get_buffer(outs[2], &b[3], 'I', 1, &n, "index_serial") < 0
        || get_buffer(drop, &b[4], 'q', 0, &n_drop, "drop_revs") < 0
        || get_buffer(shift_revs, &b[5], 'q', 0, &n_shift, "shift_revs") < 0
        || get_buffer(shift_counts, &b[6], 'q', 0, &n_shift_c, "shift_counts") < 0) {
        release_all(b, 7);
        return NULL;
    }
    if (cpr <= 0 || n_shift != n_shift_c) {
        release_all(b, 7);
        PyErr_SetString(PyExc_ValueError, "encoder_run: need counts per revolution > 0 and one "
                                          "count per shifted revolution");
        return NULL;
    }
    sp.cpr = (int64_t)cpr;
    sp.count_offset = (int64_t)offset;
    sp.drop_revs = b[4].view.buf;
    sp.n_drop = (size_t)n_drop;
    sp.shift_revs = b[5].view.buf;
    sp.shift_counts = b[6].view.buf;
    sp.n_shift = (size_t)n_shift;
    sp.drop_all = 0;
    e.have_cell = have_cell;
    e.cell = (int64_t)cell;
    e.latch = (uint32_t)latch;
    e.serial = (uint32_t)serial;
    a = b[0].view.buf;
    count = b[1].view.buf;
    lat = b[2].view.buf;
    ser = b[3].view.buf;
    Py_BEGIN_ALLOW_THREADS
    pt_encoder_run(&e, &sp, a, (size_t)n, count, lat, ser);
    Py_END_ALLOW_THREADS
    release_all(b, 7);
    return Py_BuildValue("(OLII)", e.have_cell ? Py_True : Py_False, (long long)e.cell,
                         (unsigned int)e.latch, (unsigned int)e.serial);
}

/* rate_limit(u, start, max_step, out): csrc/spindle_drive.h's pt_rate_limit */
static PyObject *rate_limit(PyObject *Py_UNUSED(module), PyObject *args)
{
    buf_t b[2];
    Py_ssize_t n = -1;
    PyObject *u, *out;
    double start, max_step;
    memset(b, 0, sizeof b);
    if (!PyArg_ParseTuple(args, "OddO", &u, &start, &max_step, &out)) {
        return NULL;
    }
    if (get_buffer(u, &b[0], 'd', 0, &n, "u") < 0 || get_buffer(out, &b[1], 'd', 1, &n, "out") < 0) {
        release_all(b, 2);
        return NULL;
    }
    if (!(max_step > 0.0)) {
        release_all(b, 2);
        PyErr_SetString(PyExc_ValueError, "rate_limit: max_step must be > 0");
        return NULL;
    }
    Py_BEGIN_ALLOW_THREADS
    pt_rate_limit(b[0].view.buf, (size_t)n, start, max_step, b[1].view.buf);
    Py_END_ALLOW_THREADS
    release_all(b, 2);
    Py_RETURN_NONE;
}

/* The spindle drive's settings and state tuples (see spindle_run). */
static int parse_spindle(PyObject *cfg, PyObject *state, pt_spindle_cfg *c, pt_spindle_state *st)
{
    long long ticks;
    if (!PyArg_ParseTuple(cfg, "ddddddd;spindle cfg: (max_rpm, max_step_rpm, speed_factor, "
                          "ripple, ripple_w_rad_per_s, sag_rpm_per_n_m, dt_s)", &c->max_rpm,
                          &c->max_step_rpm, &c->speed_factor, &c->ripple, &c->ripple_w_rad_per_s,
                          &c->sag_rpm_per_n_m, &c->dt_s)
        || !PyArg_ParseTuple(state, "ddL;spindle state: (drive_rpm, angle_rev, ticks)",
                             &st->drive_rpm, &st->angle_rev, &ticks)) {
        return -1;
    }
    st->ticks = (int64_t)ticks;
    if (!(c->max_step_rpm > 0.0) || !(c->dt_s > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "spindle cfg: max_step_rpm and dt_s must be > 0");
        return -1;
    }
    return 0;
}

/* n writable float64 outputs of one length into b[0..n_out) (released on failure). */
static int get_outputs(PyObject *const *outs, const char *const *names, int n_out, buf_t *b,
                       int n_all, Py_ssize_t *n)
{
    int i;
    for (i = 0; i < n_out; ++i) {
        if (get_buffer(outs[i], &b[i], 'd', 1, n, names[i]) < 0) {
            release_all(b, n_all);
            return -1;
        }
    }
    return 0;
}

/* spindle_run(cfg, state, cmd_rpm, torque_n_m, time_s, rpm, angle_rev, drive_rpm) -> state */
static PyObject *spindle_run(PyObject *Py_UNUSED(module), PyObject *args)
{
    static const char *names[4] = {"time_s", "rpm", "angle_rev", "drive_rpm"};
    buf_t b[6];
    Py_ssize_t n = -1, n_cmd = -1, n_torque = -1;
    PyObject *cfg, *state, *cmd, *torque, *outs[4];
    pt_spindle_cfg c;
    pt_spindle_state st;
    memset(b, 0, sizeof b);
    if (!PyArg_ParseTuple(args, "OOOOOOOO", &cfg, &state, &cmd, &torque, &outs[0], &outs[1],
                          &outs[2], &outs[3])
        || parse_spindle(cfg, state, &c, &st) < 0
        || get_outputs(outs, names, 4, b, 6, &n) < 0) {
        return NULL;
    }
    if (get_buffer(cmd, &b[4], 'd', 0, &n_cmd, "cmd_rpm") < 0
        || get_buffer(torque, &b[5], 'd', 0, &n_torque, "torque_n_m") < 0) {
        release_all(b, 6);
        return NULL;
    }
    if ((n_cmd != 1 && n_cmd != n) || (n_torque != 1 && n_torque != n)) {
        release_all(b, 6);
        PyErr_SetString(PyExc_ValueError, "spindle_run: cmd_rpm and torque_n_m need 1 or n "
                                          "values");
        return NULL;
    }
    Py_BEGIN_ALLOW_THREADS
    pt_spindle_run(&c, &st, (size_t)n, b[4].view.buf, (size_t)n_cmd, b[5].view.buf,
                   (size_t)n_torque, b[0].view.buf, b[1].view.buf, b[2].view.buf, b[3].view.buf);
    Py_END_ALLOW_THREADS
    release_all(b, 6);
    return Py_BuildValue("(ddL)", st.drive_rpm, st.angle_rev, (long long)st.ticks);
}

/* Parse a move's path tuple (see move_run). */
static int parse_move_path(PyObject *obj, pt_move_path *p)
{
    if (!PyArg_ParseTuple(obj, "dddddiidddddd;path: (x0, z0, x1, z1, length, arc, clockwise, "
                          "cx, cz, r0, r1, a0, sweep)", &p->x0_mm, &p->z0_mm, &p->x1_mm,
                          &p->z1_mm, &p->length_mm, &p->arc, &p->clockwise, &p->cx_mm,
                          &p->cz_mm, &p->r0_mm, &p->r1_mm, &p->a0_rad, &p->sweep_rad)) {
        return -1;
    }
    if (!(p->length_mm > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "path: the length must be > 0");
        return -1;
    }
    return 0;
}

/* move_points(path, s_mm, x_mm, z_mm): csrc/cnc_motion.h's pt_move_points */
static PyObject *move_points(PyObject *Py_UNUSED(module), PyObject *args)
{
    static const char *names[3] = {"s_mm", "x_mm", "z_mm"};
    buf_t b[3];
    Py_ssize_t n;
    pt_move_path p;
    PyObject *path;
    memset(b, 0, sizeof b);
    if (PyTuple_Size(args) != 4) {
        PyErr_SetString(PyExc_TypeError, "move_points(path, s_mm, x_mm, z_mm)");
        return NULL;
    }
    path = PyTuple_GET_ITEM(args, 0);
    if (parse_move_path(path, &p) < 0) {
        return NULL;
    }
    {
        PyObject *rest = PyTuple_GetSlice(args, 1, 4);
        int bad = rest == NULL || get_buffers(rest, "ddd", 1, names, b, &n) < 0;
        Py_XDECREF(rest);
        if (bad) {
            return NULL;
        }
    }
    pt_move_points(&p, b[0].view.buf, (size_t)n, b[1].view.buf, b[2].view.buf);
    release_all(b, 3);
    Py_RETURN_NONE;
}

/* move_run(path, rate, spindle_cfg, spindle_state, s_done_mm, x_now_mm, last_rpm, torque_n_m,
 *          x_mm, z_mm, speed_mm_per_s, cmd_rpm, rpm, angle_rev)
 *   -> (ticks, s_done_mm, finished, spindle_state) */
static PyObject *move_run(PyObject *Py_UNUSED(module), PyObject *args)
{
    static const char *names[6] = {"x_mm", "z_mm", "speed_mm_per_s", "cmd_rpm", "rpm",
                                   "angle_rev"};
    buf_t b[7];
    Py_ssize_t n = -1, n_torque = -1;
    PyObject *path, *rate_obj, *cfg, *state, *torque, *outs[6];
    pt_move_path p;
    pt_move_rate rate;
    pt_spindle_cfg c;
    pt_spindle_state st;
    pt_move_out o;
    double s_done, x_now, last_rpm;
    size_t k;
    int finished = 0;
    memset(b, 0, sizeof b);
    if (!PyArg_ParseTuple(args, "OOOOdddOOOOOOO", &path, &rate_obj, &cfg, &state, &s_done,
                          &x_now, &last_rpm, &torque, &outs[0], &outs[1], &outs[2], &outs[3],
                          &outs[4], &outs[5])
        || parse_move_path(path, &p) < 0
        || !PyArg_ParseTuple(rate_obj, "idddidd;rate: (per_rev, speed_mm_per_s, "
                             "feed_mm_per_rev, vmax_mm_per_s, css, value, limit_rpm)",
                             &rate.per_rev, &rate.speed_mm_per_s, &rate.feed_mm_per_rev,
                             &rate.vmax_mm_per_s, &rate.css, &rate.value, &rate.limit_rpm)
        || parse_spindle(cfg, state, &c, &st) < 0
        || get_outputs(outs, names, 6, b, 7, &n) < 0) {
        return NULL;
    }
    if (get_buffer(torque, &b[6], 'd', 0, &n_torque, "torque_n_m") < 0) {
        release_all(b, 7);
        return NULL;
    }
    if ((n_torque != 1 && n_torque != n) || (!rate.per_rev && !(rate.speed_mm_per_s > 0.0))) {
        release_all(b, 7);
        PyErr_SetString(PyExc_ValueError, "move_run: torque_n_m needs 1 or n values; the "
                                          "constant speed must be > 0");
        return NULL;
    }
    o.x_mm = b[0].view.buf;
    o.z_mm = b[1].view.buf;
    o.speed_mm_per_s = b[2].view.buf;
    o.cmd_rpm = b[3].view.buf;
    o.rpm = b[4].view.buf;
    o.angle_rev = b[5].view.buf;
    Py_BEGIN_ALLOW_THREADS
    k = pt_move_run(&p, &rate, &c, &st, &s_done, x_now, last_rpm, (size_t)n, b[6].view.buf,
                    (size_t)n_torque, &o, &finished);
    Py_END_ALLOW_THREADS
    release_all(b, 7);
    return Py_BuildValue("(ndO(ddL))", (Py_ssize_t)k, s_done, finished ? Py_True : Py_False,
                         st.drive_rpm, st.angle_rev, (long long)st.ticks);
}

static PyMethodDef rtcore_functions[] = {
    {"lon_feed", lon_feed, METH_VARARGS,
     "lon_feed(dx_mm, dz_mm, speed_mm_per_s, rpm, out): the signed longitudinal feed per "
     "revolution of each step, mm/rev (csrc/dry_run.h's pt_dry_lon_feed; float64 arrays)."},
    {"lon_feed_trace", lon_feed_trace, METH_VARARGS,
     "lon_feed_trace(x_mm, z_mm, speed_mm_per_s, rpm, out): pt_dry_lon_feed along a trace, its "
     "steps by central differences (one-sided at the ends)."},
    {"true_phase", true_phase, METH_VARARGS,
     "true_phase(cpr, state, angle_rev, dt_s, phase_rev, speed_rps, valid) -> state: the "
     "spindle's true phase on the loop's zero, its speed and whether homed (csrc/dry_run.h); "
     "state = (have_rev0, rev0, have_origin, origin_rev, homed)."},
    {"encoder_run", encoder_run, METH_VARARGS,
     "encoder_run(spec, state, angle_rev, count, index_latch, index_serial) -> state: the "
     "simulated encoder sampled at each angle (csrc/encoder_sim.h); spec = (counts_per_rev, "
     "count_offset, drop_revs, shift_revs, shift_counts) (int64 arrays), state = (have_cell, "
     "cell, latch, serial); outputs uint32."},
    {"rate_limit", rate_limit, METH_VARARGS,
     "rate_limit(u, start, max_step, out): out[k] = clip(u[k], out[k-1] -+ max_step), "
     "out[-1] = start (csrc/spindle_drive.h's pt_rate_limit; out may be u)."},
    {"spindle_run", spindle_run, METH_VARARGS,
     "spindle_run(cfg, state, cmd_rpm, torque_n_m, time_s, rpm, angle_rev, drive_rpm) -> state: "
     "the simulated spindle drive over n ticks (csrc/spindle_drive.h); cfg = (max_rpm, "
     "max_step_rpm, speed_factor, ripple, ripple_w_rad_per_s, sag_rpm_per_n_m, dt_s), state = "
     "(drive_rpm, angle_rev, ticks); cmd_rpm and torque_n_m hold 1 or n float64 values."},
    {"move_points", move_points, METH_VARARGS,
     "move_points(path, s_mm, x_mm, z_mm): the points of a move's path (see move_run) s_mm "
     "along it (csrc/cnc_motion.h's pt_move_points; float64 arrays)."},
    {"move_run", move_run, METH_VARARGS,
     "move_run(path, rate, spindle_cfg, spindle_state, s_done_mm, x_now_mm, last_rpm, "
     "torque_n_m, x_mm, z_mm, speed_mm_per_s, cmd_rpm, rpm, angle_rev) -> (ticks, s_done_mm, "
     "finished, spindle_state): the mock CNC's motion along one move with its spindle "
     "(csrc/cnc_motion.h); path = (x0, z0, x1, z1, length, arc, clockwise, cx, cz, r0, r1, a0, "
     "sweep), rate = (per_rev, speed_mm_per_s, feed_mm_per_rev, vmax_mm_per_s, css, value, "
     "limit_rpm)."},
    {"cut_blank_ring", cut_blank_ring, METH_VARARGS,
     "cut_blank_ring(radius_mm, ecc_mm, ecc_phase_deg, out): the blank's radius at each angle "
     "bin's centre (out: float64, one per bin), by csrc/cut.c's pt_cut_blank_ring."},
    {"profile_series_eval", profile_series_eval, METH_VARARGS,
     "profile_series_eval(block, theta_rev, z_mm, out): the depth of a series block (player.h), um, "
     "at each angle and Z (float64 arrays of one length), by the player's own evaluator."},
    {NULL, NULL, 0, NULL}
};

static struct PyModuleDef rtcore_module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "actuator_rt._rtcore",
    .m_doc = "The C real-time core of piezoturn (csrc/), batch interface.",
    .m_size = -1,
    .m_methods = rtcore_functions,
};

PyMODINIT_FUNC PyInit__rtcore(void)
{
    PyObject *m;
    if (PyType_Ready(&CoreType) < 0) {
        return NULL;
    }
    m = PyModule_Create(&rtcore_module);
    if (m == NULL) {
        return NULL;
    }
    Py_INCREF(&CoreType);
    if (PyModule_AddObject(m, "Core", (PyObject *)&CoreType) < 0) {
        Py_DECREF(&CoreType);
        Py_DECREF(m);
        return NULL;
    }
    if (PyType_Ready(&LoopType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&LoopType);
    if (PyModule_AddObject(m, "Loop", (PyObject *)&LoopType) < 0) {
        Py_DECREF(&LoopType);
        Py_DECREF(m);
        return NULL;
    }
    if (PyType_Ready(&PlayerType) < 0 || PyType_Ready(&CutType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&PlayerType);
    Py_INCREF(&CutType);
    if (PyModule_AddObject(m, "Player", (PyObject *)&PlayerType) < 0
        || PyModule_AddObject(m, "Cut", (PyObject *)&CutType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    {
        PyObject *layout = make_layout();
        if (layout == NULL || PyModule_AddObject(m, "LAYOUT", layout) < 0) {
            Py_XDECREF(layout);
            Py_DECREF(m);
            return NULL;
        }
    }
    PyModule_AddIntConstant(m, "DRY_STOP_NEW_OP", PT_DRY_STOP_NEW_OP);
    PyModule_AddIntConstant(m, "DRY_STOP_DONE", PT_DRY_STOP_DONE);
    PyModule_AddIntConstant(m, "CFG_BLOCK_LEN", PT_RT_CFG_BLOCK_LEN);
    PyModule_AddIntConstant(m, "FAULT_HOST_ABORT", PT_RT_FAULT_HOST_ABORT);
    PyModule_AddIntConstant(m, "REP_LEARN_ALWAYS", PT_REP_LEARN_ALWAYS);
    PyModule_AddIntConstant(m, "REP_LEARN_IN_PROFILE", PT_REP_LEARN_IN_PROFILE);
    PyModule_AddIntConstant(m, "KIND_PID", RT_CTRL_PID);
    PyModule_AddIntConstant(m, "KIND_RST", RT_CTRL_RST);
    PyModule_AddIntConstant(m, "KIND_SSF", RT_CTRL_SSF);
    PyModule_AddIntConstant(m, "MAX_POLY", RT_MAX_POLY);
    PyModule_AddIntConstant(m, "MAX_STATES", RT_MAX_STATES);
    PyModule_AddIntConstant(m, "MAX_PREVIEW", RT_MAX_PREVIEW);
    PyModule_AddIntConstant(m, "REP_MAX_BINS", RT_REP_MAX_BINS);
    PyModule_AddStringConstant(m, "REPLAY_IN_MAGIC", PT_REPLAY_IN_MAGIC);
    PyModule_AddStringConstant(m, "REPLAY_OUT_MAGIC", PT_REPLAY_OUT_MAGIC);
    PyModule_AddIntConstant(m, "REPLAY_VERSION", PT_REPLAY_VERSION);
    PyModule_AddIntConstant(m, "REPLAY_HEADER_BYTES", PT_REPLAY_HEADER_BYTES);
    PyModule_AddIntConstant(m, "REPLAY_MAX_RECORDS", PT_REPLAY_MAX_RECORDS);
    PyModule_AddIntConstant(m, "HAVE_PLANT", 1);
    PyModule_AddIntConstant(m, "HAVE_TICK", 1);
    return m;
}
