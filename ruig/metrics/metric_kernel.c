/* The per-pixel passes of the no-reference metrics (docs/metrics.md) in the default
 * conventions, one image at a time: UIQM "paper", UCIQE "matlab" and CCF "matlab" with
 * Octave's Canny. Each function reduces the image to what the torch code of ruig.metrics
 * needs to finish the metric (histograms, block extrema, block and patch features). The
 * arithmetic is float64 on 8-bit levels. Where a convention fixes an order of operations (the
 * Canny smoothing, FADE's tie pixels) that order is kept, unfused (the file is built with
 * -ffp-contract=off); elsewhere sums may be reordered or fused (FADE's filters) and
 * divisions by constants become products with their reciprocals (UCIQE), within ~1e-14 of
 * the torch code. Planes are H x W uint8, rows contiguous. Written by hand because no library
 * has these metrics; torch spends its time here in many passes over float64 planes.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#ifndef RUIG_SOURCE_SHA256
#define RUIG_SOURCE_SHA256 ""
#endif
/* The SHA-256 of this file as it was built (setup.py): ruig.native refuses a stale library. */
const char ruig_source_sha256[] = RUIG_SOURCE_SHA256;

/* float sRGB in [0, 1] -> 8-bit levels, clip(round_half_even(255 x)) (§0); returns the
 * number of values that are not finite (their level is 0; the caller rejects them). */
int64_t ruig_levels_f32(int64_t n, const float *restrict x, uint8_t *restrict out) {
    int64_t bad = 0;
    for (int64_t i = 0; i < n; i++) {
        double v = (double)x[i];
        int finite = v - v == 0.0;
        bad += !finite;
        v = finite ? __builtin_rint(v * 255.0) : 0.0;
        v = v < 0.0 ? 0.0 : v > 255.0 ? 255.0 : v;
        out[i] = (uint8_t)v;
    }
    return bad;
}

/* ---------------------------------------------------------------------------- UIQM paper */
/* Histograms of R - G (+255, 511 bins) and R + G - 2B (+510, 1021 bins: YB on its half-level
 * grid) over rows [row0, row1); for the crop-tiled block x block blocks of block rows
 * [brow0, brow1): max and min of E_c = |Sobel C| * C per channel (3 x kr x kc, channel-major)
 * and of Y = 0.299 R + 0.587 G + 0.114 B (kr x kc). Sobel with replicate borders on the whole
 * image, in integers (exact). Disjoint ranges can run in parallel into the same outputs
 * (histograms apart). Returns 0, or -1 when out of memory. */
