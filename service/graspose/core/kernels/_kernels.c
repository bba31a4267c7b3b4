/* graspose.core.kernels._kernels: graspose's compiled kernels (docs/kernels.md).
 *
 * Each serves one case and thousands alike.  The placement kernel: for each hypothesis triple, the
 * 7-sample DFT of the 3x3 determinant det [A(theta) | b(theta)], its roots as a polynomial in
 * z = exp(i theta) (a quadratic in closed form, else Aberth-Ehrlich; no LAPACK), three guarded
 * Newton steps on the real angle,
 * the orientation masks at the root's bin, the least-squares translation, and the segment and
 * open-side tests.  docs/solver.md has the mathematics; pose3.py and placement.py the Python
 * side, which allocates every output and passes contiguous buffers (so only Python.h is needed
 * to build this: no numpy headers).
 *
 * Functions (all buffers C-contiguous; float64 unless said):
 *   roots(rows (N,3,3,3), rel_zero_tol, theta (N,6), t (N,6,2), res (N,6), ok (N,6) uint8,
 *         degenerate (N,) uint8) -> None
 *       Every real-theta root of each triple, finite ones first and NaN after, with its
 *       translation, largest row residual and whether the 2x2 system was well conditioned.
 *   place(rows (H,3,3), triples (T,3) int64, kind (H,) int64, seg_a (H,2), seg_b (H,2),
 *         feature (H,2), side_a (H,4,2), side_b (H,4,2), theta_bits (H,B) uint8 with B = 0
 *         or 128, distance, side_slack, out_pose (6T,3), out_which (6T,) int64) -> int
 *       The accepted placements of the triples, in triple order, and the count written.
 *   blocked(corner (R,2), velocity (R,2), speed (R,), end (R,2), normal (R,2), pivot (R,2),
 *           sense (R,), joint (R,) int64, n_joints, points (P*V,2), nxt (P*V,2),
 *           normals (P*V,2), V, distance, direction, resolution, out (P,) uint8) -> None
 *       Whether every joint is blocked at each of P placements of a V-gon (verify.all_blocked):
 *       R body corners and the body edges that start at them, 4 per stopped body.
 *   touched(features (P*V,F), V, F, roots (F,3R), segment (F,4R), limit (R,), touch_eps,
 *           out (P,) uint8) -> None
 *       Whether any of R sweep rows touches each of P placements below its limit
 *       (sweep.touches_before; the rows' coefficients are bilinear in the object's features).
 *   triples(adjacency (N,N) uint8, masks (N,2) uint64, n_anchor, start, chunk_pairs,
 *           out (C,3) int64) -> (count, next_start, pairs)
 *       The consistent triples of rows start.. (hypotheses.consistent_triples), whole rows
 *       only: a row that does not fit in out is left for the next call.
 *   overlaps(features (P*V,F), V, F, factor (F,2E), corner_y (E,), next_corner (E,) int64,
 *            y0 (P*V,), y1 (P*V,), dir_y (P*V,), out (P,) uint8) -> None
 *       Whether each of P placements overlaps any of E/4 inset bodies (overlap.overlap_any).
 *   pairs(ve (A,), ev (B,), v_of (A,), f_of (A,), p_of (B,), e_of (B,) int64, vpos (V,2),
 *         fa (F,2), fb (F,2), ppos (P,2), ea (E,2), eb (E,2), masks (N,2) uint64, slack,
 *         out (N,N) uint8) -> None
 *       The pairwise distance-interval test of N hypotheses, A of them VE and B EV, each
 *       naming its distinct features (hypotheses.pair_consistency).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <complex.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define UNIT_CIRCLE_TOL 2e-2 /* roots this far off |z| = 1 still count (near double roots) */
#define REL_ZERO 1e-12       /* harmonics below this share of the largest coefficient drop */
#define THETA_BINS 128       /* the orientation masks' bins (hypotheses.THETA_BINS) */
#define VE 0                 /* hypotheses.VE; EV is 1 */
#define TWO_PI (2.0 * M_PI)
#ifndef KERNEL_SOURCE_SHA256
#define KERNEL_SOURCE_SHA256 ""
#endif

static double CS[7], SN[7], CK[3][7], SK[3][7];

/* The trigonometric coefficients (a0, a1, b1, a2, b2, a3, b3) of the triple's determinant;
 * r[(row * 3 + col) * 3 + basis], basis (1, cos, sin). */
static void coefficients(const double *r, double *out) {
    double d[7];
    for (int j = 0; j < 7; j++) {
        double c = CS[j], s = SN[j], m[9];
        for (int e = 0; e < 9; e++) m[e] = r[3 * e] + r[3 * e + 1] * c + r[3 * e + 2] * s;
        d[j] = m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) +
               m[2] * (m[3] * m[7] - m[4] * m[6]);
    }
    double a0 = 0.0;
    for (int j = 0; j < 7; j++) a0 += d[j];
    out[0] = a0 / 7.0;
    for (int k = 0; k < 3; k++) {
        double a = 0.0, b = 0.0;
        for (int j = 0; j < 7; j++) {
            a += d[j] * CK[k][j];
            b += d[j] * SK[k][j];
        }
        out[1 + 2 * k] = (2.0 / 7.0) * a;
        out[2 + 2 * k] = (2.0 / 7.0) * b;
    }
}

/* The degree m of the monic polynomial p[0..m] (highest power first) in z whose roots on the
 * unit circle are the determinant's real roots; 0 when it has none, -1 when the determinant is
 * identically zero (the triple does not fix the pose). */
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

static inline double norm2(double complex z) { return creal(z) * creal(z) + cimag(z) * cimag(z); }

/* Aberth-Ehrlich iteration (Gauss-Seidel sweeps) for the m roots z of the monic p.  A root
 * whose correction fell below 1e-15 (relative) is frozen.  Returns 0 if every root is finite. */
static int aberth(const double complex *p, int m, double complex *z, double start) {
    int done[6] = {0, 0, 0, 0, 0, 0};
    /* start on the circle of the roots' geometric mean radius |p[m]|^(1/m) */
    double radius = pow(cabs(p[m]), 1.0 / m);
    if (!(radius > 1e-3 && radius < 1e3)) radius = 1.0;
    for (int k = 0; k < m; k++) {
        double ang = TWO_PI * k / m + start;
        z[k] = CMPLX(radius * cos(ang), radius * sin(ang));
    }
    for (int it = 0; it < 200; it++) {
        int active = 0;
        for (int k = 0; k < m; k++) {
            if (done[k]) continue;
            double complex zk = z[k], f = p[0], df = 0.0, w, s = 0.0;
            for (int j = 1; j <= m; j++) {
                df = df * zk + f;
                f = f * zk + p[j];
            }
            if (f == 0.0) {
                done[k] = 1;
                continue;
            }
            for (int j = 0; j < m; j++)
                if (j != k) s += 1.0 / (zk - z[j]);
            if (df == 0.0) {
                w = f;
            } else {
                double complex ratio = f / df, den = 1.0 - ratio * s;
                w = den == 0.0 ? ratio : ratio / den;
            }
            z[k] = zk - w;
            if (norm2(w) < 1e-30 * (1.0 + norm2(zk))) /* |w| below 1e-15 of the root's size */
                done[k] = 1;
            else
                active++;
        }
        if (!active) break;
    }
    for (int k = 0; k < m; k++)
        if (!isfinite(creal(z[k])) || !isfinite(cimag(z[k]))) return 1;
    return 0;
}

