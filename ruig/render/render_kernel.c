/* CPU fast path of RUIG's render for grey reflectors in uniform water (setup.py builds it,
 * ruig/render/kernel.py loads and checks it; the reference is the composition of the stage functions in
 * functional.py, and tests/test_render_kernel.py fails naming the stage where the two differ).
 *
 * Written by hand because neither torch nor torch.compile has it: per pixel the render looks
 * up T, k B/r and their slopes at the pixel's range, and on a CPU those table lookups are the
 * cost. torch fetches every channel's four values as separate gathers from twelve planes; here
 * one pixel reads one 64-byte row holding all twelve values, and the three channels are
 * computed in the lanes of one vector (GCC/Clang vector extensions: SSE on x86, NEON on Arm).
 * One set of loops for every machine: on an AVX2-only AMD EPYC these plain loops rendered a
 * frame faster than the AVX2 intrinsics they replace (scripts/bench_render.py).
 *
 * Two passes per image, with the camera gains computed between them in Python (one formula,
 * functional.camera_gains, for both paths):
 *   ruig_render_physics: sRGB decode (8-bit levels by table, floats by tone_curve below),
 *     x_c = min((K_c + f dK_c) r, veil_c) + lin_c (T_c + f dT_c) into planar (3, P), the
 *     channel sums (float within blocks of 256 pixels, double across blocks) and the range
 *     check (NaN, Inf, negative);
 *   ruig_render_camera, per channel in place: x = x gain [+ sqrt(max(read_var + x gain shot,
 *     0)) noise], then the encode table (sRGB encode and 8-bit quantisation in one lookup) or
 *     the float sRGB encode (tone_curve), or nothing (linear out).
 * Every table is made in kernel.py from the torch functions, so the kernel holds no sRGB
 * formula and no constant of the model.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#ifndef RUIG_SOURCE_SHA256
#define RUIG_SOURCE_SHA256 ""
#endif
/* The SHA-256 of this file as it was built (setup.py): ruig.native refuses a stale library. */
const char ruig_source_sha256[] = RUIG_SOURCE_SHA256;

typedef float v4f __attribute__((vector_size(16)));
typedef int32_t v4i __attribute__((vector_size(16)));
typedef double v4d __attribute__((vector_size(32)));

static inline v4f load4(const float *p) { v4f v; memcpy(&v, p, sizeof v); return v; }
static inline v4f vmin(v4f a, v4f b) {
    v4i m = a < b;
    return (v4f)(((v4i)a & m) | ((v4i)b & ~m));
}

/* A tone curve f on [0, 2) (the sRGB decode, or the encode) from its table, as in
 * kernel.py's curve_table: cells are the floats of one exponent 2^e, e = -CURVE_OCTAVES ..
 * 0, and one pattern of their CURVE_BITS leading mantissa bits, so that the cells are narrow
 * where the curve bends and the interpolation is within 3e-7 of f in float64
 * (tests/test_render_kernel.py); a table, not a formula, so that the curve is written once, in torch, and no libm call keeps
 * the loops from vectorising (kornia's pow-based conversion costs 16 ms per 640x480 frame).
 * curve = [(value, slope to the next cell's value) of each cell (2 x CURVE_CELLS), then
 * f(2^-CURVE_OCTAVES) / 2^-CURVE_OCTAVES]: the pairs make one 64-bit gather per value, where
 * two tables made two 32-bit ones (float input measured 5-9 % faster on an AVX2 AMD EPYC).
 * Below the end of the first cell (and for negative x), f is the line through 0 with that
 * slope, which the sRGB curves are there. */
#define CURVE_BITS 10
#define CURVE_OCTAVES 16
#define CURVE_CELLS ((CURVE_OCTAVES + 1) << CURVE_BITS)

/* The tone curves' layout, which kernel.py reads to make the tables. */
void ruig_render_curve_layout(int32_t *bits, int32_t *octaves) { *bits = CURVE_BITS; *octaves = CURVE_OCTAVES; }

#define CHUNK 256

/* tone_curve of n <= CHUNK values in[k * stride] (clipped to [0, 1] first where ``clip``)
 * into out[k] (which may be ``in`` where stride is 1). The float's bits are read from a union,
 * and the line's value is kept in its own array: a loop that reads one memory as two types
 * does not vectorise (GCC 12), this one does (measured 1.1 against 1.7-3.2 ns per value). */
