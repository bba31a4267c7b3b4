/* Candidate 2: a small C (C99) CPython extension: the pose-from-three kernel of pose3.py.
 * _kern_c.solve(rows (N,3,3,3) float64 C-contiguous, zero_tol (N,) float64)
 *   -> (theta (N,6) finite first NaN-padded, nroots (N,) int64, t (N,6,2), res (N,6),
 *       ok (N,6) bool, degenerate (N,) bool)
 * Roots: Aberth-Ehrlich on the monic degree-2k polynomial in z = exp(i theta) (no LAPACK). */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <complex.h>
#include <math.h>

#define UNIT_CIRCLE_TOL 2e-2
#define REL_ZERO 1e-12
static double CS[7], SN[7], CK[3][7], SK[3][7];

static void coefficients(const double *r, double *out) {
    /* r[(row*3 + col)*3 + basis] */
    double d[7];
    for (int j = 0; j < 7; j++) {
        double c = CS[j], s = SN[j], m[9];
        for (int e = 0; e < 9; e++) m[e] = r[3 * e] + r[3 * e + 1] * c + r[3 * e + 2] * s;
        d[j] = m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6])
             + m[2] * (m[3] * m[7] - m[4] * m[6]);
    }
    double a0 = 0.0;
    for (int j = 0; j < 7; j++) a0 += d[j];
    out[0] = a0 / 7.0;
    for (int k = 0; k < 3; k++) {
        double a = 0.0, b = 0.0;
        for (int j = 0; j < 7; j++) { a += d[j] * CK[k][j]; b += d[j] * SK[k][j]; }
        out[1 + 2 * k] = (2.0 / 7.0) * a;
        out[2 + 2 * k] = (2.0 / 7.0) * b;
    }
}

/* m (0: no roots, -1: identically zero) and the monic p[0..m] */
static int monic(const double *cf, double zero_tol, double complex *p) {
    double scale = 0.0;
    for (int k = 0; k < 7; k++) scale = fmax(scale, fabs(cf[k]));
    if (scale <= zero_tol) return -1;
    double complex c[7];
    c[3] = cf[0];
    int high = 0;
    for (int k = 1; k < 4; k++) {
        double a = cf[2 * k - 1], b = cf[2 * k];
        c[3 + k] = CMPLX(0.5 * a, -0.5 * b);
        c[3 - k] = CMPLX(0.5 * a, 0.5 * b);
        if (0.5 * hypot(a, b) > REL_ZERO * scale) high = k;
    }
    int m = 2 * high;
    if (m) {
        double complex lead = c[3 + high];
        for (int j = 0; j <= m; j++) p[j] = c[3 + high - j] / lead;
    }
    return m;
}

static void aberth(const double complex *p, int m, double complex *z) {
    /* Gauss-Seidel Aberth-Ehrlich sweeps; a root whose correction fell below 1e-15 (relative)
     * is frozen */
    int done[6] = {0, 0, 0, 0, 0, 0};
    for (int k = 0; k < m; k++) {
        double ang = 2.0 * M_PI * k / m + 0.7;
        z[k] = CMPLX(cos(ang), sin(ang));
    }
    for (int it = 0; it < 100; it++) {
        int active = 0;
        for (int k = 0; k < m; k++) {
            if (done[k]) continue;
            double complex zk = z[k], f = p[0], df = 0.0, w, s = 0.0;
            for (int j = 1; j <= m; j++) { df = df * zk + f; f = f * zk + p[j]; }
            if (f == 0.0) { done[k] = 1; continue; }
            for (int j = 0; j < m; j++) if (j != k) s += 1.0 / (zk - z[j]);
            if (df == 0.0) w = f;
            else { double complex ratio = f / df; w = ratio / (1.0 - ratio * s); }
            z[k] = zk - w;
            if (cabs(w) < 1e-15 * (1.0 + cabs(zk))) done[k] = 1; else active++;
        }
        if (!active) break;
    }
}