/* Three guarded Newton steps on the real root t of the trigonometric polynomial cf. */
static double polish(const double *cf, double t) {
    double a1 = cf[1], b1 = cf[2], a2 = cf[3], b2 = cf[4], a3 = cf[5], b3 = cf[6];
    for (int it = 0; it < 3; it++) {
        /* the second and third harmonics by the angle-sum formulas: two library calls, not six */
        double c1 = cos(t), s1 = sin(t);
        double c2 = c1 * c1 - s1 * s1, s2 = 2.0 * s1 * c1;
        double c3 = c2 * c1 - s2 * s1, s3 = s2 * c1 + c2 * s1;
        double val = cf[0] + a1 * c1 + b1 * s1 + a2 * c2 + b2 * s2 + a3 * c3 + b3 * s3;
        double der = (-a1 * s1 + b1 * c1) + 2.0 * (-a2 * s2 + b2 * c2) + 3.0 * (-a3 * s3 + b3 * c3);
        double step = fabs(der) > 1e-300 ? val / der : 0.0;
        t = t - fmin(fmax(step, -0.05), 0.05);
    }
    return t;
}

/* The real-theta roots (in [-pi, pi), eigenvalue order) of the triple r; returns their count,
 * or -1 when the determinant is identically zero. */
static int triple_roots(const double *r, double rel_zero_tol, double *theta) {
    double cf[7], zt = 0.0;
    double complex p[7], z[6];
    coefficients(r, cf);
    for (int e = 0; e < 27; e++) zt = fmax(zt, fabs(r[e]));
    int m = monic(cf, rel_zero_tol * zt, p);
    if (m <= 0) return m;
    if (m == 2) { /* a quadratic (every triple of three vertex contacts): in closed form */
        double complex root = csqrt(p[1] * p[1] - 4.0 * p[2]);
        /* the larger of -p1 +- root first, the other from the product p2 (no cancellation) */
        double complex big = creal(conj(p[1]) * root) >= 0.0 ? -0.5 * (p[1] + root)
                                                               : -0.5 * (p[1] - root);
        if (big == 0.0) return 0; /* p1 = p2 = 0: a double root at 0, off the unit circle */
        z[0] = big;
        z[1] = p[2] / big;
    } else if (aberth(p, m, z, 0.7) && aberth(p, m, z, 0.3)) {
        return 0;
    }
    int q = 0;
    for (int j = 0; j < m; j++) {
        if (!(fabs(cabs(z[j]) - 1.0) <= UNIT_CIRCLE_TOL)) continue;
        double t0 = atan2(cimag(z[j]), creal(z[j]));
        double tp = polish(cf, t0);
        double th = fabs(tp - t0) < 0.1 ? tp : t0;
        double x = th + M_PI; /* into [-pi, pi): x lies in [-0.15, 2 pi + 0.15] */
        if (x < 0.0)
            x += TWO_PI;
        else if (x >= TWO_PI)
            x -= TWO_PI;
        theta[q++] = x - M_PI;
    }
    return q;
}

/* The least-squares translation of the triple r at angle th, and its largest row residual
 * (metres: rows have unit normals).  0 when the 2x2 normal equations are ill conditioned. */
static int translation(const double *r, double c, double s, double *out_t, double *out_res) {
    double v[9];
    for (int e = 0; e < 9; e++) v[e] = r[3 * e] + r[3 * e + 1] * c + r[3 * e + 2] * s;
    double x0 = v[0], y0 = v[1], b0 = v[2], x1 = v[3], y1 = v[4], b1 = v[5];
    double x2 = v[6], y2 = v[7], b2 = v[8];
    double a00 = x0 * x0 + x1 * x1 + x2 * x2, a01 = x0 * y0 + x1 * y1 + x2 * y2;
    double a11 = y0 * y0 + y1 * y1 + y2 * y2;
    double v0 = x0 * b0 + x1 * b1 + x2 * b2, v1 = y0 * b0 + y1 * b1 + y2 * b2;
    double det = a00 * a11 - a01 * a01;
    if (!(det > 1e-10)) {
        out_t[0] = out_t[1] = 0.0;
        *out_res = INFINITY;
        return 0;
    }
    double tx = (a11 * v0 - a01 * v1) / det, ty = (a00 * v1 - a01 * v0) / det;
    out_t[0] = tx;
    out_t[1] = ty;
    *out_res = fmax(fmax(fabs(x0 * tx + y0 * ty - b0), fabs(x1 * tx + y1 * ty - b1)),
                    fabs(x2 * tx + y2 * ty - b2));
    return 1;
}

static void roots_all(Py_ssize_t n, const double *rows, double rel_zero_tol, double *theta,
                      double *t, double *res, uint8_t *ok, uint8_t *degenerate) {
    for (Py_ssize_t i = 0; i < n; i++) {
        const double *r = rows + 27 * i;
        double th[6];
        for (int q = 0; q < 6; q++) {
            theta[6 * i + q] = NAN;
            res[6 * i + q] = INFINITY;
            ok[6 * i + q] = 0;
            t[12 * i + 2 * q] = t[12 * i + 2 * q + 1] = 0.0;
        }
        int nq = triple_roots(r, rel_zero_tol, th);
        degenerate[i] = nq < 0;
        for (int q = 0; q < nq; q++) {
            theta[6 * i + q] = th[q];
            ok[6 * i + q] = (uint8_t)translation(r, cos(th[q]), sin(th[q]), t + 12 * i + 2 * q,
                                                 res + 6 * i + q);
        }
    }
}

/* Whether the open side of hypothesis h's pairs (a, b) allows bin `bin`: a . R(theta) b =
 * cos(theta - phi) >= -sin(slack) over the bin, widened by half a bin (hypotheses.arc_mask). */
static int arc_allows(const double *sa, const double *sb, double slack, int bin) {
    const double bw = TWO_PI / THETA_BINS, centre = (bin + 0.5) * bw;
    for (int k = 0; k < 4; k++) {
        double ux = sa[2 * k], uy = sa[2 * k + 1], wx = sb[2 * k], wy = sb[2 * k + 1];
        double dot = ux * wx + uy * wy, crs = ux * wy - uy * wx;
        if (fabs(dot) + fabs(crs) == 0.0) continue; /* padding allows every bin */
        double x = centre - atan2(-crs, dot) + M_PI; /* in [0, 4 pi) */
        if (x >= TWO_PI) x -= TWO_PI;
        if (!(fabs(x - M_PI) <= 0.5 * M_PI + slack + 0.5 * bw)) return 0;
    }
    return 1;
}

