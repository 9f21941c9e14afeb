// CPU kernels of the mapper's hash grid (ap_mapper.hashgrid), of the row-sparse Adam step
// of its tables (ap_mapper.optim), of voxel indices along rays (ap_mapper.occupancy) and of
// planning renders (ap_mapper.rendering: sample placement, per-ray sums of the heads).
// Built and loaded at run time by ap_mapper._native; every kernel has a plain-torch twin that
// gives the same results (tests: test/test_hashgrid_native.py).
//
// Arithmetic is written to repeat the torch path's operation by operation (built with
// -ffp-contract=off, no fast-math): the lattice coordinates, the corner indices and the
// trilinear weights are bit-identical; the gather accumulates corner by corner with a fused
// multiply-add from zero as F.embedding_bag's fbgemm kernel does; the backward scatter adds
// round(grad * weight) into each row in point-then-corner order, as index_add_ does.

#include <ATen/Parallel.h>
#include <ATen/core/Tensor.h>
#include <ATen/ops/empty.h>
#include <ATen/ops/zeros.h>
#include <torch/library.h>

#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

namespace {

struct Level {
  float scale[3];
  float res_m1[3];  // cells per axis minus one, as float (torch: res - 1)
  int32_t stride[3];  // dense levels: lattice strides; hashed levels: the primes (int32 bits)
  bool dense;
};

// Corner indices (global table rows) and trilinear weights of point p at every level.
inline bool corners(const float* p, const float* lo, const float* ext, const float* shift,
                    const std::vector<Level>& levels, int64_t table_size, int32_t* idx,
                    float* w) {
  float unit[3];
  for (int a = 0; a < 3; ++a) {
    float u = (p[a] - lo[a]) / ext[a];
    if (std::isnan(u)) return false;
    unit[a] = u < 0.0f ? 0.0f : (u > 1.0f ? 1.0f : u);
  }
  const uint32_t mask = static_cast<uint32_t>(table_size - 1);
  for (size_t l = 0; l < levels.size(); ++l) {
    const Level& L = levels[l];
    uint32_t two[3][2];
    float wt[3][2];
    for (int a = 0; a < 3; ++a) {
      float pos = unit[a] * L.scale[a];
      pos = pos + shift[a];
      float base = std::floor(pos);
      base = base < L.res_m1[a] ? base : L.res_m1[a];
      float frac = pos - base;
      int32_t b = static_cast<int32_t>(base);
      // int32 products wrap (two's complement) like the torch path's int32 tensors
      two[a][0] = static_cast<uint32_t>(b) * static_cast<uint32_t>(L.stride[a]);
      two[a][1] = static_cast<uint32_t>(b + 1) * static_cast<uint32_t>(L.stride[a]);
      wt[a][0] = 1.0f - frac;
      wt[a][1] = frac;
    }
    const uint32_t off = static_cast<uint32_t>(l * table_size);
    int c = 0;
    for (int i = 0; i < 2; ++i) {
      for (int j = 0; j < 2; ++j) {
        const float wij = wt[0][i] * wt[1][j];
        for (int k = 0; k < 2; ++k, ++c) {
          uint32_t r;
          if (L.dense) {
            r = two[0][i] + two[1][j] + two[2][k];
          } else {
            r = (two[0][i] ^ two[1][j] ^ two[2][k]) & mask;
          }
          idx[l * 8 + c] = static_cast<int32_t>(r + off);
          w[l * 8 + c] = wij * wt[2][k];
        }
      }
    }
  }
  return true;
}

std::vector<Level> parse_levels(const at::Tensor& scale, const at::Tensor& res,
                                const at::Tensor& stride, const at::Tensor& dense) {
  TORCH_CHECK(scale.dtype() == at::kFloat && scale.dim() == 2 && scale.size(1) == 3,
              "scale must be (L, 3) float32");
  TORCH_CHECK(res.dtype() == at::kFloat && res.sizes() == scale.sizes(),
              "res must be (L, 3) float32");
  TORCH_CHECK(stride.dtype() == at::kInt && stride.sizes() == scale.sizes(),
              "stride must be (L, 3) int32");
  TORCH_CHECK(dense.dtype() == at::kBool && dense.dim() == 1 && dense.size(0) == scale.size(0),
              "dense must be (L,) bool");
  auto s = scale.contiguous(), r = res.contiguous(), st = stride.contiguous();
  auto d = dense.contiguous();
  std::vector<Level> levels(scale.size(0));
  for (int64_t l = 0; l < scale.size(0); ++l) {
    for (int a = 0; a < 3; ++a) {
      levels[l].scale[a] = s.data_ptr<float>()[l * 3 + a];
      levels[l].res_m1[a] = r.data_ptr<float>()[l * 3 + a] - 1.0f;
      levels[l].stride[a] = st.data_ptr<int32_t>()[l * 3 + a];
    }
    levels[l].dense = d.data_ptr<bool>()[l];
  }
  return levels;
}

void check_cpu_f32(const at::Tensor& t, const char* name) {
  TORCH_CHECK(t.device().is_cpu() && t.dtype() == at::kFloat && t.is_contiguous(), name,
              " must be a contiguous float32 CPU tensor");
}

// Encode (N, 3) points: (N, L*F) features, and with `save` the (N, L*8) int32 rows and
// float32 weights the backward needs (else empty tensors).
std::tuple<at::Tensor, at::Tensor, at::Tensor> encode(
    const at::Tensor& x, const at::Tensor& table, const at::Tensor& lo, const at::Tensor& ext,
    const at::Tensor& shift, const at::Tensor& scale, const at::Tensor& res,
    const at::Tensor& stride, const at::Tensor& dense, int64_t table_size, bool save) {
  check_cpu_f32(x, "x");
  check_cpu_f32(table, "table");
  check_cpu_f32(lo, "bounds_min");
  check_cpu_f32(ext, "extent");
  check_cpu_f32(shift, "shift");
  TORCH_CHECK(x.dim() == 2 && x.size(1) == 3, "x must be (N, 3)");
  TORCH_CHECK(table_size > 0 && (table_size & (table_size - 1)) == 0,
              "table_size must be a power of two");
  auto levels = parse_levels(scale, res, stride, dense);
  const int64_t n = x.size(0), nl = static_cast<int64_t>(levels.size()), f = table.size(1);
  TORCH_CHECK(table.dim() == 2 && table.size(0) == nl * table_size, "table must be (L*T, F)");
  TORCH_CHECK(nl * table_size < (int64_t(1) << 31), "table too large for int32 rows");
  auto out = at::empty({n, nl * f}, x.options());
  at::Tensor idx_t = at::empty({save ? n : 0, nl * 8}, x.options().dtype(at::kInt));
  at::Tensor w_t = at::empty({save ? n : 0, nl * 8}, x.options());
  const float* px = x.data_ptr<float>();
  const float* tb = table.data_ptr<float>();
  const float *plo = lo.data_ptr<float>(), *pext = ext.data_ptr<float>();
  const float* psh = shift.data_ptr<float>();
  float* po = out.data_ptr<float>();
  int32_t* pidx = save ? idx_t.data_ptr<int32_t>() : nullptr;
  float* pw = save ? w_t.data_ptr<float>() : nullptr;
  std::atomic<bool> bad{false};
  // Software-pipelined by one point: the corners of point i are computed and their rows
  // prefetched before point i - 1 is gathered, so the table's cache misses overlap.
  at::parallel_for(0, n, 2048, [&](int64_t begin, int64_t end) {
    std::vector<int32_t> ib(2 * nl * 8);
    std::vector<float> wb(2 * nl * 8);
    auto id_of = [&](int64_t i) {
      return save ? pidx + i * nl * 8 : ib.data() + (i & 1) * nl * 8;
    };
    auto w_of = [&](int64_t i) { return save ? pw + i * nl * 8 : wb.data() + (i & 1) * nl * 8; };
    auto gather = [&](int64_t i) {
      const int32_t* id = id_of(i);
      const float* ww = w_of(i);
      float* o = po + i * nl * f;
      for (int64_t l = 0; l < nl; ++l) {
        float* ol = o + l * f;
        for (int64_t k = 0; k < f; ++k) ol[k] = 0.0f;
        for (int c = 0; c < 8; ++c) {
          const float wc = ww[l * 8 + c];
          const float* row = tb + static_cast<int64_t>(id[l * 8 + c]) * f;
          for (int64_t k = 0; k < f; ++k) ol[k] = std::fma(wc, row[k], ol[k]);
        }
      }
    };
    for (int64_t i = begin; i < end; ++i) {
      int32_t* id = id_of(i);
      float* ww = w_of(i);
      if (!corners(px + i * 3, plo, pext, psh, levels, table_size, id, ww)) {
        bad = true;
        for (int64_t j = 0; j < nl * 8; ++j) {
          id[j] = 0;
          ww[j] = 0.0f;
        }
      }
      for (int64_t j = 0; j < nl * 8; ++j) {
        __builtin_prefetch(tb + static_cast<int64_t>(id[j]) * f, 0);
      }
      if (i > begin) gather(i - 1);
    }
    if (end > begin) gather(end - 1);
  });
  TORCH_CHECK(!bad.load(), "hash grid: non-finite point coordinates");
  return {out, idx_t, w_t};
}

// grad_table[idx[n, j]] += round(grad_out[n, level(j)] * w[n, j]) in (n, j) order per row;
// with a non-empty uint8 `touched`, touched[row] = 1 for every row written. Threads own
// row ranges (no atomics, the same order as a serial loop).
void scatter(at::Tensor grad_table, const at::Tensor& grad_out, const at::Tensor& idx,
             const at::Tensor& w, at::Tensor touched) {
  check_cpu_f32(grad_table, "grad_table");
  check_cpu_f32(grad_out, "grad_out");
  check_cpu_f32(w, "w");
  TORCH_CHECK(idx.dtype() == at::kInt && idx.is_contiguous() && idx.sizes() == w.sizes(),
              "idx must be contiguous int32 of w's shape");
  const int64_t n = idx.size(0), nj = idx.size(1), f = grad_table.size(1);
  const int64_t rows = grad_table.size(0);
  TORCH_CHECK(nj % 8 == 0 && grad_out.size(0) == n && grad_out.size(1) == nj / 8 * f,
              "grad_out must be (N, L*F)");
  const bool mark = touched.numel() > 0;
  if (mark) {
    TORCH_CHECK(touched.dtype() == at::kByte && touched.is_contiguous() &&
                    touched.numel() == rows, "touched must be (rows,) uint8");
  }
  float* gt = grad_table.data_ptr<float>();
  const float* go = grad_out.data_ptr<float>();
  const int32_t* pi = idx.data_ptr<int32_t>();
  const float* pw = w.data_ptr<float>();
  uint8_t* pt = mark ? touched.data_ptr<uint8_t>() : nullptr;
  const int64_t total = n * nj;
  for (int64_t i = 0; i < total; ++i) {
    TORCH_CHECK(pi[i] >= 0 && pi[i] < rows, "hash grid: row index out of range");
  }
  const int nt = std::max(1, std::min<int>(at::get_num_threads(), n * nj >= 65536 ? 64 : 1));
  const int64_t span = (rows + nt - 1) / nt;
  at::parallel_for(0, nt, 1, [&](int64_t t0, int64_t t1) {
    for (int64_t t = t0; t < t1; ++t) {
      const int32_t r0 = static_cast<int32_t>(t * span);
      const int32_t r1 = static_cast<int32_t>(std::min(rows, (t + 1) * span));
      constexpr int64_t ahead = 16;
      for (int64_t e = 0; e < total; ++e) {
        if (e + ahead < total) {
          const int32_t q = pi[e + ahead];
          if (q >= r0 && q < r1) __builtin_prefetch(gt + static_cast<int64_t>(q) * f, 1);
        }
        const int32_t r = pi[e];
        if (r < r0 || r >= r1) continue;
        const int64_t i = e / nj, j = e % nj;
        const float wj = pw[e];
        const float* gl = go + i * (nj / 8) * f + (j / 8) * f;
        float* dst = gt + static_cast<int64_t>(r) * f;
        for (int64_t k = 0; k < f; ++k) {
          const float prod = gl[k] * wj;
          dst[k] = dst[k] + prod;
        }
        if (pt) pt[r] = 1;
      }
    }
  });
}

// Adam on the rows with touched[row] != 0 (then zeroed with their gradients); the same
// operations as torch's fused CPU Adam (lerp form of the first moment). Returns the rows
// updated.
int64_t sparse_adam(at::Tensor param, at::Tensor grad, at::Tensor exp_avg, at::Tensor exp_avg_sq,
                    at::Tensor touched, double lr, double beta1, double beta2, double eps,
                    double bias_correction1, double bias_correction2_sqrt) {
  for (auto* t : {&param, &grad, &exp_avg, &exp_avg_sq}) check_cpu_f32(*t, "adam tensor");
  TORCH_CHECK(param.sizes() == grad.sizes() && param.sizes() == exp_avg.sizes() &&
                  param.sizes() == exp_avg_sq.sizes() && param.dim() == 2,
              "adam tensors must share one (rows, F) shape");
  const int64_t rows = param.size(0), f = param.size(1);
  TORCH_CHECK(touched.dtype() == at::kByte && touched.is_contiguous() && touched.numel() == rows,
              "touched must be (rows,) uint8");
  float *p = param.data_ptr<float>(), *g = grad.data_ptr<float>();
  float *m = exp_avg.data_ptr<float>(), *v = exp_avg_sq.data_ptr<float>();
  uint8_t* tch = touched.data_ptr<uint8_t>();
  const float w1 = static_cast<float>(1.0 - beta1);
  const float b1 = static_cast<float>(beta1), b2 = static_cast<float>(beta2);
  const float c2 = static_cast<float>(1.0 - beta2);
  const float step_size = static_cast<float>(lr / bias_correction1);
  const float bc2s = static_cast<float>(bias_correction2_sqrt);
  const float e = static_cast<float>(eps);
  const bool small_w = std::fabs(w1) < 0.5f;
  // The touched rows in ascending order first (a branch-free compaction), then the update
  // with the rows a few ahead prefetched: the rows are scattered over the table, and a scan
  // that branches on the mask and waits for each row's misses is several times slower.
  std::vector<int32_t> list(rows);
  int64_t count = 0;
  for (int64_t r = 0; r < rows; ++r) {
    list[count] = static_cast<int32_t>(r);
    count += tch[r] != 0;
  }
  std::memset(tch, 0, rows);
  constexpr int64_t ahead = 24;
  auto update = [&](int64_t k0, int64_t nk) {
#pragma GCC ivdep
    for (int64_t k = k0; k < k0 + nk; ++k) {
      const float gk = g[k];
      const float mk = m[k];
      // exp_avg.lerp_(grad, 1 - beta1), as ATen's vectorised lerp
      const float mn = small_w ? std::fma(w1, gk - mk, mk) : std::fma(w1 - 1.0f, gk - mk, gk);
      const float vn = v[k] * b2 + c2 * gk * gk;
      const float denom = std::sqrt(vn) / bc2s + e;
      m[k] = mn;
      v[k] = vn;
      p[k] = p[k] - step_size * mn / denom;
      g[k] = 0.0f;
    }
  };
  at::parallel_for(0, count, 4096, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      if (i + ahead < end) {
        const int64_t q = static_cast<int64_t>(list[i + ahead]) * f;
        __builtin_prefetch(p + q, 1);
        __builtin_prefetch(g + q, 1);
        __builtin_prefetch(m + q, 1);
        __builtin_prefetch(v + q, 1);
      }
      const int64_t r = list[i];
      if (f == 8) {
        update(r * 8, 8);
      } else {
        update(r * f, f);
      }
    }
  });
  (void)b1;
  return count;
}

