/* Fused CPU kernel of RUIG's grey-reflector render (ruig/render/native.py builds and loads it).
 *
 * Written by hand because neither torch nor torch.compile has it: the per-pixel work looks up
 * T, k B/r and their slopes at the pixel's range, and on a CPU those table lookups are the
 * cost. torch (eager or compiled) fetches every channel's four values as separate gathers from
 * twelve planes; here one pixel reads one 64-byte row holding all twelve values (rows are
 * node-major) with four 4-lane loads, and the three channels are computed in the lanes of one
 * vector. GCC/Clang vector extensions keep the code portable (SSE/AVX on x86, NEON on Arm).
 *
 * Model (the same as _grey_pixels in functional.py):
 *   pass 1: x_c = min((K_c + f dK_c) r, veil_c) + lin_c (T_c + f dT_c), planar (3, P),
 *           and the per-channel sums of x (for auto-exposure): float within blocks of 256
 *           pixels, double across blocks;
 *   pass 2: y = x g_c [+ sqrt(read_var + x g_c shot) n], then optionally the encode table
 *           (sRGB encode and 8-bit quantisation in one lookup), planar (3, P) out.
 */
#include <stdint.h>
#include <string.h>

typedef float v4f __attribute__((vector_size(16)));
typedef int32_t v4i __attribute__((vector_size(16)));
typedef double v4d __attribute__((vector_size(32)));

static inline v4f load4(const float *p) { v4f v; memcpy(&v, p, sizeof v); return v; }
static inline void store4(float *p, v4f v) { memcpy(p, &v, sizeof v); }
static inline v4f vmin(v4f a, v4f b) {
    v4i m = a < b;
    return (v4f)(((v4i)a & m) | ((v4i)b & ~m));
}

/* Version of this interface; native.py refuses a library that reports another one. */
int ruig_grey_version(void) { return 1; }

/* Pass 1 for one image of P pixels.
 * Clean image: uint8 levels (u8 != NULL; channel c of pixel p at u8[c * sc + p * sp]) decoded
 * through decode[256], or linear floats lin[c * P + p].
 * r: (P,) ranges in metres; tab: (n, 16) rows [T0 T1 T2 0 K0 K1 K2 0 dT0 dT1 dT2 0 dK0 dK1 dK2 0],
 * node j at range j / npm; veil: k_veil b_inf (3,). work: (3, P) out; sums: (3,) out. */
void ruig_grey_pass1(int64_t P, const uint8_t *restrict u8, int64_t sc, int64_t sp,
                     const float *restrict decode, const float *restrict lin, const float *restrict r,
                     const float *restrict tab, int64_t n, float npm, const float *restrict veil,
                     float *restrict work, double *restrict sums)
{
    const float top = (float)(n - 1);
    const v4f veil4 = {veil[0], veil[1], veil[2], 0.0f};
    v4d acc = {0.0, 0.0, 0.0, 0.0};
    v4f block = {0.0f, 0.0f, 0.0f, 0.0f}; /* float sums of up to 256 pixels, then added in double */
    for (int64_t p = 0; p < P; p++) {
        const float rr = r[p];
        float pos = rr * npm;
        pos = pos > 0.0f ? pos : 0.0f; /* also maps NaN to node 0: never an out-of-table read */
        pos = pos < top ? pos : top;
        const int64_t i = (int64_t)pos;
        const float f = pos - (float)i;
        const float *row = tab + 16 * i;
        const v4f t = load4(row) + f * load4(row + 8);
        const v4f k = load4(row + 4) + f * load4(row + 12);
        v4f c;
        if (u8) {
            const uint8_t *q = u8 + p * sp;
            c = (v4f){decode[q[0]], decode[q[sc]], decode[q[2 * sc]], 0.0f};
        } else {
            c = (v4f){lin[p], lin[P + p], lin[2 * P + p], 0.0f};
        }
        const v4f x = vmin(k * rr, veil4) + c * t;
        work[p] = x[0];
        work[P + p] = x[1];
        work[2 * P + p] = x[2];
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

/* Pass 2 for channel c: out[p] = encode(x g + sqrt(read_var + x gs) noise[p]) with x = work[c P + p].
 * noise NULL: no noise; enc NULL: no table (out is linear); enc has enc_n + 1 entries. */
void ruig_grey_pass2(int64_t P, const float *restrict work, int64_t c, float g, float gs, float read_var,
                     const float *restrict noise, const float *restrict enc, float enc_n, float *restrict out)
{
    const float *restrict x = work + c * P;
    if (noise && enc) {
        for (int64_t p = 0; p < P; p++) {
            const float v = x[p];
            float s = read_var + v * gs;
            s = s > 0.0f ? s : 0.0f;
            float y = v * g + __builtin_sqrtf(s) * noise[p];
            y = y > 0.0f ? y : 0.0f;
            y = y < enc_n ? y : enc_n;
            out[p] = enc[(int32_t)y];
        }
    } else if (noise) {
        for (int64_t p = 0; p < P; p++) {
            const float v = x[p];
            float s = read_var + v * gs;
            s = s > 0.0f ? s : 0.0f;
            out[p] = v * g + __builtin_sqrtf(s) * noise[p];
        }
    } else if (enc) {
        for (int64_t p = 0; p < P; p++) {
            float y = x[p] * g;
            y = y > 0.0f ? y : 0.0f;
            y = y < enc_n ? y : enc_n;
            out[p] = enc[(int32_t)y];
        }
    } else {
        for (int64_t p = 0; p < P; p++) out[p] = x[p] * g;
    }
}
