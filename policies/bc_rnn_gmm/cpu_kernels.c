/* BC-RNN-GMM training kernels for one CPU thread: the LSTM stack (forward and backward) and the GMM head + masked
 * negative log-likelihood (forward and backward), for float32 and float64.
 *
 * Why: at the tiny preset's sizes (batch 32 x 10 steps, 64 units) a training step is a few hundred small tensor
 * operations; torch spends more time dispatching them than computing, and oneDNN's LSTM runs at a third of the
 * core's GEMM speed. Here each pass (the stack forward, its backward, the head forward, its backward) is one call,
 * every matrix product goes to the BLAS ``?gemm_`` that torch itself uses (its address is passed in by the caller),
 * and the transcendental functions are short polynomials that the compiler vectorises.
 *
 * Layouts (row-major, C order), per LSTM layer with T steps, B rows, H units, G = 4 H gates in torch's order
 * (input, forget, cell, output):
 *   gates  (T, B, G): in: x W_ih^T + b_ih + b_hh; out: the gate activations (sigmoid, sigmoid, tanh, sigmoid)
 *   w_hh   (G, H):    torch's weight_hh
 *   h, c   (T + 1, B, H): h[0], c[0] the initial state; h[t + 1], c[t + 1] after step t
 *   tanh_c (T, B, H): tanh(c[t + 1])
 * No -ffast-math: it would change the floating-point mode of the whole process (flush to zero), and MuJoCo shares it.
 *
 * The kernels are written once (the second half of this file) and compiled for both precisions: the file includes
 * itself twice (by its name, so it must keep it), with T_ = float / double and FN(name) = name_f32 / name_f64.
 */
#ifndef SMG_KERNEL_BODY
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

typedef void (*sgemm_t)(const char *, const char *, const int *, const int *, const int *, const float *,
                        const float *, const int *, const float *, const int *, const float *, float *, const int *);
typedef void (*dgemm_t)(const char *, const char *, const int *, const int *, const int *, const double *,
                        const double *, const int *, const double *, const int *, const double *, double *,
                        const int *);

/* exp(x) for float: 2^n * p(r), r = x - n ln2 in [-ln2/2, ln2/2], degree-6 Taylor polynomial (relative error
 * < 2e-7, about 2 ulp); x clamped to [-87, 88] (no overflow to inf, no denormals). Branch-free, so loops over it
 * vectorise. */
static inline float exp_f32(float x) {
    x = x < -87.0f ? -87.0f : (x > 88.0f ? 88.0f : x);
    float n = floorf(x * 1.44269504088896341f + 0.5f);
    float r = x - n * 0.693145751953125f - n * 1.42860682030941723212e-6f;
    float p = 1.0f / 720.0f;
    p = p * r + 1.0f / 120.0f;
    p = p * r + 1.0f / 24.0f;
    p = p * r + 1.0f / 6.0f;
    p = p * r + 0.5f;
    p = p * r + 1.0f;
    p = p * r + 1.0f;
    int32_t bits = ((int32_t)n + 127) << 23;
    float scale;
    memcpy(&scale, &bits, sizeof scale);
    return p * scale;
}

/* log(x) for float x > 0 (normal numbers): x = m 2^e with m in [sqrt(1/2), sqrt(2)), log m = 2 atanh(s),
 * s = (m - 1) / (m + 1), |s| < 0.172, series to s^9 (relative error < 1e-7). Branch-free. */
static inline float log_f32(float x) {
    int32_t bits;
    memcpy(&bits, &x, sizeof bits);
    int32_t e = ((bits >> 23) & 0xff) - 127;
    int32_t mbits = (bits & 0x007fffff) | 0x3f800000; /* m in [1, 2) */
    float m;
    memcpy(&m, &mbits, sizeof m);
    int32_t big = m > 1.41421356f;
    m = big ? m * 0.5f : m;
    e += big;
    float s = (m - 1.0f) / (m + 1.0f), s2 = s * s;
    float p = 1.0f / 9.0f;
    p = p * s2 + 1.0f / 7.0f;
    p = p * s2 + 1.0f / 5.0f;
    p = p * s2 + 1.0f / 3.0f;
    p = p * s2 + 1.0f;
    return (float)e * 0.693147180559945309f + 2.0f * s * p;
}