// Flat voxel index and inside flag of the n points o + d * t[j] of one ray, in
// VoxelIndexer.flat_index's float32 operations and order (p = o + d * t; floor((p - lo) *
// inv); clamped; the flat index (g0 * sy + g1) * sz + g2 in float32, exact below 2^24
// cells), axis by axis so the loops vectorise. A non-finite point gets index 0 and counts as
// outside. `flat`, `fin` and `ins` are scratch of n elements.
inline void voxel_row(const float* o, const float* d, const float* t, int64_t n,
                      const float* lo, float invf, const float* hi, float fy, float fz,
                      float* flat, char* fin, char* ins, int64_t* ix, bool* in) {
  for (int c = 0; c < 3; ++c) {
    const float oc = o[c], dc = d[c], lc = lo[c], hc = hi[c];
#pragma omp simd
    for (int64_t j = 0; j < n; ++j) {
      const float step = dc * t[j];
      const float p = oc + step;
      float q = std::floor((p - lc) * invf);
      const bool f = std::isfinite(q);
      const bool inside = (q >= 0.0f) && (q < hc);
      q = q < 0.0f ? 0.0f : q;
      q = q > hc - 1.0f ? hc - 1.0f : q;
      flat[j] = c == 0 ? q : (c == 1 ? flat[j] * fy + q : flat[j] * fz + q);
      fin[j] = c == 0 ? f : (fin[j] && f);
      ins[j] = c == 0 ? inside : (ins[j] && inside);
    }
  }
  for (int64_t j = 0; j < n; ++j) {
    ix[j] = fin[j] ? static_cast<int64_t>(flat[j]) : 0;
    in[j] = fin[j] && ins[j];
  }
}

