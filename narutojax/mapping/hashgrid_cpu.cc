// Multi-resolution hash encoding on the CPU as XLA FFI handlers (see narutojax/mapping/native_encoding.py).
//
// The level layout arrives as attributes (HashGridSpec of encoding.py); the corner rule is the one of
// encoding.hash_cells, operation for operation in float32 / uint32, so the rows are bit-identical:
//   x01 = (x - lo) * (1 / ext), pos = x01 * scale_l + 0.5, cell = floor(pos), frac = pos - cell;
//   dense level: (cx + cy res + cz res^2) mod size_l; hashed: (cx ^ cy 2654435761 ^ cz 805459861) & (T - 1);
//   weights (wx wy) wz with w = frac or 1 - frac; features sum_c w_c row_c for c = 0..7 in order.
// Threads: the forward splits points into contiguous chunks (each point is written by one thread); the
// table gradient splits levels (each level's rows are accumulated by one thread, in point order), so
// every result is bit-identical for any thread count and from run to run.
// Multiply-adds (the cell position and the feature sum) are fused exactly where XLA fuses them: XLA's
// CPU compiler targets the host and contracts a * b + c into an FMA when the host has one, so the
// kernel runs an FMA build on such hosts and a plain one elsewhere (-ffp-contract=off keeps the
// compiler from fusing anything else). A different rounding of the cell position would move cell
// boundaries away from XLA's.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

constexpr uint32_t kPrimeY = 2654435761u;
constexpr uint32_t kPrimeZ = 805459861u;
constexpr int64_t kPointsPerThread = 2048;  // below this many points per thread, fewer threads

#if defined(__x86_64__) || defined(__i386__)
#define NARUTOJAX_FMA_TARGET __attribute__((target("fma")))
bool HostHasFma() { return __builtin_cpu_supports("fma"); }
#else
#define NARUTOJAX_FMA_TARGET
bool HostHasFma() { return true; }
#endif
#define NARUTOJAX_INLINE inline __attribute__((always_inline))

// a * b + c, rounded once (kFma) or twice.
template <bool kFma>
NARUTOJAX_INLINE float Mad(float a, float b, float c) {
  if constexpr (kFma) return __builtin_fmaf(a, b, c);
  return a * b + c;
}

struct Layout {
  int64_t levels = 0;
  int64_t table_size = 0;  // T rows per level
  int64_t features = 0;    // F
  ffi::Span<const float> scales;
  ffi::Span<const int64_t> resolutions;
  ffi::Span<const int64_t> level_sizes;
  ffi::Span<const int32_t> dense;
  float lo[3];
  float inv_ext[3];  // float32 1 / extent (encoding.inverse_extent)
};

struct Cell {
  uint32_t row[8];  // into the flat (L T, F) table
  float weight[8];
};

// float -> int32 as XLA converts: saturating, NaN -> 0.
NARUTOJAX_INLINE int32_t SaturatingInt(float v) {
  if (!(v == v)) return 0;
  if (v >= 2147483648.0f) return INT32_MAX;
  if (v < -2147483648.0f) return INT32_MIN;
  return static_cast<int32_t>(v);
}

NARUTOJAX_INLINE void Normalise(const Layout& g, const float* x, float x01[3]) {
  for (int k = 0; k < 3; ++k) x01[k] = (x[k] - g.lo[k]) * g.inv_ext[k];
}

