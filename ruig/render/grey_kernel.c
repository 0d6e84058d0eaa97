/* Fused CPU kernel of RUIG's grey-reflector render (ruig/render/native.py builds and loads it).
 *
 * Written by hand because neither torch nor torch.compile has it: the per-pixel work looks up
 * T, k B/r and their slopes at the pixel's range, and on a CPU those table lookups are the
 * cost. torch (eager or compiled) fetches every channel's four values as separate gathers from
 * twelve planes. Three builds of the same loops, chosen by what the compiler targets:
 *   - portable (GCC/Clang vector extensions: SSE/AVX on x86, NEON on Arm): one pixel reads one
 *     64-byte row holding all twelve values (rows are node-major) with four 4-lane loads, and
 *     the three channels are computed in the lanes of one vector (the whole render of a
 *     640x480 frame measured 1.9-2.3 ms);
 *   - AVX-512 (below): 16 pixels per step, the table values picked by register permutes from
 *     a window of 32 nodes, uint8 levels decoded by byte permutes (measured 2.0 -> 0.66 ms per
 *     640x480 frame for the physics pass on the same machine);
 *   - AVX2 (below): 8 pixels per step, a window of 8 nodes, decode by gathers (the whole
 *     render 1.1-1.3 ms, same machine).
 *
 * The model is _grey_pixels in functional.py. One call of ruig_grey_render renders one sample:
 *   the physics pass: x_c = min((K_c + f dK_c) r, veil_c) + lin_c (T_c + f dT_c), planar (3, P)
 *     out, with its channel sums (for auto-exposure: float within blocks of 256 pixels,
 *     double across blocks) and the range check (NaN, Inf, negative);
 *   the camera pass, per channel in place: x = x gain [+ sqrt(read_var + x gain_shot) noise],
 *     then optionally the encode table (sRGB encode and 8-bit quantisation in one lookup).
 * One call instead of a dozen small tensor ops per sample: at 640x480 they cost as much as
 * the pixels.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* The AVX-512 loops (end of file) where the compiler targets AVX-512 F, BW, VL and VBMI, the
 * AVX2 loops where it targets AVX2 and FMA, the portable loops elsewhere. */
#if defined(__AVX512F__) && defined(__AVX512BW__) && defined(__AVX512VL__) && defined(__AVX512VBMI__)
#include <immintrin.h>
#define RUIG_AVX512 1
#define RUIG_AVX2 0
#elif defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#define RUIG_AVX512 0
#define RUIG_AVX2 1
#else
#define RUIG_AVX512 0
#define RUIG_AVX2 0
#endif
#define RUIG_PLANES (RUIG_AVX512 || RUIG_AVX2)

typedef float v4f __attribute__((vector_size(16)));
typedef int32_t v4i __attribute__((vector_size(16)));
typedef double v4d __attribute__((vector_size(32)));

static inline v4f load4(const float *p) { v4f v; memcpy(&v, p, sizeof v); return v; }
static inline v4f vmin(v4f a, v4f b) {
    v4i m = a < b;
    return (v4f)(((v4i)a & m) | ((v4i)b & ~m));
}

/* Version of this interface; native.py refuses a library that reports another one. */
int ruig_grey_version(void) { return 6; }

/* The node-major table rows of one sample from its range tables t and kb (3, n) each, kb
 * times k: row j = [t(j) 0 k kb(j) 0 dt(j) 0 d(k kb)(j) 0], the slopes to node j + 1 (0 at the
 * last node). */
static void rows_node_major(int64_t n, const float *restrict t, const float *restrict kb, float k, float *restrict rows)
{
    for (int64_t j = 0; j < n; j++) {
        float *row = rows + 16 * j;
        for (int c = 0; c < 3; c++) {
            row[c] = t[c * n + j];
            row[4 + c] = kb[c * n + j] * k;
        }
        row[3] = row[7] = row[11] = row[15] = 0.0f;
    }
    /* slopes from the stored values: k kb is rounded once, as torch's range_slopes(k * kb) */
    for (int64_t j = 0; j < n; j++) {
        float *row = rows + 16 * j;
        const float *next = rows + 16 * (j + 1 < n ? j + 1 : j);
        for (int c = 0; c < 3; c++) {
            row[8 + c] = next[c] - row[c];
            row[12 + c] = next[4 + c] - row[4 + c];
        }
    }
}