static void tone_curve(int64_t n, const float *in, int64_t stride, float *out, const float *restrict curve, int clip)
{
    union { float f[CHUNK]; int32_t i[CHUNK]; } x;
    float line[CHUNK];
    const float slope0 = curve[2 * CURVE_CELLS];
    for (int64_t k = 0; k < n; k++) {
        float v = in[k * stride];
        if (clip) {
            v = v > 0.0f ? v : 0.0f; /* NaN -> 0 */
            v = v < 1.0f ? v : 1.0f;
        }
        x.f[k] = v, line[k] = v * slope0;
    }
    for (int64_t k = 0; k < n; k++) {
        const int32_t bits = x.i[k];
        /* exponent and leading mantissa bits in one shift: the cell, counted from
         * 2^-CURVE_OCTAVES (negative for smaller and for negative values) */
        int32_t cell = (bits >> (23 - CURVE_BITS)) - ((127 - CURVE_OCTAVES) << CURVE_BITS);
        cell = cell > 0 ? cell : 0;
        cell = cell < CURVE_CELLS - 1 ? cell : CURVE_CELLS - 1;
        const float frac = (float)(bits & ((1 << (23 - CURVE_BITS)) - 1)) * (1.0f / (1 << (23 - CURVE_BITS)));
        uint64_t pair; /* the cell's value and slope, side by side: one 64-bit gather per value */
        memcpy(&pair, curve + 2 * cell, sizeof pair);
        union { uint32_t u; float f; } y0 = {(uint32_t)pair}, dy = {(uint32_t)(pair >> 32)};
        const float y = y0.f + frac * dy.f;
        out[k] = cell == 0 ? line[k] : y; /* the first cell lies on the line too */
    }
}

/* Node-major table rows of one sample from its range tables t (transmission) and b_per_m
 * (B / r, 1/m), (3, n) each, b_per_m times k (k_veil): row j = [t(j) 0 kb(j) 0 dt(j) 0 dkb(j) 0]
 * with kb = k b_per_m, the slopes to node j + 1 (0 at the last); kb is rounded once, as
 * torch's range_slopes(k * b_per_m). */
static void table_rows(int64_t n, const float *restrict t, const float *restrict b_per_m, float k, float *restrict rows)
{
    for (int64_t j = 0; j < n; j++) {
        float *row = rows + 16 * j;
        for (int c = 0; c < 3; c++) {
            row[c] = t[c * n + j];
            row[4 + c] = b_per_m[c * n + j] * k;
        }
        row[3] = row[7] = row[11] = row[15] = 0.0f;
    }
    for (int64_t j = 0; j < n; j++) {
        float *row = rows + 16 * j;
        const float *next = rows + 16 * (j + 1 < n ? j + 1 : j);
        for (int c = 0; c < 3; c++) {
            row[8 + c] = next[c] - row[c];
            row[12 + c] = next[4 + c] - row[4 + c];
        }
    }
}

/* The physics pass over one image of P pixels. Clean image: channel c of pixel p at
 * [c * channel_stride + p * pixel_stride] (planar or interleaved, read in place) of uint8
 * levels u8, decoded through decode[256], or (u8 NULL) of floats lin, through decode_curve
 * where it is given.
 * range_m (P,) metres; t, b_per_m (3, n) the range tables of T and B / r (1/m, before k_veil), node j
 * at range j / nodes_per_m; veil (3,) k_veil b_inf. out (3, P); sums (3,).
 * Returns 0, 1 where a range is NaN, Inf or negative, 2 where the table could not be
 * allocated. In chunks of 256 pixels: the node positions (and float decodes) in loops that
 * the compiler vectorises, then the lookups and the physics per pixel. */
