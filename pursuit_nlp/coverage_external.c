/* CasADi external functions for the coverage objective on the whole grid, by the patch kernel.

   coverage_val: (P, W, lam, f0) -> H,  coverage_grad: -> (H, dH),  coverage_hess: -> d2H,
   with P m x n (vec order a + m j), W K x 1 (nodes in C order), lam and f0 n x 1, dH mn x 1
   and d2H mn x mn dense: the signatures of the CasADi-generated functions they replace.

   Every pursuer's patch is the whole grid and every pair is listed, so the kernel's fast path
   does the work: products and the innermost axis summed first, instead of a mapped function
   call per node.  No state is kept between calls: each call takes its own misses.

   Prepended by Python: CK_M, CK_N, the internal sizes CK_S0, CK_S1, CK_S2 (the grid padded in
   front to 3 axes) and their coordinates ck_ax0, ck_ax1, ck_ax2; then the kernel's source. */
#include <stdlib.h>

typedef long long int casadi_int; /* CasADi's default integer */
typedef double casadi_real;

#define CK_K ((casadi_int)CK_S0 * CK_S1 * CK_S2)
#define CK_MN (CK_M * CK_N)
#define CK_NP (CK_N * (CK_N - 1) / 2)
#define CK_E (CK_N * (CK_S0 + CK_S1 + CK_S2))
#define CK_ZEROS (CK_K > CK_MN ? CK_K : CK_MN)

static const casadi_int sp_P[3] = {CK_M, CK_N, 1}; /* CasADi's compact dense pattern */
static const casadi_int sp_W[3] = {CK_K, 1, 1};
static const casadi_int sp_n[3] = {CK_N, 1, 1};
static const casadi_int sp_1[3] = {1, 1, 1};
static const casadi_int sp_g[3] = {CK_MN, 1, 1};
static const casadi_int sp_h[3] = {CK_MN, CK_MN, 1};
static const int ck_shape[3] = {CK_S0, CK_S1, CK_S2};

enum { VAL, GRAD, HESS };

/* w: a zero input (CasADi passes NULL for one), G, Z (K each), E, D; for the derivatives also
   R (n K) and the kernel's gradient and Hessian blocks */
static casadi_int work_size(int what) {
  casadi_int w = CK_ZEROS + 2 * CK_K + 2 * (casadi_int)CK_E;
  if (what != VAL) w += CK_N * CK_K + CK_MN + CK_M * CK_M * (CK_N + (casadi_int)CK_NP);
  return w;
}

