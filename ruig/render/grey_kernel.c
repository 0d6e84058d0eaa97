/* Fused CPU kernel of RUIG's grey-reflector render (ruig/render/native.py builds and loads it).
 *
 * Written by hand because neither torch nor torch.compile has it: the per-pixel work looks up
 * T, k B/r and their slopes at the pixel's range, and on a CPU those table lookups are the
 * cost. torch (eager or compiled) fetches every channel's four values as separate gathers from
 * twelve planes; here one pixel reads one 64-byte row holding all twelve values (rows are
 * node-major) with four 4-lane loads, and the three channels are computed in the lanes of one
 * vector. GCC/Clang vector extensions keep the code portable (SSE/AVX on x86, NEON on Arm).
 *
 * The model is _grey_pixels in functional.py:
 *   ruig_grey_physics: x_c = min((K_c + f dK_c) r, veil_c) + lin_c (T_c + f dT_c) for one
 *     image, planar (3, P) out, and its channel sums (for auto-exposure): float within blocks
 *     of 256 pixels, double across blocks;
 *   ruig_grey_camera: x = x gain [+ sqrt(read_var + x gain_shot) noise], then optionally the
 *     encode table (sRGB encode and 8-bit quantisation in one lookup), one channel, in place.
 */
#include <stdint.h>
#include <string.h>

typedef float v4f __attribute__((vector_size(16)));
typedef int32_t v4i __attribute__((vector_size(16)));
typedef double v4d __attribute__((vector_size(32)));

static inline v4f load4(const float *p) { v4f v; memcpy(&v, p, sizeof v); return v; }
static inline v4f vmin(v4f a, v4f b) {
    v4i m = a < b;
    return (v4f)(((v4i)a & m) | ((v4i)b & ~m));
}

/* Version of this interface; native.py refuses a library that reports another one. */
int ruig_grey_version(void) { return 3; }

/* The node-major table rows of one sample from its range tables t and kb (3, n) each:
 * row j = [t(j) 0 kb(j) 0 dt(j) 0 dkb(j) 0], the slopes to node j + 1 (0 at the last node). */
void ruig_grey_rows(int64_t n, const float *restrict t, const float *restrict kb, float *restrict rows)
{
    for (int64_t j = 0; j < n; j++) {
        float *row = rows + 16 * j;
        const int64_t next = j + 1 < n ? j + 1 : j;
        for (int c = 0; c < 3; c++) {
            row[c] = t[c * n + j];
            row[4 + c] = kb[c * n + j];
            row[8 + c] = t[c * n + next] - t[c * n + j];
            row[12 + c] = kb[c * n + next] - kb[c * n + j];
        }
        row[3] = row[7] = row[11] = row[15] = 0.0f;
    }
}

/* One image of P pixels.
 * Clean image: uint8 levels (u8 != NULL; channel c of pixel p at u8[c * channel_stride +
 * p * pixel_stride]) decoded through decode[256], or linear floats lin[c * P + p].
 * range_m: (P,) metres; rows: (n_nodes, 16) [T0 T1 T2 0 K0 K1 K2 0 dT0 dT1 dT2 0 dK0 dK1 dK2 0],
 * node j at range j / nodes_per_m; veil: k_veil b_inf (3,). out: (3, P); sums: (3,). */
void ruig_grey_physics(int64_t P, const uint8_t *restrict u8, int64_t channel_stride, int64_t pixel_stride,
                       const float *restrict decode, const float *restrict lin, const float *restrict range_m,
                       const float *restrict rows, int64_t n_nodes, float nodes_per_m,
                       const float *restrict veil, float *restrict out, double *restrict sums)
{
    const float last = (float)(n_nodes - 1);
    const v4f veil4 = {veil[0], veil[1], veil[2], 0.0f};
    v4d acc = {0.0, 0.0, 0.0, 0.0};
    v4f block = {0.0f, 0.0f, 0.0f, 0.0f};
    for (int64_t p = 0; p < P; p++) {
        const float r = range_m[p];
        float pos = r * nodes_per_m;
        pos = pos > 0.0f ? pos : 0.0f; /* also maps NaN to node 0: never an out-of-table read */
        pos = pos < last ? pos : last;
        const int64_t i = (int64_t)pos;
        const float f = pos - (float)i;
        const float *row = rows + 16 * i;
        const v4f t = load4(row) + f * load4(row + 8);
        const v4f k = load4(row + 4) + f * load4(row + 12);
        v4f c;
        if (u8) {
            const uint8_t *q = u8 + p * pixel_stride;
            c = (v4f){decode[q[0]], decode[q[channel_stride]], decode[q[2 * channel_stride]], 0.0f};
        } else {
            c = (v4f){lin[p], lin[P + p], lin[2 * P + p], 0.0f};
        }
        const v4f x = vmin(k * r, veil4) + c * t;
        out[p] = x[0];
        out[P + p] = x[1];
        out[2 * P + p] = x[2];
        block += x;
        if ((p & 255) == 255) {
            acc += __builtin_convertvector(block, v4d);
            block = (v4f){0.0f, 0.0f, 0.0f, 0.0f};
        }
    }
    acc += __builtin_convertvector(block, v4d);
    sums[0] = acc[0];
    sums[1] = acc[1];
    sums[2] = acc[2];
}

/* One channel of P values x, in place. noise NULL: no noise; enc NULL: no table (x stays
 * linear); enc has enc_last + 1 entries. Separate loops keep each one vectorised. */
void ruig_grey_camera(int64_t P, float *x, float gain, float gain_shot, float read_var,
                      const float *restrict noise, const float *restrict enc, float enc_last)
{
    if (noise && enc) {
        for (int64_t p = 0; p < P; p++) {
            const float v = x[p];
            float s = read_var + v * gain_shot;
            s = s > 0.0f ? s : 0.0f;
            float y = v * gain + __builtin_sqrtf(s) * noise[p];
            y = y > 0.0f ? y : 0.0f; /* NaN -> 0 */
            y = y < enc_last ? y : enc_last;
            x[p] = enc[(int32_t)y];
        }
    } else if (noise) {
        for (int64_t p = 0; p < P; p++) {
            const float v = x[p];
            float s = read_var + v * gain_shot;
            s = s > 0.0f ? s : 0.0f;
            x[p] = v * gain + __builtin_sqrtf(s) * noise[p];
        }
    } else if (enc) {
        for (int64_t p = 0; p < P; p++) {
            float y = x[p] * gain;
            y = y > 0.0f ? y : 0.0f;
            y = y < enc_last ? y : enc_last;
            x[p] = enc[(int32_t)y];
        }
    } else {
        for (int64_t p = 0; p < P; p++) x[p] *= gain;
    }
}
