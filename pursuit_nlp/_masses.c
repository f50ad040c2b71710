/* Node masses of Gaussian target densities, in C.
 *
 * The same computation as quadrature.py's NumPy code, step by step (the docstrings
 * there explain the method); quadrature.py compiles this file when a C compiler is
 * available and uses the NumPy code otherwise.  The tests compare the two.
 *
 *   pn_resolved: densities evaluated at the nodes (running products along the last axis)
 *   pn_narrow:   densities integrated axis after axis on half-cell pieces or Gauss-Hermite
 *                points, each point's mass shared between nodes by cubic Lagrange weights
 *
 * Both add each density's masses to row rows[g] of out (n_rows x K, C order), so a step's
 * densities can be summed on the fly.  Arrays are C-ordered doubles (int64 for indices).
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define MAXDIM 3
#define Z_MAX 5.5

/* ---------------------------------------------------------------- resolved densities */

/* Line number `line` of the grid (all axes but the last; its indices into idx): the log
 * mass at its first node, and (in *step) the cross increment of the log per unit of the
 * last axis (quadrature._node_masses's `lead` and `step`). */
static double line_start(int m, const int64_t *n, const int64_t *off, const double *d, const double *terms,
                         const double *P, int64_t line, int64_t *idx, double *step)
{
    int last = m - 1;
    int64_t rem = line;
    for (int a = last - 1; a >= 0; a--) { idx[a] = rem % n[a]; rem /= n[a]; }
    double lead = 0.0, s = 0.0;
    for (int a = 0; a < last; a++) {
        double da = d[off[a] + idx[a]];
        lead += terms[off[a] + idx[a]];
        for (int b = a + 1; b < last; b++) lead -= P[a * m + b] * da * d[off[b] + idx[b]];
        lead -= P[a * m + last] * da * d[off[last]];
        s -= P[a * m + last] * da;
    }
    *step = s;
    return lead + terms[off[last]];
}

/* axes: the node coordinates of every axis, one after another (n[a] each); logw: the
 * log of the rule's axis weights, laid out the same way; h_last: the last axis's spacing.
 * Per density g: mean[g*m + a], prec[g*m*m + a*m + b] (the inverse covariance), c0[g]
 * (the log normalising constant), rows[g].  running: evaluate lines as running products
 * (the midpoint lattice), else one exp per node. */
int pn_resolved(int m, const int64_t *n, const double *axes, const double *logw, double h_last,
                int64_t G, const double *mean, const double *prec, const double *c0,
                const int64_t *rows, int running, double *out)
{
    int64_t off[MAXDIM], K = 1, total = 0;
    for (int a = 0; a < m; a++) { off[a] = total; total += n[a]; K *= n[a]; }
    double *d = malloc(sizeof(double) * total), *terms = malloc(sizeof(double) * total);
    int64_t nl = n[m - 1];
    double *rise = malloc(sizeof(double) * (nl > 1 ? nl : 1));
    if (!d || !terms || !rise) { free(d); free(terms); free(rise); return -1; }
    int last = m - 1;
    int64_t lines = K / nl;
    for (int64_t g = 0; g < G; g++) {
        const double *mu = mean + g * m, *P = prec + g * m * m;
        double *o = out + rows[g] * K;
        for (int a = 0; a < m; a++)
            for (int64_t k = 0; k < n[a]; k++) {
                double x = axes[off[a] + k] - mu[a];
                d[off[a] + k] = x;
                terms[off[a] + k] = -0.5 * P[a * m + a] * x * x + logw[off[a] + k] + (a == 0 ? c0[g] : 0.0);
            }
        int safe = 0;
        if (running && nl > 1) {
            safe = 1;
            for (int64_t k = 0; k + 1 < nl; k++) {
                rise[k] = terms[off[last] + k + 1] - terms[off[last] + k];
                if (!(fabs(rise[k]) < 300.0)) safe = 0;
            }
            for (int64_t k = 0; k + 1 < nl; k++) rise[k] = exp(rise[k]);   /* the factors along a line */
            /* a line's first log mass and its cross increment; the density is safe when
             * no line's first mass underflows and no factor overflows */
            for (int64_t line = 0; line < lines && safe; line++) {
                int64_t idx[MAXDIM];
                double step, lead = line_start(m, n, off, d, terms, P, line, idx, &step);
                if (!(lead > -700.0) || !(fabs(step * h_last) < 300.0)) safe = 0;
            }
        }
        for (int64_t line = 0; line < lines; line++) {
            int64_t idx[MAXDIM];
            double step, lead = line_start(m, n, off, d, terms, P, line, idx, &step);
            double *row = o + line * nl;
            if (safe) {
                double es = exp(step * h_last), v = exp(lead);
                row[0] += v;
                for (int64_t k = 1; k < nl; k++) {
                    v *= es * rise[k - 1];
                    row[k] += v;
                }
            } else {
                double base = 0.0;
                for (int a = 0; a < last; a++) {
                    base += terms[off[a] + idx[a]];
                    for (int b = a + 1; b < last; b++)
                        base -= P[a * m + b] * d[off[a] + idx[a]] * d[off[b] + idx[b]];
                }
                for (int64_t k = 0; k < nl; k++) {
                    double dl = d[off[last] + k], v = base + terms[off[last] + k];
                    for (int a = 0; a < last; a++) v -= P[a * m + last] * d[off[a] + idx[a]] * dl;
                    row[k] += exp(v);
                }
            }
        }
    }
    free(d); free(terms); free(rise);
    return 0;
}