template <bool kFma>
NARUTOJAX_INLINE void LevelCell(const Layout& g, int64_t level, const float x01[3], Cell* out) {
  const float scale = g.scales[level];
  uint32_t base[3];
  float frac[3], comp[3];
  for (int k = 0; k < 3; ++k) {
    const float pos = Mad<kFma>(x01[k], scale, 0.5f);
    const float cell = std::floor(pos);
    base[k] = static_cast<uint32_t>(SaturatingInt(cell));
    frac[k] = pos - cell;
    comp[k] = 1.0f - frac[k];
  }
  const uint32_t offset = static_cast<uint32_t>(level * g.table_size);
  // Per-axis terms of the corner index, lower and upper corner: the index combines one of each.
  uint32_t tx[2], ty[2], tz[2];
  const bool dense = g.dense[level] != 0;
  if (dense) {
    const uint32_t res = static_cast<uint32_t>(g.resolutions[level]);
    const uint32_t res2 = res * res;
    tx[0] = base[0], tx[1] = base[0] + 1u;
    ty[0] = base[1] * res, ty[1] = (base[1] + 1u) * res;
    tz[0] = base[2] * res2, tz[1] = (base[2] + 1u) * res2;
  } else {
    tx[0] = base[0], tx[1] = base[0] + 1u;
    ty[0] = base[1] * kPrimeY, ty[1] = (base[1] + 1u) * kPrimeY;
    tz[0] = base[2] * kPrimeZ, tz[1] = (base[2] + 1u) * kPrimeZ;
  }
  const uint32_t size = static_cast<uint32_t>(g.level_sizes[level]);
  const uint32_t mask = static_cast<uint32_t>(g.table_size - 1);
  const float wx[2] = {comp[0], frac[0]}, wy[2] = {comp[1], frac[1]}, wz[2] = {comp[2], frac[2]};
  for (int c = 0; c < 8; ++c) {
    const int dx = c & 1, dy = (c >> 1) & 1, dz = (c >> 2) & 1;
    uint32_t index;
    if (dense) {
      index = tx[dx] + ty[dy] + tz[dz];
      if (index >= size) index %= size;  // only corners past the grid's far faces (and points outside)
    } else {
      index = (tx[dx] ^ ty[dy] ^ tz[dz]) & mask;
    }
    out->row[c] = index + offset;
    out->weight[c] = (wx[dx] * wy[dy]) * wz[dz];
  }
}

// Runs body(begin, end) over [0, n) split into `parts` contiguous chunks, one thread each.
template <typename Body>
void ParallelFor(int64_t n, int64_t parts, const Body& body) {
  parts = std::max<int64_t>(1, std::min(parts, n));
  if (parts == 1) {
    body(int64_t{0}, n);
    return;
  }
  std::vector<std::thread> workers;
  workers.reserve(parts - 1);
  for (int64_t p = 1; p < parts; ++p) workers.emplace_back(body, n * p / parts, n * (p + 1) / parts);
  body(int64_t{0}, n / parts);
  for (auto& w : workers) w.join();
}

int64_t ThreadCount(int32_t requested, int64_t work_items, int64_t min_items_per_thread) {
  int64_t n = requested > 0 ? requested : static_cast<int64_t>(std::thread::hardware_concurrency());
  n = std::max<int64_t>(n, 1);
  return std::max<int64_t>(1, std::min(n, work_items / std::max<int64_t>(min_items_per_thread, 1)));
}

template <int kF, bool kFma>
NARUTOJAX_INLINE void EncodeRange(const Layout& g, const float* table, const float* points, float* out, int64_t begin, int64_t end) {
  const int64_t nf = kF > 0 ? kF : g.features;
  const int64_t width = g.levels * nf;
  float acc[kF > 0 ? kF : 64];
  for (int64_t n = begin; n < end; ++n) {
    float x01[3];
    Normalise(g, points + 3 * n, x01);
    float* dst = out + n * width;
    for (int64_t l = 0; l < g.levels; ++l) {
      Cell cell;
      LevelCell<kFma>(g, l, x01, &cell);
      for (int64_t f = 0; f < nf; ++f) acc[f] = 0.0f;
      for (int c = 0; c < 8; ++c) {
        const float* row = table + static_cast<int64_t>(cell.row[c]) * nf;
        const float w = cell.weight[c];
        for (int64_t f = 0; f < nf; ++f) acc[f] = Mad<kFma>(row[f], w, acc[f]);
      }
      for (int64_t f = 0; f < nf; ++f) dst[l * nf + f] = acc[f];
    }
  }
}