static inline double exp_f64(double x) { return exp(x); }
static inline double log_f64(double x) { return log(x); }

#define SMG_CAT_(a, b) a##b
#define SMG_CAT(a, b) SMG_CAT_(a, b)
#define SMG_KERNEL_BODY
#define T_ float
#define GEMM_T sgemm_t
#define FN(name) SMG_CAT(name, _f32)
#include "cpu_kernels.c" /* this file (quoted includes search its own folder first) */
#undef T_
#undef GEMM_T
#undef FN
#define T_ double
#define GEMM_T dgemm_t
#define FN(name) SMG_CAT(name, _f64)
#include "cpu_kernels.c" /* this file (quoted includes search its own folder first) */

#else /* SMG_KERNEL_BODY: the kernels for one scalar type T_ */

static inline T_ FN(sigmoid)(T_ x) { return (T_)1 / ((T_)1 + FN(exp)(-x)); }
static inline T_ FN(tanh)(T_ x) { return (T_)1 - (T_)2 / ((T_)1 + FN(exp)((T_)2 * x)); }

/* One step of one row: gate pre-activations (gi, gf, gc, go: H each) -> activations in place; new c, tanh(c), h. */
static void FN(cell_forward)(int H, T_ *restrict gi, T_ *restrict gf, T_ *restrict gc, T_ *restrict go,
                             const T_ *restrict cp, T_ *restrict cn, T_ *restrict tc, T_ *restrict hn) {
    for (int j = 0; j < H; ++j) {
        T_ i = FN(sigmoid)(gi[j]), f = FN(sigmoid)(gf[j]), gg = FN(tanh)(gc[j]), o = FN(sigmoid)(go[j]);
        T_ cc = f * cp[j] + i * gg, th = FN(tanh)(cc);
        gi[j] = i;
        gf[j] = f;
        gc[j] = gg;
        go[j] = o;
        cn[j] = cc;
        tc[j] = th;
        hn[j] = o * th;
    }
}

/* One step of one row backward: gate activations a*, previous c, tanh(new c), dL/dh (dho from above + dhr from
 * the next step) -> dL/d(gate pre-activations) d* (also added into the bias gradient db*); dcr: dL/dc from the
 * next step in, to the previous step out. */
static void FN(cell_backward)(int H, const T_ *restrict ai, const T_ *restrict af, const T_ *restrict ac,
                              const T_ *restrict ao, const T_ *restrict cp, const T_ *restrict tc,
                              const T_ *restrict dho, const T_ *restrict dhr, T_ *restrict dcr, T_ *restrict di,
                              T_ *restrict df, T_ *restrict dg, T_ *restrict d_o, T_ *restrict dbi,
                              T_ *restrict dbf, T_ *restrict dbg, T_ *restrict dbo) {
    for (int j = 0; j < H; ++j) {
        T_ i = ai[j], f = af[j], gg = ac[j], o = ao[j];
        T_ dh = dho[j] + dhr[j], th = tc[j];
        T_ dc = dcr[j] + dh * o * ((T_)1 - th * th);
        T_ vi = dc * gg * i * ((T_)1 - i), vf = dc * cp[j] * f * ((T_)1 - f);
        T_ vg = dc * i * ((T_)1 - gg * gg), vo = dh * th * o * ((T_)1 - o);
        di[j] = vi;
        df[j] = vf;
        dg[j] = vg;
        d_o[j] = vo;
        dbi[j] += vi;
        dbf[j] += vf;
        dbg[j] += vg;
        dbo[j] += vo;
        dcr[j] = dc * f;
    }
}

/* One LSTM layer forward over T steps (see the layout above); gates are overwritten by activations. h0_zero:
 * h[0] is all zero (its product with W_hh is skipped: adding zeros changes nothing). */
void FN(smg_lstm_forward)(GEMM_T gemm, int T, int B, int H, T_ *gates, const T_ *w_hh, T_ *h, T_ *c, T_ *tanh_c,
                          int h0_zero) {
    const int G = 4 * H;
    const T_ one = 1;
    for (int t = 0; t < T; ++t) {
        T_ *g = gates + (size_t)t * B * G;
        if (t > 0 || !h0_zero) /* g += h W_hh^T */
            gemm("T", "N", &G, &B, &H, &one, w_hh, &H, h + (size_t)t * B * H, &H, &one, g, &G);
        for (int b = 0; b < B; ++b) {
            T_ *gb = g + (size_t)b * G;
            const size_t row = (size_t)t * B + b, next = row + B;
            FN(cell_forward)(H, gb, gb + H, gb + 2 * H, gb + 3 * H, c + row * H, c + next * H, tanh_c + row * H,
                             h + next * H);
        }
    }
}