static double polish_one(const double *cf, double t) {
    double a1 = cf[1], b1 = cf[2], a2 = cf[3], b2 = cf[4], a3 = cf[5], b3 = cf[6];
    for (int it = 0; it < 3; it++) {
        double t2 = t * 2.0, t3 = t * 3.0;
        double c1 = cos(t), s1 = sin(t), c2 = cos(t2), s2 = sin(t2), c3 = cos(t3), s3 = sin(t3);
        double val = cf[0] + a1 * c1 + b1 * s1;
        val = val + a2 * c2 + b2 * s2;
        val = val + a3 * c3 + b3 * s3;
        double der = 0.0 + 1.0 * (-a1 * s1 + b1 * c1);
        der = der + 2.0 * (-a2 * s2 + b2 * c2);
        der = der + 3.0 * (-a3 * s3 + b3 * c3);
        double step = fabs(der) > 1e-300 ? val / der : 0.0;
        t = t - fmin(fmax(step, -0.05), 0.05);
    }
    return t;
}

static int translation(const double *r, double th, double *out_t, double *out_res) {
    double c = cos(th), s = sin(th), v[9];
    for (int e = 0; e < 9; e++) v[e] = r[3 * e] + r[3 * e + 1] * c + r[3 * e + 2] * s;
    double x0 = v[0], y0 = v[1], b0 = v[2], x1 = v[3], y1 = v[4], b1 = v[5];
    double x2 = v[6], y2 = v[7], b2 = v[8];
    double a00 = x0 * x0 + x1 * x1 + x2 * x2, a01 = x0 * y0 + x1 * y1 + x2 * y2;
    double a11 = y0 * y0 + y1 * y1 + y2 * y2;
    double v0 = x0 * b0 + x1 * b1 + x2 * b2, v1 = y0 * b0 + y1 * b1 + y2 * b2;
    double det = a00 * a11 - a01 * a01;
    if (!(det > 1e-10)) { out_t[0] = out_t[1] = 0.0; *out_res = INFINITY; return 0; }
    double tx = (a11 * v0 - a01 * v1) / det, ty = (a00 * v1 - a01 * v0) / det;
    out_t[0] = tx; out_t[1] = ty;
    *out_res = fmax(fmax(fabs(x0 * tx + y0 * ty - b0), fabs(x1 * tx + y1 * ty - b1)),
                    fabs(x2 * tx + y2 * ty - b2));
    return 1;
}

static void solve_all(npy_intp n, const double *rows, const double *zero_tol, double rel, double *theta,
                      npy_int64 *nroots, double *t, double *res, npy_bool *ok, npy_bool *degen) {
    for (npy_intp i = 0; i < n; i++) {
        const double *r = rows + 27 * i;
        double cf[7];
        double complex p[7], z[6];
        for (int q = 0; q < 6; q++) {
            theta[6 * i + q] = NAN; res[6 * i + q] = INFINITY; ok[6 * i + q] = 0;
            t[12 * i + 2 * q] = t[12 * i + 2 * q + 1] = 0.0;
        }
        nroots[i] = 0;
        coefficients(r, cf);
        double zt;
        if (zero_tol) zt = zero_tol[i];
        else { zt = 0.0; for (int e = 0; e < 27; e++) zt = fmax(zt, fabs(r[e])); zt *= rel; }
        int m = monic(cf, zt, p);
        degen[i] = m < 0;
        if (m <= 0) continue;
        aberth(p, m, z);
        int q = 0;
        for (int j = 0; j < m; j++) {
            if (!(fabs(cabs(z[j]) - 1.0) <= UNIT_CIRCLE_TOL)) continue;
            double t0 = atan2(cimag(z[j]), creal(z[j]));
            double tp = polish_one(cf, t0);
            double th = fabs(tp - t0) < 0.1 ? tp : t0;
            double x = th + M_PI;
            if (x < 0.0) x += 2.0 * M_PI; else if (x >= 2.0 * M_PI) x -= 2.0 * M_PI;
            th = x - M_PI;
            theta[6 * i + q] = th;
            ok[6 * i + q] = (npy_bool)translation(r, th, t + 12 * i + 2 * q, res + 6 * i + q);
            q++;
        }
        nroots[i] = q;
    }
}