template <int kF, bool kFma>
NARUTOJAX_INLINE void TableGradLevels(const Layout& g, const float* points, const float* cot, float* grad, int64_t n_points,
                     int64_t level_begin, int64_t level_end) {
  const int64_t nf = kF > 0 ? kF : g.features;
  const int64_t width = g.levels * nf;
  const int64_t level_floats = g.table_size * nf;
  std::memset(grad + level_begin * level_floats, 0, sizeof(float) * (level_end - level_begin) * level_floats);
  for (int64_t l = level_begin; l < level_end; ++l) {
    for (int64_t n = 0; n < n_points; ++n) {
      float x01[3];
      Normalise(g, points + 3 * n, x01);
      Cell cell;
      LevelCell<kFma>(g, l, x01, &cell);
      const float* gn = cot + n * width + l * nf;
      for (int c = 0; c < 8; ++c) {
        float* row = grad + static_cast<int64_t>(cell.row[c]) * nf;
        const float w = cell.weight[c];
        for (int64_t f = 0; f < nf; ++f) row[f] = Mad<kFma>(w, gn[f], row[f]);
      }
    }
  }
}

// The points' gradient: per point and level, d(features)/d(frac) from the weights' derivatives
// (the other two axes' weights, signed), each corner's row dotted with the cotangent, then
// d(frac)/dx = scale / extent. Points are independent, so threads split them.
template <int kF, bool kFma>
NARUTOJAX_INLINE void PointGradRange(const Layout& g, const float* table, const float* points, const float* cot,
                                     float* out, int64_t begin, int64_t end) {
  const int64_t nf = kF > 0 ? kF : g.features;
  const int64_t width = g.levels * nf;
  for (int64_t n = begin; n < end; ++n) {
    float x01[3];
    Normalise(g, points + 3 * n, x01);
    float dx01[3] = {0.0f, 0.0f, 0.0f};
    for (int64_t l = 0; l < g.levels; ++l) {
      Cell cell;
      LevelCell<kFma>(g, l, x01, &cell);
      const float scale = g.scales[l];
      float frac[3];
      for (int k = 0; k < 3; ++k) {
        const float pos = Mad<kFma>(x01[k], scale, 0.5f);
        frac[k] = pos - std::floor(pos);
      }
      const float w[3][2] = {{1.0f - frac[0], frac[0]}, {1.0f - frac[1], frac[1]}, {1.0f - frac[2], frac[2]}};
      const float* gn = cot + n * width + l * nf;
      float dfrac[3] = {0.0f, 0.0f, 0.0f};
      for (int c = 0; c < 8; ++c) {
        const int d[3] = {c & 1, (c >> 1) & 1, (c >> 2) & 1};
        const float* row = table + static_cast<int64_t>(cell.row[c]) * nf;
        float dot = 0.0f;
        for (int64_t f = 0; f < nf; ++f) dot = Mad<kFma>(row[f], gn[f], dot);
        for (int k = 0; k < 3; ++k) {
          const float sign = d[k] ? 1.0f : -1.0f;
          dfrac[k] += sign * w[(k + 1) % 3][d[(k + 1) % 3]] * w[(k + 2) % 3][d[(k + 2) % 3]] * dot;
        }
      }
      for (int k = 0; k < 3; ++k) dx01[k] += dfrac[k] * scale;
    }
    for (int k = 0; k < 3; ++k) out[3 * n + k] = dx01[k] * g.inv_ext[k];
  }
}

template <template <int> class Kernel, typename... Args>
void DispatchF(int64_t features, Args&&... args) {
  switch (features) {
    case 1: return Kernel<1>::Run(args...);
    case 2: return Kernel<2>::Run(args...);
    case 4: return Kernel<4>::Run(args...);
    case 8: return Kernel<8>::Run(args...);
    default: return Kernel<0>::Run(args...);
  }
}