/* ---------------------------------------------------------------- narrow densities */

static double ndtr(double z)
{
    double t = z * M_SQRT1_2;
    if (fabs(t) < M_SQRT1_2) return 0.5 + 0.5 * erf(t);
    return t > 0 ? 1.0 - 0.5 * erfc(t) : 0.5 * erfc(-t);
}

/* First node and Lagrange weights L[0..p] of the degree-min(3, n-1) stencil around y. */
static int64_t stencil(const double *x, int64_t n, int uniform, double y, double *L, int *np1)
{
    int p = n - 1 < 3 ? (int)(n - 1) : 3;
    *np1 = p + 1;
    if (p == 0) { L[0] = 1.0; return 0; }
    int64_t cell, start;
    if (uniform) {
        double h = (x[n - 1] - x[0]) / (double)(n - 1);
        double u = (y - x[0]) / h;
        double c = u < -1.0 ? -1.0 : (u > (double)n ? (double)n : u);
        cell = (int64_t)floor(c);
        start = cell - (p - 1) / 2;
        if (start < 0) start = 0;
        if (start > n - p - 1) start = n - p - 1;
        double t = u - (double)start;
        if (p == 3) {   /* prod_{k != j} (t - k) / prod_{k != j} (j - k) */
            double t1 = t - 1.0, t2 = t - 2.0, t3 = t - 3.0;
            L[0] = -(t1 * t2 * t3) / 6.0;
            L[1] = (t * t2 * t3) / 2.0;
            L[2] = -(t * t1 * t3) / 2.0;
            L[3] = (t * t1 * t2) / 6.0;
            return start;
        }
        for (int j = 0; j <= p; j++) {
            double num = 1.0, den = 1.0;
            for (int k = 0; k <= p; k++) if (k != j) { num *= t - k; den *= (double)(j - k); }
            L[j] = num / den;
        }
        return start;
    }
    int64_t lo = 0, hi = n;                 /* searchsorted(x, y, side="right") */
    while (lo < hi) { int64_t mid = (lo + hi) / 2; if (x[mid] <= y) lo = mid + 1; else hi = mid; }
    cell = lo - 1;
    start = cell - (p - 1) / 2;
    if (start < 0) start = 0;
    if (start > n - p - 1) start = n - p - 1;
    for (int j = 0; j <= p; j++) {
        double num = 1.0, den = 1.0;
        for (int k = 0; k <= p; k++)
            if (k != j) { num *= y - x[start + k]; den *= x[start + j] - x[start + k]; }
        L[j] = num / den;
    }
    return start;
}

