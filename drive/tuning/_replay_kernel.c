/*
 * The replay of a tuning grid, in C: drive/tuning/replay.py's replay_many, candidate by
 * candidate the same expressions in the same order as its numpy path, so the two agree to
 * the last bits of rounding (tanh and hypot are libm's here, numpy's own there: an ulp or
 * two).  The numpy path runs where this extension is not built (an editable install, a
 * pure wheel); tests/test_tuning.py holds the two to each other.
 *
 * Why C: the observer's recursion is sequential in time, so numpy can only vectorise it
 * across the candidates, and at a hundred candidates the cost is the ufunc calls (about
 * twenty a sample), not the arithmetic.  No numpy headers: the arrays come in through the
 * buffer protocol, as C-contiguous float64, checked here.  The GIL is released while the
 * loops run, so two threads can replay two halves of the candidates at once.
 *
 * Built with -ffp-contract=off (setup.py): a fused multiply-add would round differently
 * from Python's and numpy's separate multiply and add.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* numpy's maximum and minimum: a NaN in the first argument wins (the second is finite) */
static inline double np_max(double a, double b) { return (isnan(a) || a >= b) ? a : b; }
static inline double np_min(double a, double b) { return (isnan(a) || a <= b) ? a : b; }

typedef struct {
    Py_buffer view;
    double *data;
    Py_ssize_t n;
} Array;

/* a C-contiguous float64 buffer of ``n`` doubles (any shape), writable where asked */
static int take(PyObject *obj, Array *a, Py_ssize_t n, int writable, const char *name) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &a->view, flags) < 0) {
        return -1;
    }
    if (a->view.itemsize != 8 || a->view.format == NULL || strcmp(a->view.format, "d") != 0 ||
        a->view.len != n * 8) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd float64 values, got a buffer of %zd bytes",
                     name, n, a->view.len);
        PyBuffer_Release(&a->view);
        return -1;
    }
    a->data = (double *)a->view.buf;
    a->n = n;
    return 0;
}

static void release(Array *arrays, int count) {
    for (int k = 0; k < count; k++) {
        if (arrays[k].data != NULL) {
            PyBuffer_Release(&arrays[k].view);
        }
    }
}

/*
 * The excitation level after a sample (count samples so far), for ``width`` candidates:
 * drive/core/excitation.py's level_series, the smallest eigenvalue of the window's sums of
 * (x, tanh(v x)) products, the window's sums as differences of running sums kept in a ring
 * of ``ring`` rows, 3 sums a candidate.
 */
typedef struct {
    double *sums;
    Py_ssize_t ring, blocks, block, width;
    double dt;
} Window;

static inline void level_row(const Window *w, Py_ssize_t count, const double *x, Py_ssize_t stride,
                             const double *tv, double *out) {
    const Py_ssize_t whole = count / w->block - w->blocks, begin = (whole > 0 ? whole : 0) * w->block;
    double *now = w->sums + 3 * w->width * (count % w->ring);
    const double *before = w->sums + 3 * w->width * ((count - 1) % w->ring);
    const double *then = w->sums + 3 * w->width * (begin % w->ring);
    for (Py_ssize_t j = 0; j < w->width; j++) {
        const double xj = x[j * stride], t = tv[j];
        double *s = now + 3 * j;
        const double *b = before + 3 * j, *o = then + 3 * j;
        s[0] = b[0] + xj * xj;
        s[1] = b[1] + xj * t;
        s[2] = b[2] + t * t;
        const double m11 = (s[0] - o[0]) * w->dt, m12 = (s[1] - o[1]) * w->dt, m22 = (s[2] - o[2]) * w->dt;
        const double lvl = 0.5 * (m11 + m22) - hypot(0.5 * (m11 - m22), m12);
        out[j * stride] = (isnan(lvl) || lvl > 0.0) ? lvl : 0.0; /* np.maximum(0, lvl) */
    }
}