#if !RUIG_PLANES
/* The physics pass over one image of P pixels (the AVX loops below take the same arguments).
 * Clean image: uint8 levels (u8 != NULL; channel c of pixel p at u8[c * channel_stride +
 * p * pixel_stride]) decoded through decode[256], or linear floats lin[c * P + p].
 * range_m: (P,) metres; rows: (n_nodes, 16) [T0 T1 T2 0 K0 K1 K2 0 dT0 dT1 dT2 0 dK0 dK1 dK2 0],
 * node j at range j / nodes_per_m; veil: k_veil b_inf (3,). out: (3, P); sums: (3,).
 * Returns 1 where a range is NaN, Inf or negative.
 * In chunks of 256 pixels (one float block of the sums): the node positions in one loop that
 * the compiler vectorises, then the lookups and the physics per pixel. */
#define PHYSICS_CHUNK 256
static int physics_portable(int64_t P, const uint8_t *restrict u8, int64_t channel_stride, int64_t pixel_stride,
                            const float *restrict decode, const float *restrict lin, const float *restrict range_m,
                            const float *restrict rows, int64_t n_nodes, float nodes_per_m,
                            const float *restrict veil, float *restrict out, double *restrict sums)
{
    const float last = (float)(n_nodes - 1);
    const v4f veil4 = {veil[0], veil[1], veil[2], 0.0f};
    v4d acc = {0.0, 0.0, 0.0, 0.0};
    int32_t node[PHYSICS_CHUNK];
    float frac[PHYSICS_CHUNK];
    int bad = 0;
    for (int64_t p0 = 0; p0 < P; p0 += PHYSICS_CHUNK) {
        const int64_t n = P - p0 < PHYSICS_CHUNK ? P - p0 : PHYSICS_CHUNK;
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
        v4f block = {0.0f, 0.0f, 0.0f, 0.0f};
        for (int64_t k = 0; k < n; k++) {
            const int64_t p = p0 + k;
            const float *row = rows + 16 * (int64_t)node[k];
            const float f = frac[k], r = rc[k];
            const v4f t = load4(row) + f * load4(row + 8);
            const v4f kb = load4(row + 4) + f * load4(row + 12);
            v4f c;
            if (u8) {
                const uint8_t *q = u8 + p * pixel_stride;
                c = (v4f){decode[q[0]], decode[q[channel_stride]], decode[q[2 * channel_stride]], 0.0f};
            } else {
                c = (v4f){lin[p], lin[P + p], lin[2 * P + p], 0.0f};
            }
            const v4f x = vmin(kb * r, veil4) + c * t;
            out[p] = x[0];
            out[P + p] = x[1];
            out[2 * P + p] = x[2];
            block += x;
        }
        acc += __builtin_convertvector(block, v4d);
    }
    sums[0] = acc[0];
    sums[1] = acc[1];
    sums[2] = acc[2];
    return bad;
}

/* One channel of P values x, in place. noise NULL: no noise; enc NULL: no table (x stays
 * linear); enc has enc_last + 1 entries. In chunks: the arithmetic in one loop that the
 * compiler vectorises (the square root included), the table lookups in a second one; a
 * lookup in the first loop would keep it scalar (measured 3x slower). */
#define CAMERA_CHUNK 256
static void camera_portable(int64_t P, float *x, float gain, float gain_shot, float read_var,
                            const float *restrict noise, const float *restrict enc, float enc_last)
{
    int32_t cell[CAMERA_CHUNK];
    for (int64_t p0 = 0; p0 < P; p0 += CAMERA_CHUNK) {
        const int64_t n = P - p0 < CAMERA_CHUNK ? P - p0 : CAMERA_CHUNK;
        float *restrict xc = x + p0;
        const float *restrict nc = noise ? noise + p0 : NULL;
        if (nc) {
            for (int64_t k = 0; k < n; k++) {
                const float v = xc[k];
                float s = read_var + v * gain_shot;
                s = s > 0.0f ? s : 0.0f;
                xc[k] = v * gain + __builtin_sqrtf(s) * nc[k];
            }
        } else {
            for (int64_t k = 0; k < n; k++) xc[k] *= gain;
        }
        if (!enc) continue;
        for (int64_t k = 0; k < n; k++) {
            float y = xc[k];
            y = y > 0.0f ? y : 0.0f; /* NaN -> 0 */
            y = y < enc_last ? y : enc_last;
            cell[k] = (int32_t)y;
        }
        for (int64_t k = 0; k < n; k++) xc[k] = enc[cell[k]];
    }
}
#endif