static int evaluate(int what, const casadi_real **arg, casadi_real **res, casadi_real *w) {
  int *ints = malloc(sizeof(int) * (9 * (size_t)CK_N + 2 * (size_t)CK_NP + 1));
  long *roff = malloc(sizeof(long) * CK_N);
  if (!ints || !roff) {
    free(ints);
    free(roff);
    return 1;
  }
  int *lo = ints, *hi = lo + 3 * CK_N, *off = hi + 3 * CK_N, *pairs = off + 3 * CK_N, stage = 0;
  for (int j = 0; j < CK_N; j++)
    for (int A = 0; A < 3; A++) {
      lo[3 * j + A] = 0;
      hi[3 * j + A] = ck_shape[A];
    }
  int np = 0;
  for (int j = 0; j < CK_N; j++)
    for (int l = j + 1; l < CK_N; l++, np++) {
      pairs[2 * np] = j;
      pairs[2 * np + 1] = l;
    }
  double *zeros = w, *G = zeros + CK_ZEROS, *Z = G + CK_K, *E = Z + CK_K, *D = E + CK_E;
  for (casadi_int i = 0; i < CK_ZEROS; i++) zeros[i] = 0.0;
  double *R = what == VAL ? NULL : D + CK_E;
  double *grad = what == VAL ? NULL : R + CK_N * CK_K;
  double *hdiag = what == VAL ? NULL : grad + CK_MN, *hcross = what == VAL ? NULL : hdiag + CK_M * CK_M * CK_N;
  const double *in[4];
  for (int i = 0; i < 4; i++) in[i] = arg[i] ? arg[i] : zeros;
  double H = 0.0;
  patch_coverage(CK_M, CK_N, ck_shape, ck_ax0, ck_ax1, ck_ax2, in[1], in[0], in[2], in[3], lo, hi,
                 what == HESS ? np : 0, pairs, what == HESS ? NULL : &H,
                 what == GRAD ? grad : NULL, what == HESS ? hdiag : NULL,
                 what == HESS ? hcross : NULL, G, Z, E, D, R, off, roff, &stage);
  if (what != HESS && res[0]) res[0][0] = H;
  if (what == GRAD && res[1])
    for (int i = 0; i < CK_MN; i++) res[1][i] = grad[i];
  if (what == HESS && res[0]) {
    double *out = res[0];
    const int m = CK_M;
    for (casadi_int i = 0; i < (casadi_int)CK_MN * CK_MN; i++) out[i] = 0.0;
    for (int j = 0; j < CK_N; j++)
      for (int a = 0; a < m; a++)
        for (int b = 0; b < m; b++)
          out[(a + m * j) + (casadi_int)CK_MN * (b + m * j)] = hdiag[m * m * j + m * a + b];
    for (int p = 0; p < np; p++) {
      int j = pairs[2 * p], l = pairs[2 * p + 1];
      for (int a = 0; a < m; a++)
        for (int b = 0; b < m; b++) {
          double h = hcross[m * m * p + m * a + b]; /* d2H / dP_aj dP_bl */
          out[(a + m * j) + (casadi_int)CK_MN * (b + m * l)] = h;
          out[(b + m * l) + (casadi_int)CK_MN * (a + m * j)] = h;
        }
    }
  }
  free(ints);
  free(roff);
  return 0;
}

static const char *names_in[4] = {"P", "W", "lam", "f0"};

#define CK_API(NAME, WHAT, N_OUT, SP_OUT, NAMES_OUT)                                        \
  int NAME(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w,      \
           int mem) {                                                                       \
    (void)iw;                                                                               \
    (void)mem;                                                                              \
    return evaluate(WHAT, arg, res, w);                                                     \
  }                                                                                         \
  casadi_int NAME##_n_in(void) { return 4; }                                                \
  casadi_int NAME##_n_out(void) { return N_OUT; }                                           \
  const char *NAME##_name_in(casadi_int i) { return i >= 0 && i < 4 ? names_in[i] : 0; }    \
  const char *NAME##_name_out(casadi_int i) {                                               \
    static const char *names[] = NAMES_OUT;                                                 \
    return i >= 0 && i < N_OUT ? names[i] : 0;                                              \
  }                                                                                         \
  const casadi_int *NAME##_sparsity_in(casadi_int i) {                                      \
    switch (i) {                                                                            \
      case 0: return sp_P;                                                                  \
      case 1: return sp_W;                                                                  \
      case 2:                                                                               \
      case 3: return sp_n;                                                                  \
      default: return 0;                                                                    \
    }                                                                                       \
  }                                                                                         \
  const casadi_int *NAME##_sparsity_out(casadi_int i) {                                     \
    static const casadi_int *sp[] = SP_OUT;                                                 \
    return i >= 0 && i < N_OUT ? sp[i] : 0;                                                 \
  }                                                                                         \
  int NAME##_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw,               \
                  casadi_int *sz_w) {                                                       \
    if (sz_arg) *sz_arg = 4;                                                                \
    if (sz_res) *sz_res = N_OUT;                                                            \
    if (sz_iw) *sz_iw = 0;                                                                  \
    if (sz_w) *sz_w = work_size(WHAT);                                                      \
    return 0;                                                                               \
  }

#define CK_LIST(...) {__VA_ARGS__}
CK_API(coverage_val, VAL, 1, CK_LIST(sp_1), CK_LIST("H"))
CK_API(coverage_grad, GRAD, 2, CK_LIST(sp_1, sp_g), CK_LIST("H", "dH"))
CK_API(coverage_hess, HESS, 1, CK_LIST(sp_h), CK_LIST("d2H"))