/*
 * observe(u, h, dy, y, k1, v, x2h, t1, t2, resid, level, held, cell, half, q, dt, blocks, block, j0, j1)
 *
 * FrictionObserver.update of candidates j0 <= j < j1 over samples 1..n-1.  The series are
 * m x n, a candidate's a row (contiguous, as its scores read it); column 0 of x2h, t1, t2
 * holds the starts, held each candidate's position in its count's cell (CountCell) where
 * cell is true.  resid gets the one-sample residual in counts of each sample (row 0 left),
 * level the excitation level after each sample (a window of ``blocks`` blocks of ``block``
 * samples, dt each), from the same tanh(v x) the update takes.
 */
static PyObject *observe(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *objs[12];
    int cell;
    double half, q, dt;
    Py_ssize_t n, m, j0, j1, blocks, block;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOpdddnnnn", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4],
                          &objs[5], &objs[6], &objs[7], &objs[8], &objs[9], &objs[10], &objs[11], &cell,
                          &half, &q, &dt, &blocks, &block, &j0, &j1)) {
        return NULL;
    }
    n = PyObject_Length(objs[0]);
    m = PyObject_Length(objs[4]);
    if (n < 0 || m < 0) {
        return NULL;
    }
    if (n < 1 || j0 < 0 || j1 > m || j0 > j1 || block < 1 || blocks < 0) {
        PyErr_Format(PyExc_ValueError, "observe: %zd samples, candidates %zd to %zd of %zd, window %zd x %zd",
                     n, j0, j1, m, blocks, block);
        return NULL;
    }
    static const char *names[12] = {"u", "h", "dy", "y", "k1", "v", "x2h", "t1", "t2", "resid", "level", "held"};
    Py_ssize_t sizes[12] = {n, n, n, n, m, m, n * m, n * m, n * m, n * m, n * m, m};
    Array a[12];
    memset(a, 0, sizeof(a));
    for (int k = 0; k < 12; k++) {
        if (take(objs[k], &a[k], sizes[k], k >= 6, names[k]) < 0) {
            release(a, k);
            return NULL;
        }
    }
    const double *u = a[0].data, *h = a[1].data, *dy = a[2].data, *y = a[3].data;
    const double *k1 = a[4].data, *v = a[5].data;
    double *x2h = a[6].data, *t1 = a[7].data, *t2 = a[8].data, *resid = a[9].data, *level = a[10].data;
    double *held = a[11].data;
    const Py_ssize_t width = j1 - j0;
    Window win = {NULL, (blocks + 1) * block + 1, blocks, block, width, dt};
    double *tv = width ? malloc(sizeof(double) * (size_t)width * (1 + 3 * (size_t)win.ring)) : NULL;
    if (width && tv == NULL) {
        release(a, 12);
        return PyErr_NoMemory();
    }
    win.sums = tv + width;
    Py_BEGIN_ALLOW_THREADS
    if (width) {
        memset(win.sums, 0, sizeof(double) * 3 * (size_t)width); /* the sums before the first sample */
    }
    for (Py_ssize_t i = 1; i <= n; i++) {
        const Py_ssize_t prev = i - 1; /* candidate j's sample i: [j * n + i] */
        for (Py_ssize_t j = j0; j < j1; j++) {
            tv[j - j0] = tanh(v[j] * x2h[j * n + prev]);
        }
        level_row(&win, i, x2h + j0 * n + prev, n, tv, level + j0 * n + prev); /* after sample i - 1 */
        if (i == n) {
            break;
        }
        const double ui = u[i], hi = h[i], dyi = dy[i], yi = y[i];
        const double c = 0.5 * hi * hi, lo = yi - half, top = yi + half;
        for (Py_ssize_t j = j0; j < j1; j++) {
            const Py_ssize_t at = j * n + i;
            const double xp = x2h[at - 1], a1 = t1[at - 1], a2 = t2[at - 1], tvj = tv[j - j0];
            const double acc = (ui - a1 * xp) - a2 * tvj; /* u - th1 x - th2 tanh(v x) */
            double w = hi * xp;
            resid[at] = (dyi - (w + acc * c)) / q;
            if (cell) { /* CountCell.increment: the prediction held within the cell's inner half */
                const double last = held[j];
                const double now = np_min(np_max(last + w, lo), top);
                held[j] = now;
                w -= now - last;
            } else {
                w -= dyi; /* h x - dy */
            }
            x2h[at] = (hi * acc + xp) - k1[j] * w; /* x + h accel - k1 w */
            w *= v[j];
            t1[at] = a1 + w * xp;
            t2[at] = a2 + w * tvj;
        }
    }
    Py_END_ALLOW_THREADS
    free(tv);
    release(a, 12);
    Py_RETURN_NONE;
}