/* ------------------------------------------------------------ AVX-512 and AVX2 paths
 * Where the compiler targets AVX-512 (F, BW, VL and VBMI, as on Intel since Ice Lake and AMD
 * since Zen 4), the loops run over 16 pixels per step instead of one pixel's three channels;
 * with AVX2 and FMA (x86 since 2013), over 8. The table is then plane-major: 12 planes
 * [T0 T1 T2 K0 K1 K2 dT0 dT1 dT2 dK0 dK1 dK2] of n_nodes + PLANE_PAD floats each. Depth maps
 * are smooth, so the nodes of a step nearly always lie within a few consecutive ones: each
 * plane's window (32 nodes with AVX-512, 8 with AVX2) is then loaded once and the values
 * picked by a register permute; elsewhere they are gathered. */
#define PLANE_PAD 32

/* Table layout of this build: 0 node-major rows, 1 planes. */
int ruig_grey_layout(void) { return RUIG_PLANES; }

/* Loops of this build: 0 portable, 1 AVX2, 2 AVX-512. */
int ruig_grey_loops(void) { return RUIG_AVX512 ? 2 : RUIG_AVX2; }

/* Floats of one sample's table for n nodes in this build's layout. */
int64_t ruig_grey_table_floats(int64_t n) { return RUIG_PLANES ? 12 * (n + PLANE_PAD) : 16 * n; }

/* One sample's table from its range tables t and kb (3, n) each, kb times k (k_veil), in this
 * build's layout: values and slopes to node j + 1 (0 at the last node). Node-major: row j =
 * [t(j) 0 k kb(j) 0 dt(j) 0 d(k kb)(j) 0]; planes: see above, padded with zeros. */
void ruig_grey_rows(int64_t n, const float *restrict t, const float *restrict kb, float k, float *restrict rows)
{
    if (!RUIG_PLANES) {
        rows_node_major(n, t, kb, k, rows);
        return;
    }
    const int64_t stride = n + PLANE_PAD;
    for (int c = 0; c < 3; c++) {
        float *tp = rows + c * stride, *kp = rows + (3 + c) * stride;
        float *dtp = rows + (6 + c) * stride, *dkp = rows + (9 + c) * stride;
        for (int64_t j = 0; j < n; j++) {
            tp[j] = t[c * n + j];
            kp[j] = kb[c * n + j] * k;
        }
        for (int64_t j = 0; j < n; j++) { /* slopes from the stored values, as in rows_node_major */
            const int64_t next = j + 1 < n ? j + 1 : j;
            dtp[j] = tp[next] - tp[j];
            dkp[j] = kp[next] - kp[j];
        }
    }
    for (int q = 0; q < 12; q++) memset(rows + q * stride + n, 0, PLANE_PAD * sizeof(float));
}

#if RUIG_AVX512
static inline __mmask16 tail_mask(int64_t left) { return left >= 16 ? (__mmask16)0xFFFF : (__mmask16)((1u << left) - 1u); }

/* The decode table as four byte planes (byte b of every entry), each as the two 128-byte
 * tables of a two-register byte permute (vpermi2b): planes[4 b + h] is bytes 64 h ... of plane b. */
static inline void decode_byte_planes(const float *decode, __m512i planes[16])
{
    uint8_t bytes[4][256];
    for (int j = 0; j < 256; j++) {
        uint32_t u;
        memcpy(&u, decode + j, sizeof u);
        for (int b = 0; b < 4; b++) bytes[b][j] = (uint8_t)(u >> (8 * b));
    }
    for (int b = 0; b < 4; b++)
        for (int h = 0; h < 4; h++) planes[4 * b + h] = _mm512_loadu_si512(bytes[b] + 64 * h);
}

