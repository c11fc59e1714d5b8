/* Direct sparse convolution over a compressed weight layout (CSR per output channel).
 *
 * out[oc, oy*osy + py, ox*osx + px] = bias[oc] + sum_k val[k] * x[off[k] + oy*row_step + ox]
 * for k in row_ptr[oc] .. row_ptr[oc + 1], oy < OH, ox < OW.
 *
 * The caller lays the input out so that every kept weight reads a contiguous run of output
 * columns: a padded NCHW plane for stride 1, column-phase planes for stride 2, and the
 * sub-pixel phases of a transposed convolution as separate calls writing interleaved output.
 * Only kept weights are touched: the work is nnz * OH * OW fused multiply-adds.
 *
 * AVX2 + FMA.  Work is split (OpenMP) over pairs of output rows and 32-column blocks; within
 * one, every output channel reads the same few input rows, which stay in cache while the
 * channels pass over them.  Two rows of up to 32 columns are 8 independent accumulators, which
 * hide the FMA latency, and each kept weight's offset and value are read once for both rows.
 */
#include <stdint.h>
#include <string.h>
#include <immintrin.h>

#define TILE 32

/* m (1..4) full vectors and an optional masked one (tail: 0..7 columns), for rows r (1 or 2). */
static inline __attribute__((always_inline)) void tile(
        const float *base, int64_t step, const int32_t *off, const float *val, int n, float b,
        float *acc0, float *acc1, const int m, const int rows, const int tail) {
    const __m256i idx = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    const __m256i mask = _mm256_cmpgt_epi32(_mm256_set1_epi32(tail), idx);
    __m256 a[5], c[5];
    for (int j = 0; j < 5; j++) a[j] = c[j] = _mm256_set1_ps(b);
    for (int k = 0; k < n; k++) {
        const float *s = base + off[k];
        const __m256 w = _mm256_broadcast_ss(val + k);
        for (int j = 0; j < m; j++) a[j] = _mm256_fmadd_ps(w, _mm256_loadu_ps(s + 8 * j), a[j]);
        if (tail) a[m] = _mm256_fmadd_ps(w, _mm256_maskload_ps(s + 8 * m, mask), a[m]);
        if (rows == 2) {
            const float *t = s + step;
            for (int j = 0; j < m; j++) c[j] = _mm256_fmadd_ps(w, _mm256_loadu_ps(t + 8 * j), c[j]);
            if (tail) c[m] = _mm256_fmadd_ps(w, _mm256_maskload_ps(t + 8 * m, mask), c[m]);
        }
    }
    for (int j = 0; j < m; j++) _mm256_storeu_ps(acc0 + 8 * j, a[j]);
    if (tail) _mm256_maskstore_ps(acc0 + 8 * m, mask, a[m]);
    if (rows == 2) {
        for (int j = 0; j < m; j++) _mm256_storeu_ps(acc1 + 8 * j, c[j]);
        if (tail) _mm256_maskstore_ps(acc1 + 8 * m, mask, c[m]);
    }
}

/* Dispatch to a tile whose shape is known at compile time (so its loops unroll). */
static void tile_any(const float *base, int64_t step, const int32_t *off, const float *val, int n, float b,
                     float *acc0, float *acc1, int w, int rows) {
    const int m = w / 8, tail = w % 8;
#define CASE(M) \
    if (m == M) { \
        if (rows == 2) { if (tail) tile(base, step, off, val, n, b, acc0, acc1, M, 2, tail); \
                         else tile(base, step, off, val, n, b, acc0, acc1, M, 2, 0); } \
        else { if (tail) tile(base, step, off, val, n, b, acc0, acc1, M, 1, tail); \
               else tile(base, step, off, val, n, b, acc0, acc1, M, 1, 0); } \
        return; }
    CASE(4) CASE(3) CASE(2) CASE(1) CASE(0)
#undef CASE
}

static inline void store_row(float *dst, const float *acc, int w, int osx) {
    if (osx == 1) {
        memcpy(dst, acc, sizeof(float) * (size_t)w);
    } else {
        for (int i = 0; i < w; i++) dst[(int64_t)i * osx] = acc[i];
    }
}

/* Returns 0. */
int spconv_rows(const float *x, int64_t row_step, int OC, int OH, int OW,
                const int32_t *row_ptr, const int32_t *off, const float *val, const float *bias,
                float *out, int64_t out_plane, int64_t out_row, int osy, int osx, int py, int px,
                int nthreads) {
    const int nblk = (OW + TILE - 1) / TILE;
    const int npair = (OH + 1) / 2;
    #pragma omp parallel for collapse(2) schedule(static) num_threads(nthreads)
    for (int pr = 0; pr < npair; pr++) {
        for (int blk = 0; blk < nblk; blk++) {
            float acc0[TILE], acc1[TILE];
            const int oy = 2 * pr;
            const int rows = oy + 1 < OH ? 2 : 1;
            const int x0 = blk * TILE;
            const int w = OW - x0 < TILE ? OW - x0 : TILE;
            const float *base = x + (int64_t)oy * row_step + x0;
            for (int oc = 0; oc < OC; oc++) {
                const int k0 = row_ptr[oc];
                tile_any(base, row_step, off + k0, val + k0, row_ptr[oc + 1] - k0, bias ? bias[oc] : 0.0f,
                         acc0, acc1, w, rows);
                float *dst = out + (int64_t)oc * out_plane + (int64_t)(oy * osy + py) * out_row
                             + (int64_t)x0 * osx + px;
                store_row(dst, acc0, w, osx);
                if (rows == 2) store_row(dst + (int64_t)osy * out_row, acc1, w, osx);
            }
        }
    }
    return 0;
}
