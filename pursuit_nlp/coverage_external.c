/* CasADi external functions for the coverage objective on the whole grid, by the patch kernel.

   coverage_val: (P, W, lam, f0) -> H,  coverage_grad: -> (H, dH),  coverage_hess: -> d2H,
   with P m x n (vec order a + m j), W K x 1 (nodes in C order), lam and f0 n x 1, dH mn x 1
   and d2H mn x mn dense: the signatures of the CasADi-generated functions they replace.

   Every pursuer's patch is the whole grid and every pair is listed, so the kernel's fast path
   does the work: products and the innermost axis summed first, instead of a mapped function
   call per node.  What a call computes at a point is kept for the next calls at the same
   point (see Memo).

   Prepended by Python: CK_M, CK_N, the internal sizes CK_S0, CK_S1, CK_S2 (the grid padded in
   front to 3 axes) and their coordinates ck_ax0, ck_ax1, ck_ax2; then the kernel's source. */
#include <stdlib.h>
#include <string.h>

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

/* What one thread keeps of the last point it was asked about: the kernel's work arrays, whose
   stage says what they hold (the misses, the gradient pass; see patch_coverage), so the
   next calls at the same point skip what was done.  The key is the whole input (positions,
   sensors and every weight, compared exactly), so a call never gets another point's
   answer, whichever NLP makes it. */
typedef struct {
  double *key;                  /* P, lam, f0, W as last given */
  double *G, *Z, *E, *D, *R;    /* the kernel's work for that point */
  double H, *grad, *hdiag, *hcross;
  int *lo, *hi, *off, *pairs;
  long *roff;
  int stage, valid, np;
} Memo;

static _Thread_local Memo memo;

#define CK_KEY (CK_MN + 2 * CK_N + CK_K)

static int memo_alloc(Memo *c) {
  if (c->key) return 0;
  c->key = malloc(sizeof(double) * (size_t)CK_KEY);
  c->G = malloc(sizeof(double) * (size_t)(2 * CK_K + 2 * (casadi_int)CK_E + CK_N * CK_K));
  c->grad = malloc(sizeof(double) * (size_t)(CK_MN + CK_M * CK_M * (CK_N + (casadi_int)CK_NP)));
  c->lo = malloc(sizeof(int) * (9 * (size_t)CK_N + 2 * (size_t)CK_NP + 1));
  c->roff = malloc(sizeof(long) * CK_N);
  if (!c->key || !c->G || !c->grad || !c->lo || !c->roff) {
    free(c->key), free(c->G), free(c->grad), free(c->lo), free(c->roff);
    c->key = NULL;
    return 1;
  }
  c->Z = c->G + CK_K, c->E = c->Z + CK_K, c->D = c->E + CK_E, c->R = c->D + CK_E;
  c->hdiag = c->grad + CK_MN, c->hcross = c->hdiag + CK_M * CK_M * CK_N;
  c->hi = c->lo + 3 * CK_N, c->off = c->hi + 3 * CK_N, c->pairs = c->off + 3 * CK_N;
  for (int j = 0; j < CK_N; j++)
    for (int A = 0; A < 3; A++) {
      c->lo[3 * j + A] = 0;
      c->hi[3 * j + A] = ck_shape[A];
    }
  c->np = 0;
  for (int j = 0; j < CK_N; j++)
    for (int l = j + 1; l < CK_N; l++, c->np++) {
      c->pairs[2 * c->np] = j;
      c->pairs[2 * c->np + 1] = l;
    }
  c->valid = 0;
  return 0;
}

/* whether the inputs are the kept point's; if not, they become it */
static int same_point(Memo *c, const double *P, const double *W, const double *lam,
                      const double *f0) {
  const double *part[4] = {P, lam, f0, W};
  const casadi_int size[4] = {CK_MN, CK_N, CK_N, CK_K};
  int same = c->valid;
  double *k = c->key;
  for (int i = 0; i < 4 && same; k += size[i], i++)
    same = memcmp(k, part[i], sizeof(double) * (size_t)size[i]) == 0;
  if (same) return 1;
  k = c->key;
  for (int i = 0; i < 4; k += size[i], i++) memcpy(k, part[i], sizeof(double) * (size_t)size[i]);
  c->valid = 1, c->stage = 0;
  return 0;
}

static int evaluate(int what, const casadi_real **arg, casadi_real **res, casadi_real *w) {
  Memo *c = &memo;
  if (memo_alloc(c)) return 1;
  const double *in[4];
  for (int i = 0; i < 4; i++) {
    if (!arg[i]) /* CasADi passes NULL for an input that is structurally zero */
      for (casadi_int q = 0; q < CK_ZEROS; q++) w[q] = 0.0;
    in[i] = arg[i] ? arg[i] : w;
  }
  same_point(c, in[0], in[1], in[2], in[3]);
  /* the gradient's pass makes the diagonal blocks too (kept in grad, hdiag) */
  int own = what != VAL;
  patch_coverage(CK_M, CK_N, ck_shape, ck_ax0, ck_ax1, ck_ax2, in[1], in[0], in[2], in[3],
                 c->lo, c->hi, what == HESS ? c->np : 0, c->pairs, &c->H,
                 own ? c->grad : NULL, own ? c->hdiag : NULL, what == HESS ? c->hcross : NULL,
                 c->G, c->Z, c->E, c->D, c->R, c->off, c->roff, &c->stage);
  if (what != HESS && res[0]) res[0][0] = c->H;
  if (what == GRAD && res[1])
    for (int i = 0; i < CK_MN; i++) res[1][i] = c->grad[i];
  if (what == HESS && res[0]) {
    double *out = res[0];
    const int m = CK_M;
    for (casadi_int i = 0; i < (casadi_int)CK_MN * CK_MN; i++) out[i] = 0.0;
    for (int j = 0; j < CK_N; j++)
      for (int a = 0; a < m; a++)
        for (int b = 0; b < m; b++)
          out[(a + m * j) + (casadi_int)CK_MN * (b + m * j)] = c->hdiag[m * m * j + m * a + b];
    for (int p = 0; p < c->np; p++) {
      int j = c->pairs[2 * p], l = c->pairs[2 * p + 1];
      for (int a = 0; a < m; a++)
        for (int b = 0; b < m; b++) {
          double h = c->hcross[m * m * p + m * a + b]; /* d2H / dP_aj dP_bl */
          out[(a + m * j) + (casadi_int)CK_MN * (b + m * l)] = h;
          out[(b + m * l) + (casadi_int)CK_MN * (a + m * j)] = h;
        }
    }
  }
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
    if (sz_w) *sz_w = CK_ZEROS; /* a zero input (CasADi passes NULL for one) */             \
    return 0;                                                                               \
  }

#define CK_LIST(...) {__VA_ARGS__}
CK_API(coverage_val, VAL, 1, CK_LIST(sp_1), CK_LIST("H"))
CK_API(coverage_grad, GRAD, 2, CK_LIST(sp_1, sp_g), CK_LIST("H", "dH"))
CK_API(coverage_hess, HESS, 1, CK_LIST(sp_h), CK_LIST("d2H"))