int64_t ruig_uiqm_paper(int64_t h, int64_t w, const uint8_t *restrict r, const uint8_t *restrict g,
                        const uint8_t *restrict b, int64_t block, int64_t row0, int64_t row1, int64_t brow0,
                        int64_t brow1, int64_t *restrict hist_rg, int64_t *restrict hist_yb,
                        double *restrict emax, double *restrict emin, double *restrict ymax, double *restrict ymin) {
    {  /* four interleaved histograms: repeated levels do not wait on each other's stores */
        int32_t (*hrg)[512] = calloc(4, sizeof *hrg), (*hyb)[1024] = calloc(4, sizeof *hyb);
        if (!hrg || !hyb) {
            free(hrg);
            free(hyb);
            return -1;
        }
        int64_t i = row0 * w, end = row1 * w;
        for (; i + 4 <= end; i += 4)
            for (int l = 0; l < 4; l++) {
                int rv = r[i + l], gv = g[i + l], bv = b[i + l];
                hrg[l][rv - gv + 255]++, hyb[l][rv + gv - 2 * bv + 510]++;
            }
        for (; i < end; i++) hrg[0][(int)r[i] - (int)g[i] + 255]++, hyb[0][(int)r[i] + (int)g[i] - 2 * (int)b[i] + 510]++;
        for (int l = 0; l < 4; l++) {
            for (int k = 0; k < 511; k++) hist_rg[k] += hrg[l][k];
            for (int k = 0; k < 1021; k++) hist_yb[k] += hyb[l][k];
        }
        free(hrg);
        free(hyb);
    }
    int64_t kr = h / block, kc = w / block, cw = kc * block;
    if (kr == 0 || kc == 0 || brow0 >= brow1) return 0;
    /* per channel, rows i-1, i, i+1 as int32 with one replicated column each side, slid down */
    int32_t *pad = malloc(sizeof(int32_t) * 9 * (size_t)(w + 2));
    int64_t *e = malloc(sizeof(int64_t) * (size_t)w), *cmax = malloc(sizeof(int64_t) * 3 * (size_t)w),
            *cmin = malloc(sizeof(int64_t) * 3 * (size_t)w);
    double *ye = malloc(sizeof(double) * (size_t)w), *ycmax = malloc(sizeof(double) * (size_t)w),
           *ycmin = malloc(sizeof(double) * (size_t)w);
    if (!pad || !e || !cmax || !cmin || !ye || !ycmax || !ycmin) {
        free(pad), free(e), free(cmax), free(cmin), free(ye), free(ycmax), free(ycmin);
        return -1;
    }
    const uint8_t *planes[3] = {r, g, b};
    int32_t *slot[3][3];
    for (int c = 0; c < 3; c++)
        for (int t = 0; t < 3; t++) slot[c][t] = pad + (3 * c + t) * (w + 2);
    for (int64_t i = brow0 * block; i < brow1 * block; i++) {
        int64_t bi = i / block;
        if (i % block == 0) {
            for (int64_t j = 0; j < 3 * w; j++) cmax[j] = -1, cmin[j] = INT64_MAX;
            for (int64_t j = 0; j < w; j++) ycmax[j] = -INFINITY, ycmin[j] = INFINITY;
        }
        for (int c = 0; c < 3; c++) {
            for (int t = i == brow0 * block ? 0 : 2; t < 3; t++) {
                if (t == 2 && i != brow0 * block) {  /* slide: the new row below */
                    int32_t *old = slot[c][0];
                    slot[c][0] = slot[c][1], slot[c][1] = slot[c][2], slot[c][2] = old;
                }
                int64_t src = i + t - 1;
                const uint8_t *row = planes[c] + (src < 0 ? 0 : src >= h ? h - 1 : src) * w;
                int32_t *q = slot[c][t];
                q[0] = row[0];
                for (int64_t j = 0; j < w; j++) q[j + 1] = row[j];
                q[w + 1] = row[w - 1];
            }
            const int32_t *up = slot[c][0], *mid = slot[c][1], *dn = slot[c][2];
            const uint8_t *cur = planes[c] + i * w;
            /* E^2 = (gx^2 + gy^2) C^2 exactly, in integers: it orders the pixels as E does,
             * so the block extrema need no square root per pixel */
            for (int64_t j = 0; j < cw; j++) {
                int32_t gx = (up[j + 2] - up[j]) + 2 * (mid[j + 2] - mid[j]) + (dn[j + 2] - dn[j]);
                int32_t gy = (dn[j] + 2 * dn[j + 1] + dn[j + 2]) - (up[j] + 2 * up[j + 1] + up[j + 2]);
                int64_t cc = cur[j];
                e[j] = (int64_t)(gx * gx + gy * gy) * (cc * cc);
            }
            int64_t *hi = cmax + c * w, *lo = cmin + c * w;
            for (int64_t j = 0; j < cw; j++) hi[j] = e[j] > hi[j] ? e[j] : hi[j], lo[j] = e[j] < lo[j] ? e[j] : lo[j];
        }
        const uint8_t *rr = r + i * w, *gg = g + i * w, *bb = b + i * w;
        for (int64_t j = 0; j < cw; j++) {
            ye[j] = (0.299 * rr[j] + 0.587 * gg[j]) + 0.114 * bb[j];
            ycmax[j] = ye[j] > ycmax[j] ? ye[j] : ycmax[j], ycmin[j] = ye[j] < ycmin[j] ? ye[j] : ycmin[j];
        }
        if (i % block == block - 1)  /* the block row is complete: reduce each block's columns */
            for (int64_t bj = 0; bj < kc; bj++) {
                for (int c = 0; c < 3; c++) {
                    int64_t vh = -1, vl = INT64_MAX;
                    for (int64_t j = bj * block; j < (bj + 1) * block; j++) {
                        vh = cmax[c * w + j] > vh ? cmax[c * w + j] : vh;
                        vl = cmin[c * w + j] < vl ? cmin[c * w + j] : vl;
                    }
                    /* E of the extreme pixels: sqrt(E^2), within an ulp of |Sobel| C */
                    emax[c * kr * kc + bi * kc + bj] = sqrt((double)vh);
                    emin[c * kr * kc + bi * kc + bj] = sqrt((double)vl);
                }
                double yh = -INFINITY, yl = INFINITY;
                for (int64_t j = bj * block; j < (bj + 1) * block; j++)
                    yh = ycmax[j] > yh ? ycmax[j] : yh, yl = ycmin[j] < yl ? ycmin[j] : yl;
                ymax[bi * kc + bj] = yh, ymin[bi * kc + bj] = yl;
            }
    }
    free(pad), free(e), free(cmax), free(cmin), free(ye), free(ycmax), free(ycmin);
    return 0;
}

/* -------------------------------------------------------------------------- UCIQE matlab */
/* Lab's f(t) (§2.1): the cube root above 216/24389, without a division and branch-free
 * so that it vectorises: t reduced into [1/8, 1.25) by at most two factors of 8, a degree-6
 * seed of t^(-1/3) (within 0.8 %), three Newton steps r <- r (4 - t r^3) / 3 (within 3e-15),
 * then t r^2 with the scale restored; the linear part below. Within 3e-15 of the pow() of
 * the torch code: an 8-bit level of Lab could differ only on a tie to that precision. */
static inline double lab_f(double t) {
    double lin = (24389.0 / 27.0 * t + 16.0) * (1.0 / 116.0);
    double u = t < 0.125 ? t * 8.0 : t, s = t < 0.125 ? 0.5 : 1.0;
    s = u < 0.125 ? s * 0.5 : s;
    u = u < 0.125 ? u * 8.0 : u;
    double y = 2.802030116005288 + u * (-9.142005474783891 + u * (25.594328149715377 + u * (-42.799245862226456
               + u * (40.99816367532262 + u * (-20.74206874829173 + u * 4.289711464318069)))));
    for (int k = 0; k < 3; k++) y = y * (4.0 - u * (y * y * y)) * (1.0 / 3.0);
    return t > 216.0 / 24389.0 ? u * y * y * s : lin;
}

static inline double round_level(double v) {  /* clip to 0..255, round half up (v >= 0) */
    v = v < 0.0 ? 0.0 : v > 255.0 ? 255.0 : v;
    return __builtin_floor(v + 0.5);
}

/* 8-bit lab8 of every pixel (MATLAB's sRGB -> Lab, §2.1): histogram of L8 (256), joint
 * histogram of (a8, b8) (65536, a8 major) and the sum of the saturation
 * chroma / sqrt(chroma^2 + (L8 / 255 + eps)^2). ``lin``: the 256-level sRGB decode;
 * ``m``: the 3x3 adapted sRGB -> XYZ matrix, row-major; ``white``: XYZ of the white. */