ffi::Error MakeLayout(ffi::AnyBuffer::Dimensions table_dims, ffi::Span<const float> scales,
                      ffi::Span<const int64_t> resolutions, ffi::Span<const int64_t> level_sizes,
                      ffi::Span<const int32_t> dense, ffi::Span<const float> bound_min,
                      ffi::Span<const float> bound_inv_extent, Layout* g) {
  if (table_dims.size() != 3) return ffi::Error::InvalidArgument("hash table must be (L, T, F)");
  g->levels = table_dims[0];
  g->table_size = table_dims[1];
  g->features = table_dims[2];
  if (static_cast<int64_t>(scales.size()) != g->levels || static_cast<int64_t>(resolutions.size()) != g->levels ||
      static_cast<int64_t>(level_sizes.size()) != g->levels || static_cast<int64_t>(dense.size()) != g->levels)
    return ffi::Error::InvalidArgument("level attributes must have one entry per table level");
  if (bound_min.size() != 3 || bound_inv_extent.size() != 3) return ffi::Error::InvalidArgument("bound must be (3,)");
  if (g->table_size <= 0 || (g->table_size & (g->table_size - 1)) != 0)
    return ffi::Error::InvalidArgument("table size T must be a power of two");
  if (g->features < 1 || g->features > 64) return ffi::Error::InvalidArgument("features per level must be in [1, 64]");
  for (int64_t l = 0; l < g->levels; ++l)
    if (level_sizes[l] < 1 || level_sizes[l] > g->table_size)
      return ffi::Error::InvalidArgument("level sizes must be in [1, T]");
  g->scales = scales;
  g->resolutions = resolutions;
  g->level_sizes = level_sizes;
  g->dense = dense;
  for (int k = 0; k < 3; ++k) {
    g->lo[k] = bound_min[k];
    g->inv_ext[k] = bound_inv_extent[k];
  }
  return ffi::Error::Success();
}

// Thread bodies: the FMA build compiled for the fma target (the inlined kernels follow it).
template <int kF>
NARUTOJAX_FMA_TARGET void EncodeRangeFma(const Layout& g, const float* table, const float* points, float* out, int64_t b, int64_t e) {
  EncodeRange<kF, true>(g, table, points, out, b, e);
}
template <int kF>
void EncodeRangePlain(const Layout& g, const float* table, const float* points, float* out, int64_t b, int64_t e) {
  EncodeRange<kF, false>(g, table, points, out, b, e);
}
template <int kF>
NARUTOJAX_FMA_TARGET void TableGradFma(const Layout& g, const float* points, const float* cot, float* grad, int64_t n, int64_t b, int64_t e) {
  TableGradLevels<kF, true>(g, points, cot, grad, n, b, e);
}
template <int kF>
void TableGradPlain(const Layout& g, const float* points, const float* cot, float* grad, int64_t n, int64_t b, int64_t e) {
  TableGradLevels<kF, false>(g, points, cot, grad, n, b, e);
}
template <int kF>
NARUTOJAX_FMA_TARGET void PointGradFma(const Layout& g, const float* table, const float* points, const float* cot, float* out, int64_t b, int64_t e) {
  PointGradRange<kF, true>(g, table, points, cot, out, b, e);
}
template <int kF>
void PointGradPlain(const Layout& g, const float* table, const float* points, const float* cot, float* out, int64_t b, int64_t e) {
  PointGradRange<kF, false>(g, table, points, cot, out, b, e);
}
NARUTOJAX_FMA_TARGET void LevelCellFma(const Layout& g, int64_t level, const float x01[3], Cell* out) {
  LevelCell<true>(g, level, x01, out);
}
void LevelCellPlain(const Layout& g, int64_t level, const float x01[3], Cell* out) { LevelCell<false>(g, level, x01, out); }

template <int kF>
struct EncodeKernel {
  static void Run(const Layout& g, const float* table, const float* points, float* out, int64_t n, int64_t threads) {
    const auto body = HostHasFma() ? EncodeRangeFma<kF> : EncodeRangePlain<kF>;
    ParallelFor(n, threads, [&](int64_t b, int64_t e) { body(g, table, points, out, b, e); });
  }
};

template <int kF>
struct GradKernel {
  static void Run(const Layout& g, const float* points, const float* cot, float* grad, int64_t n, int64_t threads) {
    const auto body = HostHasFma() ? TableGradFma<kF> : TableGradPlain<kF>;
    ParallelFor(g.levels, threads, [&](int64_t b, int64_t e) { body(g, points, cot, grad, n, b, e); });
  }
};

template <int kF>
struct PointGradKernel {
  static void Run(const Layout& g, const float* table, const float* points, const float* cot, float* out, int64_t n, int64_t threads) {
    const auto body = HostHasFma() ? PointGradFma<kF> : PointGradPlain<kF>;
    ParallelFor(n, threads, [&](int64_t b, int64_t e) { body(g, table, points, cot, out, b, e); });
  }
};

