/* Coverage objective on per-pursuer patches of a tensor grid: value, gradient, sparse Hessian.

   H(P) = sum_k W_k (1 - prod_{j : k in patch_j} g_j(q_k)),  g_j = 1 - f_j,
   f_j = f0_j prod_a e_aj(q_a),  e_aj(x) = exp(-lam_j (x - P_aj)^2).

   Pursuer j's patch is the sub-grid lo[j][A] <= i_A < hi[j][A] over 3 internal axes; a grid
   of m < 3 axes is padded in FRONT with axes of one node at 0 (so the innermost loop runs
   over a real axis), and the pursuer sits at 0 on them.  Nodes outside every patch contribute
   nothing that depends on P.  Work: the patches' sizes (value, gradient, diagonal Hessian
   blocks) plus the listed pairs' overlaps (cross blocks).

   At node k the misses' product is G_k (nonzero factors) and Z_k (number of factors exactly 0:
   f0 = 1 at a node exactly under a pursuer).  Without zeros (the fast path) the derivative
   terms need only WG_k = W_k G_k and the odds r_j = f_j / g_j:
       dH/dP_aj        = sum_k WG r_j d_aj,
       d2H/dP_aj dP_bj = sum_k WG r_j (d_aj d_bj - 2 lam_j [a = b]),
       d2H/dP_aj dP_bl = -sum_k WG r_j r_l d_aj d_bl,      d_aj = 2 lam_j (q_a - P_aj),
   and since d_aj depends on axis a's index only, sums over the innermost axis are taken first.
   With zeros a plain per-node path is used (same formulas, products without the factors).

   Layouts: P[a + m j] (vec of the m x n matrix P); lo/hi[3 j + A] (internal axes);
   pairs[2 p], pairs[2 p + 1]; hdiag[(m m) j + m a + b]; hcross[(m m) p + m a + b] is
   d2H / dP_a,pairs[2p] dP_b,pairs[2p+1].
*/
#include <math.h>
#include <string.h>

typedef struct {
  int m, n, pad;          /* pad = 3 - m: internal axis A is real axis A - pad */
  const int *shape;       /* 3 internal sizes */
  const double *axes[3];  /* node coordinates per internal axis */
  const double *W;
  const double *P, *lam, *f0;
  const int *lo, *hi;
  double *G, *Z;          /* K each */
  double *E, *D;          /* per pursuer and internal axis, on its range: factor, slope */
  double *R;              /* per pursuer, on its patch: odds f / (1 - f) */
  int *off;               /* 3 n offsets into E, D */
  long *roff;             /* n offsets into R */
} Ctx;

static long node(const Ctx *c, int i0, int i1, int i2) {
  return ((long)i0 * c->shape[1] + i1) * c->shape[2] + i2;
}

static double pos(const Ctx *c, int j, int A) {
  return A < c->pad ? 0.0 : c->P[(A - c->pad) + c->m * j];
}

#define LO(j, A) (c->lo[3 * (j) + (A)])
#define HI(j, A) (c->hi[3 * (j) + (A)])
#define E_(j, A, i) (c->E[c->off[3 * (j) + (A)] + (i) - LO(j, A)])
#define D_(j, A, i) (c->D[c->off[3 * (j) + (A)] + (i) - LO(j, A)])
#define R_(j, i0, i1, i2) \
  (c->R[c->roff[j] + (((long)(i0) - LO(j, 0)) * (HI(j, 1) - LO(j, 1)) + (i1) - LO(j, 1)) * (HI(j, 2) - LO(j, 2)) + (i2) - LO(j, 2)])
#define FOR_PATCH(j)                                   \
  for (int i0 = LO(j, 0); i0 < HI(j, 0); i0++)         \
    for (int i1 = LO(j, 1); i1 < HI(j, 1); i1++)       \
      for (int i2 = LO(j, 2); i2 < HI(j, 2); i2++)