/* One LSTM layer backward: dh_out (T, B, H) = dL/dh[t + 1] from above; writes dgates (T, B, G) = dL/d(gate
 * pre-activations) and adds their sum over steps and rows into dbias (G). dh_rec, dc_rec (B, H): zero on entry
 * (scratch for the recurrent gradients). */
void FN(smg_lstm_backward)(GEMM_T gemm, int T, int B, int H, const T_ *acts, const T_ *c, const T_ *tanh_c,
                           const T_ *w_hh, const T_ *dh_out, T_ *dgates, T_ *dh_rec, T_ *dc_rec, T_ *dbias) {
    const int G = 4 * H;
    const T_ one = 1, zero = 0;
    for (int t = T - 1; t >= 0; --t) {
        for (int b = 0; b < B; ++b) {
            const size_t row = (size_t)t * B + b;
            const T_ *a = acts + row * G;
            T_ *d = dgates + row * G;
            FN(cell_backward)(H, a, a + H, a + 2 * H, a + 3 * H, c + row * H, tanh_c + row * H, dh_out + row * H,
                              dh_rec + (size_t)b * H, dc_rec + (size_t)b * H, d, d + H, d + 2 * H, d + 3 * H,
                              dbias, dbias + H, dbias + 2 * H, dbias + 3 * H);
        }
        if (t > 0) /* dh_rec = dgates[t] W_hh: (B, G) x (G, H) */
            gemm("N", "N", &H, &B, &G, &one, w_hh, &H, dgates + (size_t)t * B * G, &G, &zero, dh_rec, &H);
    }
}

/* Work-buffer layout of one layer in the stack functions below: gates (T, B, G), h (T + 1, B, H), c (T + 1, B, H),
 * tanh_c (T, B, H); layer l starts at l * FN(lstm_layer_work)(T, B, H). */
size_t FN(smg_lstm_layer_work)(int T, int B, int H) {
    return (size_t)T * B * 4 * H + 2 * (size_t)(T + 1) * B * H + (size_t)T * B * H;
}

/* A whole L-layer LSTM forward from a zero state: x (T, B, I0) time-major; per layer l the torch weights w_ih[l]
 * (G, I_l) (I_l = I0 for l = 0, else H), w_hh[l] (G, H), b_ih[l], b_hh[l] (G). Fills work (see above); the top
 * layer's output is its h[1 .. T]. */
void FN(smg_lstm_stack_forward)(GEMM_T gemm, int L, int T, int B, int I0, int H, const T_ *x, const T_ *const *w_ih,
                                const T_ *const *w_hh, const T_ *const *b_ih, const T_ *const *b_hh, T_ *work) {
    const int G = 4 * H, TB = T * B;
    const T_ one = 1;
    const size_t stride = FN(smg_lstm_layer_work)(T, B, H);
    const T_ *inp = x;
    int in_dim = I0;
    for (int l = 0; l < L; ++l) {
        T_ *gates = work + l * stride, *h = gates + (size_t)TB * G, *c = h + (size_t)(T + 1) * B * H;
        T_ *tanh_c = c + (size_t)(T + 1) * B * H;
        for (int r = 0; r < TB; ++r) /* gates = b_ih + b_hh, then += inp W_ih^T */
            for (int j = 0; j < G; ++j) gates[(size_t)r * G + j] = b_ih[l][j] + b_hh[l][j];
        gemm("T", "N", &G, &TB, &in_dim, &one, w_ih[l], &in_dim, inp, &in_dim, &one, gates, &G);
        memset(h, 0, sizeof(T_) * (size_t)B * H);
        memset(c, 0, sizeof(T_) * (size_t)B * H);
        FN(smg_lstm_forward)(gemm, T, B, H, gates, w_hh[l], h, c, tanh_c, 1);
        inp = h + (size_t)B * H;
        in_dim = H;
    }
}