ffi::Error PointCount(ffi::AnyBuffer::Dimensions dims, int64_t* n) {
  if (dims.size() != 2 || dims[1] != 3) return ffi::Error::InvalidArgument("points must be (N, 3)");
  *n = dims[0];
  return ffi::Error::Success();
}

// Every handler's inputs: the table's layout from the attributes, and the number of (N, 3) points.
ffi::Error LayoutAndPoints(ffi::AnyBuffer::Dimensions table_dims, ffi::AnyBuffer::Dimensions point_dims,
                           ffi::Span<const float> scales, ffi::Span<const int64_t> resolutions,
                           ffi::Span<const int64_t> level_sizes, ffi::Span<const int32_t> dense,
                           ffi::Span<const float> bound_min, ffi::Span<const float> bound_inv_extent, Layout* g,
                           int64_t* n) {
  if (auto err = MakeLayout(table_dims, scales, resolutions, level_sizes, dense, bound_min, bound_inv_extent, g);
      !err.success())
    return err;
  return PointCount(point_dims, n);
}

// The gradients' features cotangent must be (N, L F).
ffi::Error CotangentCount(const ffi::Buffer<ffi::F32>& cot, const Layout& g, int64_t n) {
  if (cot.element_count() != static_cast<size_t>(n * g.levels * g.features))
    return ffi::Error::InvalidArgument("features cotangent must be (N, L F)");
  return ffi::Error::Success();
}

ffi::Error EncodeImpl(ffi::Buffer<ffi::F32> table, ffi::Buffer<ffi::F32> points, ffi::ResultBuffer<ffi::F32> out,
                      ffi::Span<const float> scales, ffi::Span<const int64_t> resolutions,
                      ffi::Span<const int64_t> level_sizes, ffi::Span<const int32_t> dense,
                      ffi::Span<const float> bound_min, ffi::Span<const float> bound_inv_extent, int32_t n_threads) {
  Layout g;
  int64_t n = 0;
  if (auto err = LayoutAndPoints(table.dimensions(), points.dimensions(), scales, resolutions, level_sizes, dense, bound_min,
                                 bound_inv_extent, &g, &n);
      !err.success())
    return err;
  if (out->element_count() != static_cast<size_t>(n * g.levels * g.features))
    return ffi::Error::InvalidArgument("features output must be (N, L F)");
  const int64_t threads = ThreadCount(n_threads, n, kPointsPerThread);
  DispatchF<EncodeKernel>(g.features, g, table.typed_data(), points.typed_data(), out->typed_data(), n, threads);
  return ffi::Error::Success();
}

ffi::Error TableGradImpl(ffi::Buffer<ffi::F32> table, ffi::Buffer<ffi::F32> points, ffi::Buffer<ffi::F32> cot,
                         ffi::ResultBuffer<ffi::F32> grad, ffi::Span<const float> scales,
                         ffi::Span<const int64_t> resolutions, ffi::Span<const int64_t> level_sizes,
                         ffi::Span<const int32_t> dense, ffi::Span<const float> bound_min,
                         ffi::Span<const float> bound_inv_extent, int32_t n_threads) {
  Layout g;
  int64_t n = 0;
  if (auto err = LayoutAndPoints(table.dimensions(), points.dimensions(), scales, resolutions, level_sizes, dense, bound_min,
                                 bound_inv_extent, &g, &n);
      !err.success())
    return err;
  if (auto err = CotangentCount(cot, g, n); !err.success()) return err;
  if (grad->element_count() != table.element_count()) return ffi::Error::InvalidArgument("table gradient must be (L, T, F)");
  // Levels split over threads; a thread's share costs one pass over the points per level.
  const int64_t threads = std::min(ThreadCount(n_threads, n, kPointsPerThread), g.levels);
  DispatchF<GradKernel>(g.features, g, points.typed_data(), cot.typed_data(), grad->typed_data(), n, threads);
  return ffi::Error::Success();
}

