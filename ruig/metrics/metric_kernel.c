/* The per-pixel passes of the no-reference metrics (shared/metrics/SPEC.md) in the default
 * conventions, one image at a time: UIQM "paper", UCIQE "matlab" and CCF "matlab" with
 * Octave's Canny. Each function reduces the image to what the torch code of ruig.metrics
 * needs to finish the metric (histograms, block extrema, block and patch features), with the
 * same arithmetic: float64 on 8-bit levels, and where the spec fixes an order of operations
 * (the Canny smoothing, FADE's tie pixels) that order, unfused (built with
 * -ffp-contract=off). Planes are H x W uint8, rows contiguous. Written by hand because no
 * library has these metrics; torch spends its time here in many passes over float64 planes.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

int ruig_metrics_version(void) { return 1; }

/* float sRGB in [0, 1] -> 8-bit levels, clip(round_half_even(255 x)) (SPEC 0); returns the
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
 * grid); per crop-tiled block x block: max and min of E_c = |Sobel C| * C per channel
 * (kr x kc each, channel-major) and of Y = 0.299 R + 0.587 G + 0.114 B. Sobel with replicate
 * borders on the whole image, in integers (exact). */
void ruig_uiqm_paper(int64_t h, int64_t w, const uint8_t *restrict r, const uint8_t *restrict g,
                     const uint8_t *restrict b, int64_t block, int64_t *restrict hist_rg,
                     int64_t *restrict hist_yb, double *restrict emax, double *restrict emin,
                     double *restrict ymax, double *restrict ymin) {
    int64_t n = h * w;
    for (int64_t i = 0; i < n; i++) {
        hist_rg[(int)r[i] - (int)g[i] + 255]++;
        hist_yb[(int)r[i] + (int)g[i] - 2 * (int)b[i] + 510]++;
    }
    int64_t kr = h / block, kc = w / block, cw = kc * block;
    if (kr == 0 || kc == 0) return;
    int32_t *pad = malloc(sizeof(int32_t) * 3 * (size_t)(w + 2));
    double *e = malloc(sizeof(double) * (size_t)w);
    const uint8_t *planes[3] = {r, g, b};
    for (int64_t c = 0; c < 3; c++)
        for (int64_t k = 0; k < kr * kc; k++) emax[c * kr * kc + k] = -INFINITY, emin[c * kr * kc + k] = INFINITY;
    for (int64_t k = 0; k < kr * kc; k++) ymax[k] = -INFINITY, ymin[k] = INFINITY;
    for (int64_t i = 0; i < kr * block; i++) {
        int64_t bi = i / block;
        for (int64_t c = 0; c < 3; c++) {
            const uint8_t *p = planes[c];
            const uint8_t *rows[3] = {p + (i > 0 ? i - 1 : 0) * w, p + i * w, p + (i + 1 < h ? i + 1 : h - 1) * w};
            for (int t = 0; t < 3; t++) {  /* rows i-1, i, i+1 with one replicated column each side */
                int32_t *q = pad + t * (w + 2);
                q[0] = rows[t][0];
                for (int64_t j = 0; j < w; j++) q[j + 1] = rows[t][j];
                q[w + 1] = rows[t][w - 1];
            }
            const int32_t *up = pad, *mid = pad + (w + 2), *dn = pad + 2 * (w + 2);
            const uint8_t *cur = rows[1];
            for (int64_t j = 0; j < cw; j++) {
                int32_t gx = (up[j + 2] - up[j]) + 2 * (mid[j + 2] - mid[j]) + (dn[j + 2] - dn[j]);
                int32_t gy = (dn[j] + 2 * dn[j + 1] + dn[j + 2]) - (up[j] + 2 * up[j + 1] + up[j + 2]);
                e[j] = sqrt((double)gx * gx + (double)gy * gy) * (double)cur[j];
            }
            double *mx = emax + c * kr * kc + bi * kc, *mn = emin + c * kr * kc + bi * kc;
            for (int64_t bj = 0; bj < kc; bj++) {
                double hi = mx[bj], lo = mn[bj];
                for (int64_t j = bj * block; j < (bj + 1) * block; j++) {
                    hi = e[j] > hi ? e[j] : hi;
                    lo = e[j] < lo ? e[j] : lo;
                }
                mx[bj] = hi, mn[bj] = lo;
            }
        }
        const uint8_t *rr = r + i * w, *gg = g + i * w, *bb = b + i * w;
        for (int64_t j = 0; j < cw; j++) e[j] = (0.299 * rr[j] + 0.587 * gg[j]) + 0.114 * bb[j];
        double *mx = ymax + bi * kc, *mn = ymin + bi * kc;
        for (int64_t bj = 0; bj < kc; bj++) {
            double hi = mx[bj], lo = mn[bj];
            for (int64_t j = bj * block; j < (bj + 1) * block; j++) {
                hi = e[j] > hi ? e[j] : hi;
                lo = e[j] < lo ? e[j] : lo;
            }
            mx[bj] = hi, mn[bj] = lo;
        }
    }
    free(pad);
    free(e);
}