/* The points of one 1-D Gaussian N(mu, sd^2) on [lo, hi] cut to [clip_lo, clip_hi]
 * (quadrature._interval_pieces for a single Gaussian): pmass[i], pos[i]; returns their
 * number.  gh_z/gh_w: Gauss-Hermite rules of 4..64 points, rule k at gh_off[k]. */
static int pieces(double lo, double hi, double step, double mu, double sd, double clip_lo, double clip_hi,
                  int smooth, int gauss_hermite, const double *gh_z, const double *gh_w, const int64_t *gh_off,
                  double *pmass, double *pos)
{
    if (!isfinite(mu) || !isfinite(sd)) return 0;   /* (the caller passes finite values) */
    long npieces = lround((hi - lo) / step);
    if (npieces < 1) npieces = 1;
    step = (hi - lo) / (double)npieces;
    double c_lo = clip_lo > lo ? clip_lo : lo, c_hi = clip_hi < hi ? clip_hi : hi;
    if (sd <= 1e-12 * step) {
        if (mu >= c_lo && mu <= c_hi) { pmass[0] = 1.0; pos[0] = mu; return 1; }
        return 0;
    }
    if (!(c_lo < c_hi)) return 0;
    if (gauss_hermite && smooth && mu - Z_MAX * sd >= c_lo && mu + Z_MAX * sd <= c_hi) {
        double c = 4.0 + ceil(sd / step);
        int k = c < 4 ? 4 : (c > 64 ? 64 : (int)c);
        if (gh_off[k] < 0) return -1;   /* a rule the caller did not supply */
        for (int i = 0; i < k; i++) { pmass[i] = gh_w[gh_off[k] + i]; pos[i] = mu + sd * gh_z[gh_off[k] + i]; }
        return k;
    }
    double f = floor(((mu - Z_MAX * sd > c_lo ? mu - Z_MAX * sd : c_lo) - lo) / step);
    double l = ceil(((mu + Z_MAX * sd < c_hi ? mu + Z_MAX * sd : c_hi) - lo) / step);
    long first = f < 0 ? 0 : (f > npieces - 1 ? npieces - 1 : (long)f);
    long lastp = l < 1 ? 1 : (l > npieces ? npieces : (long)l);
    int count = 0;
    const double inv_sqrt_2pi = 0.3989422804014327;
    double prev_edge = 0, prev_z = 0, prev_cdf = 0, prev_pdf = 0;
    for (long k = first; k <= lastp; k++) {
        double e = lo + step * (double)k;
        e = e < c_lo ? c_lo : (e > c_hi ? c_hi : e);
        double z = (e - mu) / sd, cdf = ndtr(z), pdf = exp(-0.5 * z * z) * inv_sqrt_2pi;
        if (k > first) {
            double left = prev_edge, right = e, a = prev_z, b = z, pa = prev_pdf, pb = pdf;
            double mass = right > left ? cdf - prev_cdf : 0.0;
            double dens = pa - pb;
            int ok = mass > 1e-300;
            double top = left > right ? left : right;
            double centre = ok ? mu + sd * dens / mass : 0.5 * (left + right);
            centre = centre < left ? left : (centre > top ? top : centre);
            double za = isfinite(a) ? a : 0.0, zb = isfinite(b) ? b : 0.0;
            double okm = ok ? mass : 1.0;
            double m1 = dens / okm;
            double ez2 = 1.0 + (za * pa - zb * pb) / okm;
            double vz = ez2 - m1 * m1;
            double m3 = 2.0 * m1 + (za * za * pa - zb * zb * pb) / okm - 3.0 * m1 * ez2 + 2.0 * m1 * m1 * m1;
            double var = sd * sd * vz;
            if (!(ok && isfinite(var))) var = 0.0;
            double cap = 0.25 * (right - left) * (right - left);
            double psd = sqrt(var < 0 ? 0.0 : (var > cap ? cap : var));
            int spread = vz > 1e-150;
            double vs = spread ? vz : 1.0;
            double skew = (spread && isfinite(m3)) ? m3 / (vs * sqrt(vs)) : 0.0;
            skew = skew < -2.0 ? -2.0 : (skew > 2.0 ? 2.0 : skew);
            double root = sqrt(skew * skew + 4.0);
            double t_lo = 0.5 * (skew - root), t_hi = 0.5 * (skew + root);
            if (mass > 0) {
                double p1 = centre + t_lo * psd, p2 = centre + t_hi * psd;
                pmass[count] = mass * (t_hi / root);
                pos[count++] = p1 < left ? left : (p1 > top ? top : p1);
                pmass[count] = mass * (-t_lo / root);
                pos[count++] = p2 < left ? left : (p2 > top ? top : p2);
            }
        }
        prev_edge = e; prev_z = z; prev_cdf = cdf; prev_pdf = pdf;
    }
    return count;
}

