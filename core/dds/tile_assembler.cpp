#include "core/dds/tile_assembler.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>

namespace stmarray::dds {
namespace {

io::Image nan_image(int rows, int cols) {
  return io::Image::Constant(rows, cols, std::numeric_limits<float>::quiet_NaN());
}

void init(TileImages& t, int rows, int cols) {
  t.topography_nm = t.current_A = t.didz_raw_A = t.didz_A_per_m = t.barrier_eV =
      nan_image(rows, cols);
}

void reset(AssembledTile& t, int lines, int pixels) {
  init(t.forward, lines, pixels);
  init(t.backward, lines, pixels);
  t.have_forward.assign(static_cast<std::size_t>(lines), 0);
  t.have_backward.assign(static_cast<std::size_t>(lines), 0);
  t.forward_lines = t.backward_lines = 0;
  t.duplicates = 0;
  t.have_origin = false;
  t.nominal_origin_nm.setZero();
  t.start_time_s = 0.0;
}

void put(io::Image& img, int row, const std::vector<float>& v) {
  if (v.empty()) return;
  img.row(row) = Eigen::Map<const Eigen::Array<float, 1, Eigen::Dynamic>>(
      v.data(), static_cast<Eigen::Index>(v.size()));
}

}  // namespace

void ScanLayout::validate() const {
  if (job_id.empty()) throw std::invalid_argument("ScanLayout.job_id must not be empty");
  if (tip_ids.empty()) throw std::invalid_argument("ScanLayout.tip_ids must not be empty");
  if (n_tiles < 1 || pixels < 1 || lines < 1)
    throw std::invalid_argument("ScanLayout: n_tiles, pixels and lines must be >= 1, got " +
                                std::to_string(n_tiles) + ", " + std::to_string(pixels) + ", " +
                                std::to_string(lines));
  if (!(pixel_nm > 0.0 && std::isfinite(pixel_nm)))
    throw std::invalid_argument("ScanLayout.pixel_nm must be finite and > 0");
}

TileAssembler::TileAssembler(const ScanLayout& layout) : layout_(layout) {
  layout_.validate();
  for (std::size_t i = 0; i < layout_.tip_ids.size(); ++i) {
    if (!tip_index_.emplace(layout_.tip_ids[i], static_cast<int>(i)).second)
      throw std::invalid_argument("ScanLayout: tip " + std::to_string(layout_.tip_ids[i]) +
                                  " is listed twice");
  }
  tiles_.resize(layout_.tip_ids.size() * static_cast<std::size_t>(layout_.n_tiles));
  for (std::size_t i = 0; i < layout_.tip_ids.size(); ++i) {
    for (int m = 0; m < layout_.n_tiles; ++m) {
      AssembledTile& t = tiles_[i * layout_.n_tiles + m];
      t.tip_id = layout_.tip_ids[i];
      t.tile = m;
      const int tx = layout_.tiles_x > 0 ? layout_.tiles_x : layout_.n_tiles;
      t.tile_x = m % tx;
      t.tile_y = m / tx;
      t.pixel_nm = layout_.pixel_nm;
      t.owner_job = layout_.job_id;
      reset(t, layout_.lines, layout_.pixels);
    }
  }
  counts_.total_tiles = static_cast<int>(tiles_.size());
  counts_.lines_expected = 2ull * layout_.lines * tiles_.size();
}

AssembledTile& TileAssembler::slot(std::int32_t tip_id, int tile) {
  const int i = tip_index_.at(tip_id);
  return tiles_[static_cast<std::size_t>(i) * layout_.n_tiles + tile];
}

const AssembledTile* TileAssembler::find(std::int32_t tip_id, int tile) const {
  auto it = tip_index_.find(tip_id);
  if (it == tip_index_.end() || tile < 0 || tile >= layout_.n_tiles) return nullptr;
  return &tiles_[static_cast<std::size_t>(it->second) * layout_.n_tiles + tile];
}

LineVerdict TileAssembler::add(const ScanLineMsg& line) {
  const int tile = static_cast<int>(line.tile);
  const bool shape_ok = static_cast<int>(line.pixels) == layout_.pixels &&
                        static_cast<int>(line.line) < layout_.lines && line.tile < 1u << 30;
  if (!shape_ok || find(line.tip_id, tile) == nullptr) {
    ++counts_.unexpected;
    return LineVerdict::unexpected;
  }
  AssembledTile& t = slot(line.tip_id, tile);
  if (line.job_id != t.owner_job) {
    ++counts_.stale;
    return LineVerdict::stale;
  }
  const bool fwd = line.direction == ScanDirection::forward;
  auto& have = fwd ? t.have_forward : t.have_backward;
  const int r = static_cast<int>(line.line);
  if (have[static_cast<std::size_t>(r)]) {
    ++t.duplicates;
    ++counts_.duplicates;
    return LineVerdict::duplicate;
  }
  const bool was_complete = delivered(t);
  have[static_cast<std::size_t>(r)] = 1;
  (fwd ? t.forward_lines : t.backward_lines) += 1;
  TileImages& img = fwd ? t.forward : t.backward;
  put(img.topography_nm, r, line.topography_nm);
  put(img.current_A, r, line.current_A);
  put(img.didz_raw_A, r, line.didz_raw_A);
  put(img.didz_A_per_m, r, line.didz_A_per_m);
  put(img.barrier_eV, r, line.barrier_eV);
  if (fwd && r == 0) {
    t.have_origin = true;
    t.nominal_origin_nm = {line.x_start_nm, line.y_start_nm};
    t.start_time_s = line.start_time_s;
  }
  ++counts_.added;
  if (!was_complete && delivered(t)) ++counts_.complete_tiles;
  return LineVerdict::added;
}

void TileAssembler::reopen(const std::vector<TileKey>& keys, const std::string& job_id) {
  for (const TileKey& k : keys) {
    if (find(k.tip_id, k.tile) == nullptr) continue;
    AssembledTile& t = slot(k.tip_id, k.tile);
    if (delivered(t)) --counts_.complete_tiles;
    // Its lines are scanned again: count them once (a re-run of a tile with NaN pixels had
    // taken `added` past the lines expected).
    counts_.added -= static_cast<std::uint64_t>(t.forward_lines + t.backward_lines);
    reset(t, layout_.lines, layout_.pixels);
    t.owner_job = job_id;
  }
}

std::vector<TileKey> TileAssembler::missing() const {
  // Incomplete, or complete with pixels where the tip was not tracking (NaN): either way the
  // tile holds no image yet, and a re-run (reopen) scans it again. Tiles of withdrawn tips had
  // counted as delivered, so rescan_missing could never recover them.
  std::vector<TileKey> out;
  for (const auto& t : tiles_)
    if (!delivered(t)) out.push_back({t.tip_id, t.tile});
  return out;
}

bool TileAssembler::delivered(const AssembledTile& t) const {
  return t.complete(layout_.lines) && t.forward.topography_nm.allFinite() &&
         t.backward.topography_nm.allFinite();
}

AssemblyCounts TileAssembler::counts() const { return counts_; }

std::vector<stitch::Tile> TileAssembler::stitch_tiles() const {
  std::vector<stitch::Tile> out;
  for (const auto& t : tiles_) {
    // Incomplete tiles, and tiles with pixels where the tip was not tracking (NaN), are left out.
    if (!t.complete(layout_.lines) || !t.forward.topography_nm.allFinite()) continue;
    stitch::Tile s;
    s.height_nm = t.forward.topography_nm;
    s.pixel_nm = layout_.pixel_nm;
    s.nominal_origin_nm = t.nominal_origin_nm;
    s.tip = t.tip_id;
    s.id = t.tip_id * layout_.n_tiles + t.tile;
    s.channels["current_A"] = t.forward.current_A;
    s.channels["didz_A_per_m"] = t.forward.didz_A_per_m;
    out.push_back(std::move(s));
  }
  return out;
}

}  // namespace stmarray::dds