/* The stack's backward: dh_top (T, B, H) = dL/d(top layer output); writes the weight gradients dw_ih[l] (G, I_l),
 * dw_hh[l] (G, H), db_ih[l] = db_hh[l] (G), and dx (T, B, I0) unless NULL. scratch: T B (G + H) + 2 B H values. */
void FN(smg_lstm_stack_backward)(GEMM_T gemm, int L, int T, int B, int I0, int H, const T_ *x,
                                 const T_ *const *w_ih, const T_ *const *w_hh, const T_ *work, const T_ *dh_top,
                                 T_ *const *dw_ih, T_ *const *dw_hh, T_ *const *db_ih, T_ *const *db_hh, T_ *dx,
                                 T_ *scratch) {
    const int G = 4 * H, TB = T * B, TB1 = (T - 1) * B;
    const T_ one = 1, zero = 0;
    const size_t stride = FN(smg_lstm_layer_work)(T, B, H);
    T_ *dgates = scratch, *dh_below = dgates + (size_t)TB * G, *dh_rec = dh_below + (size_t)TB * H;
    T_ *dc_rec = dh_rec + (size_t)B * H;
    const T_ *dh_out = dh_top;
    for (int l = L - 1; l >= 0; --l) {
        const T_ *gates = work + l * stride, *h = gates + (size_t)TB * G, *c = h + (size_t)(T + 1) * B * H;
        const T_ *tanh_c = c + (size_t)(T + 1) * B * H;
        const T_ *inp = l == 0 ? x : work + (l - 1) * stride + (size_t)TB * G + (size_t)B * H; /* h[1..T] below */
        int in_dim = l == 0 ? I0 : H;
        memset(dh_rec, 0, sizeof(T_) * 2 * (size_t)B * H);
        memset(db_ih[l], 0, sizeof(T_) * G);
        FN(smg_lstm_backward)(gemm, T, B, H, gates, c, tanh_c, w_hh[l], dh_out, dgates, dh_rec, dc_rec, db_ih[l]);
        memcpy(db_hh[l], db_ih[l], sizeof(T_) * G);
        /* dW_ih = dgates^T inp; dW_hh = dgates[1..T-1]^T h[1..T-1] (h[0] = 0 adds nothing) */
        gemm("N", "T", &in_dim, &G, &TB, &one, inp, &in_dim, dgates, &G, &zero, dw_ih[l], &in_dim);
        if (T > 1)
            gemm("N", "T", &H, &G, &TB1, &one, h + (size_t)B * H, &H, dgates + (size_t)B * G, &G, &zero, dw_hh[l], &H);
        else
            memset(dw_hh[l], 0, sizeof(T_) * (size_t)G * H);
        /* dL/d(layer input) = dgates W_ih: the layer below's dh_out, or dx */
        T_ *d_in = l > 0 ? dh_below : dx;
        if (d_in != NULL)
            gemm("N", "N", &in_dim, &TB, &G, &one, w_ih[l], &in_dim, dgates, &G, &zero, d_in, &in_dim);
        dh_out = dh_below;
    }
}

/* The head's activations over one row's KA means / stds: mean = tanh, std = softplus + min_std, lstd = log(std),
 * sig = sigmoid (the derivative of softplus). */
static void FN(head_activations)(int KA, const T_ *restrict pm, const T_ *restrict ps, T_ min_std,
                                 T_ *restrict mean, T_ *restrict std, T_ *restrict lstd, T_ *restrict sig) {
    for (int q = 0; q < KA; ++q) {
        const T_ x = ps[q];
        const T_ e = FN(exp)(-(x < 0 ? -x : x)); /* softplus(x) = max(x, 0) + log(1 + e^-|x|) */
        const T_ s = (x > 0 ? x : 0) + FN(log)((T_)1 + e) + min_std;
        mean[q] = FN(tanh)(pm[q]);
        std[q] = s;
        lstd[q] = FN(log)(s);
        sig[q] = (x >= 0 ? (T_)1 : e) / ((T_)1 + e);
    }
}