// Flat voxel index of the points o + d * t along rays (VoxelIndexer.ray_index): (R, K) int64
// indices clamped into the grid and whether each point lies inside. The torch path builds the
// (R, K, 3) points and runs ten element-wise passes over them; this is one pass with the same
// float32 operations in the same order (p = o + d * t; floor((p - lo) * inv); the flat index
// in float32, exact below 2^24 cells), so the results are bit-identical. A non-finite point
// gets index 0 and counts as outside.
std::tuple<at::Tensor, at::Tensor> ray_index(const at::Tensor& o, const at::Tensor& d,
                                             const at::Tensor& t, const at::Tensor& lo,
                                             double inv, int64_t sx, int64_t sy, int64_t sz) {
  check_cpu_f32(o, "origins");
  check_cpu_f32(d, "directions");
  check_cpu_f32(t, "t");
  check_cpu_f32(lo, "bounds_min");
  TORCH_CHECK(o.dim() == 2 && o.size(1) == 3 && d.sizes() == o.sizes(),
              "origins and directions must be (R, 3)");
  TORCH_CHECK(t.dim() == 2 && t.size(0) == o.size(0), "t must be (R, K)");
  TORCH_CHECK(lo.numel() == 3, "bounds_min must have 3 elements");
  TORCH_CHECK(sx > 0 && sy > 0 && sz > 0 && sx * sy * sz < (int64_t(1) << 24),
              "grid shape must be positive with fewer than 2^24 cells");
  const int64_t r = o.size(0), k = t.size(1);
  auto idx = at::empty({r, k}, o.options().dtype(at::kLong));
  auto inside = at::empty({r, k}, o.options().dtype(at::kBool));
  const float *po = o.data_ptr<float>(), *pd = d.data_ptr<float>(), *pt = t.data_ptr<float>();
  const float* plo = lo.data_ptr<float>();
  int64_t* pi = idx.data_ptr<int64_t>();
  bool* pin = inside.data_ptr<bool>();
  const float invf = static_cast<float>(inv);
  const float hi[3] = {static_cast<float>(sx), static_cast<float>(sy), static_cast<float>(sz)};
  const float fy = static_cast<float>(sy), fz = static_cast<float>(sz);
  at::parallel_for(0, r, 64, [&](int64_t begin, int64_t end) {
    std::vector<float> flat(k);
    std::vector<char> fin(k), ins(k);
    for (int64_t i = begin; i < end; ++i) {
      voxel_row(po + 3 * i, pd + 3 * i, pt + i * k, k, plo, invf, hi, fy, fz, flat.data(),
                fin.data(), ins.data(), pi + i * k, pin + i * k);
    }
  });
  return {idx, inside};
}