/*
 * horizon(y, u, h, v, x2h, t1, t2, out, steps, start, stride, j0, j1)
 *
 * The sum of squared horizon errors (m) of candidates j0..j1: from every anchor i = start,
 * start + stride, ... below n - steps, the model free-runs ``steps`` samples on the logged
 * torques (u: the torque over the sample per unit inertia, h: its length) from the
 * replayed estimates at i, against the measured position.  The candidates run side by
 * side within a sample: their chains are independent, so the processor overlaps them.
 */
static PyObject *horizon(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *objs[8];
    Py_ssize_t steps, start, stride, j0, j1;
    if (!PyArg_ParseTuple(args, "OOOOOOOOnnnnn", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4], &objs[5],
                          &objs[6], &objs[7], &steps, &start, &stride, &j0, &j1)) {
        return NULL;
    }
    Py_ssize_t n = PyObject_Length(objs[0]), m = PyObject_Length(objs[3]);
    if (n < 0 || m < 0) {
        return NULL;
    }
    if (j0 < 0 || j1 > m || j0 > j1 || stride < 1 || start < 0 || steps < 1) {
        PyErr_SetString(PyExc_ValueError, "horizon: bad candidates, anchors or steps");
        return NULL;
    }
    static const char *names[8] = {"y", "u", "h", "v", "x2h", "t1", "t2", "out"};
    Py_ssize_t sizes[8] = {n, n, n, m, n * m, n * m, n * m, m};
    Array a[8];
    memset(a, 0, sizeof(a));
    for (int k = 0; k < 8; k++) {
        if (take(objs[k], &a[k], sizes[k], k == 7, names[k]) < 0) {
            release(a, k);
            return NULL;
        }
    }
    const double *y = a[0].data, *u = a[1].data, *h = a[2].data, *v = a[3].data;
    const double *x2h = a[4].data, *t1 = a[5].data, *t2 = a[6].data;
    double *out = a[7].data;
    const Py_ssize_t width = j1 - j0;
    double *x = width ? malloc(sizeof(double) * 4 * (size_t)width) : NULL;
    double *p = x + width, *a1 = x + 2 * width, *a2 = x + 3 * width; /* at the anchor */
    if (width && x == NULL) {
        release(a, 8);
        return PyErr_NoMemory();
    }
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t j = j0; j < j1; j++) {
        out[j] = 0.0;
    }
    for (Py_ssize_t i = start; i < n - steps; i += stride) {
        for (Py_ssize_t j = 0; j < width; j++) {
            x[j] = x2h[(j0 + j) * n + i];
            a1[j] = t1[(j0 + j) * n + i];
            a2[j] = t2[(j0 + j) * n + i];
            p[j] = y[i];
        }
        for (Py_ssize_t s = i + 1; s <= i + steps; s++) {
            const double us = u[s], hs = h[s];
            for (Py_ssize_t j = 0; j < width; j++) {
                const double accel = (us - a1[j] * x[j]) - a2[j] * tanh(v[j0 + j] * x[j]);
                p[j] = p[j] + hs * x[j];
                x[j] = x[j] + hs * accel;
            }
        }
        for (Py_ssize_t j = 0; j < width; j++) {
            const double e = y[i + steps] - p[j];
            out[j0 + j] += e * e;
        }
    }
    Py_END_ALLOW_THREADS
    free(x);
    release(a, 8);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"observe", observe, METH_VARARGS, "The observer's update of a range of candidates over the log."},
    {"horizon", horizon, METH_VARARGS, "Sums of squared horizon errors of a range of candidates."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_replay_kernel", "The replay of a tuning grid, in C (drive/tuning/replay.py).",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__replay_kernel(void) { return PyModule_Create(&module); }