/* -------------------------------------------------------------------------- UCIQE matlab */
/* Lab's f(t) (SPEC 2.1): the cube root above 216/24389, branch-free so that it vectorises:
 * t reduced into [1/8, 1.25) by at most two factors of 8, a quintic seed (within 0.4 %), two
 * Halley steps (full precision), the scale restored; the linear part below. */
static inline double lab_f(double t) {
    double lin = (24389.0 / 27.0 * t + 16.0) / 116.0;
    double u = t < 0.125 ? t * 8.0 : t, s = t < 0.125 ? 0.5 : 1.0;
    s = u < 0.125 ? s * 0.5 : s;
    u = u < 0.125 ? u * 8.0 : u;
    double y = 0.3140876333114871 + u * (1.827982635918072 + u * (-3.0017757543093584 + u * (3.454778073530945
               + u * (-2.11261608610513 + u * 0.5177420216270875))));
    for (int k = 0; k < 2; k++) {
        double y3 = y * y * y;
        y = y * (y3 + 2.0 * u) / (2.0 * y3 + u);
    }
    return t > 216.0 / 24389.0 ? y * s : lin;
}

static inline double round_level(double v) {  /* clip to 0..255, round half up (v >= 0) */
    v = v < 0.0 ? 0.0 : v > 255.0 ? 255.0 : v;
    return __builtin_floor(v + 0.5);
}

/* 8-bit lab8 of every pixel (MATLAB's sRGB -> Lab, SPEC 2.1): histogram of L8 (256), joint
 * histogram of (a8, b8) (65536, a8 major) and the sum of the saturation
 * chroma / sqrt(chroma^2 + (L8 / 255 + eps)^2). ``lin``: the 256-level sRGB decode;
 * ``m``: the 3x3 adapted sRGB -> XYZ matrix, row-major; ``white``: XYZ of the white. */