// Per-ray sums of the weighted heads of K samples (rendering._accumulate_heads): colour
// sum w c, its second moment sum (w c) c and class probabilities sum w p, into (R, 3), (R, 3)
// and (R, C). The torch path takes three products and three index_add_ passes; this is one.
// Each ray's samples are added in their order in the inputs with the same float32 products
// (w * c, then * c; w * p), so the sums are bit-identical. Threads own ranges of rays and
// each scans all K samples, so the order per ray never depends on the thread count.
std::tuple<at::Tensor, at::Tensor, at::Tensor> accumulate_heads(
    const at::Tensor& ri, const at::Tensor& w, const at::Tensor& rgb, const at::Tensor& probs,
    int64_t n_rays) {
  TORCH_CHECK(ri.device().is_cpu() && ri.dtype() == at::kLong && ri.is_contiguous() &&
                  ri.dim() == 1, "ray index must be a contiguous int64 (K,) CPU tensor");
  check_cpu_f32(w, "weights");
  check_cpu_f32(rgb, "rgb");
  check_cpu_f32(probs, "probs");
  const int64_t k = ri.size(0);
  TORCH_CHECK(w.dim() == 1 && w.size(0) == k, "weights must be (K,)");
  TORCH_CHECK(rgb.dim() == 2 && rgb.size(0) == k && rgb.size(1) == 3, "rgb must be (K, 3)");
  TORCH_CHECK(probs.dim() == 2 && probs.size(0) == k && probs.size(1) > 0,
              "probs must be (K, C)");
  TORCH_CHECK(n_rays >= 0, "n_rays must be >= 0");
  const int64_t c = probs.size(1);
  auto color = at::zeros({n_rays, 3}, rgb.options());
  auto color2 = at::zeros({n_rays, 3}, rgb.options());
  auto acc = at::zeros({n_rays, c}, rgb.options());
  const int64_t* pr = ri.data_ptr<int64_t>();
  for (int64_t i = 0; i < k; ++i) {
    TORCH_CHECK(pr[i] >= 0 && pr[i] < n_rays, "ray index out of range");
  }
  const float *pw = w.data_ptr<float>(), *pc = rgb.data_ptr<float>();
  const float* pp = probs.data_ptr<float>();
  float *oc = color.data_ptr<float>(), *oc2 = color2.data_ptr<float>();
  float* oa = acc.data_ptr<float>();
  at::parallel_for(0, n_rays, 512, [&](int64_t begin, int64_t end) {
    for (int64_t i = 0; i < k; ++i) {
      const int64_t r = pr[i];
      if (r < begin || r >= end) continue;
      const float wi = pw[i];
      for (int a = 0; a < 3; ++a) {
        const float wc = wi * pc[3 * i + a];
        oc[3 * r + a] += wc;
        oc2[3 * r + a] += wc * pc[3 * i + a];
      }
      const float* pi = pp + c * i;
      float* ar = oa + c * r;
      for (int64_t j = 0; j < c; ++j) ar[j] += wi * pi[j];
    }
  });
  return {color, color2, acc};
}