typedef struct {
    const double *rows, *seg_a, *seg_b, *feature, *side_a, *side_b;
    const int64_t *kind;
    const uint8_t *bits; /* (H, THETA_BINS) or NULL */
    double distance, slack;
} Table;

static Py_ssize_t place_all(const Table *tab, Py_ssize_t n_triples, const int64_t *triples,
                            double *out_pose, int64_t *out_which) {
    const double floor_ = -sin(fmin(tab->slack, 0.5 * M_PI));
    Py_ssize_t n_out = 0;
    for (Py_ssize_t i = 0; i < n_triples; i++) {
        const int64_t *hs = triples + 3 * i;
        double r[27], th[6], ref = 0.0;
        for (int q = 0; q < 3; q++)
            for (int e = 0; e < 9; e++) r[9 * q + e] = tab->rows[9 * hs[q] + e];
        for (int e = 0; e < 27; e++) ref = fmax(ref, fabs(r[e]));
        int nq = triple_roots(r, 1e-12, th);
        for (int q = 0; q < nq; q++) {
            double wrapped = th[q] < 0.0 ? th[q] + TWO_PI : th[q];
            int bin = (int)floor(wrapped / (TWO_PI / THETA_BINS)) % THETA_BINS;
            int good = 1;
            for (int k = 0; k < 3 && good; k++) { /* the orientation masks at the root's bin */
                int64_t h = hs[k];
                good = tab->bits ? tab->bits[THETA_BINS * h + bin] != 0
                                 : arc_allows(tab->side_a + 8 * h, tab->side_b + 8 * h, tab->slack,
                                              bin);
            }
            if (!good) continue;
            double c = cos(th[q]), s = sin(th[q]), tr[2], res;
            if (!translation(r, c, s, tr, &res)) continue;
            if (!(res <= tab->distance + 1e-12 * ref)) continue;
            for (int k = 0; k < 3 && good; k++) { /* each contact on its segment, open sides */
                int64_t h = hs[k];
                const double *a = tab->seg_a + 2 * h, *b = tab->seg_b + 2 * h;
                const double *p = tab->feature + 2 * h;
                double sx = b[0] - a[0], sy = b[1] - a[1], seg_len2 = sx * sx + sy * sy;
                double qx, qy;
                if (tab->kind[h] == VE) { /* the object vertex into the palm frame */
                    qx = c * p[0] - s * p[1] + tr[0];
                    qy = s * p[0] + c * p[1] + tr[1];
                } else { /* the hand point into the object frame */
                    double dx = p[0] - tr[0], dy = p[1] - tr[1];
                    qx = c * dx + s * dy;
                    qy = -s * dx + c * dy;
                }
                /* a degenerate segment gives NaN and fails, as numpy's arithmetic did */
                double u = ((qx - a[0]) * sx + (qy - a[1]) * sy) / seg_len2;
                double margin = tab->distance / sqrt(seg_len2) + 1e-9;
                good = u >= -margin && u <= 1.0 + margin;
                const double *sa = tab->side_a + 8 * h, *sb = tab->side_b + 8 * h;
                for (int j = 0; j < 4 && good; j++) {
                    double ux = sa[2 * j], uy = sa[2 * j + 1], wx = sb[2 * j], wy = sb[2 * j + 1];
                    double dot = ux * wx + uy * wy, crs = ux * wy - uy * wx;
                    good = c * dot - s * crs >= floor_;
                }
            }
            if (!good) continue;
            out_pose[3 * n_out] = tr[0];
            out_pose[3 * n_out + 1] = tr[1];
            out_pose[3 * n_out + 2] = th[q];
            out_which[n_out++] = (int64_t)i;
        }
    }
    return n_out;
}

/* a * b, or -1 when either is negative or the product does not fit: the counts the checks
 * below compare with a buffer's length come from the caller's integers. */
static Py_ssize_t mul(Py_ssize_t a, Py_ssize_t b) {
    Py_ssize_t p;
    if (a < 0 || b < 0 || __builtin_mul_overflow(a, b, &p)) return -1;
    return p;
}

/* A buffer argument's checks: its byte size must be count * item. */
static int sized(Py_buffer *b, Py_ssize_t count, Py_ssize_t item, const char *name) {
    if (count < 0 || count > PY_SSIZE_T_MAX / item) {
        PyErr_Format(PyExc_ValueError, "%s: the sizes given overflow", name);
        return 0;
    }
    if (b->len != count * item) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", name, b->len, count * item);
        return 0;
    }
    return 1;
}

/* An int64 index array's checks: every index lies in 0..bound-1. */
static int indices_in(Py_buffer *b, Py_ssize_t bound, const char *name) {
    const int64_t *x = b->buf;
    for (Py_ssize_t k = 0; k < b->len / (Py_ssize_t)sizeof(int64_t); k++) {
        if (x[k] < 0 || x[k] >= bound) {
            PyErr_Format(PyExc_IndexError, "%s: %lld outside 0..%zd", name, (long long)x[k],
                         bound - 1);
            return 0;
        }
    }
    return 1;
}

static PyObject *py_roots(PyObject *self, PyObject *args) {
    Py_buffer rows, theta, t, res, ok, dg;
    double rel;
    if (!PyArg_ParseTuple(args, "y*dw*w*w*w*w*", &rows, &rel, &theta, &t, &res, &ok, &dg))
        return NULL;
    Py_ssize_t n = rows.len / (27 * (Py_ssize_t)sizeof(double));
    PyObject *out = NULL;
    if (sized(&rows, 27 * n, sizeof(double), "rows") && sized(&theta, 6 * n, sizeof(double), "theta") &&
        sized(&t, 12 * n, sizeof(double), "t") && sized(&res, 6 * n, sizeof(double), "res") &&
        sized(&ok, 6 * n, 1, "ok") && sized(&dg, n, 1, "degenerate")) {
        Py_BEGIN_ALLOW_THREADS roots_all(n, rows.buf, rel, theta.buf, t.buf, res.buf, ok.buf, dg.buf);
        Py_END_ALLOW_THREADS out = Py_None;
        Py_INCREF(out);
    }
    PyBuffer_Release(&rows);
    PyBuffer_Release(&theta);
    PyBuffer_Release(&t);
    PyBuffer_Release(&res);
    PyBuffer_Release(&ok);
    PyBuffer_Release(&dg);
    return out;
}