static PyObject *py_solve(PyObject *self, PyObject *args) {
    PyObject *rows_o, *tol_o;
    if (!PyArg_ParseTuple(args, "OO", &rows_o, &tol_o)) return NULL;
    PyArrayObject *rows = (PyArrayObject *)PyArray_FROMANY(rows_o, NPY_DOUBLE, 4, 4,
                                                           NPY_ARRAY_IN_ARRAY);
    if (!rows) return NULL;
    /* zero_tol: an (N,) array, or a float relative to max |rows[i]| (as placement.py does) */
    double rel = 0.0;
    PyArrayObject *tol = NULL;
    if (PyFloat_Check(tol_o)) {
        rel = PyFloat_AS_DOUBLE(tol_o);
    } else {
        tol = (PyArrayObject *)PyArray_FROMANY(tol_o, NPY_DOUBLE, 1, 1, NPY_ARRAY_IN_ARRAY);
        if (!tol) { Py_DECREF(rows); return NULL; }
    }
    npy_intp *sh = PyArray_DIMS(rows), n = sh[0];
    if (sh[1] != 3 || sh[2] != 3 || sh[3] != 3 || (tol && PyArray_DIM(tol, 0) != n)) {
        Py_DECREF(rows); Py_XDECREF(tol);
        PyErr_SetString(PyExc_ValueError, "rows must be (N,3,3,3) and zero_tol (N,)");
        return NULL;
    }
    npy_intp d2[2] = {n, 6}, d3[3] = {n, 6, 2}, d1[1] = {n};
    PyObject *theta = PyArray_SimpleNew(2, d2, NPY_DOUBLE);
    PyObject *nr = PyArray_SimpleNew(1, d1, NPY_INT64);
    PyObject *t = PyArray_SimpleNew(3, d3, NPY_DOUBLE);
    PyObject *res = PyArray_SimpleNew(2, d2, NPY_DOUBLE);
    PyObject *ok = PyArray_SimpleNew(2, d2, NPY_BOOL);
    PyObject *dg = PyArray_SimpleNew(1, d1, NPY_BOOL);
    if (!theta || !nr || !t || !res || !ok || !dg) {
        Py_XDECREF(theta); Py_XDECREF(nr); Py_XDECREF(t); Py_XDECREF(res); Py_XDECREF(ok);
        Py_XDECREF(dg); Py_DECREF(rows); Py_XDECREF(tol); return NULL;
    }
    const double *rp = PyArray_DATA(rows), *tp = tol ? PyArray_DATA(tol) : NULL;
    Py_BEGIN_ALLOW_THREADS
    solve_all(n, rp, tp, rel, PyArray_DATA((PyArrayObject *)theta), PyArray_DATA((PyArrayObject *)nr),
              PyArray_DATA((PyArrayObject *)t), PyArray_DATA((PyArrayObject *)res),
              PyArray_DATA((PyArrayObject *)ok), PyArray_DATA((PyArrayObject *)dg));
    Py_END_ALLOW_THREADS
    Py_DECREF(rows); Py_XDECREF(tol);
    return Py_BuildValue("(NNNNNN)", theta, nr, t, res, ok, dg);
}

static PyMethodDef methods[] = {
    {"solve", py_solve, METH_VARARGS, "pose-from-three roots and translations"},
    {NULL, NULL, 0, NULL}};
static struct PyModuleDef mod = {PyModuleDef_HEAD_INIT, "_kern_c", NULL, -1, methods};

PyMODINIT_FUNC PyInit__kern_c(void) {
    import_array();
    for (int j = 0; j < 7; j++) {
        double st = 2.0 * M_PI * j / 7.0;
        CS[j] = cos(st); SN[j] = sin(st);
        for (int k = 0; k < 3; k++) { CK[k][j] = cos((k + 1) * st); SK[k][j] = sin((k + 1) * st); }
    }
    return PyModule_Create(&mod);
}