/* Byte order that the lookup below wants: byte 16 L + 4 k + j holds channel k of pixel 4 L + j
 * (k = 3 unused), so that the byte unpacks of decode16 give each channel's 16 floats in order.
 * src(pixel, channel) is the byte's position in the loaded vector. */
static inline __m512i lookup_order(int interleaved)
{
    uint8_t order[64];
    for (int lane = 0; lane < 4; lane++)
        for (int k = 0; k < 4; k++)
            for (int j = 0; j < 4; j++) {
                const int px = 4 * lane + j;
                order[16 * lane + 4 * k + j] = k == 3 ? 0 : (uint8_t)(interleaved ? 3 * px + k : 16 * k + px);
            }
    return _mm512_loadu_si512(order);
}

/* The decoded floats of the three channels of 16 pixels: levels (one byte each, in
 * lookup_order) looked up in the table's four byte planes by byte permutes, whose results
 * interleave back into floats. Replaces three 16-lane gathers, which cost more than the rest
 * of the pixel's physics. */
static inline void decode16(__m512i idx, const __m512i planes[16], __m512 out[3])
{
    const __mmask64 upper = _mm512_movepi8_mask(idx); /* levels 128-255: the second table */
    __m512i b[4];
    for (int k = 0; k < 4; k++) {
        const __m512i lo = _mm512_permutex2var_epi8(planes[4 * k], idx, planes[4 * k + 1]);
        const __m512i hi = _mm512_permutex2var_epi8(planes[4 * k + 2], idx, planes[4 * k + 3]);
        b[k] = _mm512_mask_blend_epi8(upper, lo, hi);
    }
    const __m512i b01lo = _mm512_unpacklo_epi8(b[0], b[1]), b01hi = _mm512_unpackhi_epi8(b[0], b[1]);
    const __m512i b23lo = _mm512_unpacklo_epi8(b[2], b[3]), b23hi = _mm512_unpackhi_epi8(b[2], b[3]);
    out[0] = _mm512_castsi512_ps(_mm512_unpacklo_epi16(b01lo, b23lo));
    out[1] = _mm512_castsi512_ps(_mm512_unpackhi_epi16(b01lo, b23lo));
    out[2] = _mm512_castsi512_ps(_mm512_unpacklo_epi16(b01hi, b23hi));
}

/* The levels of 16 pixels (fewer when left < 16; the rest 0) in lookup_order. */
static inline __m512i levels16(const uint8_t *q, int64_t channel_stride, int64_t pixel_stride, int64_t left,
                               __m512i order_interleaved, __m512i order_planar)
{
    const int64_t n = left < 16 ? left : 16;
    if (pixel_stride == 3 && channel_stride == 1) { /* interleaved RGB: one load */
        const __mmask64 bm = n == 16 ? (((__mmask64)1 << 48) - 1) : (((__mmask64)1 << (3 * n)) - 1);
        return _mm512_permutexvar_epi8(order_interleaved, _mm512_maskz_loadu_epi8(bm, q));
    }
    __m512i planar;
    if (pixel_stride == 1) {
        const __mmask16 m = tail_mask(left);
        planar = _mm512_castsi128_si512(_mm_maskz_loadu_epi8(m, q));
        planar = _mm512_inserti32x4(planar, _mm_maskz_loadu_epi8(m, q + channel_stride), 1);
        planar = _mm512_inserti32x4(planar, _mm_maskz_loadu_epi8(m, q + 2 * channel_stride), 2);
    } else {
        uint8_t tmp[64] = {0};
        for (int64_t k = 0; k < n; k++)
            for (int c = 0; c < 3; c++) tmp[16 * c + k] = q[k * pixel_stride + c * channel_stride];
        planar = _mm512_loadu_si512(tmp);
    }
    return _mm512_permutexvar_epi8(order_planar, planar);
}