ffi::Error PointGradImpl(ffi::Buffer<ffi::F32> table, ffi::Buffer<ffi::F32> points, ffi::Buffer<ffi::F32> cot,
                         ffi::ResultBuffer<ffi::F32> out, ffi::Span<const float> scales,
                         ffi::Span<const int64_t> resolutions, ffi::Span<const int64_t> level_sizes,
                         ffi::Span<const int32_t> dense, ffi::Span<const float> bound_min,
                         ffi::Span<const float> bound_inv_extent, int32_t n_threads) {
  Layout g;
  int64_t n = 0;
  if (auto err = LayoutAndPoints(table.dimensions(), points.dimensions(), scales, resolutions, level_sizes, dense, bound_min,
                                 bound_inv_extent, &g, &n);
      !err.success())
    return err;
  if (auto err = CotangentCount(cot, g, n); !err.success()) return err;
  if (out->element_count() != static_cast<size_t>(n * 3)) return ffi::Error::InvalidArgument("points gradient must be (N, 3)");
  const int64_t threads = ThreadCount(n_threads, n, kPointsPerThread);
  DispatchF<PointGradKernel>(g.features, g, table.typed_data(), points.typed_data(), cot.typed_data(), out->typed_data(), n, threads);
  return ffi::Error::Success();
}

ffi::Error RowsImpl(ffi::Buffer<ffi::F32> table, ffi::Buffer<ffi::F32> points, ffi::ResultBuffer<ffi::S32> rows,
                    ffi::ResultBuffer<ffi::F32> weights, ffi::Span<const float> scales,
                    ffi::Span<const int64_t> resolutions, ffi::Span<const int64_t> level_sizes,
                    ffi::Span<const int32_t> dense, ffi::Span<const float> bound_min,
                    ffi::Span<const float> bound_inv_extent) {
  Layout g;
  int64_t n = 0;
  if (auto err = LayoutAndPoints(table.dimensions(), points.dimensions(), scales, resolutions, level_sizes, dense, bound_min,
                                 bound_inv_extent, &g, &n);
      !err.success())
    return err;
  if (rows->element_count() != static_cast<size_t>(n * g.levels * 8) || weights->element_count() != rows->element_count())
    return ffi::Error::InvalidArgument("rows and weights outputs must be (N, L, 8)");
  const auto level_cell = HostHasFma() ? LevelCellFma : LevelCellPlain;
  int32_t* r = rows->typed_data();
  float* w = weights->typed_data();
  for (int64_t i = 0; i < n; ++i) {
    float x01[3];
    Normalise(g, points.typed_data() + 3 * i, x01);
    for (int64_t l = 0; l < g.levels; ++l) {
      Cell cell;
      level_cell(g, l, x01, &cell);
      for (int c = 0; c < 8; ++c) {
        r[(i * g.levels + l) * 8 + c] = static_cast<int32_t>(cell.row[c]);
        w[(i * g.levels + l) * 8 + c] = cell.weight[c];
      }
    }
  }
  return ffi::Error::Success();
}

}  // namespace

#define NARUTOJAX_LAYOUT_ATTRS                    \
  .Attr<ffi::Span<const float>>("scales")         \
      .Attr<ffi::Span<const int64_t>>("resolutions") \
      .Attr<ffi::Span<const int64_t>>("level_sizes") \
      .Attr<ffi::Span<const int32_t>>("dense")       \
      .Attr<ffi::Span<const float>>("bound_min")     \
      .Attr<ffi::Span<const float>>("bound_inv_extent")

XLA_FFI_DEFINE_HANDLER_SYMBOL(NarutojaxHashEncode, EncodeImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>() NARUTOJAX_LAYOUT_ATTRS.Attr<int32_t>("n_threads"));

XLA_FFI_DEFINE_HANDLER_SYMBOL(NarutojaxHashTableGrad, TableGradImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>() NARUTOJAX_LAYOUT_ATTRS.Attr<int32_t>("n_threads"));

XLA_FFI_DEFINE_HANDLER_SYMBOL(NarutojaxHashRows, RowsImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::S32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>() NARUTOJAX_LAYOUT_ATTRS);

XLA_FFI_DEFINE_HANDLER_SYMBOL(NarutojaxHashPointGrad, PointGradImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>() NARUTOJAX_LAYOUT_ATTRS.Attr<int32_t>("n_threads"));