static PyObject *py_place(PyObject *self, PyObject *args) {
    Py_buffer rows, triples, kind, seg_a, seg_b, feature, side_a, side_b, bits, pose, which;
    double distance, slack;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*y*ddw*w*", &rows, &triples, &kind, &seg_a,
                          &seg_b, &feature, &side_a, &side_b, &bits, &distance, &slack, &pose,
                          &which))
        return NULL;
    Py_buffer *all[] = {&rows, &triples, &kind, &seg_a, &seg_b, &feature,
                        &side_a, &side_b, &bits, &pose, &which};
    Py_ssize_t h = kind.len / (Py_ssize_t)sizeof(int64_t);
    Py_ssize_t n = triples.len / (3 * (Py_ssize_t)sizeof(int64_t));
    PyObject *out = NULL;
    int ok = sized(&rows, 9 * h, sizeof(double), "rows") &&
             sized(&triples, 3 * n, sizeof(int64_t), "triples") &&
             sized(&seg_a, 2 * h, sizeof(double), "seg_a") &&
             sized(&seg_b, 2 * h, sizeof(double), "seg_b") &&
             sized(&feature, 2 * h, sizeof(double), "feature") &&
             sized(&side_a, 8 * h, sizeof(double), "side_a") &&
             sized(&side_b, 8 * h, sizeof(double), "side_b") &&
             (bits.len == 0 || sized(&bits, THETA_BINS * h, 1, "theta_bits")) &&
             sized(&pose, 18 * n, sizeof(double), "out_pose") &&
             sized(&which, 6 * n, sizeof(int64_t), "out_which");
    const int64_t *tri = triples.buf;
    for (Py_ssize_t i = 0; ok && i < 3 * n; i++) {
        if (tri[i] < 0 || tri[i] >= h) {
            PyErr_Format(PyExc_IndexError, "triples: hypothesis %lld outside 0..%zd",
                         (long long)tri[i], h - 1);
            ok = 0;
        }
    }
    if (ok) {
        Table tab = {rows.buf, seg_a.buf, seg_b.buf, feature.buf, side_a.buf, side_b.buf,
                     kind.buf, bits.len ? bits.buf : NULL, distance, slack};
        Py_ssize_t count;
        Py_BEGIN_ALLOW_THREADS count = place_all(&tab, n, tri, pose.buf, which.buf);
        Py_END_ALLOW_THREADS out = PyLong_FromSsize_t(count);
    }
    for (size_t k = 0; k < sizeof(all) / sizeof(all[0]); k++) PyBuffer_Release(all[k]);
    return out;
}

/* ---- the blocked test (verify.all_blocked) ------------------------------------------------ */

typedef struct {
    const double *corner, *velocity, *speed, *end, *normal, *pivot, *sense;
    const int64_t *joint;
    Py_ssize_t n_rows; /* body corners = body edges (4 per stopped body) */
    double distance, direction, resolution, cone_slack;
} Blocks;

static double segment_distance(double px, double py, const double *a, const double *b) {
    double abx = b[0] - a[0], aby = b[1] - a[1];
    double t = ((px - a[0]) * abx + (py - a[1]) * aby) / fmax(abx * abx + aby * aby, 1e-300);
    t = fmin(fmax(t, 0.0), 1.0);
    double ex = px - (a[0] + t * abx), ey = py - (a[1] + t * aby);
    return sqrt(ex * ex + ey * ey);
}

/* Whether turning the joint drives body corner `corner` into the object at its vertex
 * `vertex` (0..n_v-1 of the placement's points `pts`) when the two touch: the corner's motion
 * must lie in the cone of the object's edges at the vertex and the reversed body edges at the
 * corner (a reflex vertex always blocks; verify._corner_vertex_blocks in docs/solver.md). */
static int corner_vertex_blocks(const Blocks *bk, const double *pts, Py_ssize_t n_v,
                                Py_ssize_t corner, Py_ssize_t vertex) {
    const double *here = pts + 2 * vertex, *prev = pts + 2 * ((vertex + n_v - 1) % n_v);
    const double *next = pts + 2 * ((vertex + 1) % n_v);
    Py_ssize_t body = corner - corner % 4;
    const double *c = bk->corner + 2 * corner;
    const double *c_next = bk->corner + 2 * (body + (corner % 4 + 1) % 4);
    const double *c_prev = bk->corner + 2 * (body + (corner % 4 + 3) % 4);
    double vx = bk->velocity[2 * corner], vy = bk->velocity[2 * corner + 1];
    double gens[4][2] = {{prev[0] - here[0], prev[1] - here[1]},
                         {next[0] - here[0], next[1] - here[1]},
                         {c[0] - c_next[0], c[1] - c_next[1]},
                         {c[0] - c_prev[0], c[1] - c_prev[1]}};
    if (gens[1][0] * gens[0][1] - gens[1][1] * gens[0][0] < 0.0) return 1; /* reflex vertex */
    if (vx == 0.0 && vy == 0.0) return 0;
    double left = INFINITY, right = -INFINITY; /* min of the angles >= -slack, max of <= slack */
    for (int g = 0; g < 4; g++) {
        double phi = atan2(vx * gens[g][1] - vy * gens[g][0], vx * gens[g][0] + vy * gens[g][1]);
        if (phi >= -bk->cone_slack) left = fmin(left, phi);
        if (phi <= bk->cone_slack) right = fmax(right, phi);
    }
    return isfinite(left) && isfinite(right) && left - right <= M_PI;
}

/* Whether every joint is blocked at the placement whose n_v points, edge ends and outward
 * edge normals are pts, nxt and nrm: (i) a body corner near an object edge, moving into the
 * object; (ii) an object vertex near a body edge, the edge moving toward it. A contact where
 * a body corner meets an object vertex (within the resolution) is judged by its cone. */
static int placement_blocked(const Blocks *bk, Py_ssize_t n_joints, const double *pts,
                             const double *nxt, const double *nrm, Py_ssize_t n_v,
                             uint8_t *joint_blocked) {
    memset(joint_blocked, 0, (size_t)n_joints);
    Py_ssize_t left = n_joints;
    for (Py_ssize_t j = 0; j < bk->n_rows && left > 0; j++) {
        int64_t joint = bk->joint[j];
        if (joint_blocked[joint]) continue;
        const double *h = bk->corner + 2 * j, *v = bk->velocity + 2 * j;
        const double *e0 = bk->corner + 2 * j, *e1 = bk->end + 2 * j, *en = bk->normal + 2 * j;
        const double *pv = bk->pivot + 2 * j;
        double speed = bk->speed[j], sense = bk->sense[j];
        int hit = 0;
        for (Py_ssize_t k = 0; k < n_v && !hit; k++) {
            /* (i) corner j near object edge k */
            const double *a = pts + 2 * k, *b = nxt + 2 * k, *m = nrm + 2 * k;
            if (speed > bk->resolution && segment_distance(h[0], h[1], a, b) <= bk->distance &&
                -(v[0] * m[0] + v[1] * m[1]) >= -bk->direction * speed) {
                int at_start = hypot(a[0] - h[0], a[1] - h[1]) <= bk->resolution;
                int at_end = hypot(b[0] - h[0], b[1] - h[1]) <= bk->resolution;
                hit = (at_start || at_end)
                          ? corner_vertex_blocks(bk, pts, n_v, j, at_start ? k : (k + 1) % n_v)
                          : 1;
                if (hit) break;
            }
            /* (ii) object vertex k near body edge j */
            double x = a[0], y = a[1];
            double vqx = sense * -(y - pv[1]), vqy = sense * (x - pv[0]);
            double sq = sqrt(vqx * vqx + vqy * vqy);
            if (sq > bk->resolution && segment_distance(x, y, e0, e1) <= bk->distance &&
                vqx * en[0] + vqy * en[1] >= -bk->direction * sq) {
                Py_ssize_t j_next = j - j % 4 + (j % 4 + 1) % 4;
                const double *c1 = bk->corner + 2 * j_next;
                int at_start = hypot(e0[0] - x, e0[1] - y) <= bk->resolution;
                int at_end = hypot(c1[0] - x, c1[1] - y) <= bk->resolution;
                hit = (at_start || at_end)
                          ? corner_vertex_blocks(bk, pts, n_v, at_start ? j : j_next, k)
                          : 1;
            }
        }
        if (hit) {
            joint_blocked[joint] = 1;
            left--;
        }
    }
    return left == 0;
}