static int physics_planes(int64_t P, const uint8_t *restrict u8, int64_t channel_stride, int64_t pixel_stride,
                           const float *restrict decode, const float *restrict lin, const float *restrict range_m,
                           const float *restrict planes, int64_t n_nodes, float nodes_per_m,
                           const float *restrict veil, float *restrict out, double *restrict sums)
{
    const int64_t stride = n_nodes + PLANE_PAD;
    const __m512 zero = _mm512_setzero_ps(), npm = _mm512_set1_ps(nodes_per_m);
    const __m512 last = _mm512_set1_ps((float)(n_nodes - 1));
    const __m512i wide = _mm512_set1_epi32(32);
    const __m512 inf = _mm512_set1_ps(__builtin_inff());
    __mmask16 bad = 0;
    __m512i dec[16];
    if (u8) decode_byte_planes(decode, dec);
    const __m512i order_interleaved = lookup_order(1), order_planar = lookup_order(0);
    __m512 veil16[3];
    __m512d acc[3][2];
    __m512 block[3];
    for (int c = 0; c < 3; c++) {
        veil16[c] = _mm512_set1_ps(veil[c]);
        acc[c][0] = acc[c][1] = _mm512_setzero_pd();
        block[c] = zero;
    }
    for (int64_t p = 0; p < P; p += 16) {
        const __mmask16 m = tail_mask(P - p);
        const __m512 r = _mm512_maskz_loadu_ps(m, range_m + p);
        bad |= m & ~(_mm512_cmp_ps_mask(r, zero, _CMP_GE_OQ) & _mm512_cmp_ps_mask(r, inf, _CMP_LT_OQ));
        /* max returns its second operand for NaN: NaN maps to node 0, never an out-of-table read */
        const __m512 pos = _mm512_min_ps(_mm512_max_ps(_mm512_mul_ps(r, npm), zero), last);
        const __m512i node = _mm512_cvttps_epi32(pos);
        const __m512 f = _mm512_sub_ps(pos, _mm512_cvtepi32_ps(node));
        int base = _mm_cvtsi128_si32(_mm512_castsi512_si128(node)) - 8;
        base = base > 0 ? base : 0;
        const __m512i off = _mm512_sub_epi32(node, _mm512_set1_epi32(base));
        __m512 v[12];
        if (!_mm512_mask_cmpge_epu32_mask(m, off, wide)) { /* all 16 nodes in the window */
            for (int q = 0; q < 12; q++) {
                const float *w = planes + q * stride + base;
                v[q] = _mm512_permutex2var_ps(_mm512_loadu_ps(w), off, _mm512_loadu_ps(w + 16));
            }
        } else {
            for (int q = 0; q < 12; q++) v[q] = _mm512_mask_i32gather_ps(zero, m, node, planes + q * stride, 4);
        }
        __m512 c3[3];
        if (u8) {
            decode16(levels16(u8 + p * pixel_stride, channel_stride, pixel_stride, P - p, order_interleaved,
                              order_planar), dec, c3);
        } else {
            for (int c = 0; c < 3; c++) c3[c] = _mm512_maskz_loadu_ps(m, lin + c * P + p);
        }
        for (int c = 0; c < 3; c++) {
            const __m512 t = _mm512_fmadd_ps(f, v[6 + c], v[c]);
            const __m512 k = _mm512_fmadd_ps(f, v[9 + c], v[3 + c]);
            const __m512 x = _mm512_maskz_mov_ps(m, _mm512_fmadd_ps(c3[c], t, _mm512_min_ps(_mm512_mul_ps(k, r), veil16[c])));
            _mm512_mask_storeu_ps(out + c * P + p, m, x);
            block[c] = _mm512_add_ps(block[c], x);
        }
        if ((p & 255) == 240 || p + 16 >= P) { /* 256 pixels per float block, as the portable loop */
            for (int c = 0; c < 3; c++) {
                acc[c][0] = _mm512_add_pd(acc[c][0], _mm512_cvtps_pd(_mm512_castps512_ps256(block[c])));
                acc[c][1] = _mm512_add_pd(acc[c][1], _mm512_cvtps_pd(_mm512_extractf32x8_ps(block[c], 1)));
                block[c] = zero;
            }
        }
    }
    for (int c = 0; c < 3; c++) sums[c] = _mm512_reduce_add_pd(_mm512_add_pd(acc[c][0], acc[c][1]));
    return bad != 0;
}