static double f_at(const Ctx *c, int j, int i0, int i1, int i2) {
  return c->f0[j] * E_(j, 0, i0) * E_(j, 1, i1) * E_(j, 2, i2);
}

/* per-axis factors e and slopes d of every pursuer on its ranges */
static void factors(Ctx *c) {
  int k = 0;
  for (int j = 0; j < c->n; j++)
    for (int A = 0; A < 3; A++) {
      c->off[3 * j + A] = k;
      double p = pos(c, j, A);
      for (int i = LO(j, A); i < HI(j, A); i++, k++) {
        double dx = c->axes[A][i] - p;
        c->E[k] = exp(-c->lam[j] * dx * dx);
        c->D[k] = 2.0 * c->lam[j] * dx;
      }
    }
}

/* product of the nonzero misses of pursuers 0..upto at one node (the rare zero path) */
static double zero_fix(const Ctx *c, int upto, int i0, int i1, int i2) {
  double G = 1.0;
  for (int l = 0; l <= upto; l++) {
    if (i0 < LO(l, 0) || i0 >= HI(l, 0) || i1 < LO(l, 1) || i1 >= HI(l, 1) || i2 < LO(l, 2) || i2 >= HI(l, 2))
      continue;
    double g = 1.0 - f_at(c, l, i0, i1, i2);
    if (g != 0.0) G *= g;
  }
  return G;
}

/* G and Z on the union of the patches; returns whether any factor is exactly zero */
static int misses(Ctx *c) {
  int zero = 0;
  for (int j = 0; j < c->n; j++)
    for (int i0 = LO(j, 0); i0 < HI(j, 0); i0++)
      for (int i1 = LO(j, 1); i1 < HI(j, 1); i1++) {
        double *restrict G = c->G + node(c, i0, i1, 0), *restrict Z = c->Z + node(c, i0, i1, 0);
        for (int i2 = LO(j, 2); i2 < HI(j, 2); i2++) { G[i2] = 1.0; Z[i2] = 0.0; }
      }
  for (int j = 0; j < c->n; j++)
    for (int i0 = LO(j, 0); i0 < HI(j, 0); i0++)
      for (int i1 = LO(j, 1); i1 < HI(j, 1); i1++) {
        double *restrict G = c->G + node(c, i0, i1, 0);
        const double *restrict e2 = &E_(j, 2, LO(j, 2)) - LO(j, 2);
        double outer = c->f0[j] * E_(j, 0, i0) * E_(j, 1, i1);
        int hit = 0;
        for (int i2 = LO(j, 2); i2 < HI(j, 2); i2++) {
          double g = 1.0 - outer * e2[i2];
          hit |= (g == 0.0);
          G[i2] *= g;
        }
        if (hit) { /* rare: count the zero factors, and redo the product without them */
          zero = 1;
          double *Z = c->Z + node(c, i0, i1, 0);
          for (int i2 = LO(j, 2); i2 < HI(j, 2); i2++)
            if (1.0 - outer * e2[i2] == 0.0) { Z[i2] += 1.0; G[i2] = zero_fix(c, j, i0, i1, i2); }
        }
      }
  return zero;
}