static PyObject *py_blocked(PyObject *self, PyObject *args) {
    Py_buffer corner, velocity, speed, end, normal, pivot, sense, joint, pts, nxt, nrm, out;
    Py_ssize_t n_joints, n_v;
    double distance, direction, resolution;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*ny*y*y*ndddw*", &corner, &velocity, &speed,
                          &end, &normal, &pivot, &sense, &joint, &n_joints, &pts, &nxt, &nrm,
                          &n_v, &distance, &direction, &resolution, &out))
        return NULL;
    Py_buffer *all[] = {&corner, &velocity, &speed, &end, &normal, &pivot,
                        &sense,  &joint,    &pts,   &nxt, &nrm,    &out};
    Py_ssize_t r = speed.len / (Py_ssize_t)sizeof(double), n_p = out.len;
    PyObject *result = NULL;
    uint8_t *scratch = NULL;
    int ok = n_v > 0 && n_joints > 0 && sized(&corner, 2 * r, sizeof(double), "corner") &&
             sized(&velocity, 2 * r, sizeof(double), "velocity") &&
             sized(&end, 2 * r, sizeof(double), "end") &&
             sized(&normal, 2 * r, sizeof(double), "normal") &&
             sized(&pivot, 2 * r, sizeof(double), "pivot") &&
             sized(&sense, r, sizeof(double), "sense") &&
             sized(&joint, r, sizeof(int64_t), "joint") &&
             sized(&pts, mul(2 * n_p, n_v), sizeof(double), "points") &&
             sized(&nxt, mul(2 * n_p, n_v), sizeof(double), "nxt") &&
             sized(&nrm, mul(2 * n_p, n_v), sizeof(double), "normals");
    if (!ok && !PyErr_Occurred())
        PyErr_SetString(PyExc_ValueError, "n_vertices and n_joints must be positive");
    if (ok && (r % 4 != 0)) {
        PyErr_SetString(PyExc_ValueError, "corner: rows come 4 per body");
        ok = 0;
    }
    const int64_t *jt = joint.buf;
    ok = ok && indices_in(&joint, n_joints, "joint");
    if (ok && !(scratch = PyMem_Malloc((size_t)n_joints))) {
        PyErr_NoMemory();
        ok = 0;
    }
    if (ok) {
        Blocks bk = {corner.buf, velocity.buf, speed.buf, end.buf,  normal.buf,
                     pivot.buf,  sense.buf,    jt,        r,        distance,
                     direction,  resolution,   asin(fmin(1.0, direction))};
        uint8_t *o = out.buf;
        const double *p = pts.buf, *q = nxt.buf, *m = nrm.buf;
        Py_BEGIN_ALLOW_THREADS for (Py_ssize_t i = 0; i < n_p; i++) o[i] =
            (uint8_t)placement_blocked(&bk, n_joints, p + 2 * n_v * i, q + 2 * n_v * i,
                                       m + 2 * n_v * i, n_v, scratch);
        Py_END_ALLOW_THREADS result = Py_None;
        Py_INCREF(result);
    }
    PyMem_Free(scratch);
    for (size_t k = 0; k < sizeof(all) / sizeof(all[0]); k++) PyBuffer_Release(all[k]);
    return result;
}

/* ---- the early-touch sweep (sweep.touches_before) ----------------------------------------- */

#define TWO_PI_LESS_ANGLE_EPS (TWO_PI - 1e-12) /* sweep._ANGLE_EPS: a root this close to a full
                                                  turn wraps to 0 */
#define SEG_EPS 1e-9                           /* sweep._SEG_EPS */

/* Whether any sweep row touches the placement whose V object features (rows of
 * PlacedPolygons.features) are `features`: a row's crossing K + A cos d + B sin d (its rotating
 * point's signed distance to a line) enters below the row's limit, and the point then lies on
 * the segment, G + U cos d + W sin d over L in [0, 1]. K, A, B and G, U, W, L are bilinear in
 * (feature, row): features . roots[:, 3r + i] and features . segment[:, 4r + i]. */
static int placement_touched(const double *features, Py_ssize_t n_v, Py_ssize_t n_f,
                             const double *roots, const double *segment, const double *limit,
                             Py_ssize_t n_r, double touch_eps) {
    const double slack = touch_eps * touch_eps * (1e9 + 1.0) * 2.0;
    for (Py_ssize_t v = 0; v < n_v; v++) {
        const double *x = features + n_f * v;
        for (Py_ssize_t r = 0; r < n_r; r++) {
            double k = 0.0, a = 0.0, b = 0.0;
            for (Py_ssize_t f = 0; f < n_f; f++) {
                const double *col = roots + 3 * n_r * f + 3 * r;
                k += x[f] * col[0];
                a += x[f] * col[1];
                b += x[f] * col[2];
            }
            /* a root exists where |K| <= hypot(A, B), or the point starts on the line */
            if (!(k * k <= (a * a + b * b) * (1.0 + 1e-9) + slack)) continue;
            double ratio = -k / hypot(a, b);
            double delta = atan2(b, a) + acos(ratio); /* NaN when |ratio| > 1 */
            if (delta < 0.0) delta += TWO_PI;
            int wrap = delta > TWO_PI_LESS_ANGLE_EPS;
            int start = fabs(k + a) <= touch_eps && b < 0.0;
            if (!(start || (fabs(ratio) <= 1.0 && (delta < limit[r] || wrap)))) continue;
            if (start || wrap) delta = 0.0;
            double g = 0.0, u = 0.0, w = 0.0, l = 0.0;
            for (Py_ssize_t f = 0; f < n_f; f++) {
                const double *col = segment + 4 * n_r * f + 4 * r;
                g += x[f] * col[0];
                u += x[f] * col[1];
                w += x[f] * col[2];
                l += x[f] * col[3];
            }
            double t = (g + cos(delta) * u + sin(delta) * w) / l;
            if (t >= -SEG_EPS && t <= 1.0 + SEG_EPS) return 1;
        }
    }
    return 0;
}