/* One mode's Gaussian: z = (a - mean) / std; returns -|z|^2 / 2 - sum log std (its log density + A log(2 pi) / 2). */
static T_ FN(mode_log_density)(int A, const T_ *restrict act, const T_ *restrict mean, const T_ *restrict std,
                               const T_ *restrict lstd, T_ *restrict z) {
    T_ sq = 0, ls = 0;
    for (int j = 0; j < A; ++j) {
        const T_ zz = (act[j] - mean[j]) / std[j];
        z[j] = zz;
        sq += zz * zz;
        ls += lstd[j];
    }
    return (T_)-0.5 * sq - ls;
}

/* One mode's gradient times its weighted responsibility r: d/d(mean pre-activation) into dm, d/d(std
 * pre-activation) into ds (which holds sigmoid(std pre-activation) on entry). */
static void FN(mode_gradient)(int A, T_ r, const T_ *restrict z, const T_ *restrict mean, const T_ *restrict std,
                              T_ *restrict dm, T_ *restrict ds) {
    for (int j = 0; j < A; ++j) {
        const T_ zz = z[j], s = std[j], m = mean[j];
        dm[j] = r * zz / s * ((T_)1 - m * m);
        ds[j] *= r * (zz * zz - (T_)1) / s;
    }
}

/* GMM head log-likelihood on N rows, K modes (K <= 64), A action dims. pre (N, 2KA + K): per row [mean
 * pre-activations (K, A), std pre-activations (K, A), mixture logits (K)]; actions (N, A); valid (N,) row weights.
 * Returns sum_n valid_n log p(a_n) (nats); writes d_pre (N, 2KA + K) = d(that sum)/d(pre) and *std_sum = the sum
 * of every std. scratch: 4KA values. */
T_ FN(smg_gmm_loglik)(int N, int K, int A, const T_ *pre, const T_ *actions, const T_ *valid, T_ min_std, T_ *d_pre,
                      T_ *std_sum, T_ *scratch) {
    const int KA = K * A, W = 2 * KA + K;
    const T_ half_log_2pi = (T_)0.91893853320467274178;
    T_ *mean = scratch, *std = scratch + KA, *lstd = scratch + 2 * KA, *z = scratch + 3 * KA;
    T_ comp[64], logw[64];
    T_ total = 0, ssum = 0;
    for (int n = 0; n < N; ++n) {
        const T_ *p = pre + (size_t)n * W, *act = actions + (size_t)n * A, *logit = p + 2 * KA;
        T_ *dp = d_pre + (size_t)n * W;
        FN(head_activations)(KA, p, p + KA, min_std, mean, std, lstd, dp + KA);
        T_ lmax = logit[0], jmax = -INFINITY, lsum = 0, jsum = 0;
        for (int k = 1; k < K; ++k) lmax = logit[k] > lmax ? logit[k] : lmax;
        for (int k = 0; k < K; ++k) lsum += FN(exp)(logit[k] - lmax);
        const T_ lnorm = lmax + FN(log)(lsum);
        for (int k = 0; k < K; ++k) {
            logw[k] = logit[k] - lnorm; /* log mixture weight */
            comp[k] = FN(mode_log_density)(A, act, mean + k * A, std + k * A, lstd + k * A, z + k * A) -
                      (T_)A * half_log_2pi + logw[k]; /* joint log density of (mode k, action) */
            jmax = comp[k] > jmax ? comp[k] : jmax;
        }
        for (int k = 0; k < K; ++k) jsum += FN(exp)(comp[k] - jmax);
        const T_ lp = jmax + FN(log)(jsum), v = valid[n];
        total += v * lp;
        for (int k = 0; k < K; ++k) {
            const T_ r = v * FN(exp)(comp[k] - lp); /* posterior of mode k, times the row's weight */
            dp[2 * KA + k] = r - v * FN(exp)(logw[k]);
            FN(mode_gradient)(A, r, z + k * A, mean + k * A, std + k * A, dp + k * A, dp + KA + k * A);
        }
        for (int q = 0; q < KA; ++q) ssum += std[q];
    }
    *std_sum = ssum;
    return total;
}

/* The whole GMM head + masked mean NLL forward on N rows of hidden (N, D): pre = [means | scales | logits] =
 * hidden [w_mean; w_scale; w_logit]^T + biases (torch nn.Linear weights (KA, D), (KA, D), (K, D)); then
 * smg_gmm_loglik. Writes pre (N, 2KA + K), d_pre = d(loss)/d(pre) and out = {loss (nats), mean std}; loss =
 * -sum valid log p / max(sum valid, 1). scratch: 4KA values. */