/* sum_k W_k F_k over the union, each node once (Z flipped negative while counted) */
static double value(Ctx *c) {
  double H = 0.0;
  for (int j = 0; j < c->n; j++) {
    int all = 1;
    for (int A = 0; A < 3; A++) all &= LO(j, A) == 0 && HI(j, A) == c->shape[A];
    if (all) { /* the union is the grid: one plain pass, no marks */
      long K = (long)c->shape[0] * c->shape[1] * c->shape[2];
      const double *restrict G = c->G, *restrict Z = c->Z, *restrict W = c->W;
      for (long k = 0; k < K; k++) H += W[k] * (Z[k] > 0.0 ? 1.0 : 1.0 - G[k]);
      return H;
    }
  }
  for (int j = 0; j < c->n; j++)
    for (int i0 = LO(j, 0); i0 < HI(j, 0); i0++)
      for (int i1 = LO(j, 1); i1 < HI(j, 1); i1++) {
        long k0 = node(c, i0, i1, 0);
        double *restrict Z = c->Z + k0;
        const double *restrict G = c->G + k0, *restrict W = c->W + k0;
        for (int i2 = LO(j, 2); i2 < HI(j, 2); i2++) {
          if (Z[i2] < 0.0) continue;
          H += W[i2] * (Z[i2] > 0.0 ? 1.0 : 1.0 - G[i2]);
          Z[i2] = -1.0 - Z[i2];
        }
      }
  for (int j = 0; j < c->n; j++)
    for (int i0 = LO(j, 0); i0 < HI(j, 0); i0++)
      for (int i1 = LO(j, 1); i1 < HI(j, 1); i1++) {
        double *restrict Z = c->Z + node(c, i0, i1, 0);
        for (int i2 = LO(j, 2); i2 < HI(j, 2); i2++)
          if (Z[i2] < 0.0) Z[i2] = -1.0 - Z[i2];
      }
  return H;
}

/* fast path set-up: G <- W G on the union (Z marks the nodes done), odds R per patch */
static void odds(Ctx *c) {
  for (int j = 0; j < c->n; j++)
    for (int i0 = LO(j, 0); i0 < HI(j, 0); i0++)
      for (int i1 = LO(j, 1); i1 < HI(j, 1); i1++) {
        long k0 = node(c, i0, i1, 0);
        double *restrict G = c->G + k0, *restrict Z = c->Z + k0;
        const double *restrict W = c->W + k0;
        for (int i2 = LO(j, 2); i2 < HI(j, 2); i2++)
          if (Z[i2] == 0.0) { G[i2] *= W[i2]; Z[i2] = -1.0; }
      }
  long r = 0;
  for (int j = 0; j < c->n; j++) {
    c->roff[j] = r;
    const double *restrict e2 = &E_(j, 2, LO(j, 2));
    int len = HI(j, 2) - LO(j, 2);
    for (int i0 = LO(j, 0); i0 < HI(j, 0); i0++)
      for (int i1 = LO(j, 1); i1 < HI(j, 1); i1++) {
        double outer = c->f0[j] * E_(j, 0, i0) * E_(j, 1, i1);
        double *restrict R = c->R + r;
        for (int q = 0; q < len; q++) {
          double f = outer * e2[q];
          R[q] = f / (1.0 - f);
        }
        r += len;
      }
  }
}

/* write the m x m real-axis part of a 3 x 3 internal block */
static void store(const Ctx *c, const double *h3, double *out) {
  int m = c->m, p = c->pad;
  for (int a = 0; a < m; a++)
    for (int b = 0; b < m; b++) out[m * a + b] = h3[3 * (a + p) + b + p];
}

/* fast path: gradient and diagonal blocks, innermost axis summed first */
static void own_fast(Ctx *c, double *grad, double *hdiag) {
  for (int j = 0; j < c->n; j++) {
    double g3[3] = {0, 0, 0}, h3[9] = {0}, two_lam = 2.0 * c->lam[j];
    for (int i0 = LO(j, 0); i0 < HI(j, 0); i0++)
      for (int i1 = LO(j, 1); i1 < HI(j, 1); i1++) {
        const double *wg = c->G + node(c, i0, i1, 0);
        const double *rj = &R_(j, i0, i1, LO(j, 2));
        const double *d2 = &D_(j, 2, LO(j, 2));
        double s = 0, s2 = 0, s22 = 0;
        for (int i2 = LO(j, 2), q = 0; i2 < HI(j, 2); i2++, q++) {
          double w = wg[i2] * rj[q];
          s += w;
          s2 += w * d2[q];
          s22 += w * d2[q] * d2[q];
        }
        double d0 = D_(j, 0, i0), d1 = D_(j, 1, i1);
        g3[0] += d0 * s; g3[1] += d1 * s; g3[2] += s2;
        h3[0] += (d0 * d0 - two_lam) * s; h3[4] += (d1 * d1 - two_lam) * s;
        h3[8] += s22 - two_lam * s;
        h3[1] += d0 * d1 * s; h3[2] += d0 * s2; h3[5] += d1 * s2;
      }
    h3[3] = h3[1]; h3[6] = h3[2]; h3[7] = h3[5];
    if (grad)
      for (int a = 0; a < c->m; a++) grad[a + c->m * j] = g3[a + c->pad];
    if (hdiag) store(c, h3, hdiag + c->m * c->m * j);
  }
}

