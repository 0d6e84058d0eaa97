/* CPU fast path of the affine restorer's full-resolution step for 8-bit images (setup.py builds
 * it, ruig/nn/affine_kernel.py loads it; the reference is AffineRestorer.apply_coefficients, and
 * tests/test_restorer.py checks the two within one 8-bit level).
 *
 * Written by hand because torch has no fused form of it: torch upsamples twelve coefficient
 * planes to full resolution (grid_sample), decodes sRGB with pow, multiplies and adds plane by
 * plane, encodes with pow, and quantises, each a pass over float images many times the size of
 * the 8-bit frame. Here one pass reads the 8-bit pixels and writes 8-bit pixels:
 *   per row, the two grid rows around it are blended into one row of 3x4 transforms (bilinear,
 *   as grid_sample with align_corners=False and border padding); per pixel, the two columns
 *   around it are blended, the 8-bit levels decoded by a 256-entry table, the transform applied
 *   with the three output channels in the lanes of one vector (GCC/Clang vector extensions),
 *   the result clipped to [0, 1] and encoded and quantised by one lookup in the render's encode
 *   table (ruig.render.functional._encode_table: the sRGB encode at the centres of cells of
 *   linear values). Both tables come from the torch functions, so no sRGB formula is here.
 * Rows [row0, row1) only, so that threads can share an image (ctypes releases the GIL).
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

static inline v4f load4(const float *p) { v4f v; memcpy(&v, p, sizeof v); return v; }

/* Source coordinate of output index i of n over a grid of m cells (align_corners=False), clipped
 * to [0, m - 1] (border padding): the lower cell, the upper cell and the weight of the upper. */
static inline void source_cell(int64_t i, int64_t n, int32_t m, int32_t *lo, int32_t *hi, float *frac) {
    float u = ((float)i + 0.5f) / (float)n * (float)m - 0.5f;
    if (u < 0.0f) u = 0.0f;
    if (u > (float)(m - 1)) u = (float)(m - 1);
    int32_t j = (int32_t)u;
    *lo = j;
    *hi = j + 1 < m ? j + 1 : m - 1;
    *frac = u - (float)j;
}

/* src, dst: (h, w, 3) 8-bit, interleaved. coeffs: (gh, gw, 4, 4) float, per cell the transform's
 * four columns (the weights of R, G, B and the offset), each with the three output channels in
 * lanes 0-2 (lane 3 unused). decode: 256 linear values. encode: encode_cells + 1 levels for the
 * linear cells [i, i + 1) / encode_cells. Returns 0, or -1 when memory ran out. */
int ruig_affine_apply_u8(const uint8_t *restrict src, uint8_t *restrict dst, int64_t h, int64_t w,
                         const float *restrict coeffs, int32_t gh, int32_t gw, const float *restrict decode,
                         const uint8_t *restrict encode, int32_t encode_cells, int64_t row0, int64_t row1) {
    float *row = malloc(sizeof(float) * 16 * (size_t)gw);
    int32_t *col_lo = malloc(sizeof(int32_t) * (size_t)w);
    int32_t *col_hi = malloc(sizeof(int32_t) * (size_t)w);
    float *col_frac = malloc(sizeof(float) * (size_t)w);
    if (!row || !col_lo || !col_hi || !col_frac) {
        free(row); free(col_lo); free(col_hi); free(col_frac);
        return -1;
    }
    for (int64_t x = 0; x < w; x++) source_cell(x, w, gw, &col_lo[x], &col_hi[x], &col_frac[x]);
    const float scale = (float)encode_cells;
    for (int64_t y = row0; y < row1; y++) {
        int32_t r0, r1;
        float fy;
        source_cell(y, h, gh, &r0, &r1, &fy);
        const float *a = coeffs + (size_t)r0 * gw * 16, *b = coeffs + (size_t)r1 * gw * 16;
        for (int64_t k = 0; k < (int64_t)gw * 16; k++) row[k] = a[k] + fy * (b[k] - a[k]);
        const uint8_t *s = src + (size_t)y * w * 3;
        uint8_t *d = dst + (size_t)y * w * 3;
        for (int64_t x = 0; x < w; x++) {
            const float *l = row + (size_t)col_lo[x] * 16, *r = row + (size_t)col_hi[x] * 16;
            const float fx = col_frac[x];
            v4f m[4];
            for (int k = 0; k < 4; k++) {
                v4f lv = load4(l + 4 * k), rv = load4(r + 4 * k);
                m[k] = lv + fx * (rv - lv);
            }
            v4f out = m[0] * decode[s[3 * x]] + m[1] * decode[s[3 * x + 1]] + m[2] * decode[s[3 * x + 2]] + m[3];
            for (int c = 0; c < 3; c++) {
                float v = out[c];
                v = v > 0.0f ? (v < 1.0f ? v : 1.0f) : 0.0f; /* also sends NaN to 0 */
                d[3 * x + c] = encode[(int32_t)(v * scale)];
            }
        }
    }
    free(row); free(col_lo); free(col_hi); free(col_frac);
    return 0;
}