void FN(smg_gmm_head_forward)(GEMM_T gemm, int N, int D, int K, int A, const T_ *hidden, const T_ *w_mean,
                              const T_ *b_mean, const T_ *w_scale, const T_ *b_scale, const T_ *w_logit,
                              const T_ *b_logit, const T_ *actions, const T_ *valid, T_ min_std, T_ *pre,
                              T_ *d_pre, T_ *out, T_ *scratch) {
    const int KA = K * A, W = 2 * KA + K;
    const T_ one = 1;
    for (int n = 0; n < N; ++n) {
        T_ *p = pre + (size_t)n * W;
        for (int q = 0; q < KA; ++q) {
            p[q] = b_mean[q];
            p[KA + q] = b_scale[q];
        }
        for (int k = 0; k < K; ++k) p[2 * KA + k] = b_logit[k];
    }
    gemm("T", "N", &KA, &N, &D, &one, w_mean, &D, hidden, &D, &one, pre, &W);
    gemm("T", "N", &KA, &N, &D, &one, w_scale, &D, hidden, &D, &one, pre + KA, &W);
    gemm("T", "N", &K, &N, &D, &one, w_logit, &D, hidden, &D, &one, pre + 2 * KA, &W);
    T_ std_sum, denom = 0;
    const T_ total = FN(smg_gmm_loglik)(N, K, A, pre, actions, valid, min_std, d_pre, &std_sum, scratch);
    for (int n = 0; n < N; ++n) denom += valid[n];
    denom = denom > 1 ? denom : 1;
    const T_ scale = -(T_)1 / denom;
    for (size_t q = 0; q < (size_t)N * W; ++q) d_pre[q] *= scale;
    out[0] = -total / denom;
    out[1] = std_sum / ((T_)N * KA);
}

/* Its backward for d(loss) = g: d_hidden (N, D) (unless NULL) = g d_pre W, the weight gradients dw_* = g d_pre^T
 * hidden and the bias gradients db_* = g * column sums of d_pre. */
void FN(smg_gmm_head_backward)(GEMM_T gemm, int N, int D, int K, int A, T_ g, const T_ *d_pre, const T_ *hidden,
                               const T_ *w_mean, const T_ *w_scale, const T_ *w_logit, T_ *d_hidden, T_ *dw_mean,
                               T_ *db_mean, T_ *dw_scale, T_ *db_scale, T_ *dw_logit, T_ *db_logit) {
    const int KA = K * A, W = 2 * KA + K;
    const T_ zero = 0, one = 1;
    if (d_hidden != NULL) {
        gemm("N", "N", &D, &N, &KA, &g, w_mean, &D, d_pre, &W, &zero, d_hidden, &D);
        gemm("N", "N", &D, &N, &KA, &g, w_scale, &D, d_pre + KA, &W, &one, d_hidden, &D);
        gemm("N", "N", &D, &N, &K, &g, w_logit, &D, d_pre + 2 * KA, &W, &one, d_hidden, &D);
    }
    gemm("N", "T", &D, &KA, &N, &g, hidden, &D, d_pre, &W, &zero, dw_mean, &D);
    gemm("N", "T", &D, &KA, &N, &g, hidden, &D, d_pre + KA, &W, &zero, dw_scale, &D);
    gemm("N", "T", &D, &K, &N, &g, hidden, &D, d_pre + 2 * KA, &W, &zero, dw_logit, &D);
    for (int q = 0; q < KA; ++q) db_mean[q] = db_scale[q] = 0;
    for (int k = 0; k < K; ++k) db_logit[k] = 0;
    for (int n = 0; n < N; ++n) {
        const T_ *dp = d_pre + (size_t)n * W;
        for (int q = 0; q < KA; ++q) {
            db_mean[q] += dp[q];
            db_scale[q] += dp[KA + q];
        }
        for (int k = 0; k < K; ++k) db_logit[k] += dp[2 * KA + k];
    }
    for (int q = 0; q < KA; ++q) {
        db_mean[q] *= g;
        db_scale[q] *= g;
    }
    for (int k = 0; k < K; ++k) db_logit[k] *= g;
}

#endif /* SMG_KERNEL_BODY */