static PyObject *py_touched(PyObject *self, PyObject *args) {
    Py_buffer features, roots, segment, limit, out;
    Py_ssize_t n_v, n_f;
    double touch_eps;
    if (!PyArg_ParseTuple(args, "y*nny*y*y*dw*", &features, &n_v, &n_f, &roots, &segment,
                          &limit, &touch_eps, &out))
        return NULL;
    Py_buffer *all[] = {&features, &roots, &segment, &limit, &out};
    Py_ssize_t n_r = limit.len / (Py_ssize_t)sizeof(double), n_p = out.len;
    PyObject *result = NULL;
    if (n_v > 0 && n_f > 0 &&
        sized(&features, mul(mul(n_p, n_v), n_f), sizeof(double), "features") &&
        sized(&roots, mul(3 * n_r, n_f), sizeof(double), "roots") &&
        sized(&segment, mul(4 * n_r, n_f), sizeof(double), "segment")) {
        uint8_t *o = out.buf;
        const double *x = features.buf;
        Py_BEGIN_ALLOW_THREADS for (Py_ssize_t i = 0; i < n_p; i++) o[i] =
            (uint8_t)placement_touched(x + n_v * n_f * i, n_v, n_f, roots.buf, segment.buf,
                                       limit.buf, n_r, touch_eps);
        Py_END_ALLOW_THREADS result = Py_None;
        Py_INCREF(result);
    } else if (!PyErr_Occurred()) {
        PyErr_SetString(PyExc_ValueError, "n_vertices and n_features must be positive");
    }
    for (size_t k = 0; k < sizeof(all) / sizeof(all[0]); k++) PyBuffer_Release(all[k]);
    return result;
}

/* ---- consistent triples (hypotheses.consistent_triples) ----------------------------------- */

/* Triples (i < j < k), pairwise consistent in adj (N x N, uint8) with three orientation masks
 * (N x 2 words) that share a bit, for i from `start` on (below n_anchor when it is positive:
 * every path holds a contact known to exist).  A row i is done whole or not at all: the rows
 * stop when the pairs expanded reach `chunk_pairs`, or before a row whose triples would not
 * fit in the `capacity` left.  Writes the triples to out (capacity x 3) and returns the count;
 * next_start and pairs (the consistent pairs of the rows done) through the pointers. */
static Py_ssize_t triples_from(const uint8_t *adj, const uint64_t *masks, Py_ssize_t n,
                               Py_ssize_t n_anchor, Py_ssize_t start, Py_ssize_t chunk_pairs,
                               int64_t *out, Py_ssize_t capacity, Py_ssize_t *next_start,
                               Py_ssize_t *pairs) {
    Py_ssize_t stop = n_anchor > 0 ? n_anchor : n, count = 0, i = start;
    *pairs = 0;
    for (; i < stop && *pairs < chunk_pairs; i++) {
        const uint8_t *row_i = adj + n * i;
        const uint64_t mi0 = masks[2 * i], mi1 = masks[2 * i + 1];
        Py_ssize_t row_count = count, row_pairs = 0;
        int full = 0;
        for (Py_ssize_t j = i + 1; j < n && !full; j++) {
            if (!row_i[j]) continue;
            row_pairs++;
            const uint8_t *row_j = adj + n * j;
            const uint64_t mj0 = masks[2 * j] & mi0, mj1 = masks[2 * j + 1] & mi1;
            if (!mj0 && !mj1) continue; /* no bin shared by i and j: no k can share one */
            for (Py_ssize_t k = j + 1; k < n; k++) {
                if (!row_i[k] || !row_j[k]) continue;
                if (!((masks[2 * k] & mj0) | (masks[2 * k + 1] & mj1))) continue;
                if (row_count == capacity) {
                    full = 1;
                    break;
                }
                int64_t *t = out + 3 * row_count++;
                t[0] = i;
                t[1] = j;
                t[2] = k;
            }
        }
        if (full) break; /* this row again, with more room */
        count = row_count;
        *pairs += row_pairs;
    }
    *next_start = i;
    return count;
}

static PyObject *py_triples(PyObject *self, PyObject *args) {
    Py_buffer adj, masks, out;
    Py_ssize_t n_anchor, start, chunk_pairs;
    if (!PyArg_ParseTuple(args, "y*y*nnnw*", &adj, &masks, &n_anchor, &start, &chunk_pairs,
                          &out))
        return NULL;
    Py_ssize_t n = masks.len / (2 * (Py_ssize_t)sizeof(uint64_t));
    Py_ssize_t capacity = out.len / (3 * (Py_ssize_t)sizeof(int64_t));
    PyObject *result = NULL;
    if (sized(&adj, mul(n, n), 1, "adjacency") &&
        sized(&out, 3 * capacity, sizeof(int64_t), "out")) {
        if (start < 0 || n_anchor < 0 || n_anchor > n) {
            PyErr_SetString(PyExc_ValueError, "start and n_anchor must lie in 0..N");
        } else {
            Py_ssize_t count, next_start, pairs;
            Py_BEGIN_ALLOW_THREADS count =
                triples_from(adj.buf, masks.buf, n, n_anchor, start, chunk_pairs, out.buf,
                             capacity, &next_start, &pairs);
            Py_END_ALLOW_THREADS result = Py_BuildValue("(nnn)", count, next_start, pairs);
        }
    }
    PyBuffer_Release(&adj);
    PyBuffer_Release(&masks);
    PyBuffer_Release(&out);
    return result;
}

/* ---- overlap of the object with the hand's bodies (overlap.overlap_any) ------------------- */

/* Whether the placement's interior meets any body, given each object feature's (row of
 * PlacedPolygons.features, V of them) signed distance to each body edge line (side, V x E) and
 * side of the object edge x -> x + d that each body corner lies on (cross, V x E): (a) an
 * object vertex strictly inside a body, (b) an object edge and a body edge crossing properly,
 * (c) a body corner inside the object by the crossing number of a ray in +x. */
static int placement_overlaps(const double *side, const double *cross, Py_ssize_t n_v,
                              Py_ssize_t n_e, const double *corner_y, const int64_t *next_corner,
                              const double *y0, const double *y1, const double *dir_y) {
    for (Py_ssize_t v = 0; v < n_v; v++) /* (a) */
        for (Py_ssize_t b = 0; b < n_e; b += 4) {
            const double *s = side + n_e * v + b;
            if (s[0] < 0.0 && s[1] < 0.0 && s[2] < 0.0 && s[3] < 0.0) return 1;
        }
    for (Py_ssize_t v = 0; v < n_v; v++) { /* (b) */
        const double *s0 = side + n_e * v, *s1 = side + n_e * ((v + 1) % n_v);
        const double *c = cross + n_e * v;
        for (Py_ssize_t e = 0; e < n_e; e++)
            if (s0[e] * s1[e] < 0.0 && c[e] * c[next_corner[e]] < 0.0) return 1;
    }
    for (Py_ssize_t e = 0; e < n_e; e++) { /* (c) */
        int crossings = 0;
        for (Py_ssize_t v = 0; v < n_v; v++)
            if (((y0[v] > corner_y[e]) != (y1[v] > corner_y[e])) &&
                cross[n_e * v + e] * dir_y[v] > 0.0)
                crossings ^= 1;
        if (crossings) return 1;
    }
    return 0;
}