int ruig_render_physics(int64_t P, const uint8_t *restrict u8, int64_t channel_stride, int64_t pixel_stride,
                        const float *restrict decode, const float *restrict lin, const float *restrict decode_curve,
                        const float *restrict range_m, const float *restrict t, const float *restrict b_per_m,
                        int64_t n_nodes, float nodes_per_m, float k_veil, const float *restrict veil,
                        float *restrict out, double *restrict sums)
{
    float *rows = malloc((size_t)(16 * n_nodes) * sizeof(float));
    if (!rows) return 2;
    table_rows(n_nodes, t, b_per_m, k_veil, rows);
    const float last = (float)(n_nodes - 1);
    const v4f veil4 = {veil[0], veil[1], veil[2], 0.0f};
    v4d acc = {0.0, 0.0, 0.0, 0.0};
    int32_t node[CHUNK];
    float frac[CHUNK], dec[3][CHUNK];
    int bad = 0;
    for (int64_t p0 = 0; p0 < P; p0 += CHUNK) {
        const int64_t n = P - p0 < CHUNK ? P - p0 : CHUNK;
        const float *restrict rc = range_m + p0;
        for (int64_t k = 0; k < n; k++) {
            const float r = rc[k];
            bad |= !(r >= 0.0f && r < __builtin_inff()); /* NaN, Inf or negative */
            float pos = r * nodes_per_m;
            pos = pos > 0.0f ? pos : 0.0f; /* also maps NaN to node 0: never an out-of-table read */
            pos = pos < last ? pos : last;
            node[k] = (int32_t)pos;
            frac[k] = pos - (float)node[k];
        }
        if (!u8 && decode_curve)
            for (int c = 0; c < 3; c++)
                tone_curve(n, lin + c * channel_stride + p0 * pixel_stride, pixel_stride, dec[c], decode_curve, 0);
        v4f block = {0.0f, 0.0f, 0.0f, 0.0f};
        for (int64_t k = 0; k < n; k++) {
            const int64_t p = p0 + k;
            const float *row = rows + 16 * (int64_t)node[k];
            const float f = frac[k], r = rc[k];
            const v4f tv = load4(row) + f * load4(row + 8);
            const v4f kb = load4(row + 4) + f * load4(row + 12); /* k_veil B / r, 1/m */
            v4f c;
            if (u8) {
                const uint8_t *q = u8 + p * pixel_stride;
                c = (v4f){decode[q[0]], decode[q[channel_stride]], decode[q[2 * channel_stride]], 0.0f};
            } else if (decode_curve) {
                c = (v4f){dec[0][k], dec[1][k], dec[2][k], 0.0f};
            } else {
                const float *q = lin + p * pixel_stride;
                c = (v4f){q[0], q[channel_stride], q[2 * channel_stride], 0.0f};
            }
            const v4f x = vmin(kb * r, veil4) + c * tv;
            out[p] = x[0];
            out[P + p] = x[1];
            out[2 * P + p] = x[2];
            block += x;
        }
        acc += __builtin_convertvector(block, v4d);
    }
    free(rows);
    sums[0] = acc[0];
    sums[1] = acc[1];
    sums[2] = acc[2];
    return bad;
}

/* The camera pass over one channel of P values x, in place. noise NULL: no noise. Then
 * x clipped to [0, 1] through encode_curve (float sRGB out), or the 8-bit encode table enc
 * of enc_last + 1 entries (x in table cells), or neither (x stays linear). In chunks: the arithmetic in one loop that the
 * compiler vectorises (the square root included), the table lookups in a second one; a
 * lookup in the first loop would keep it scalar (measured 3x slower). */
void ruig_render_camera(int64_t P, float *x, float gain, float gain_shot, float read_var,
                        const float *restrict noise, const float *restrict encode_curve, const float *restrict enc,
                        float enc_last)
{
    int32_t cell[CHUNK];
    for (int64_t p0 = 0; p0 < P; p0 += CHUNK) {
        const int64_t n = P - p0 < CHUNK ? P - p0 : CHUNK;
        float *restrict xc = x + p0;
        const float *restrict nc = noise ? noise + p0 : NULL;
        if (nc) {
            for (int64_t k = 0; k < n; k++) {
                const float v = xc[k];
                float s = read_var + v * gain_shot;
                s = s > 0.0f ? s : 0.0f;
                xc[k] = v * gain + __builtin_sqrtf(s) * nc[k];
            }
        } else if (gain != 1.0f) {
            for (int64_t k = 0; k < n; k++) xc[k] *= gain;
        }
        if (encode_curve) {
            tone_curve(n, xc, 1, xc, encode_curve, 1);
        } else if (enc) {
            for (int64_t k = 0; k < n; k++) {
                float y = xc[k];
                y = y > 0.0f ? y : 0.0f; /* NaN -> 0 */
                y = y < enc_last ? y : enc_last;
                cell[k] = (int32_t)y;
            }
            for (int64_t k = 0; k < n; k++) xc[k] = enc[cell[k]];
        }
    }
}
