#include "core/stitch/blend.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <thread>

#include "core/stitch/interpolation.hpp"

namespace stmarray::stitch {

namespace {

// Rounding slack, px: a tile's last pixel centre lands on (n − 1)·pixel only up to a few ulps
// of its coordinates (30·0.1/0.1 = 29.999…), and flooring that, or testing u ≤ n − 1 strictly,
// would drop the tile's last row or column. 1e-6 px is far above the rounding of coordinates
// up to 10⁶ px and far below any position that means something.
constexpr double kEdgeSlackPx = 1e-6;

// A sample's weight from the share of its bilinear support that has data: 1 with all of it,
// falling to 0 at half, so a sample nearer to a pixel without data than to one with data is
// never taken from its neighbours (that would extend a line across a lost one), and no weight
// jumps where data ends (no seam where another tile takes over).
float data_weight(float share) noexcept { return std::clamp(2.f * share - 1.f, 0.f, 1.f); }

struct Placed {
  int c0, r0, c1, r1;                 // mosaic pixel bounding box (inclusive)
  Eigen::Matrix2d inv;                // mosaic nm → tile px (linear part)
  Eigen::Vector2d t;                  // translation nm
  double xc, yc, px;                  // tile centre (px), tile pixel size
  std::vector<const Image*> channel;  // per blended channel
};

}  // namespace

Mosaic blend_mosaic(const std::vector<Tile>& tiles, const std::vector<TileTransform>& tr,
                    const BlendOptions& opt) {
  if (tiles.size() != tr.size())
    throw std::invalid_argument("blend_mosaic: one transform per tile");
  Mosaic m;
  if (tiles.empty()) return m;
  double px = opt.pixel_nm;
  if (px <= 0) {
    px = 0;
    for (const Tile& t : tiles) px += t.pixel_nm;
    px /= tiles.size();
  }
  m.pixel_nm = px;
  // channels present in every tile
  std::vector<std::string> names;
  for (const auto& [name, im] : tiles.front().channels) {
    bool all = true;
    for (const Tile& t : tiles) all = all && t.channels.count(name);
    if (all) names.push_back(name);
  }
  // mosaic extent from every tile's transformed corners
  double lo_x = 1e300, lo_y = 1e300, hi_x = -1e300, hi_y = -1e300;
  int min_side = 1 << 30;
  for (std::size_t k = 0; k < tiles.size(); ++k) {
    const double w = tiles[k].height_nm.cols() - 1.0, h = tiles[k].height_nm.rows() - 1.0;
    min_side = std::min<int>(min_side, static_cast<int>(std::min(w, h)) + 1);
    for (double y : {0.0, h})
      for (double x : {0.0, w}) {
        const Eigen::Vector2d p = tr[k].to_mosaic(Eigen::Vector2d(x, y), tiles[k].pixel_nm);
        lo_x = std::min(lo_x, p.x());
        hi_x = std::max(hi_x, p.x());
        lo_y = std::min(lo_y, p.y());
        hi_y = std::max(hi_y, p.y());
      }
  }
  m.origin_nm = Eigen::Vector2d(lo_x, lo_y);
  const long cols = static_cast<long>(std::floor((hi_x - lo_x) / px + kEdgeSlackPx)) + 1;
  const long rows = static_cast<long>(std::floor((hi_y - lo_y) / px + kEdgeSlackPx)) + 1;
  if (cols * rows > (1L << 28))
    throw std::invalid_argument("blend_mosaic: mosaic of " + std::to_string(cols) + "x" +
                                std::to_string(rows) + " pixels is too large; raise pixel_nm");
  const double F = opt.feather_px > 0 ? opt.feather_px : std::max(1.0, 0.25 * min_side);

  std::vector<Placed> placed(tiles.size());
  for (std::size_t k = 0; k < tiles.size(); ++k) {
    const Tile& t = tiles[k];
    Placed& p = placed[k];
    const double a = tr[k].scale * std::cos(tr[k].rotation_rad);
    const double b = tr[k].scale * std::sin(tr[k].rotation_rad);
    Eigen::Matrix2d fwd;
    fwd << a, -b, b, a;
    p.inv = fwd.inverse() / t.pixel_nm;
    p.t = tr[k].translation_nm;
    p.px = t.pixel_nm;
    p.xc = 0.5 * (t.height_nm.cols() - 1);
    p.yc = 0.5 * (t.height_nm.rows() - 1);
    double bx0 = 1e300, by0 = 1e300, bx1 = -1e300, by1 = -1e300;
    for (double y : {0.0, t.height_nm.rows() - 1.0})
      for (double x : {0.0, t.height_nm.cols() - 1.0}) {
        const Eigen::Vector2d q =
            (tr[k].to_mosaic(Eigen::Vector2d(x, y), t.pixel_nm) - m.origin_nm) / px;
        bx0 = std::min(bx0, q.x());
        bx1 = std::max(bx1, q.x());
        by0 = std::min(by0, q.y());
        by1 = std::max(by1, q.y());
      }
    p.c0 = std::max(0, static_cast<int>(std::floor(bx0)));
    p.r0 = std::max(0, static_cast<int>(std::floor(by0)));
    p.c1 = std::min<int>(static_cast<int>(cols) - 1, static_cast<int>(std::ceil(bx1)));
    p.r1 = std::min<int>(static_cast<int>(rows) - 1, static_cast<int>(std::ceil(by1)));
    for (const std::string& name : names) p.channel.push_back(&t.channels.at(name));
  }

  m.height_nm = Image::Zero(rows, cols);
  m.weight = Image::Zero(rows, cols);
  std::vector<Image*> ch_out;
  // a channel's own weights: a channel sample without data (NaN) counts for that channel only
  std::vector<Image> ch_weight(names.size(), Image::Zero(rows, cols));
  for (const std::string& name : names) {
    m.channels[name] = Image::Zero(rows, cols);
    ch_out.push_back(&m.channels[name]);
  }

  auto band = [&](int row_begin, int row_end) {
    for (std::size_t k = 0; k < tiles.size(); ++k) {
      const Placed& p = placed[k];
      const Tile& t = tiles[k];
      const TileTransform& tk = tr[k];
      const int r_lo = std::max(row_begin, p.r0), r_hi = std::min(row_end - 1, p.r1);
      const double wmax_x = t.height_nm.cols() - 1.0, wmax_y = t.height_nm.rows() - 1.0;
      // u = inv·(origin + (c, r)·px − T) is affine in c: step along the row incrementally
      const Eigen::Vector2d du = p.inv.col(0) * px;
      const float inv_f = static_cast<float>(1.0 / F);
      const float z0 = static_cast<float>(tk.z_offset_nm);
      const float sx = static_cast<float>(tk.slope_x * p.px),
                  sy = static_cast<float>(tk.slope_y * p.px);
      for (int r = r_lo; r <= r_hi; ++r) {
        const Eigen::Vector2d u0 = p.inv * (m.origin_nm + Eigen::Vector2d(p.c0, r) * px - p.t);
        float* out_h = m.height_nm.data() + static_cast<Eigen::Index>(r) * cols;
        float* out_w = m.weight.data() + static_cast<Eigen::Index>(r) * cols;
        for (int c = p.c0; c <= p.c1; ++c) {
          double ux = u0.x() + (c - p.c0) * du.x(), uy = u0.y() + (c - p.c0) * du.y();
          if (ux < -kEdgeSlackPx || uy < -kEdgeSlackPx || ux > wmax_x + kEdgeSlackPx ||
              uy > wmax_y + kEdgeSlackPx)
            continue;
          ux = std::clamp(ux, 0.0, wmax_x);  // within the slack: the edge pixel itself
          uy = std::clamp(uy, 0.0, wmax_y);
          float share;  // of the height's support that has data
          const float z = sample_with_data(t.height_nm, ux, uy, share);
          const float have = data_weight(share);
          if (have <= 0.f) continue;
          const float dx = static_cast<float>(std::min(ux, wmax_x - ux) + 0.5);
          const float dy = static_cast<float>(std::min(uy, wmax_y - uy) + 0.5);
          const float w = have * std::min(1.f, dx * inv_f) * std::min(1.f, dy * inv_f);
          const float lev =
              z0 + sx * static_cast<float>(ux - p.xc) + sy * static_cast<float>(uy - p.yc);
          out_h[c] += w * (z - lev);
          out_w[c] += w;
          for (std::size_t n = 0; n < ch_out.size(); ++n) {
            float ch_share;
            const float v = sample_with_data(*p.channel[n], ux, uy, ch_share);
            const float ch_have = data_weight(ch_share);
            if (ch_have <= 0.f) continue;
            (*ch_out[n])(r, c) += w * ch_have * v;
            ch_weight[n](r, c) += w * ch_have;
          }
        }
      }
    }
    for (int r = row_begin; r < row_end; ++r)
      for (long c = 0; c < cols; ++c) {
        const float w = m.weight(r, c);
        if (w > 0) {
          m.height_nm(r, c) /= w;
          for (std::size_t n = 0; n < ch_out.size(); ++n) {
            const float wc = ch_weight[n](r, c);
            (*ch_out[n])(r, c) =
                wc > 0 ? (*ch_out[n])(r, c) / wc : std::numeric_limits<float>::quiet_NaN();
          }
        }
      }
  };
  int threads =
      opt.threads > 0
          ? opt.threads
          : static_cast<int>(std::min(2u, std::max(1u, std::thread::hardware_concurrency())));
  threads = std::max(1, std::min<int>(threads, static_cast<int>(rows)));
  std::vector<std::thread> pool;
  const int per = static_cast<int>((rows + threads - 1) / threads);
  for (int w = 1; w < threads; ++w)
    pool.emplace_back(band, w * per, std::min<int>(static_cast<int>(rows), (w + 1) * per));
  band(0, std::min<int>(static_cast<int>(rows), per));
  for (auto& th : pool) th.join();
  return m;
}

}  // namespace stmarray::stitch