static PyObject *py_overlaps(PyObject *self, PyObject *args) {
    Py_buffer features, factor, corner_y, next_corner, y0, y1, dir_y, out;
    Py_ssize_t n_v, n_f;
    if (!PyArg_ParseTuple(args, "y*nny*y*y*y*y*y*w*", &features, &n_v, &n_f, &factor,
                          &corner_y, &next_corner, &y0, &y1, &dir_y, &out))
        return NULL;
    Py_buffer *all[] = {&features, &factor, &corner_y, &next_corner, &y0, &y1, &dir_y, &out};
    Py_ssize_t n_e = corner_y.len / (Py_ssize_t)sizeof(double), n_p = out.len;
    PyObject *result = NULL;
    double *scratch = NULL;
    int ok = n_v > 0 && n_f > 0 && n_e % 4 == 0 &&
             sized(&features, mul(mul(n_p, n_v), n_f), sizeof(double), "features") &&
             sized(&factor, mul(2 * n_e, n_f), sizeof(double), "factor") &&
             sized(&next_corner, n_e, sizeof(int64_t), "next_corner") &&
             sized(&y0, mul(n_p, n_v), sizeof(double), "y0") &&
             sized(&y1, mul(n_p, n_v), sizeof(double), "y1") &&
             sized(&dir_y, mul(n_p, n_v), sizeof(double), "dir_y");
    if (!ok && !PyErr_Occurred())
        PyErr_SetString(PyExc_ValueError, "n_vertices, n_features > 0 and 4 corners per body");
    const int64_t *nc = next_corner.buf;
    ok = ok && indices_in(&next_corner, n_e, "next_corner");
    Py_ssize_t cells = mul(2, mul(n_v, n_e)); /* n_v is bounded by y0 only when n_p > 0 */
    if (ok && n_p > 0 && n_e > 0 &&
        (cells < 0 || !(scratch = PyMem_Malloc(sizeof(double) * (size_t)cells)))) {
        PyErr_NoMemory();
        ok = 0;
    }
    if (ok) {
        uint8_t *o = out.buf;
        const double *x = features.buf, *fa = factor.buf;
        Py_BEGIN_ALLOW_THREADS for (Py_ssize_t i = 0; i < n_p; i++) {
            if (n_e == 0) {
                o[i] = 0;
                continue;
            }
            double *side = scratch, *cross = scratch + n_v * n_e;
            for (Py_ssize_t v = 0; v < n_v; v++) {
                const double *row = x + n_f * (n_v * i + v);
                for (Py_ssize_t e = 0; e < 2 * n_e; e++) {
                    double acc = 0.0;
                    for (Py_ssize_t f = 0; f < n_f; f++) acc += row[f] * fa[2 * n_e * f + e];
                    if (e < n_e)
                        side[n_e * v + e] = acc;
                    else
                        cross[n_e * v + e - n_e] = acc;
                }
            }
            o[i] = (uint8_t)placement_overlaps(side, cross, n_v, n_e, corner_y.buf, nc,
                                               (const double *)y0.buf + n_v * i,
                                               (const double *)y1.buf + n_v * i,
                                               (const double *)dir_y.buf + n_v * i);
        }
        Py_END_ALLOW_THREADS result = Py_None;
        Py_INCREF(result);
    }
    PyMem_Free(scratch);
    for (size_t k = 0; k < sizeof(all) / sizeof(all[0]); k++) PyBuffer_Release(all[k]);
    return result;
}

/* ---- pair pruning (hypotheses.pair_consistency) ------------------------------------------- */

static inline double point_distance(const double *p, const double *q) {
    double dx = p[0] - q[0], dy = p[1] - q[1];
    return sqrt(dx * dx + dy * dy);
}

/* z of (a - o) x (b - o) */
static inline double turn(const double *o, const double *a, const double *b) {
    double ux = a[0] - o[0], uy = a[1] - o[1], vx = b[0] - o[0], vy = b[1] - o[1];
    return ux * vy - uy * vx;
}

/* Min and max distance between points of segments a1-b1 and a2-b2 (planar's
 * segment_segment_range: the four point-segment distances, 0 when they cross properly). */
static void segment_range(const double *a1, const double *b1, const double *a2, const double *b2,
                          double *lo, double *hi) {
    double m = fmin(
        fmin(segment_distance(a1[0], a1[1], a2, b2), segment_distance(b1[0], b1[1], a2, b2)),
        fmin(segment_distance(a2[0], a2[1], a1, b1), segment_distance(b2[0], b2[1], a1, b1)));
    if (turn(a2, b2, a1) * turn(a2, b2, b1) < 0.0 && turn(a1, b1, a2) * turn(a1, b1, b2) < 0.0)
        m = 0.0;
    *lo = m;
    *hi = fmax(fmax(point_distance(a1, a2), point_distance(a1, b2)),
               fmax(point_distance(b1, a2), point_distance(b1, b2)));
}

/* out[n * a + b]: the distance between points a and b of pts (n x 2). */
static void distance_table(const double *pts, Py_ssize_t n, double *out) {
    for (Py_ssize_t a = 0; a < n; a++)
        for (Py_ssize_t b = 0; b < n; b++)
            out[n * a + b] = point_distance(pts + 2 * a, pts + 2 * b);
}

/* out[2 (m a + b)], out[2 (m a + b) + 1]: min and max distance between point a of pts (n x 2)
 * and segment b of sa-sb (m x 2 each), or between segments a and b when pts is NULL (n = m). */
static void range_table(const double *pts, Py_ssize_t n, const double *sa, const double *sb,
                        Py_ssize_t m, double *out) {
    for (Py_ssize_t a = 0; a < n; a++)
        for (Py_ssize_t b = 0; b < m; b++) {
            double *r = out + 2 * (m * a + b);
            const double *b0 = sa + 2 * b, *b1 = sb + 2 * b;
            if (pts == NULL) {
                segment_range(sa + 2 * a, sb + 2 * a, b0, b1, r, r + 1);
            } else {
                const double *p = pts + 2 * a;
                r[0] = segment_distance(p[0], p[1], b0, b1);
                r[1] = fmax(point_distance(p, b0), point_distance(p, b1));
            }
        }
}

typedef struct {
    const int64_t *ve, *ev, *v_of, *f_of, *p_of, *e_of; /* hypotheses, and their features */
    const double *vpos, *fa, *fb, *ppos, *ea, *eb;     /* the distinct features */
    Py_ssize_t n, n_ve, n_ev, nv, nf, np_, ne;
} PairInput;

/* The distance-interval test of every pair of hypotheses (out: N x N, 1 where consistent),
 * from the distances between distinct features, each computed once into scratch. */