// Active length of each of a ray's m segments and its running sum (rendering.sample_rays):
// a segment is occupied when either end point's voxel is (ix, in: the m + 1 end points), or
// `inc`, never when `exc` (null: none), and only with a positive length; with
// `transmittance` it also needs the grid's optical depth before it below `limit`. The running
// sums are in double, rounded per element, as torch's CPU cumsum does, and skip exact zeros
// (adding +0.0 changes no sum; most segments are empty).
inline void active_segments(const int64_t* ix, const bool* in, const float* len,
                            const bool* binary, const float* density, const bool* inc,
                            const bool* exc, int64_t m, bool transmittance, float limit,
                            float* cum, float* act) {
  double tau_run = 0.0, run = 0.0;
  bool occ_prev = binary[ix[0]] && in[0];
  float dens_prev = (transmittance && occ_prev) ? density[ix[0]] : 0.0f;
  for (int64_t j = 0; j < m; ++j) {
    const bool occ_next = binary[ix[j + 1]] && in[j + 1];
    const float dens_next = (transmittance && occ_next) ? density[ix[j + 1]] : 0.0f;
    bool occ = occ_prev || occ_next;
    if (inc) occ = occ || inc[j];
    if (exc) occ = occ && !exc[j];
    occ = occ && (len[j] > 0.0f);
    bool active = occ;
    if (transmittance) {
      const float tau = (dens_prev > dens_next ? dens_prev : dens_next) * len[j];
      if (tau != 0.0f) tau_run += static_cast<double>(tau);
      const float before = static_cast<float>(tau_run) - tau;
      active = occ && (before < limit);
    }
    act[j] = active ? len[j] : 0.0f;
    if (act[j] != 0.0f) run += static_cast<double>(act[j]);
    cum[j] = static_cast<float>(run);
    occ_prev = occ_next;
    dens_prev = dens_next;
  }
}