static void camera_planes(int64_t P, float *x, float gain, float gain_shot, float read_var,
                          const float *restrict noise, const float *restrict enc, float enc_last)
{
    const __m512 g = _mm512_set1_ps(gain), gs = _mm512_set1_ps(gain_shot), rv = _mm512_set1_ps(read_var);
    const __m512 zero = _mm512_setzero_ps(), top = _mm512_set1_ps(enc_last);
    for (int64_t p = 0; p < P; p += 16) {
        const __mmask16 m = tail_mask(P - p);
        const __m512 v = _mm512_maskz_loadu_ps(m, x + p);
        __m512 y = _mm512_mul_ps(v, g);
        if (noise) {
            const __m512 s = _mm512_max_ps(_mm512_fmadd_ps(v, gs, rv), zero);
            y = _mm512_fmadd_ps(_mm512_sqrt_ps(s), _mm512_maskz_loadu_ps(m, noise + p), y);
        }
        if (enc) {
            y = _mm512_min_ps(_mm512_max_ps(y, zero), top); /* NaN -> 0 */
            y = _mm512_mask_i32gather_ps(zero, m, _mm512_cvttps_epi32(y), enc, 4);
        }
        _mm512_mask_storeu_ps(x + p, m, y);
    }
}
#endif

#if RUIG_AVX2
/* Byte shuffles that pick channel c of 8 interleaved RGB pixels from their bytes 0-15
 * (from_a) and 16-23 (from_b); -1 leaves a zero. */
static inline void interleaved_shuffles(__m128i from_a[3], __m128i from_b[3])
{
    for (int c = 0; c < 3; c++) {
        int8_t sa[16], sb[16];
        for (int k = 0; k < 16; k++) {
            const int src = 3 * k + c;
            sa[k] = (int8_t)(k < 8 && src < 16 ? src : -1);
            sb[k] = (int8_t)(k < 8 && src >= 16 ? src - 16 : -1);
        }
        from_a[c] = _mm_loadu_si128((const __m128i *)sa);
        from_b[c] = _mm_loadu_si128((const __m128i *)sb);
    }
}