/* fast path: cross blocks of the listed pairs over their overlaps */
static void cross_fast(Ctx *c, int npairs, const int *pairs, double *hcross) {
  for (int p = 0; p < npairs; p++) {
    int j = pairs[2 * p], l = pairs[2 * p + 1];
    int from[3], to[3];
    double h3[9] = {0};
    for (int A = 0; A < 3; A++) {
      from[A] = LO(j, A) > LO(l, A) ? LO(j, A) : LO(l, A);
      to[A] = HI(j, A) < HI(l, A) ? HI(j, A) : HI(l, A);
    }
    if (from[0] >= to[0] || from[1] >= to[1] || from[2] >= to[2]) {
      store(c, h3, hcross + c->m * c->m * p);
      continue;
    }
    const double *dj2 = &D_(j, 2, from[2]), *dl2 = &D_(l, 2, from[2]);
    for (int i0 = from[0]; i0 < to[0]; i0++)
      for (int i1 = from[1]; i1 < to[1]; i1++) {
        const double *wg = c->G + node(c, i0, i1, from[2]);
        const double *rj = &R_(j, i0, i1, from[2]), *rl = &R_(l, i0, i1, from[2]);
        double s = 0, sj = 0, sl = 0, sjl = 0;
        for (int q = 0; q < to[2] - from[2]; q++) {
          double w = wg[q] * rj[q] * rl[q];
          s += w;
          sj += w * dj2[q];
          sl += w * dl2[q];
          sjl += w * dj2[q] * dl2[q];
        }
        double dj[2] = {D_(j, 0, i0), D_(j, 1, i1)}, dl[2] = {D_(l, 0, i0), D_(l, 1, i1)};
        for (int a = 0; a < 2; a++) {
          for (int b = 0; b < 2; b++) h3[3 * a + b] -= dj[a] * dl[b] * s;
          h3[3 * a + 2] -= dj[a] * sl;
          h3[6 + a] -= dl[a] * sj;
        }
        h3[8] -= sjl;
      }
    store(c, h3, hcross + c->m * c->m * p);
  }
}

/* ---- plain per-node path (some factor is exactly zero) ---- */

static double without(const Ctx *c, long k, const double *gs, int cnt) {
  double zeros = c->Z[k], r = c->G[k];
  for (int i = 0; i < cnt; i++) {
    if (gs[i] == 0.0) zeros -= 1.0;
    else r /= gs[i];
  }
  return zeros > 0.0 ? 0.0 : r;
}

static void own_plain(Ctx *c, double *grad, double *hdiag) {
  for (int j = 0; j < c->n; j++) {
    double g3[3] = {0, 0, 0}, h3[9] = {0};
    FOR_PATCH(j) {
      long k = node(c, i0, i1, i2);
      double f = f_at(c, j, i0, i1, i2), g = 1.0 - f;
      double w = c->W[k] * f * without(c, k, &g, 1);
      double d[3] = {D_(j, 0, i0), D_(j, 1, i1), D_(j, 2, i2)};
      for (int A = 0; A < 3; A++) {
        g3[A] += w * d[A];
        for (int B = 0; B < 3; B++) h3[3 * A + B] += w * (d[A] * d[B] - (A == B ? 2.0 * c->lam[j] : 0.0));
      }
    }
    if (grad)
      for (int a = 0; a < c->m; a++) grad[a + c->m * j] = g3[a + c->pad];
    if (hdiag) store(c, h3, hdiag + c->m * c->m * j);
  }
}