typedef struct {
    int m;
    const int64_t *perm;         /* per density: the grid axis integrated at each level */
    const int64_t *n, *stride;   /* per grid axis: nodes, stride in the output row */
    const double *axes;          /* node coordinates, axis after axis */
    int64_t off[MAXDIM];
    const int *uniform;
    const double *lower, *upper, *step;
    const double *mean, *gain, *var, *gb;   /* per density; see pn_narrow */
    const uint8_t *tied, *inside;
    int gauss_hermite;
    const double *gh_z, *gh_w;
    const int64_t *gh_off;
    double *buf_mass[MAXDIM], *buf_pos[MAXDIM];
    int *failed;
} Narrow;

static void level(const Narrow *s, int64_t g, int a, double *pts, double mass, double *L, int64_t *start,
                  int *np1, int64_t *stride, double *row)
{
    int m = s->m;
    const int64_t *perm = s->perm + g * m;
    const double *mu = s->mean + g * m;
    double cmean = mu[a];
    for (int i = 0; i < a; i++) cmean += (pts[i] - mu[i]) * s->gain[(g * m + a) * m + i];
    double v = s->var[g * m + a];
    double sd = sqrt(v > 0 ? v : 0.0);
    double clip_lo = -INFINITY, clip_hi = INFINITY;
    for (int b = a + 1; b < m; b++) {
        if (!s->tied[(g * m + a) * m + b]) continue;
        const double *gg = s->gb + ((g * m + a) * m + b) * m;
        double slope = gg[a];
        double base = mu[b] - slope * mu[a];
        for (int i = 0; i < a; i++) base += (pts[i] - mu[i]) * gg[i];
        double e1 = (s->lower[perm[b]] - base) / slope, e2 = (s->upper[perm[b]] - base) / slope;
        double emin = e1 < e2 ? e1 : e2, emax = e1 < e2 ? e2 : e1;
        if (emin > clip_lo) clip_lo = emin;
        if (emax < clip_hi) clip_hi = emax;
    }
    int smooth = 1;
    for (int b = a + 1; b < m; b++) smooth &= s->inside[g * m + b];
    int64_t ax = perm[a];
    double *pm = s->buf_mass[a], *pp = s->buf_pos[a];
    int k = pieces(s->lower[ax], s->upper[ax], s->step[ax], cmean, sd, clip_lo, clip_hi, smooth,
                   s->gauss_hermite, s->gh_z, s->gh_w, s->gh_off, pm, pp);
    if (k < 0) { *s->failed = 1; return; }
    const double *x = s->axes + s->off[ax];
    stride[a] = s->stride[ax];
    for (int i = 0; i < k; i++) {
        double w = mass * pm[i];
        pts[a] = pp[i];
        start[a] = stencil(x, s->n[ax], s->uniform[ax], pp[i], L + 4 * a, np1 + a);
        if (a + 1 < m) { level(s, g, a + 1, pts, w, L, start, np1, stride, row); continue; }
        /* a leaf: its mass times the tensor Lagrange weights */
        if (m == 1) {
            for (int j0 = 0; j0 < np1[0]; j0++) row[(start[0] + j0) * stride[0]] += w * L[j0];
        } else if (m == 2) {
            for (int j0 = 0; j0 < np1[0]; j0++) {
                double w0 = w * L[j0];
                double *r0 = row + (start[0] + j0) * stride[0] + start[1] * stride[1];
                for (int j1 = 0; j1 < np1[1]; j1++) r0[j1 * stride[1]] += w0 * L[4 + j1];
            }
        } else {
            for (int j0 = 0; j0 < np1[0]; j0++)
                for (int j1 = 0; j1 < np1[1]; j1++) {
                    double w01 = w * L[j0] * L[4 + j1];
                    double *r01 = row + (start[0] + j0) * stride[0] + (start[1] + j1) * stride[1]
                                  + start[2] * stride[2];
                    for (int j2 = 0; j2 < np1[2]; j2++) r01[j2 * stride[2]] += w01 * L[8 + j2];
                }
        }
    }
}