// n samples at the midpoints of equal steps of a ray's active length (at least min_step),
// mapped back to distances; past the active length padding (t = t0, delta = 0, invalid).
// searchsorted(cum, s, right=True) is a forward walk: the s increase.
inline void place_samples(const float* cum, const float* act, const float* seg_lo, int64_t m,
                          int64_t n, float min_step, float t0, float* t, float* delta,
                          bool* valid) {
  const float total = cum[m - 1];
  float step = total / static_cast<float>(n);
  step = step < min_step ? min_step : step;
  int64_t p = 0;
  for (int64_t k = 0; k < n; ++k) {
    const float s = (static_cast<float>(k) + 0.5f) * step;
    const bool v = s < total;
    while (p < m && cum[p] <= s) ++p;
    const int64_t j = p < m - 1 ? p : m - 1;
    const float start = cum[j] - act[j];
    const float tv = seg_lo[j] + (s - start);
    t[k] = v ? tv : t0;
    delta[k] = v ? step : 0.0f;
    valid[k] = v;
  }
}

inline void pad_samples(int64_t n, float t0, float* t, float* delta, bool* valid) {
  for (int64_t k = 0; k < n; ++k) {
    t[k] = t0;
    delta[k] = 0.0f;
    valid[k] = false;
  }
}

void check_mask(const at::Tensor& t, const char* name, int64_t n) {
  TORCH_CHECK(t.device().is_cpu() && t.dtype() == at::kBool && t.is_contiguous(), name,
              " must be a contiguous bool CPU tensor");
  TORCH_CHECK(t.size(-1) == n, name, " has ", t.size(-1), " voxels, expected ", n);
}

// Deterministic sample placement along marched rays (rendering.sample_rays without jitter):
// per ray, active_segments then place_samples. The torch path takes some twenty passes over
// (R, M) tensors; this is one pass per ray with the same float32 operations, so t, delta and
// valid are bit-identical.
std::tuple<at::Tensor, at::Tensor, at::Tensor> sample_march(
    const at::Tensor& t0, const at::Tensor& seg_lo, const at::Tensor& seg_len,
    const at::Tensor& idx, const at::Tensor& inside, const at::Tensor& binary,
    const at::Tensor& density, const at::Tensor& include, const at::Tensor& exclude,
    int64_t n_samples, double min_step, bool transmittance, double tau_limit) {
  check_cpu_f32(t0, "t0");
  check_cpu_f32(seg_lo, "seg_lo");
  check_cpu_f32(seg_len, "seg_len");
  const int64_t r = seg_lo.size(0), m = seg_lo.size(1);
  TORCH_CHECK(seg_lo.dim() == 2 && m > 0 && seg_len.sizes() == seg_lo.sizes() &&
                  t0.dim() == 1 && t0.size(0) == r, "t0 (R,), seg_lo and seg_len (R, M)");
  TORCH_CHECK(idx.device().is_cpu() && idx.dtype() == at::kLong && idx.is_contiguous() &&
                  idx.dim() == 2 && idx.size(0) == r && idx.size(1) == m + 1,
              "idx must be a contiguous int64 (R, M + 1) CPU tensor");
  TORCH_CHECK(inside.device().is_cpu() && inside.dtype() == at::kBool &&
                  inside.is_contiguous() && inside.sizes() == idx.sizes(),
              "inside must be a contiguous bool (R, M + 1) CPU tensor");
  TORCH_CHECK(binary.dim() == 1, "binary must be (N,)");
  const int64_t n_cells = binary.size(0);
  check_mask(binary, "binary", n_cells);
  if (transmittance) {
    check_cpu_f32(density, "density");
    TORCH_CHECK(density.dim() == 1 && density.size(0) == n_cells, "density must be (N,)");
  }
  for (const at::Tensor* mk : {&include, &exclude}) {
    TORCH_CHECK(mk->numel() == 0 || (mk->device().is_cpu() && mk->dtype() == at::kBool &&
                                     mk->is_contiguous() && mk->sizes() == seg_lo.sizes()),
                "include and exclude must be empty or contiguous bool (R, M) tensors");
  }
  TORCH_CHECK(n_samples > 0, "n_samples must be > 0");
  const int64_t* pidx = idx.data_ptr<int64_t>();
  std::atomic<bool> bad_index{false};
  auto t = at::empty({r, n_samples}, seg_lo.options());
  auto delta = at::empty({r, n_samples}, seg_lo.options());
  auto valid = at::empty({r, n_samples}, inside.options());
  const float *pt0 = t0.data_ptr<float>(), *plo = seg_lo.data_ptr<float>();
  const float* plen = seg_len.data_ptr<float>();
  const bool *pin = inside.data_ptr<bool>(), *pbin = binary.data_ptr<bool>();
  const float* pden = transmittance ? density.data_ptr<float>() : nullptr;
  const bool* pinc = include.numel() ? include.data_ptr<bool>() : nullptr;
  const bool* pexc = exclude.numel() ? exclude.data_ptr<bool>() : nullptr;
  float *pt = t.data_ptr<float>(), *pd = delta.data_ptr<float>();
  bool* pv = valid.data_ptr<bool>();
  const float limit = static_cast<float>(tau_limit), min_f = static_cast<float>(min_step);
  at::parallel_for(0, r, 256, [&](int64_t begin, int64_t end) {
    std::vector<float> cum(m), act(m);
    for (int64_t i = begin; i < end; ++i) {
      const int64_t* ix = pidx + i * (m + 1);
      const int64_t o = i * n_samples;
      bool bad = false;
      for (int64_t j = 0; j <= m; ++j) bad = bad || ix[j] < 0 || ix[j] >= n_cells;
      if (bad) {  // reported after the loop
        bad_index.store(true);
        pad_samples(n_samples, pt0[i], pt + o, pd + o, pv + o);
        continue;
      }
      active_segments(ix, pin + i * (m + 1), plen + i * m, pbin, pden,
                      pinc ? pinc + i * m : nullptr, pexc ? pexc + i * m : nullptr, m,
                      transmittance, limit, cum.data(), act.data());
      place_samples(cum.data(), act.data(), plo + i * m, m, n_samples, min_f, pt0[i], pt + o,
                    pd + o, pv + o);
    }
  });
  TORCH_CHECK(!bad_index.load(), "voxel index out of range");
  return {t, delta, valid};
}

