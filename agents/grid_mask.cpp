// Footprint statistics and feasibility mask of the online 3D-BPP grid (agents/grid.py), one env per task.
// Same result as the pure-torch path, entry for entry (tests/agents/test_grid_kernel.py); about 8x faster on CPU.
// Separable sliding (max, count-at-max) with doubling tables; the sliding axis is always the slow one, so every
// merge is one long contiguous loop that the compiler vectorises.
// Plain C ABI (no torch headers), loaded with ctypes by agents/grid_kernel.py, which allocates the outputs and checks
// shapes and dtypes; envs are split over `threads` OpenMP threads.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

namespace {
constexpr int16_t PAD = 127;

// (m, c) <- merge of (m, c) and (m2, c2) over n contiguous entries: max and the count that reaches it.
inline void merge(int16_t* m, int16_t* c, const int16_t* m2,
                  const int16_t* c2, const int16_t* m1, const int16_t* c1, int n) {
  for (int i = 0; i < n; ++i) {
    int16_t a = m1[i], b = m2[i];
    int16_t ca = a >= b ? c1[i] : 0, cb = b >= a ? c2[i] : 0;
    m[i] = a > b ? a : b;
    c[i] = ca + cb;
  }
}

// Sliding (max, count) along the slow axis of a [rows x cols] row-major array, window s: rows - s + 1 output rows.
// sm/sc: scratch for the doubling tables.
void slide_slow(const int16_t* m0, const int16_t* c0, int rows, int cols, int s, int16_t* om, int16_t* oc,
                std::vector<int16_t>& sm, std::vector<int16_t>& sc) {
  int levels = 0;
  while ((2 << levels) <= s) ++levels;  // tables for lengths 1, 2, ..., 2**levels
  sm.resize((size_t)(levels + 1) * rows * cols);
  sc.resize((size_t)(levels + 1) * rows * cols);
  const size_t stride = (size_t)rows * cols;
  std::copy(m0, m0 + stride, sm.data());
  std::copy(c0, c0 + stride, sc.data());
  for (int k = 1, len = 1; k <= levels; ++k, len *= 2) {
    const int16_t* pm = sm.data() + (k - 1) * stride;
    const int16_t* pc = sc.data() + (k - 1) * stride;
    int n = (rows - 2 * len + 1) * cols;
    merge(sm.data() + k * stride, sc.data() + k * stride, pm + len * cols, pc + len * cols, pm, pc, n);
  }
  const int n_out = (rows - s + 1) * cols;
  bool first = true;
  int off = 0;
  for (int k = levels; k >= 0; --k) {
    if (!(s & (1 << k))) continue;
    const int16_t* tm = sm.data() + k * stride + (size_t)off * cols;
    const int16_t* tc = sc.data() + k * stride + (size_t)off * cols;
    if (first) {
      std::copy(tm, tm + n_out, om);
      std::copy(tc, tc + n_out, oc);
      first = false;
    } else {
      merge(om, oc, tm, tc, om, oc, n_out);
    }
    off += 1 << k;
  }
}
}  // namespace