void ruig_uciqe_matlab(int64_t n, const uint8_t *restrict r, const uint8_t *restrict g,
                       const uint8_t *restrict b, const double *restrict lin, const double *restrict m,
                       const double *restrict white, double eps, int64_t *restrict hist_l,
                       int64_t *restrict hist_ab, double *restrict sum_sat) {
    enum { CHUNK = 256 };
    double f[3][CHUNK], part[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    int32_t l8[CHUNK], ab[CHUNK];
    for (int64_t start = 0; start < n; start += CHUNK) {
        int64_t len = n - start < CHUNK ? n - start : CHUNK;
        const uint8_t *rr = r + start, *gg = g + start, *bb = b + start;
        for (int64_t k = 0; k < len; k++) {
            double lr = lin[rr[k]], lg = lin[gg[k]], lb = lin[bb[k]];
            f[0][k] = ((m[0] * lr + m[1] * lg) + m[2] * lb) / white[0];
            f[1][k] = ((m[3] * lr + m[4] * lg) + m[5] * lb) / white[1];
            f[2][k] = ((m[6] * lr + m[7] * lg) + m[8] * lb) / white[2];
        }
        for (int c = 0; c < 3; c++)
            for (int64_t k = 0; k < len; k++) f[c][k] = lab_f(f[c][k]);
        for (int64_t k = 0; k < len; k++) {
            double fx = f[0][k], fy = f[1][k], fz = f[2][k];
            double L8 = round_level((116.0 * fy - 16.0) * 255.0 / 100.0);
            double a8 = round_level(500.0 * (fx - fy) + 128.0);
            double b8 = round_level(200.0 * (fy - fz) + 128.0);
            double ap = a8 / 255.0, bp = b8 / 255.0, lp = L8 / 255.0 + eps;
            double chroma = sqrt(ap * ap + bp * bp);
            f[0][k] = chroma / sqrt(chroma * chroma + lp * lp);  /* the saturation */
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
    /* rgb2gray of 8-bit levels (SPEC A.3): ((0.298936 R/255 + 0.587043 G/255) + 0.114021 B/255) 255,
     * rounded half away (the value is >= 0) and clipped; tr/tg/tb hold the three products. */
    double v = __builtin_floor(((tr[r] + tg[g]) + tb[b]) * 255.0 + 0.5);
    return v > 255.0 ? 255.0 : v;
}

/* CI (SPEC 3.1): out = (mean alpha, mean beta, var1 over columns of the per-column var1 of
 * alpha, the same of beta), with l = ln(level + 1e-5) (``logt``) centred per channel. */
void ruig_ccf_ci(int64_t h, int64_t w, const uint8_t *restrict r, const uint8_t *restrict g,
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
}

#define CB 64  /* CONI block side */

/* Octave's edge(A, "canny") on one 64x64 block of grey levels (SPEC 3.3.b): the number of
 * edge pixels. ``gauss``: the 16 smoothing taps (anchor 7), summed in order, unfused. */
static int64_t octave_canny_count(const double *restrict x, const double *restrict gauss) {
    static const int across[4][4] = {{0, 1, 0, -1}, {-1, 1, 1, -1}, {-1, 0, 1, 0}, {-1, -1, 1, 1}};
    static const int along[4][4] = {{1, 0, -1, 0}, {-1, -1, 1, 1}, {0, 1, 0, -1}, {-1, 1, 1, -1}};
    double hz[CB * CB], sm[CB * CB], es[CB * CB], pad[CB + 15];
    uint8_t dir[CB * CB], cand[CB * CB], reached[CB * CB];
    int32_t stack[CB * CB];
    for (int i = 0; i < CB; i++) {  /* horizontal pass, replicate borders */
        for (int k = 0; k < 7; k++) pad[k] = x[i * CB];
        memcpy(pad + 7, x + i * CB, CB * sizeof(double));
        for (int k = 0; k < 8; k++) pad[CB + 7 + k] = x[i * CB + CB - 1];
        double *o = hz + i * CB;
        for (int j = 0; j < CB; j++) o[j] = gauss[0] * pad[j];
        for (int k = 1; k < 16; k++)
            for (int j = 0; j < CB; j++) o[j] = o[j] + gauss[k] * pad[j + k];
    }
    for (int i = 0; i < CB; i++) {  /* vertical pass */
        double *o = sm + i * CB;
        for (int k = 0; k < 16; k++) {
            int src = i + k - 7;
            src = src < 0 ? 0 : src > CB - 1 ? CB - 1 : src;
            const double *row = hz + src * CB;
            if (k == 0)
                for (int j = 0; j < CB; j++) o[j] = gauss[0] * row[j];
            else
                for (int j = 0; j < CB; j++) o[j] = o[j] + gauss[k] * row[j];
        }
    }
    double peak = 0.0;
    const double t1 = 0.41421356237309503, t3 = 2.414213562373095;  /* tan(pi/8), tan(3pi/8) */
    for (int i = 0; i < CB; i++) {
        const double *up = sm + (i > 0 ? i - 1 : 0) * CB, *dn = sm + (i < CB - 1 ? i + 1 : CB - 1) * CB;
        const double *row = sm + i * CB;
        for (int j = 0; j < CB; j++) {
            double jx = (row[j > 0 ? j - 1 : 0] - row[j < CB - 1 ? j + 1 : CB - 1]) / 2;
            double jy = (up[j] - dn[j]) / 2;
            double e = sqrt(jx * jx + jy * jy);
            es[i * CB + j] = e;
            peak = e > peak ? e : peak;
            /* the nearest of 0, pi/4, pi/2, 3pi/4 to pi - (atan2(jy, jx) mod pi), as tangents */
            double ax = fabs(jx), ay = fabs(jy);
            dir[i * CB + j] = ay <= t1 * ax ? 0 : ay >= t3 * ax ? 2 : (jx * jy < 0 ? 1 : 3);
        }
    }
    double mean = 0.0;
    if (peak > 0)
        for (int k = 0; k < CB * CB; k++) es[k] = es[k] / peak;
    for (int k = 0; k < CB * CB; k++) mean += es[k];
    double high = mean / (CB * CB), low = 0.4 * high;
    int top = 0;
    memset(cand, 0, sizeof cand);
    memset(reached, 0, sizeof reached);
    for (int i = 1; i < CB - 1; i++)
        for (int j = 1; j < CB - 1; j++) {  /* interior only; the neighbours are inside */
            int k = i * CB + j, d = dir[k];
            double e = es[k];
            int kept = e > es[(i + across[d][0]) * CB + j + across[d][1]] &&
                       e > es[(i + across[d][2]) * CB + j + across[d][3]];
            cand[k] = kept && e > low;
            if (kept && e > high) reached[k] = 1, stack[top++] = k;
        }
    int64_t count = top;
    while (top) {  /* hysteresis: each reached pixel reaches its two neighbours along its direction */
        int k = stack[--top], d = dir[k];
        for (int s = 0; s < 4; s += 2) {
            int nb = k + along[d][s] * CB + along[d][s + 1];
            if (cand[nb] && !reached[nb]) reached[nb] = 1, stack[top++] = nb, count++;
        }
    }
    return count;
}

/* CONI's blocks (SPEC 3.2): per crop-tiled 64x64 block of the Octave grey image, the number
 * of Canny edge pixels and the population standard deviation of its grey levels. */
void ruig_coni_octave(int64_t h, int64_t w, const uint8_t *restrict r, const uint8_t *restrict g,
                      const uint8_t *restrict b, const double *restrict gray_tables,
                      const double *restrict gauss, int64_t *restrict edges, double *restrict rms) {
    int64_t kr = h / CB, kc = w / CB;
    const double *tr = gray_tables, *tg = gray_tables + 256, *tb = gray_tables + 512;
    double blockv[CB * CB];
    for (int64_t u = 0; u < kr; u++)
        for (int64_t v = 0; v < kc; v++) {
            double s = 0.0;
            for (int i = 0; i < CB; i++)
                for (int j = 0; j < CB; j++) {
                    int64_t k = (u * CB + i) * w + v * CB + j;
                    double y = octave_gray_level(tr, tg, tb, r[k], g[k], b[k]);
                    blockv[i * CB + j] = y;
                    s += y;
                }
            double mean = s / (CB * CB), ss = 0.0;
            for (int k = 0; k < CB * CB; k++) ss += (blockv[k] - mean) * (blockv[k] - mean);
            rms[u * kc + v] = sqrt(ss / (CB * CB));
            edges[u * kc + v] = octave_canny_count(blockv, gauss);
        }
}

/* ------------------------------------------------------------------------------- FADE */
/* Eight doubles as one vector (GCC/clang vector extension; without AVX-512 the compiler
 * splits it): the filters below keep 32 accumulators in registers. */
typedef double v8d __attribute__((vector_size(64)));
static inline v8d load8(const double *p) { v8d v; memcpy(&v, p, sizeof v); return v; }
static inline void store8(double *p, v8d v) { memcpy(p, &v, sizeof v); }

/* out[j] = ((taps[0] rows[0][j] + taps[1] rows[1][j]) + ...) for j < n: taps in order, each
 * product rounded before it is added. */
static void filter_rows(int64_t n, int ntaps, const double *const *rows, const double *taps, double *restrict out) {
    int64_t j = 0;
    for (; j + 32 <= n; j += 32) {
        v8d t = (v8d){0, 0, 0, 0, 0, 0, 0, 0} + taps[0];
        const double *x = rows[0] + j;
        v8d a0 = t * load8(x), a1 = t * load8(x + 8), a2 = t * load8(x + 16), a3 = t * load8(x + 24);
        for (int k = 1; k < ntaps; k++) {
            t = (v8d){0, 0, 0, 0, 0, 0, 0, 0} + taps[k];
            x = rows[k] + j;
            a0 = a0 + t * load8(x), a1 = a1 + t * load8(x + 8), a2 = a2 + t * load8(x + 16), a3 = a3 + t * load8(x + 24);
        }
        store8(out + j, a0), store8(out + j + 8, a1), store8(out + j + 16, a2), store8(out + j + 24, a3);
    }
    for (; j < n; j++) {
        double a = taps[0] * rows[0][j];
        for (int k = 1; k < ntaps; k++) a = a + taps[k] * rows[k][j];
        out[j] = a;
    }
}

/* Sums over each 8-wide patch of the per-column sums ``col`` (w) -> ``out`` (w / 8), in a
 * fixed order: the rows were added first, then the 8 columns left to right. */
static inline void patch_sums(int64_t w, const double *restrict col, double *restrict out) {
    for (int64_t v = 0; v < w / 8; v++) {
        double s = 0.0;
        for (int j = 0; j < 8; j++) s += col[8 * v + j];
        out[v] = s;
    }
}

/* FADE's 12 features of every 8x8 patch (SPEC 3.4), patches row-major, into ``feats``
 * (P x 12), on the top-left h x w (multiples of 8, at least 16) of planes with row length
 * ``ld``. ``u7``: the separable local-mean weights; ``w49``: the 7x7 window, row-major, for
 * the exact chain at tie pixels; ``taps``: CE's 20 weights; ``tau``: CE's thresholds (grey,
 * yb, rg); ``plogp``: p log2 p for the 65 counts of an 8x8 patch. Every pass is over whole
 * rows (or column tiles of them) so that it vectorises; patch statistics are column sums
 * over the patch's 8 rows, then sums of 8 columns. Returns 0, or -1 when out of memory. */
int64_t ruig_fade_features(int64_t h, int64_t w, int64_t ld, const uint8_t *restrict r,
                           const uint8_t *restrict g, const uint8_t *restrict b,
                           const double *restrict gray_tables, const double *restrict u7,
                           const double *restrict w49, const double *restrict taps,
                           const double *restrict tau, const double *restrict plogp, double tie,
                           double *restrict feats) {
    enum { NSUM = 19, TILE = 256 };
    int64_t n = h * w, kc = w / 8, kr = h / 8;
    double *buf = malloc(sizeof(double) * (size_t)(9 * n + (w + 20) + NSUM * w + 2 * NSUM * kc + 6 * TILE));
    if (!buf) return -1;
    double *ig = buf, *t1 = buf + n, *t2 = buf + 2 * n, *sig = buf + 3 * n, *mscn = buf + 4 * n,
           *cv = buf + 5 * n, *ce = buf + 6 * n /* 3 planes */, *line = buf + 9 * n,
           *col = line + (w + 20), *psum = col + NSUM * w, *pmean = psum + NSUM * kc, *mu = pmean + NSUM * kc,
           *ms = mu + TILE, *vert = ms + TILE;
    const double *tr = gray_tables, *tg = gray_tables + 256, *tb = gray_tables + 512;
    /* grey levels, and the rows of the 7x7 local means of ig and ig^2 (replicate borders) */
    for (int64_t i = 0; i < h; i++) {
        const uint8_t *rr = r + i * ld, *gg = g + i * ld, *bb = b + i * ld;
        double *x = ig + i * w;
        for (int64_t j = 0; j < w; j++) x[j] = octave_gray_level(tr, tg, tb, rr[j], gg[j], bb[j]);
        for (int64_t j = -3; j < w + 3; j++) line[j + 3] = x[j < 0 ? 0 : j >= w ? w - 1 : j];
        double *o = t1 + i * w, *o2 = t2 + i * w;
        for (int64_t j = 0; j < w; j++) {
            double a = u7[0] * line[j], a2 = u7[0] * (line[j] * line[j]);
            #pragma GCC unroll 8
            for (int c = 1; c < 7; c++) a = a + u7[c] * line[j + c], a2 = a2 + u7[c] * (line[j + c] * line[j + c]);
            o[j] = a, o2[j] = a2;
        }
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
                rows[k] = t1 + src * w + jt, rows2[k] = t2 + src * w + jt;
            }
            filter_rows(jn, 7, rows, u7, mu);
            filter_rows(jn, 7, rows2, u7, ms);
            const double *x = ig + i * w + jt;
            for (int64_t j = 0; j < jn; j++) {
                if (fabs(x[j] - mu[j]) < tie) {  /* the spec's chain: column 6 to 0, row 6 to 0 within */
                    double e = 0.0, e2 = 0.0;
                    for (int c = 6; c >= 0; c--) {
                        int64_t jj = jt + j + c - 3;
                        jj = jj < 0 ? 0 : jj >= w ? w - 1 : jj;
                        for (int k = 6; k >= 0; k--) {
                            int64_t ii = i + k - 3;
                            ii = ii < 0 ? 0 : ii >= h ? h - 1 : ii;
                            double v = ig[ii * w + jj];
                            e = e + v * w49[k * 7 + c];
                            e2 = e2 + (v * v) * w49[k * 7 + c];
                        }
                    }
                    mu[j] = e, ms[j] = e2;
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
    /* CE: |(horizontal, vertical) second-derivative filtering| of the opponent planes; the
     * normalisation by the plane's maximum is applied where the patches are summed */
    double zmax[3];
    for (int c = 0; c < 3; c++) {
        double *zc = ce + c * n, *plane = t1;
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
            for (int64_t j = 0; j < w; j++) {
                double a = taps[0] * line[j + 1];
                #pragma GCC unroll 32
                for (int k = 1; k < 20; k++) a = a + taps[k] * line[j + 1 + k];
                o[j] = a * a;
            }
        }
        double lanes[8] = {0, 0, 0, 0, 0, 0, 0, 0};
        for (int64_t jt = 0; jt < w; jt += TILE)  /* vertical, by column tiles: rows i-9..i+10, the 10 at each end copied */
            for (int64_t i = 0; i < h; i++) {
                int64_t jn = w - jt < TILE ? w - jt : TILE;
                const double *rows[20];
                for (int k = 0; k < 20; k++) {
                    int64_t src = i + k - 9;
                    rows[k] = plane + (src < 0 ? src + 10 : src >= h ? src - 10 : src) * w + jt;
                }
                filter_rows(jn, 20, rows, taps, vert);
                double *o = zc + i * w + jt;
                for (int64_t j = 0; j < jn; j++) {
                    double z = sqrt(o[j] + vert[j] * vert[j]);
                    o[j] = z;
                    lanes[j % 8] = z > lanes[j % 8] ? z : lanes[j % 8];
                }
            }
        zmax[c] = 0.0;
        for (int l = 0; l < 8; l++) zmax[c] = lanes[l] > zmax[c] ? lanes[l] : zmax[c];
    }
    /* per strip of 8 rows: column sums, patch means, then the column sums of squared deviations */
    enum { MSCN, SIG, CV, CE0, CE1, CE2, DARK, SAT, RG, BY, PPOS, NPOS, PNEG, NNEG,
           Q_MSCN, Q_PPOS, Q_PNEG, Q_RG, Q_BY };
    double *dark = t1, *sat = t1 + w, *rgv = t1 + 2 * w, *byv = t1 + 3 * w, *pair = t1 + 4 * w,
           *cev = t1 + 5 * w /* 3 rows */, *mexp = t2;
    int32_t hist[256];
    memset(hist, 0, sizeof hist);
    for (int64_t u = 0; u < kr; u++) {
        memset(col, 0, sizeof(double) * NSUM * (size_t)w);
        for (int pass = 0; pass < 2; pass++) {
            for (int64_t i = 8 * u; i < 8 * u + 8; i++) {
                const uint8_t *rr = r + i * ld, *gg = g + i * ld, *bb = b + i * ld;
                const double *m = mscn + i * w, *above = mscn + (i > 0 ? i - 1 : h - 1) * w;  /* circular */
                for (int64_t j = 0; j < w; j++) {
                    double rv = rr[j], gv = gg[j], bv = bb[j];
                    rgv[j] = rv - gv;
                    byv[j] = 0.5 * (rv + gv) - bv;
                    pair[j] = m[j] * above[j];
                }
                if (pass == 0) {
                    for (int64_t j = 0; j < w; j++) {
                        double rv = rr[j], gv = gg[j], bv = bb[j];
                        double mx = rv > gv ? rv : gv, mn = rv < gv ? rv : gv;
                        mx = bv > mx ? bv : mx, mn = bv < mn ? bv : mn;
                        dark[j] = mn / 255.0;
                        sat[j] = mx > 0 ? (mx - mn) / (mx > 0 ? mx : 1.0) : 0.0;
                    }
                    for (int c = 0; c < 3; c++) {  /* CE.m: rn = z zmax / (z + 0.1 zmax), less tau where above 1e-7 */
                        const double *zr = ce + c * n + i * w;
                        double *o = cev + c * w, zm = zmax[c], lim = 0.1 * zm, t = tau[c];
                        for (int64_t j = 0; j < w; j++) {
                            double d = zr[j] + lim, rn = zr[j] * zm / (d > 1e-300 ? d : 1e-300) - t;
                            o[j] = zm > 0 && rn > 1e-7 ? rn : 0.0;
                        }
                    }
                    const double *srcs[10] = {m, sig + i * w, cv + i * w, cev, cev + w, cev + 2 * w, dark, sat, rgv, byv};
                    for (int f = 0; f < 10; f++) {
                        double *cs = col + f * w;
                        const double *x = srcs[f];
                        for (int64_t j = 0; j < w; j++) cs[j] += x[j];
                    }
                    for (int64_t j = 0; j < w; j++) {
                        double p = pair[j];
                        col[PPOS * w + j] += p >= 0 ? p : 0.0, col[NPOS * w + j] += p >= 0 ? 1.0 : 0.0;
                        col[PNEG * w + j] += p <= 0 ? p : 0.0, col[NNEG * w + j] += p <= 0 ? 1.0 : 0.0;
                    }
                } else {
                    const double *srcs[3] = {m, rgv, byv};
                    const int which[3] = {MSCN, RG, BY}, into[3] = {Q_MSCN, Q_RG, Q_BY};
                    for (int f = 0; f < 3; f++) {
                        double *cs = col + into[f] * w;
                        const double *x = srcs[f], *me = mexp + which[f] * w;
                        for (int64_t j = 0; j < w; j++) cs[j] += (x[j] - me[j]) * (x[j] - me[j]);
                    }
                    const double *mp = mexp + PPOS * w, *mq = mexp + PNEG * w;
                    for (int64_t j = 0; j < w; j++) {
                        double p = pair[j];
                        col[Q_PPOS * w + j] += p >= 0 ? (p - mp[j]) * (p - mp[j]) : 0.0;
                        col[Q_PNEG * w + j] += p <= 0 ? (p - mq[j]) * (p - mq[j]) : 0.0;
                    }
                }
            }
            if (pass == 0) {  /* patch means, spread over their 8 columns */
                for (int f = 0; f < Q_MSCN; f++) patch_sums(w, col + f * w, psum + f * kc);
                for (int64_t v = 0; v < kc; v++) {
                    for (int f = 0; f < Q_MSCN; f++) pmean[f * kc + v] = psum[f * kc + v] / 64.0;
                    double np = psum[NPOS * kc + v], nq = psum[NNEG * kc + v];
                    pmean[PPOS * kc + v] = psum[PPOS * kc + v] / (np > 1 ? np : 1.0);
                    pmean[PNEG * kc + v] = psum[PNEG * kc + v] / (nq > 1 ? nq : 1.0);
                    for (int f = 0; f < Q_MSCN; f++)
                        for (int j = 0; j < 8; j++) mexp[f * w + 8 * v + j] = pmean[f * kc + v];
                }
            }
        }
        for (int f = Q_MSCN; f < NSUM; f++) patch_sums(w, col + f * w, psum + f * kc);
        for (int64_t v = 0; v < kc; v++) {
            double *ft = feats + (u * kc + v) * 12;
            const double *mean = pmean;
            ft[0] = psum[Q_MSCN * kc + v] / 63.0;
            double np = psum[NPOS * kc + v], nq = psum[NNEG * kc + v];
            ft[1] = np == 0 ? NAN : np == 1 ? 0.0 : psum[Q_PPOS * kc + v] / (np - 1);
            ft[2] = nq == 0 ? NAN : nq == 1 ? 0.0 : psum[Q_PNEG * kc + v] / (nq - 1);
            ft[3] = mean[SIG * kc + v], ft[4] = mean[CV * kc + v];
            ft[5] = mean[CE0 * kc + v], ft[6] = mean[CE1 * kc + v], ft[7] = mean[CE2 * kc + v];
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
            ft[9] = mean[DARK * kc + v], ft[10] = mean[SAT * kc + v];
            double mrg = mean[RG * kc + v], mby = mean[BY * kc + v];
            ft[11] = sqrt(psum[Q_RG * kc + v] / 63.0 + psum[Q_BY * kc + v] / 63.0) + 0.3 * sqrt(mrg * mrg + mby * mby);
        }
    }
    free(buf);
    return 0;
}