static int physics_avx2(int64_t P, const uint8_t *restrict u8, int64_t channel_stride, int64_t pixel_stride,
                        const float *restrict decode, const float *restrict lin, const float *restrict range_m,
                        const float *restrict planes, int64_t n_nodes, float nodes_per_m,
                        const float *restrict veil, float *restrict out, double *restrict sums)
{
    const int64_t stride = n_nodes + PLANE_PAD;
    const __m256 zero = _mm256_setzero_ps(), npm = _mm256_set1_ps(nodes_per_m);
    const __m256 last = _mm256_set1_ps((float)(n_nodes - 1)), inf = _mm256_set1_ps(__builtin_inff());
    const __m256i last_off = _mm256_set1_epi32(7), lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    __m256 veil8[3], block[3];
    __m256d acc[3];
    for (int c = 0; c < 3; c++) {
        veil8[c] = _mm256_set1_ps(veil[c]);
        block[c] = zero;
        acc[c] = _mm256_setzero_pd();
    }
    __m128i from_a[3], from_b[3];
    interleaved_shuffles(from_a, from_b);
    int bad = 0;
    for (int64_t p = 0; p < P; p += 8) {
        const int64_t n = P - p < 8 ? P - p : 8;
        const __m256i m = _mm256_cmpgt_epi32(_mm256_set1_epi32((int)n), lanes); /* lanes in the image */
        const __m256 r = _mm256_maskload_ps(range_m + p, m);
        const __m256 ok = _mm256_and_ps(_mm256_cmp_ps(r, zero, _CMP_GE_OQ), _mm256_cmp_ps(r, inf, _CMP_LT_OQ));
        bad |= _mm256_movemask_ps(_mm256_andnot_ps(ok, _mm256_castsi256_ps(m)));
        /* max returns its second operand for NaN: NaN maps to node 0, never an out-of-table read */
        const __m256 pos = _mm256_min_ps(_mm256_max_ps(_mm256_mul_ps(r, npm), zero), last);
        const __m256i node = _mm256_cvttps_epi32(pos);
        const __m256 f = _mm256_sub_ps(pos, _mm256_cvtepi32_ps(node));
        int base = _mm_cvtsi128_si32(_mm256_castsi256_si128(node)) - 2;
        base = base > 0 ? base : 0;
        const __m256i off = _mm256_sub_epi32(node, _mm256_set1_epi32(base));
        /* lanes of the image whose node lies outside base .. base + 7 (off > 7 as unsigned) */
        const __m256i outside = _mm256_andnot_si256(
            _mm256_cmpeq_epi32(_mm256_max_epu32(off, last_off), last_off), m);
        __m256 v[12];
        if (_mm256_testz_si256(outside, outside)) {
            for (int q = 0; q < 12; q++) v[q] = _mm256_permutevar8x32_ps(_mm256_loadu_ps(planes + q * stride + base), off);
        } else {
            for (int q = 0; q < 12; q++)
                v[q] = _mm256_mask_i32gather_ps(zero, planes + q * stride, node, _mm256_castsi256_ps(m), 4);
        }
        __m256 c3[3];
        if (u8) {
            const uint8_t *q = u8 + p * pixel_stride;
            __m256i lv[3];
            if (pixel_stride == 3 && channel_stride == 1) {
                uint8_t tail[24]; /* the two loads below read 24 bytes */
                if (n < 8) {
                    memset(tail, 0, sizeof tail);
                    memcpy(tail, q, (size_t)(3 * n));
                    q = tail;
                }
                const __m128i a = _mm_loadu_si128((const __m128i *)q), b = _mm_loadl_epi64((const __m128i *)(q + 16));
                for (int c = 0; c < 3; c++)
                    lv[c] = _mm256_cvtepu8_epi32(_mm_or_si128(_mm_shuffle_epi8(a, from_a[c]), _mm_shuffle_epi8(b, from_b[c])));
            } else {
                int32_t tmp[3][8] = {{0}};
                for (int64_t k = 0; k < n; k++)
                    for (int c = 0; c < 3; c++) tmp[c][k] = q[k * pixel_stride + c * channel_stride];
                for (int c = 0; c < 3; c++) lv[c] = _mm256_loadu_si256((const __m256i *)tmp[c]);
            }
            for (int c = 0; c < 3; c++) c3[c] = _mm256_i32gather_ps(decode, lv[c], 4);
        } else {
            for (int c = 0; c < 3; c++) c3[c] = _mm256_maskload_ps(lin + c * P + p, m);
        }
        for (int c = 0; c < 3; c++) {
            const __m256 t = _mm256_fmadd_ps(f, v[6 + c], v[c]);
            const __m256 k = _mm256_fmadd_ps(f, v[9 + c], v[3 + c]);
            __m256 x = _mm256_fmadd_ps(c3[c], t, _mm256_min_ps(_mm256_mul_ps(k, r), veil8[c]));
            x = _mm256_and_ps(x, _mm256_castsi256_ps(m));
            _mm256_maskstore_ps(out + c * P + p, m, x);
            block[c] = _mm256_add_ps(block[c], x);
        }
        if ((p & 255) == 248 || p + 8 >= P) { /* 256 pixels per float block, as the portable loop */
            for (int c = 0; c < 3; c++) {
                acc[c] = _mm256_add_pd(acc[c], _mm256_cvtps_pd(_mm256_castps256_ps128(block[c])));
                acc[c] = _mm256_add_pd(acc[c], _mm256_cvtps_pd(_mm256_extractf128_ps(block[c], 1)));
                block[c] = zero;
            }
        }
    }
    for (int c = 0; c < 3; c++) {
        double lane[4];
        _mm256_storeu_pd(lane, acc[c]);
        sums[c] = (lane[0] + lane[1]) + (lane[2] + lane[3]);
    }
    return bad != 0;
}

static void camera_avx2(int64_t P, float *x, float gain, float gain_shot, float read_var,
                        const float *restrict noise, const float *restrict enc, float enc_last)
{
    const __m256 g = _mm256_set1_ps(gain), gs = _mm256_set1_ps(gain_shot), rv = _mm256_set1_ps(read_var);
    const __m256 zero = _mm256_setzero_ps(), top = _mm256_set1_ps(enc_last);
    const __m256i lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    for (int64_t p = 0; p < P; p += 8) {
        const int64_t n = P - p < 8 ? P - p : 8;
        const __m256i m = _mm256_cmpgt_epi32(_mm256_set1_epi32((int)n), lanes);
        const __m256 v = _mm256_maskload_ps(x + p, m);
        __m256 y = _mm256_mul_ps(v, g);
        if (noise) {
            const __m256 s = _mm256_max_ps(_mm256_fmadd_ps(v, gs, rv), zero);
            y = _mm256_fmadd_ps(_mm256_sqrt_ps(s), _mm256_maskload_ps(noise + p, m), y);
        }
        if (enc) {
            y = _mm256_min_ps(_mm256_max_ps(y, zero), top); /* NaN -> 0 */
            y = _mm256_mask_i32gather_ps(zero, enc, _mm256_cvttps_epi32(y), _mm256_castsi256_ps(m), 4);
        }
        _mm256_maskstore_ps(x + p, m, y);
    }
}
#endif