template <typename T>
void footprint_mask_impl(const T* hp, const int64_t* bp, int64_t B, int64_t W, int64_t L, int64_t H, double support,
                         int8_t* zp, int16_t* cp, uint8_t* mp, uint8_t* ap, int threads) {
#pragma omp parallel num_threads(threads) if (threads > 1)
  {
    std::vector<int16_t> hT(W * L), ones(W * L, 1), rm(W * L), rc(W * L), tm(W * L), tc(W * L), om(W * L), oc(W * L), sm, sc;
#pragma omp for schedule(static)
    for (int64_t b = 0; b < B; ++b) {
      const T* h = hp + b * W * L;
      for (int x = 0; x < W; ++x)
        for (int y = 0; y < L; ++y) hT[y * W + x] = (int16_t)h[x * L + y];  // [L][W]: y is the slow axis
      const int64_t w = bp[b * 3], l = bp[b * 3 + 1], d = bp[b * 3 + 2];
      bool any = false;
      for (int r = 0; r < 2; ++r) {
        const int64_t base = (b * 2 + r) * W * L;
        const int sx = r ? l : w, sy = r ? w : l;
        const bool fits = sx >= 1 && sy >= 1 && sx <= W && sy <= L;
        const int ny = fits ? L - sy + 1 : 0, nx = fits ? W - sx + 1 : 0;
        if (fits) {
          slide_slow(hT.data(), ones.data(), L, W, sy, rm.data(), rc.data(), sm, sc);  // [ny][W]
          for (int y = 0; y < ny; ++y)
            for (int x = 0; x < W; ++x) { tm[x * ny + y] = rm[y * W + x]; tc[x * ny + y] = rc[y * W + x]; }  // [W][ny]
          slide_slow(tm.data(), tc.data(), W, ny, sx, om.data(), oc.data(), sm, sc);  // [nx][ny]
        }
        const int need = fits ? (int)std::ceil(sx * sy * support - 1e-9) : 0;
        for (int x = 0; x < W; ++x)
          for (int y = 0; y < L; ++y) {
            const int64_t o = base + x * L + y;
            if (x < nx && y < ny) {
              const int16_t zz = om[x * ny + y], cc = oc[x * ny + y];
              const bool ok = (zz + d <= H) && (cc >= need);
              zp[o] = (int8_t)zz;
              cp[o] = cc;
              mp[o] = ok;
              any = any || ok;
            } else {
              zp[o] = (int8_t)PAD;
              cp[o] = 0;
              mp[o] = false;
            }
          }
      }
      ap[b] = any;
    }
  }
}

extern "C" {

// heightmaps [B, W, L] in [0, 126], of the integer type `dtype` (0 uint8, 1 int8, 2 int16, 3 int32, 4 int64);
// boxes int64 [B, 3] (w, l, d); all contiguous. Writes z int8 [B, 2, W, L] (PAD where the footprint leaves the
// bin), count int16 (0 there), mask bool, and any bool [B] (some placement is feasible). Returns 0, or -1 for an
// unknown dtype.
int boxtwin_footprint_mask(int dtype, const void* heightmaps, const int64_t* boxes, int64_t B, int64_t W, int64_t L,
                           int64_t H, double support, int8_t* z, int16_t* count, uint8_t* mask, uint8_t* any,
                           int threads) {
  switch (dtype) {
    case 0: footprint_mask_impl((const uint8_t*)heightmaps, boxes, B, W, L, H, support, z, count, mask, any, threads); return 0;
    case 1: footprint_mask_impl((const int8_t*)heightmaps, boxes, B, W, L, H, support, z, count, mask, any, threads); return 0;
    case 2: footprint_mask_impl((const int16_t*)heightmaps, boxes, B, W, L, H, support, z, count, mask, any, threads); return 0;
    case 3: footprint_mask_impl((const int32_t*)heightmaps, boxes, B, W, L, H, support, z, count, mask, any, threads); return 0;
    case 4: footprint_mask_impl((const int64_t*)heightmaps, boxes, B, W, L, H, support, z, count, mask, any, threads); return 0;
    default: return -1;
  }
}

// In place: heightmaps[b, x:x+sx, y:y+sy] = top[b] where feasible[b]. heightmaps int64 [B, W, L]; boxes and
// actions (r, x, y) int64 [B, 3]; top int64 [B]; feasible bool [B]; all contiguous.
void boxtwin_place(int64_t* hp, const int64_t* bp, const int64_t* apt, const int64_t* tpp, const uint8_t* fp, int64_t B,
                   int64_t W, int64_t L, int threads) {
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
  for (int64_t b = 0; b < B; ++b) {
    if (!fp[b]) continue;
    const int64_t r = apt[b * 3], x = apt[b * 3 + 1], y = apt[b * 3 + 2];
    const int64_t sx = r ? bp[b * 3 + 1] : bp[b * 3], sy = r ? bp[b * 3] : bp[b * 3 + 1];
    const int64_t x1 = std::min<int64_t>(W, x + sx), y1 = std::min<int64_t>(L, y + sy);
    for (int64_t i = std::max<int64_t>(0, x); i < x1; ++i)
      for (int64_t j = std::max<int64_t>(0, y); j < y1; ++j) hp[(b * W + i) * L + j] = tpp[b];
  }
}

}  // extern "C"