void ruig_uciqe_matlab(int64_t n, const uint8_t *restrict r, const uint8_t *restrict g,
                       const uint8_t *restrict b, const double *restrict lin, const double *restrict m,
                       const double *restrict white, double eps, int64_t *restrict hist_l,
                       int64_t *restrict hist_ab, double *restrict sum_sat) {
    enum { CHUNK = 256 };
    double f[3][CHUNK], part[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    const double inv_white[3] = {1.0 / white[0], 1.0 / white[1], 1.0 / white[2]};
    int32_t l8[CHUNK], ab[CHUNK];
    for (int64_t start = 0; start < n; start += CHUNK) {
        int64_t len = n - start < CHUNK ? n - start : CHUNK;
        const uint8_t *rr = r + start, *gg = g + start, *bb = b + start;
        for (int64_t k = 0; k < len; k++) {
            double lr = lin[rr[k]], lg = lin[gg[k]], lb = lin[bb[k]];
            f[0][k] = ((m[0] * lr + m[1] * lg) + m[2] * lb) * inv_white[0];
            f[1][k] = ((m[3] * lr + m[4] * lg) + m[5] * lb) * inv_white[1];
            f[2][k] = ((m[6] * lr + m[7] * lg) + m[8] * lb) * inv_white[2];
        }
        for (int c = 0; c < 3; c++)
            for (int64_t k = 0; k < len; k++) f[c][k] = lab_f(f[c][k]);
        for (int64_t k = 0; k < len; k++) {
            double fx = f[0][k], fy = f[1][k], fz = f[2][k];
            double L8 = round_level((116.0 * fy - 16.0) * 2.55);
            double a8 = round_level(500.0 * (fx - fy) + 128.0);
            double b8 = round_level(200.0 * (fy - fz) + 128.0);
            double ap = a8 * (1.0 / 255.0), bp = b8 * (1.0 / 255.0), lp = L8 * (1.0 / 255.0) + eps;
            double c2 = ap * ap + bp * bp;
            f[0][k] = sqrt(c2 / (c2 + lp * lp));  /* the saturation chroma / sqrt(chroma^2 + lp^2) */
            l8[k] = (int32_t)L8;
            ab[k] = (int32_t)a8 * 256 + (int32_t)b8;
        }
        for (int64_t k = 0; k < len; k++) hist_l[l8[k]]++, hist_ab[ab[k]]++;
        for (int64_t k = 0; k < len; k++) part[k % 8] += f[0][k];
    }
    double acc = 0.0;
    for (int k = 0; k < 8; k++) acc += part[k];
    *sum_sat = acc;
}

/* ---------------------------------------------------------------------------------- CCF */
static inline double octave_gray_level(const double *restrict tr, const double *restrict tg,
                                       const double *restrict tb, uint8_t r, uint8_t g, uint8_t b) {
    /* rgb2gray of 8-bit levels (§A.3): ((0.298936 R/255 + 0.587043 G/255) + 0.114021 B/255) 255,
     * rounded half away (the value is >= 0) and clipped; tr/tg/tb hold the three products. */
    double v = __builtin_floor(((tr[r] + tg[g]) + tb[b]) * 255.0 + 0.5);
    return v > 255.0 ? 255.0 : v;
}

/* Octave's rgb2gray levels of n pixels (§A.3), for CONI and FADE. */
void ruig_octave_gray(int64_t n, const uint8_t *restrict r, const uint8_t *restrict g, const uint8_t *restrict b,
                      const double *restrict gray_tables, uint8_t *restrict out) {
    const double *tr = gray_tables, *tg = gray_tables + 256, *tb = gray_tables + 512;
    for (int64_t i = 0; i < n; i++) out[i] = (uint8_t)octave_gray_level(tr, tg, tb, r[i], g[i], b[i]);
}

/* CI (§3.1): out = (mean alpha, mean beta, var1 over columns of the per-column var1 of
 * alpha, the same of beta), with l = ln(level + 1e-5) (``logt``) centred per channel.
 * Returns 0, or -1 when out of memory. */
int64_t ruig_ccf_ci(int64_t h, int64_t w, const uint8_t *restrict r, const uint8_t *restrict g,
                    const uint8_t *restrict b, const double *restrict logt, double *restrict out) {
    int64_t n = h * w, hist[3][256];
    memset(hist, 0, sizeof hist);
    for (int64_t i = 0; i < n; i++) hist[0][r[i]]++, hist[1][g[i]]++, hist[2][b[i]]++;
    double mean[3];
    for (int c = 0; c < 3; c++) {
        double s = 0.0;
        for (int v = 0; v < 256; v++) s += (double)hist[c][v] * logt[v];
        mean[c] = s / (double)n;
    }
    double lr[256], lg[256], lb[256];
    for (int v = 0; v < 256; v++) lr[v] = logt[v] - mean[0], lg[v] = logt[v] - mean[1], lb[v] = logt[v] - mean[2];
    double *col = calloc((size_t)(4 * w), sizeof(double));  /* per column: sum a, sum b, ss a, ss b */
    if (!col) return -1;
    double *sa = col, *sb = col + w, *qa = col + 2 * w, *qb = col + 3 * w;
    double ta = 0.0, tb = 0.0;
    for (int64_t i = 0; i < h; i++)
        for (int64_t j = 0; j < w; j++) {
            int64_t k = i * w + j;
            double rr = lr[r[k]], gg = lg[g[k]], bb = lb[b[k]];
            sa[j] += rr - gg;
            sb[j] += 0.5 * (rr + gg) - bb;
        }
    for (int64_t j = 0; j < w; j++) ta += sa[j], tb += sb[j], sa[j] /= (double)h, sb[j] /= (double)h;
    for (int64_t i = 0; i < h; i++)
        for (int64_t j = 0; j < w; j++) {
            int64_t k = i * w + j;
            double rr = lr[r[k]], gg = lg[g[k]], bb = lb[b[k]];
            double da = (rr - gg) - sa[j], db = (0.5 * (rr + gg) - bb) - sb[j];
            qa[j] += da * da;
            qb[j] += db * db;
        }
    double ma = 0.0, mb = 0.0;
    for (int64_t j = 0; j < w; j++) qa[j] /= (double)(h - 1), qb[j] /= (double)(h - 1), ma += qa[j], mb += qb[j];
    ma /= (double)w, mb /= (double)w;
    double va = 0.0, vb = 0.0;
    for (int64_t j = 0; j < w; j++) va += (qa[j] - ma) * (qa[j] - ma), vb += (qb[j] - mb) * (qb[j] - mb);
    out[0] = ta / (double)n, out[1] = tb / (double)n;
    out[2] = va / (double)(w - 1), out[3] = vb / (double)(w - 1);
    free(col);
    return 0;
}

/* The loops below are plain C over contiguous doubles, which the compiler vectorises at the
 * width of the level it builds for (setup.py builds one library per x86-64 level: 4 doubles
 * with AVX2, 8 with AVX-512). Explicit 8-double vector types were lowered through the stack on AVX2-only machines
 * (measured 3x slower there). */

/* The sum of 8 lanes, pairwise in a fixed order. */
static inline double hsum(const double *v) { return ((v[0] + v[1]) + (v[2] + v[3])) + ((v[4] + v[5]) + (v[6] + v[7])); }

/* Where the order carries no meaning (FADE's local means and CE), products may be fused
 * into the additions: this file is built without contraction, such functions with it. */
#if defined(__clang__)
#define CONTRACT_ATTR
#define CONTRACT_BEGIN _Pragma("clang fp contract(fast)")
#elif defined(__GNUC__)
#define CONTRACT_ATTR __attribute__((optimize("fp-contract=fast")))
#define CONTRACT_BEGIN
#else
#define CONTRACT_ATTR
#define CONTRACT_BEGIN
#endif

/* NAME(n, ntaps, rows, taps, out): out[j] = ((taps[0] rows[0][j] + taps[1] rows[1][j]) + ...)
 * for j < n, taps in order. Each output is summed in a register over the taps (unrolled for
 * the tap counts used: 7, 16 and 20), so a vector of outputs costs one load per tap and no
 * store until the end; before, one pass over the output per tap made the loads and stores
 * the cost (measured 2x slower for FADE). ATTR/BEGIN choose whether each product is rounded
 * before it is added (filter_rows) or fused (filter_rows_fused); the order is the same. */
#define FILTER_ROWS_BODY(NT)                                                                         \
    {                                                                                                \
        const double *restrict x[NT];                                                                \
        double t[NT];                                                                                \
        for (int k = 0; k < NT; k++) x[k] = rows[k], t[k] = taps[k];                                 \
        for (int64_t j = 0; j < n; j++) {                                                            \
            double a = t[0] * x[0][j];                                                               \
            _Pragma("GCC unroll 20")                                                                 \
            for (int k = 1; k < NT; k++) a = a + t[k] * x[k][j];                                     \
            out[j] = a;                                                                              \
        }                                                                                            \
    }
#define DEFINE_FILTER_ROWS(NAME, ATTR, BEGIN)                                                          \
    ATTR static void NAME(int64_t n, int ntaps, const double *const *rows, const double *taps,        \
                          double *restrict out) {                                                    \
        BEGIN                                                                                        \
        if (ntaps == 7) FILTER_ROWS_BODY(7)                                                          \
        else if (ntaps == 16) FILTER_ROWS_BODY(16)                                                   \
        else if (ntaps == 20) FILTER_ROWS_BODY(20)                                                   \
        else {                                                                                       \
            for (int64_t j = 0; j < n; j++) out[j] = taps[0] * rows[0][j];                           \
            for (int k = 1; k < ntaps; k++)                                                          \
                for (int64_t j = 0; j < n; j++) out[j] = out[j] + taps[k] * rows[k][j];              \
        }                                                                                            \
    }

DEFINE_FILTER_ROWS(filter_rows, , )
DEFINE_FILTER_ROWS(filter_rows_fused, CONTRACT_ATTR, CONTRACT_BEGIN)

/* CE's horizontal filter of one copy-padded row: out[j] = (sum_k taps[k] line[j + 1 + k])^2. */
CONTRACT_ATTR static void ce_row(int64_t w, const double *restrict line, const double *restrict taps,
                                 double *restrict out) {
    CONTRACT_BEGIN
    for (int64_t j = 0; j < w; j++) {
        double a = taps[0] * line[j + 1];
        #pragma GCC unroll 32
        for (int k = 1; k < 20; k++) a = a + taps[k] * line[j + 1 + k];
        out[j] = a * a;
    }
}

/* The 7-tap horizontal local sums of a replicate-padded row and of its squares. */
CONTRACT_ATTR static void mean_row(int64_t w, const double *restrict line, const double *restrict u7,
                                   double *restrict o, double *restrict o2) {
    CONTRACT_BEGIN
    for (int64_t j = 0; j < w; j++) {
        double a = u7[0] * line[j], a2 = u7[0] * (line[j] * line[j]);
        #pragma GCC unroll 8
        for (int c = 1; c < 7; c++) a = a + u7[c] * line[j + c], a2 = a2 + u7[c] * (line[j + c] * line[j + c]);
        o[j] = a, o2[j] = a2;
    }
}

/* The largest of n values >= 0 (0 for none): for such doubles the order of the bit patterns
 * as integers is the numeric order, and an integer maximum vectorises. */
static double max_nonnegative(int64_t n, const double *restrict x) {
    int64_t m = 0;
    for (int64_t j = 0; j < n; j++) {
        int64_t bits;
        memcpy(&bits, x + j, sizeof bits);
        m = bits > m ? bits : m;
    }
    double v;
    memcpy(&v, &m, sizeof v);
    return v;
}

#define CB 64  /* CONI block side */

/* Octave's edge(A, "canny") on one 64x64 block of grey levels (§3.3.b): the number of
 * edge pixels, exact below ``enough``; from there on, some number >= enough (once the strong
 * pixels alone reach it, the hysteresis is not run). ``gauss``: the 16 smoothing taps
 * (anchor 7), summed in order, unfused. Branch-free where the image decides (directions,
 * suppression), so that it vectorises. */
static int64_t octave_canny_count(const double *restrict x, const double *restrict gauss, int64_t enough) {
    static const int along[4][4] = {{1, 0, -1, 0}, {-1, -1, 1, 1}, {0, 1, 0, -1}, {-1, 1, 1, -1}};
    double hz[CB * CB], sm[CB * CB], es[CB * CB], pad[CB + 15];
    int64_t dir[CB * CB];  /* as wide as the data, so that the selects below vectorise */
    uint8_t cand[CB * CB], reached[CB * CB];
    int32_t stack[CB * CB];
    const double *rows[16];
    for (int i = 0; i < CB; i++) {  /* horizontal pass, replicate borders */
        for (int k = 0; k < 7; k++) pad[k] = x[i * CB];
        memcpy(pad + 7, x + i * CB, CB * sizeof(double));
        for (int k = 0; k < 8; k++) pad[CB + 7 + k] = x[i * CB + CB - 1];
        for (int k = 0; k < 16; k++) rows[k] = pad + k;
        filter_rows(CB, 16, rows, gauss, hz + i * CB);
    }
    for (int i = 0; i < CB; i++) {  /* vertical pass */
        for (int k = 0; k < 16; k++) {
            int src = i + k - 7;
            rows[k] = hz + (src < 0 ? 0 : src > CB - 1 ? CB - 1 : src) * CB;
        }
        filter_rows(CB, 16, rows, gauss, sm + i * CB);
    }
    const double tan1 = 0.41421356237309503, tan3 = 2.414213562373095;  /* tan(pi/8), tan(3pi/8) */
    for (int i = 0; i < CB; i++) {
        const double *up = sm + (i > 0 ? i - 1 : 0) * CB, *dn = sm + (i < CB - 1 ? i + 1 : CB - 1) * CB;
        const double *row = sm + i * CB;
        double left[CB], right[CB];
        left[0] = row[0], right[CB - 1] = row[CB - 1];
        memcpy(left + 1, row, (CB - 1) * sizeof(double));
        memcpy(right, row + 1, (CB - 1) * sizeof(double));
        for (int j = 0; j < CB; j++) {
            double jx = (left[j] - right[j]) / 2, jy = (up[j] - dn[j]) / 2;
            es[i * CB + j] = sqrt(jx * jx + jy * jy);
            /* the nearest of 0, pi/4, pi/2, 3pi/4 to pi - (atan2(jy, jx) mod pi), as tangents */
            double ax = fabs(jx), ay = fabs(jy);
            int64_t diag = jx * jy < 0 ? 1 : 3;
            int64_t off_axis = ay >= tan3 * ax ? 2 : diag;
            dir[i * CB + j] = ay <= tan1 * ax ? 0 : off_axis;
        }
    }
    double peak = max_nonnegative(CB * CB, es), mean = 0.0;
    if (peak > 0)
        for (int k = 0; k < CB * CB; k++) es[k] = es[k] / peak;
    double lanes[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    for (int k = 0; k < CB * CB; k += 8)
        for (int l = 0; l < 8; l++) lanes[l] += es[k + l];
    for (int l = 0; l < 8; l++) mean += lanes[l];
    double high = mean / (CB * CB), low = 0.4 * high;
    memset(cand, 0, sizeof cand);
    memset(reached, 0, sizeof reached);
    for (int i = 1; i < CB - 1; i++) {  /* interior only; the neighbours are inside */
        const double *e = es + i * CB, *up = e - CB, *dn = e + CB;
        const int64_t *d = dir + i * CB;
        for (int j = 1; j < CB - 1; j++) {  /* across the edge: (0,+-1), (-1,+1)/(+1,-1), (-+1,0), (-1,-1)/(+1,+1) */
            double a = d[j] == 0 ? e[j + 1] : d[j] == 1 ? up[j + 1] : d[j] == 2 ? up[j] : up[j - 1];
            double c = d[j] == 0 ? e[j - 1] : d[j] == 1 ? dn[j - 1] : d[j] == 2 ? dn[j] : dn[j + 1];
            int kept = (e[j] > a) & (e[j] > c);
            cand[i * CB + j] = (uint8_t)(kept & (e[j] > low));
            reached[i * CB + j] = (uint8_t)(kept & (e[j] > high));
        }
    }
    int top = 0;
    for (int k = 0; k < CB * CB; k++) stack[top] = k, top += reached[k];
    int64_t count = top;
    if (count >= enough) return count;
    while (top) {  /* hysteresis: each reached pixel reaches its two neighbours along its direction */
        int k = stack[--top], d = dir[k];
        for (int s = 0; s < 4; s += 2) {
            int nb = k + along[d][s] * CB + along[d][s + 1];
            if (cand[nb] && !reached[nb]) reached[nb] = 1, stack[top++] = nb, count++;
        }
    }
    return count;
}

/* CONI's blocks (§3.2): per crop-tiled 64x64 block of the Octave grey image ``gray``
 * (ruig_octave_gray), the number of Canny edge pixels (exact below ``enough``, as
 * octave_canny_count) and the population standard deviation of its grey levels. */
void ruig_coni_octave(int64_t h, int64_t w, const uint8_t *restrict gray, const double *restrict gauss,
                      int64_t enough, int64_t *restrict edges, double *restrict rms) {
    int64_t kr = h / CB, kc = w / CB;
    double blockv[CB * CB];
    for (int64_t u = 0; u < kr; u++)
        for (int64_t v = 0; v < kc; v++) {
            int64_t total = 0;
            for (int i = 0; i < CB; i++) {
                const uint8_t *row = gray + (u * CB + i) * w + v * CB;
                for (int j = 0; j < CB; j++) blockv[i * CB + j] = row[j], total += row[j];
            }
            double mean = (double)total / (CB * CB), lanes[8] = {0, 0, 0, 0, 0, 0, 0, 0}, ss = 0.0;
            for (int k = 0; k < CB * CB; k += 8)
                for (int l = 0; l < 8; l++) lanes[l] += (blockv[k + l] - mean) * (blockv[k + l] - mean);
            for (int l = 0; l < 8; l++) ss += lanes[l];
            rms[u * kc + v] = sqrt(ss / (CB * CB));
            edges[u * kc + v] = octave_canny_count(blockv, gauss, enough);
        }
}

/* ------------------------------------------------------------------------------- FADE */
enum { FADE_TILE = 256 };

/* The convention's chain (docs/metrics.md §A.4) at pixels l < n <= 16 of a row: the 7x7
 * weighted sums of the values and of their squares, column 6 to 0, row 6 to 0 within, each
 * product rounded before it is added. ``win``: the window's top-left value (row -3, column
 * -3), its rows ``stride`` apart; 22 values of each are read (past n, the results are
 * dropped). 16 pixels at once: 4 vectors of independent sums, so the adds' latency overlaps. */
static void chain16(int64_t n, const double *restrict win, int64_t stride, const double *restrict w49,
                    double *restrict e_out, double *restrict e2_out) {
    double e[16] = {0}, e2[16] = {0};
    for (int c = 6; c >= 0; c--)
        for (int k = 6; k >= 0; k--) {
            const double wt = w49[k * 7 + c], *v = win + k * stride + c;
            for (int l = 0; l < 16; l++) {
                e[l] = e[l] + v[l] * wt;
                e2[l] = e2[l] + (v[l] * v[l]) * wt;
            }
        }
    for (int l = 0; l < n; l++) e_out[l] = e[l], e2_out[l] = e2[l];
}

/* The scratch ``ruig_fade_features`` needs for an h x w crop, in doubles. */
int64_t ruig_fade_scratch(int64_t h, int64_t w) {
    return 7 * h * w + (w + 20) + 5 * FADE_TILE + 7 * (FADE_TILE + 6);
}

/* FADE's 12 features of every 8x8 patch (§3.4), patches row-major, into ``feats``
 * (P x 12), on the top-left h x w (multiples of 8, at least 16) of planes with row length
 * ``ld`` (R, G, B and their Octave grey levels). ``u7``: the separable local-mean weights;
 * ``w49``: the 7x7 window, row-major, for the exact chain at tie pixels; ``taps``: CE's 20
 * weights; ``tau``: CE's thresholds (grey, yb, rg); ``plogp``: p log2 p for the 65 counts of
 * an 8x8 patch; ``tie``: |pixel - local mean| below which the chain is redone. The filter
 * passes run over whole rows (or column tiles of them) so that they vectorise; each patch's
 * statistics are summed in registers, one vector per patch row. ``buf``:
 * ruig_fade_scratch(h, w) doubles. */
void ruig_fade_features(int64_t h, int64_t w, int64_t ld, const uint8_t *restrict r,
                        const uint8_t *restrict g, const uint8_t *restrict b,
                        const uint8_t *restrict gray, const double *restrict u7,
                        const double *restrict w49, const double *restrict taps,
                        const double *restrict tau, const double *restrict plogp, double tie,
                        double *restrict buf, double *restrict feats) {
    enum { TILE = FADE_TILE };
    int64_t n = h * w, kc = w / 8, kr = h / 8;
    /* rowsum/rowsum_sq: the 7-tap row sums of ig and ig^2; rowsum holds each opponent plane after */
    double *ig = buf, *rowsum = buf + n, *rowsum_sq = buf + 2 * n, *sig = buf + 3 * n, *mscn = buf + 4 * n,
           *cv = buf + 5 * n, *ce = buf + 6 * n /* one opponent plane at a time */, *line = buf + 7 * n,
           *mu = line + (w + 20),
           *ms = mu + TILE, *vert = ms + TILE, *chain = vert + TILE, *chain2 = chain + TILE,
           *pad = chain2 + TILE /* 7 rows of TILE + 6 */;
    /* grey levels, and the rows of the 7x7 local means of ig and ig^2 (replicate borders) */
    for (int64_t i = 0; i < h; i++) {
        const uint8_t *gr = gray + i * ld;
        double *x = ig + i * w;
        for (int64_t j = 0; j < w; j++) x[j] = gr[j];
        for (int64_t j = -3; j < w + 3; j++) line[j + 3] = x[j < 0 ? 0 : j >= w ? w - 1 : j];
        double *o = rowsum + i * w, *o2 = rowsum_sq + i * w;
        mean_row(w, line, u7, o, o2);
    }
    /* the columns of the means, by column tiles (the rows read stay in cache); the tie
     * pixels redone; sigma, MSCN and CV */
    for (int64_t jt = 0; jt < w; jt += TILE) {
        int64_t jn = w - jt < TILE ? w - jt : TILE;
        for (int64_t i = 0; i < h; i++) {
            const double *rows[7], *rows2[7];
            for (int k = 0; k < 7; k++) {
                int64_t src = i + k - 3;
                src = src < 0 ? 0 : src >= h ? h - 1 : src;
                rows[k] = rowsum + src * w + jt, rows2[k] = rowsum_sq + src * w + jt;
            }
            filter_rows_fused(jn, 7, rows, u7, mu);
            filter_rows_fused(jn, 7, rows2, u7, ms);
            const double *x = ig + i * w + jt;
            int64_t ties = 0;  /* the row's tie pixels, counted in a loop that vectorises */
            for (int64_t j = 0; j < jn; j++) ties += fabs(x[j] - mu[j]) < tie;
            if (ties) {  /* the convention's chain at the ties, for each group of 16 pixels holding one */
                /* the window's 7 rows, columns jt - 3 .. jt + jn + 2, replicated past the image's edges
                 * (a copy: the image's rows, read in place, measured 1.4x slower on flat images) */
                for (int k = 0; k < 7; k++) {
                    int64_t ii = i + k - 3;
                    ii = ii < 0 ? 0 : ii >= h ? h - 1 : ii;
                    double *pk = pad + k * (TILE + 6);
                    const double *src = ig + ii * w;
                    const int64_t lo = jt >= 3 ? 0 : 3 - jt, hi = jt + jn + 3 <= w ? jn + 6 : w - jt + 3;
                    for (int64_t t = 0; t < lo; t++) pk[t] = src[0];
                    memcpy(pk + lo, src + jt - 3 + lo, (size_t)(hi - lo) * sizeof(double));
                    for (int64_t t = hi; t < TILE + 6; t++) pk[t] = src[w - 1];
                }
                for (int64_t j0 = 0; j0 < jn; j0 += 16) {
                    const int64_t m = jn - j0 < 16 ? jn - j0 : 16;
                    int any = 0;
                    for (int64_t l = 0; l < m; l++) any |= fabs(x[j0 + l] - mu[j0 + l]) < tie;
                    if (!any) continue;
                    chain16(m, pad + j0, TILE + 6, w49, chain, chain2);
                    for (int64_t l = 0; l < m; l++) {
                        const int is_tie = fabs(x[j0 + l] - mu[j0 + l]) < tie;
                        mu[j0 + l] = is_tie ? chain[l] : mu[j0 + l], ms[j0 + l] = is_tie ? chain2[l] : ms[j0 + l];
                    }
                }
            }
            double *s = sig + i * w + jt, *m = mscn + i * w + jt, *q = cv + i * w + jt;
            for (int64_t j = 0; j < jn; j++) {
                double sd = sqrt(fabs(ms[j] - mu[j] * mu[j]));
                s[j] = sd;
                m[j] = (x[j] - mu[j]) / (sd + 1.0);
                q[j] = sd / mu[j];  /* 0/0 = NaN where the neighbourhood is black */
            }
        }
    }
    /* CE: |(horizontal, vertical) second-derivative filtering| of the opponent planes, then,
     * once a plane's maximum is known, its normalisation summed per patch (features 5-7) */
    double zmax[3];
    for (int c = 0; c < 3; c++) {
        double *zc = ce, *plane = rowsum;
        zmax[c] = 0.0;
        for (int64_t i = 0; i < h; i++) {  /* horizontal: offsets -9..10, 10 values copied in order at each end */
            const uint8_t *rr = r + i * ld, *gg = g + i * ld, *bb = b + i * ld;
            double *x = plane + i * w;
            if (c == 0)
                for (int64_t j = 0; j < w; j++) x[j] = (0.299 * rr[j] + 0.587 * gg[j]) + 0.114 * bb[j];
            else if (c == 1)
                for (int64_t j = 0; j < w; j++) x[j] = (0.5 * rr[j] + 0.5 * gg[j]) - (double)bb[j];
            else
                for (int64_t j = 0; j < w; j++) x[j] = (double)rr[j] - (double)gg[j];
            memcpy(line, x, 10 * sizeof(double));
            memcpy(line + 10, x, (size_t)w * sizeof(double));
            memcpy(line + 10 + w, x + w - 10, 10 * sizeof(double));
            double *o = zc + i * w;
            ce_row(w, line, taps, o);
        }
        for (int64_t jt = 0; jt < w; jt += TILE)  /* vertical, by column tiles: rows i-9..i+10, the 10 at each end copied */
            for (int64_t i = 0; i < h; i++) {
                int64_t jn = w - jt < TILE ? w - jt : TILE;
                const double *rows[20];
                for (int k = 0; k < 20; k++) {
                    int64_t src = i + k - 9;
                    rows[k] = plane + (src < 0 ? src + 10 : src >= h ? src - 10 : src) * w + jt;
                }
                filter_rows_fused(jn, 20, rows, taps, vert);
                double *o = zc + i * w + jt;
                for (int64_t j = 0; j < jn; j++) o[j] = sqrt(o[j] + vert[j] * vert[j]);
                double m = max_nonnegative(jn, o);
                zmax[c] = m > zmax[c] ? m : zmax[c];
            }
        /* CE.m: z zmax / (z + 0.1 zmax) - tau, kept above 1e-7, per patch: in row order, each
         * patch's 8 lanes summed over its 8 rows, then the lanes pairwise (the order of the
         * sums in registers below); a sequential sweep, so the plane streams from memory */
        const double zm = zmax[c], zm10 = 0.1 * zmax[c], t = tau[c];
        for (int64_t u = 0; u < kr; u++) {
            double *acc = line;  /* patch v's lane l at 8 v + l; w = 8 kc */
            memset(acc, 0, (size_t)w * sizeof(double));
            if (zm > 0)
                for (int i = 0; i < 8; i++) {
                    const double *z = zc + (8 * u + i) * w;
                    for (int64_t j = 0; j < w; j++) {
                        double rn = z[j] * zm / (z[j] + zm10) - t;
                        acc[j] += rn * (rn > 1e-7);
                    }
                }
            for (int64_t v = 0; v < kc; v++) feats[(u * kc + v) * 12 + 5 + c] = hsum(acc + 8 * v) / 64;
        }
    }
    /* per 8x8 patch, in registers: one vector per patch row; sums in a fixed order (the 8
     * rows lane-wise, then the 8 lanes pairwise), then the squared deviations from the means */
    int32_t hist[256];
    memset(hist, 0, sizeof hist);
    for (int64_t u = 0; u < kr; u++)
        for (int64_t v = 0; v < kc; v++) {
            double s_m[8] = {0}, s_sig[8] = {0}, s_cv[8] = {0}, s_mn[8] = {0}, s_sat[8] = {0},
                   s_rg[8] = {0}, s_by[8] = {0}, s_pp[8] = {0}, n_pp[8] = {0}, s_pn[8] = {0}, n_pn[8] = {0};
            for (int i = 0; i < 8; i++) {
                int64_t row = 8 * u + i, k = row * w + 8 * v, kk = row * ld + 8 * v;
                int64_t above = (row > 0 ? row - 1 : h - 1) * w + 8 * v;  /* circular over the image */
                const double *m = mscn + k, *ma = mscn + above, *sg = sig + k, *cq = cv + k;
                const uint8_t *rp = r + kk, *gp = g + kk, *bp = b + kk;
                double rv[8], gv[8], bv[8];  /* branch-free below (selects as 0/1 factors), so it vectorises */
                for (int l = 0; l < 8; l++) rv[l] = rp[l], gv[l] = gp[l], bv[l] = bp[l];
                for (int l = 0; l < 8; l++) {
                    double pair = m[l] * ma[l], pos = pair >= 0, neg = pair <= 0;
                    double mx = rv[l] > gv[l] ? rv[l] : gv[l], mn = rv[l] < gv[l] ? rv[l] : gv[l];
                    mx = mx > bv[l] ? mx : bv[l], mn = mn < bv[l] ? mn : bv[l];
                    s_m[l] += m[l], s_sig[l] += sg[l], s_cv[l] += cq[l];
                    s_mn[l] += mn;
                    s_sat[l] += (mx - mn) / (mx + (mx == 0));  /* 0 where the pixel is black */
                    s_rg[l] += rv[l] - gv[l], s_by[l] += 0.5 * (rv[l] + gv[l]) - bv[l];
                    s_pp[l] += pair * pos, n_pp[l] += pos;  /* +-0 where excluded: the sums are unchanged */
                    s_pn[l] += pair * neg, n_pn[l] += neg;
                }
            }
            double mean_m = hsum(s_m) / 64, mrg = hsum(s_rg) / 64, mby = hsum(s_by) / 64;
            double np = hsum(n_pp), nq = hsum(n_pn), mp = hsum(s_pp) / (np > 1 ? np : 1.0), mq = hsum(s_pn) / (nq > 1 ? nq : 1.0);
            double q_m[8] = {0}, q_rg[8] = {0}, q_by[8] = {0}, q_pp[8] = {0}, q_pn[8] = {0};
            for (int i = 0; i < 8; i++) {
                int64_t row = 8 * u + i, k = row * w + 8 * v, kk = row * ld + 8 * v;
                int64_t above = (row > 0 ? row - 1 : h - 1) * w + 8 * v;
                const double *m = mscn + k, *ma = mscn + above;
                const uint8_t *rp = r + kk, *gp = g + kk, *bp = b + kk;
                double rv[8], gv[8], bv[8];
                for (int l = 0; l < 8; l++) rv[l] = rp[l], gv[l] = gp[l], bv[l] = bp[l];
                for (int l = 0; l < 8; l++) {
                    double pair = m[l] * ma[l];
                    double dm = m[l] - mean_m, drg = (rv[l] - gv[l]) - mrg, dby = (0.5 * (rv[l] + gv[l]) - bv[l]) - mby;
                    double dp = pair - mp, dq = pair - mq;
                    q_m[l] += dm * dm, q_rg[l] += drg * drg, q_by[l] += dby * dby;
                    q_pp[l] += (dp * dp) * (pair >= 0), q_pn[l] += (dq * dq) * (pair <= 0);
                }
            }
            double *ft = feats + (u * kc + v) * 12;
            ft[0] = hsum(q_m) / 63.0;
            ft[1] = np == 0 ? NAN : np == 1 ? 0.0 : hsum(q_pp) / (np - 1);
            ft[2] = nq == 0 ? NAN : nq == 1 ? 0.0 : hsum(q_pn) / (nq - 1);
            ft[3] = hsum(s_sig) / 64, ft[4] = hsum(s_cv) / 64;
            double ent = 0.0;
            for (int i = 0; i < 8; i++) {
                const double *x = ig + (8 * u + i) * w + 8 * v;
                for (int j = 0; j < 8; j++) hist[(int)x[j]]++;
            }
            for (int i = 0; i < 8; i++) {
                const double *x = ig + (8 * u + i) * w + 8 * v;
                for (int j = 0; j < 8; j++) {
                    int lv = (int)x[j];
                    ent += plogp[hist[lv]], hist[lv] = 0;  /* plogp[0] = 0: each level once */
                }
            }
            ft[8] = -ent;
            ft[9] = hsum(s_mn) / 255.0 / 64, ft[10] = hsum(s_sat) / 64;
            ft[11] = sqrt(hsum(q_rg) / 63.0 + hsum(q_by) / 63.0) + 0.3 * sqrt(mrg * mrg + mby * mby);
        }
}