/* Per grid axis: n (nodes), stride (of a step along it in an output row), axes (node
 * coordinates, axis after axis), uniform (evenly spaced nodes), lower, upper (the faces of Q)
 * and step (the pieces' width).  Per density g (G of them), with m the dimension, in the
 * order in which its axes are integrated (level a is grid axis perm[g, a]):
 *   mean[g, a];  gain[g, a, i], var[g, a]: level a given levels 0..a-1 (quadrature._conditional);
 *   tied[g, a, b]: level b (> a) has no spread of its own given levels 0..a and depends on a,
 *   with gains gb[g, a, b, 0..a] (its faces then cut level a);
 *   inside[g, a]: no face within Z_MAX marginal sd along level a;
 *   rows[g]: the output row. */
int pn_narrow(int m, const int64_t *perm, const int64_t *n, const int64_t *stride, const double *axes, const int *uniform,
              const double *lower, const double *upper, const double *step, int64_t K,
              int64_t G, const double *mean, const double *gain, const double *var, const uint8_t *tied,
              const double *gb, const uint8_t *inside, const int64_t *rows,
              int gauss_hermite, const double *gh_z, const double *gh_w, const int64_t *gh_off,
              double *out)
{
    Narrow s = {0};
    s.m = m; s.perm = perm; s.n = n; s.stride = stride; s.axes = axes; s.uniform = uniform;
    s.lower = lower; s.upper = upper; s.step = step;
    s.mean = mean; s.gain = gain; s.var = var; s.gb = gb; s.tied = tied; s.inside = inside;
    s.gauss_hermite = gauss_hermite; s.gh_z = gh_z; s.gh_w = gh_w; s.gh_off = gh_off;
    int64_t total = 0;
    int failed = 0;
    s.failed = &failed;
    long most = 1;   /* pieces of the longest axis: any level may be any axis */
    for (int a = 0; a < m; a++) {
        s.off[a] = total;
        total += n[a];
        long npieces = lround((upper[a] - lower[a]) / step[a]);
        if (npieces > most) most = npieces;
    }
    for (int a = 0; a < m; a++) {
        size_t cap = (size_t)(2 * most + 2 + 64);
        s.buf_mass[a] = malloc(sizeof(double) * cap);
        s.buf_pos[a] = malloc(sizeof(double) * cap);
        if (!s.buf_mass[a] || !s.buf_pos[a]) failed = 1;
    }
    if (!failed) {
        double pts[MAXDIM], L[4 * MAXDIM];
        int64_t start[MAXDIM], strides[MAXDIM];
        int np1[MAXDIM];
        for (int64_t g = 0; g < G && !failed; g++) level(&s, g, 0, pts, 1.0, L, start, np1, strides, out + rows[g] * K);
        if (failed) failed = 2;
    }
    for (int a = 0; a < m; a++) { free(s.buf_mass[a]); free(s.buf_pos[a]); }
    return failed ? (failed == 2 ? -2 : -1) : 0;
}