static void pairs_all(const PairInput *in, const uint64_t *masks, double slack, double *scratch,
                      uint8_t *out) {
    Py_ssize_t nv = in->nv, nf = in->nf, np_ = in->np_, ne = in->ne, n = in->n;
    double *vv = scratch, *ff = vv + nv * nv, *pp = ff + 2 * nf * nf, *ee = pp + np_ * np_;
    double *vx = ee + 2 * ne * ne, *pf = vx + 2 * nv * ne;
    distance_table(in->vpos, nv, vv);
    range_table(NULL, nf, in->fa, in->fb, nf, ff);
    distance_table(in->ppos, np_, pp);
    range_table(NULL, ne, in->ea, in->eb, ne, ee);
    range_table(in->vpos, nv, in->ea, in->eb, ne, vx); /* object side: vertex to edge */
    range_table(in->ppos, np_, in->fa, in->fb, nf, pf); /* hand side: point to face */
    memset(out, 0, (size_t)(n * n));
    for (Py_ssize_t a = 0; a < in->n_ve; a++) {
        uint8_t *row = out + n * in->ve[a];
        const Py_ssize_t va = in->v_of[a], fa = in->f_of[a];
        for (Py_ssize_t b = 0; b < in->n_ve; b++) {
            double d = vv[nv * va + in->v_of[b]];
            const double *r = ff + 2 * (nf * fa + in->f_of[b]);
            row[in->ve[b]] = d >= r[0] - slack && d <= r[1] + slack;
        }
        for (Py_ssize_t b = 0; b < in->n_ev; b++) {
            const double *o = vx + 2 * (ne * va + in->e_of[b]);
            const double *h = pf + 2 * (nf * in->p_of[b] + fa);
            uint8_t cross = fmax(o[0], h[0]) <= fmin(o[1], h[1]) + slack;
            row[in->ev[b]] = cross;
            out[n * in->ev[b] + in->ve[a]] = cross;
        }
    }
    for (Py_ssize_t a = 0; a < in->n_ev; a++) {
        uint8_t *row = out + n * in->ev[a];
        const Py_ssize_t pa = in->p_of[a], ea = in->e_of[a];
        for (Py_ssize_t b = 0; b < in->n_ev; b++) {
            double d = pp[np_ * pa + in->p_of[b]];
            const double *r = ee + 2 * (ne * ea + in->e_of[b]);
            row[in->ev[b]] = d >= r[0] - slack && d <= r[1] + slack;
        }
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        uint8_t *row = out + n * i;
        const uint64_t m0 = masks[2 * i], m1 = masks[2 * i + 1];
        for (Py_ssize_t j = 0; j < n; j++)
            if (row[j] && !((m0 & masks[2 * j]) | (m1 & masks[2 * j + 1]))) row[j] = 0;
        row[i] = 0;
    }
}

static PyObject *py_pairs(PyObject *self, PyObject *args) {
    Py_buffer ve, ev, v_of, f_of, p_of, e_of, vpos, fa, fb, ppos, ea, eb, masks, out;
    double slack;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*y*y*y*y*y*dw*", &ve, &ev, &v_of, &f_of, &p_of,
                          &e_of, &vpos, &fa, &fb, &ppos, &ea, &eb, &masks, &slack, &out))
        return NULL;
    Py_buffer *all[] = {&ve, &ev, &v_of, &f_of, &p_of, &e_of, &vpos,
                        &fa, &fb, &ppos, &ea, &eb, &masks, &out};
    const Py_ssize_t w = (Py_ssize_t)sizeof(int64_t), pt = 2 * (Py_ssize_t)sizeof(double);
    PairInput in = {ve.buf, ev.buf, v_of.buf, f_of.buf, p_of.buf, e_of.buf,
                    vpos.buf, fa.buf, fb.buf, ppos.buf, ea.buf, eb.buf,
                    masks.len / (2 * w), ve.len / w, ev.len / w,
                    vpos.len / pt, fa.len / pt, ppos.len / pt, ea.len / pt};
    PyObject *result = NULL;
    double *scratch = NULL;
    int ok = sized(&out, mul(in.n, in.n), 1, "out") && sized(&v_of, in.n_ve, w, "v_of") &&
             sized(&f_of, in.n_ve, w, "f_of") && sized(&p_of, in.n_ev, w, "p_of") &&
             sized(&e_of, in.n_ev, w, "e_of") && sized(&fb, in.nf, pt, "fb") &&
             sized(&eb, in.ne, pt, "eb") && indices_in(&ve, in.n, "ve") &&
             indices_in(&ev, in.n, "ev") && indices_in(&v_of, in.nv, "v_of") &&
             indices_in(&f_of, in.nf, "f_of") && indices_in(&p_of, in.np_, "p_of") &&
             indices_in(&e_of, in.ne, "e_of");
    size_t cells = (size_t)(in.nv * in.nv + 2 * in.nf * in.nf + in.np_ * in.np_ +
                            2 * in.ne * in.ne + 2 * in.nv * in.ne + 2 * in.nf * in.np_);
    if (ok && !(scratch = PyMem_Malloc(sizeof(double) * (cells ? cells : 1)))) {
        PyErr_NoMemory();
        ok = 0;
    }
    if (ok) {
        Py_BEGIN_ALLOW_THREADS pairs_all(&in, masks.buf, slack, scratch, out.buf);
        Py_END_ALLOW_THREADS result = Py_None;
        Py_INCREF(result);
    }
    PyMem_Free(scratch);
    for (size_t k = 0; k < sizeof(all) / sizeof(all[0]); k++) PyBuffer_Release(all[k]);
    return result;
}

static PyMethodDef methods[] = {
    {"roots", py_roots, METH_VARARGS, "Real roots, translations and residuals of triples."},
    {"place", py_place, METH_VARARGS, "Accepted placements of hypothesis triples."},
    {"blocked", py_blocked, METH_VARARGS, "Whether every joint is blocked at each placement."},
    {"touched", py_touched, METH_VARARGS, "Whether any sweep touches each placement early."},
    {"triples", py_triples, METH_VARARGS, "Consistent hypothesis triples, row by row."},
    {"overlaps", py_overlaps, METH_VARARGS, "Whether each placement overlaps any body."},
    {"pairs", py_pairs, METH_VARARGS, "The distance-interval test of every pair of hypotheses."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_kernels", "graspose's compiled kernels.", -1, methods,
    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernels(void) {
    for (int j = 0; j < 7; j++) {
        double st = TWO_PI * j / 7.0;
        CS[j] = cos(st);
        SN[j] = sin(st);
        for (int k = 0; k < 3; k++) {
            CK[k][j] = cos((k + 1) * st);
            SK[k][j] = sin((k + 1) * st);
        }
    }
    PyObject *mod = PyModule_Create(&module);
    /* the SHA-256 of this file when it was built (setup.py): a stale build is found at import */
    if (mod && PyModule_AddStringConstant(mod, "SOURCE_SHA256", KERNEL_SOURCE_SHA256) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