// The planning renders' march, unknown-space priors and sample placement for every member in
// one pass per ray, without the (R, M) march tensors (Ensemble.render_views with
// unknown_space 'prior' where every member's prior is transparent or solid). Per ray: the
// half-voxel segments from t0 (edges t0 + j * cs, clipped to t1: march_rays), the voxel of
// each end point (ray_index's arithmetic), the never-observed segments (unknown_segments),
// the first of them (the solid prior's wall: solid_prior), then per member the segments to
// exclude (unknown ones; for a solid member also all from the wall on), active_segments and
// place_samples. The same float32 operations as the torch path, so the samples and the wall
// are bit-identical to march_rays + unknown_segments + solid_prior + sample_rays.
// Returns t, delta, valid (K, R, S) and the wall distance (R,) (inf: no unknown segment).
std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor> march_sample(
    const at::Tensor& o, const at::Tensor& d, const at::Tensor& t0, const at::Tensor& t1,
    const at::Tensor& lo, double inv, int64_t sx, int64_t sy, int64_t sz, double half_voxel,
    int64_t m, const at::Tensor& observed, const at::Tensor& binaries,
    const at::Tensor& densities, const at::Tensor& solid, int64_t n_samples, double min_step,
    bool transmittance, double tau_limit) {
  check_cpu_f32(o, "origins");
  check_cpu_f32(d, "directions");
  check_cpu_f32(t0, "t0");
  check_cpu_f32(t1, "t1");
  check_cpu_f32(lo, "bounds_min");
  const int64_t r = o.size(0);
  TORCH_CHECK(o.dim() == 2 && o.size(1) == 3 && d.sizes() == o.sizes(),
              "origins and directions must be (R, 3)");
  TORCH_CHECK(t0.dim() == 1 && t0.size(0) == r && t1.sizes() == t0.sizes(), "t0, t1 (R,)");
  TORCH_CHECK(lo.numel() == 3, "bounds_min must have 3 elements");
  TORCH_CHECK(sx > 0 && sy > 0 && sz > 0 && sx * sy * sz < (int64_t(1) << 24),
              "grid shape must be positive with fewer than 2^24 cells");
  TORCH_CHECK(m > 0 && n_samples > 0, "m and n_samples must be > 0");
  const int64_t n_cells = sx * sy * sz;
  check_mask(observed, "observed", n_cells);
  check_mask(binaries, "binaries", n_cells);
  TORCH_CHECK(observed.dim() == 1 && binaries.dim() == 2, "observed (N,), binaries (K, N)");
  const int64_t nk = binaries.size(0);
  TORCH_CHECK(solid.device().is_cpu() && solid.dtype() == at::kBool && solid.is_contiguous() &&
                  solid.dim() == 1 && solid.size(0) == nk, "solid must be a bool (K,) tensor");
  if (transmittance) {
    check_cpu_f32(densities, "densities");
    TORCH_CHECK(densities.dim() == 2 && densities.size(0) == nk &&
                    densities.size(1) == n_cells, "densities must be (K, N)");
  }
  auto t = at::empty({nk, r, n_samples}, o.options());
  auto delta = at::empty({nk, r, n_samples}, o.options());
  auto valid = at::empty({nk, r, n_samples}, o.options().dtype(at::kBool));
  auto wall = at::empty({r}, o.options());
  const float *po = o.data_ptr<float>(), *pd = d.data_ptr<float>();
  const float *pt0 = t0.data_ptr<float>(), *pt1 = t1.data_ptr<float>();
  const float* plo = lo.data_ptr<float>();
  const bool *pobs = observed.data_ptr<bool>(), *pbin = binaries.data_ptr<bool>();
  const bool* psolid = solid.data_ptr<bool>();
  const float* pden = transmittance ? densities.data_ptr<float>() : nullptr;
  float *pt = t.data_ptr<float>(), *pdl = delta.data_ptr<float>(), *pw = wall.data_ptr<float>();
  bool* pv = valid.data_ptr<bool>();
  const float invf = static_cast<float>(inv), cs = static_cast<float>(half_voxel);
  const float hi[3] = {static_cast<float>(sx), static_cast<float>(sy), static_cast<float>(sz)};
  const float fy = static_cast<float>(sy), fz = static_cast<float>(sz);
  const float limit = static_cast<float>(tau_limit), min_f = static_cast<float>(min_step);
  const float inf = std::numeric_limits<float>::infinity();
  at::parallel_for(0, r, 128, [&](int64_t begin, int64_t end) {
    std::vector<int64_t> ix(m + 1);
    std::vector<char> in(m + 1), unknown(m), exc(m);
    std::vector<float> edge(m + 1), tend(m + 1), flat(m + 1), seg_len(m), cum(m), act(m);
    std::vector<char> fin(m + 1), ins(m + 1);
    for (int64_t i = begin; i < end; ++i) {
      const float* oi = po + 3 * i;
      const float* di = pd + 3 * i;
      const float a = pt0[i], b = pt1[i];
      // End points of the segments (clipped to t1: torch.minimum(edges, t1)), their voxels
#pragma omp simd
      for (int64_t j = 0; j <= m; ++j) {
        const float e = a + static_cast<float>(j) * cs;
        edge[j] = e;
        tend[j] = e < b ? e : b;
      }
      voxel_row(oi, di, tend.data(), m + 1, plo, invf, hi, fy, fz, flat.data(), fin.data(),
                ins.data(), ix.data(), reinterpret_cast<bool*>(in.data()));
      float w = inf;
      for (int64_t j = 0; j < m; ++j) {
        const float next = edge[j + 1] < b ? edge[j + 1] : b;
        float len = next - edge[j];
        len = len < 0.0f ? 0.0f : len;
        seg_len[j] = len;
        unknown[j] = !pobs[ix[j]] && in[j] && (len > 0.0f);
        if (unknown[j] && w == inf) w = edge[j];
      }
      pw[i] = w;
      for (int64_t k = 0; k < nk; ++k) {
        for (int64_t j = 0; j < m; ++j) {
          exc[j] = unknown[j] || (psolid[k] && edge[j] >= w);
        }
        const int64_t off = (k * r + i) * n_samples;
        active_segments(ix.data(), reinterpret_cast<const bool*>(in.data()), seg_len.data(),
                        pbin + k * n_cells, pden ? pden + k * n_cells : nullptr, nullptr,
                        reinterpret_cast<const bool*>(exc.data()), m, transmittance, limit,
                        cum.data(), act.data());
        place_samples(cum.data(), act.data(), edge.data(), m, n_samples, min_f, a, pt + off,
                      pdl + off, pv + off);
      }
    }
  });
  return {t, delta, valid, wall};
}

}  // namespace