static void cross_plain(Ctx *c, int npairs, const int *pairs, double *hcross) {
  for (int p = 0; p < npairs; p++) {
    int j = pairs[2 * p], l = pairs[2 * p + 1];
    int from[3], to[3];
    double h3[9] = {0};
    for (int A = 0; A < 3; A++) {
      from[A] = LO(j, A) > LO(l, A) ? LO(j, A) : LO(l, A);
      to[A] = HI(j, A) < HI(l, A) ? HI(j, A) : HI(l, A);
    }
    for (int i0 = from[0]; i0 < to[0]; i0++)
      for (int i1 = from[1]; i1 < to[1]; i1++)
        for (int i2 = from[2]; i2 < to[2]; i2++) {
          long k = node(c, i0, i1, i2);
          double fj = f_at(c, j, i0, i1, i2), fl = f_at(c, l, i0, i1, i2);
          double gs[2] = {1.0 - fj, 1.0 - fl};
          double w = -c->W[k] * fj * fl * without(c, k, gs, 2);
          double dj[3] = {D_(j, 0, i0), D_(j, 1, i1), D_(j, 2, i2)};
          double dl[3] = {D_(l, 0, i0), D_(l, 1, i1), D_(l, 2, i2)};
          for (int A = 0; A < 3; A++)
            for (int B = 0; B < 3; B++) h3[3 * A + B] += w * dj[A] * dl[B];
        }
    store(c, h3, hcross + c->m * c->m * p);
  }
}

/* Work: G, Z (K doubles each), E, D (sum of the patch ranges), R (sum of the patch sizes),
   off (3 n ints), roff (n longs).  Outputs may be NULL when not wanted; grad and hdiag are
   where the gradient pass keeps its results (see KEPT), when both are given.  axes/shape/lo/hi
   are the 3 internal axes (padded in front).  G and Z are clobbered. */
void patch_coverage(int m, int n, const int *shape, const double *ax0, const double *ax1,
                    const double *ax2, const double *W, const double *P, const double *lam,
                    const double *f0, const int *lo, const int *hi, int npairs, const int *pairs,
                    double *H, double *grad, double *hdiag, double *hcross, double *G,
                    double *Z, double *E, double *D, double *R, int *off, long *roff,
                    int *stage) {
  /* stage (in/out), what the work arrays hold for this P: 0 nothing (the caller resets it
     whenever P, W, the ranges or the sensors change); 1 the misses (G products, Z counts),
     no zero; 3 the misses, some factor zero (plain path); 2 the odds (G = W G, R); plus KEPT
     when grad and hdiag hold the gradient pass of this P.  The solvers ask for the value,
     the gradient and the Hessian at one point in turn: each call skips what an earlier one
     did, so a Hessian after the gradient adds only the cross blocks.  H is computed only
     from stage 1 or 3 (the caller keeps it). */
  enum { KEPT = 4 };
  Ctx c = {m, n, 3 - m, shape, {ax0, ax1, ax2}, W, P, lam, f0, lo, hi, G, Z, E, D, R, off, roff};
  if (*stage == 0) {
    factors(&c);
    *stage = misses(&c) ? 3 : 1;
  }
  int zero = (*stage & 3) == 3;
  if (H && (*stage & 3) != 2) *H = value(&c);
  int own = (grad || hdiag) && !(*stage & KEPT);
  if (!(own || hcross)) return;
  if (!zero) {
    if (*stage == 1) { odds(&c); *stage = 2; } /* (KEPT comes after the odds) */
    if (own) own_fast(&c, grad, hdiag);
    if (hcross) cross_fast(&c, npairs, pairs, hcross);
  } else {
    if (own) own_plain(&c, grad, hdiag);
    if (hcross) cross_plain(&c, npairs, pairs, hcross);
  }
  if (own && grad && hdiag) *stage |= KEPT; /* (a pass that made only one of them keeps nothing) */
}