#if RUIG_AVX512
#define physics_pass physics_planes
#define camera_pass camera_planes
#elif RUIG_AVX2
#define physics_pass physics_avx2
#define camera_pass camera_avx2
#else
#define physics_pass physics_portable
#define camera_pass camera_portable
#endif

/* Scalars of one sample for ruig_grey_render, in this order (doubles). */
enum {
    S_NODES_PER_M, /* range nodes per metre of the tables */
    S_K_VEIL,      /* backscatter factor k_veil */
    S_B_INF,       /* b_inf of the 3 channels (3 values) */
    S_SCALE = S_B_INF + 3, /* output scale (ENCODE_TABLE_SIZE with the encode table, else 1) */
    S_TARGET,      /* auto-exposure target mean luminance; < 0: no auto-exposure */
    S_WB,          /* white-balance gains of the 3 channels (3 values) */
    S_SHOT = S_WB + 3, /* noise: shot factor in output units */
    S_READ_VAR,    /* noise: read variance in output units */
    S_COUNT
};

/* Render one sample of P pixels into out (3, P): its table from the range tables t and kb
 * (3, n each; kb is B / r before k_veil), the physics pass with its channel sums, the camera
 * gains from them, and the camera pass per channel. The gains follow _camera_gains in
 * functional.py in float32: encode scale x min(target / max(lum, 1e-8), 64) x wb, lum with
 * kornia's grey weights. noise: (3 P,) standard normals or NULL; enc: the encode table of
 * enc_last + 1 entries or NULL. Returns 0, 1 where a range is NaN, Inf or negative (out is
 * then unusable), 2 where the table could not be allocated. */
int ruig_grey_render(int64_t P, const uint8_t *restrict u8, int64_t channel_stride, int64_t pixel_stride,
                     const float *restrict decode, const float *restrict lin, const float *restrict range_m,
                     const float *restrict t, const float *restrict kb, int64_t n, const double *restrict s,
                     const float *restrict noise, const float *restrict enc, float enc_last, float *restrict out)
{
    const float k = (float)s[S_K_VEIL];
    float *table = malloc((size_t)ruig_grey_table_floats(n) * sizeof(float));
    if (!table) return 2;
    ruig_grey_rows(n, t, kb, k, table);
    float veil[3];
    for (int c = 0; c < 3; c++) veil[c] = (float)s[S_B_INF + c] * k;
    double sums[3];
    const int bad = physics_pass(P, u8, channel_stride, pixel_stride, decode, lin, range_m, table, n,
                                 (float)s[S_NODES_PER_M], veil, out, sums);
    free(table);
    if (bad) return 1;
    float exposure = 1.0f;
    if (s[S_TARGET] >= 0.0) {
        const float m0 = (float)(sums[0] / (double)P), m1 = (float)(sums[1] / (double)P), m2 = (float)(sums[2] / (double)P);
        float lum = 0.299f * m0;
        lum = lum + 0.587f * m1;
        lum = lum + 0.114f * m2;
        const float g = (float)s[S_TARGET] / (lum > 1e-8f ? lum : 1e-8f);
        exposure = g < 64.0f ? g : 64.0f; /* MAX_EXPOSURE_GAIN */
    }
    for (int c = 0; c < 3; c++) {
        float gain = (float)s[S_SCALE];
        gain = gain * exposure;
        gain = gain * (float)s[S_WB + c];
        const float gain_shot = gain * (float)s[S_SHOT];
        camera_pass(P, out + c * P, gain, gain_shot, (float)s[S_READ_VAR], noise ? noise + c * P : NULL, enc, enc_last);
    }
    return 0;
}