TORCH_LIBRARY(ap_hashgrid, lib) {
  lib.def("encode(Tensor x, Tensor table, Tensor lo, Tensor ext, Tensor shift, Tensor scale, "
          "Tensor res, Tensor stride, Tensor dense, int table_size, bool save) "
          "-> (Tensor, Tensor, Tensor)");
  lib.def("scatter(Tensor(a!) grad_table, Tensor grad_out, Tensor idx, Tensor w, "
          "Tensor(b!) touched) -> ()");
  lib.def("sparse_adam(Tensor(a!) param, Tensor(b!) grad, Tensor(c!) exp_avg, "
          "Tensor(d!) exp_avg_sq, Tensor(e!) touched, float lr, float beta1, float beta2, "
          "float eps, float bias_correction1, float bias_correction2_sqrt) -> int");
  lib.def("ray_index(Tensor o, Tensor d, Tensor t, Tensor lo, float inv, int sx, int sy, "
          "int sz) -> (Tensor, Tensor)");
  lib.def("accumulate_heads(Tensor ri, Tensor w, Tensor rgb, Tensor probs, int n_rays) "
          "-> (Tensor, Tensor, Tensor)");
  lib.def("sample_march(Tensor t0, Tensor seg_lo, Tensor seg_len, Tensor idx, Tensor inside, "
          "Tensor binary, Tensor density, Tensor include, Tensor exclude, int n_samples, "
          "float min_step, bool transmittance, float tau_limit) -> (Tensor, Tensor, Tensor)");
  lib.def("march_sample(Tensor o, Tensor d, Tensor t0, Tensor t1, Tensor lo, float inv, "
          "int sx, int sy, int sz, float half_voxel, int m, Tensor observed, Tensor binaries, "
          "Tensor densities, Tensor solid, int n_samples, float min_step, bool transmittance, "
          "float tau_limit) -> (Tensor, Tensor, Tensor, Tensor)");
}

TORCH_LIBRARY_IMPL(ap_hashgrid, CPU, lib) {
  lib.impl("encode", &encode);
  lib.impl("scatter", &scatter);
  lib.impl("sparse_adam", &sparse_adam);
  lib.impl("ray_index", &ray_index);
  lib.impl("accumulate_heads", &accumulate_heads);
  lib.impl("sample_march", &sample_march);
  lib.impl("march_sample", &march_sample);
}
