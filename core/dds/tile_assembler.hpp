#pragma once
// Assembles the ScanLines of one scan job into per-tip tiles as they arrive, exactly once.
//
//   ScanLine (job, tip_id, tile, line, direction, channels) ──add()──► tile (tip_id, tile):
//       row `line` of the forward or backward images of every channel it carries
//
// A tile is owned by one job: the scan job, or the re-run that reopened it (reopen()). A line is
//   added       its job owns the tile and its (line, direction) had not arrived: stored
//   duplicate   its key (job, tip, tile, line, direction) had already arrived: dropped, counted
//   stale       another job owns the tile (a re-run replaced it, or a re-run scanned a tile that
//               was already complete): dropped, counted
//   unexpected  tip or tile outside the layout, or a line of the wrong shape: dropped, counted
// A tile is complete when all `lines` rows arrived in both directions; missing() lists the rest,
// and the complete tiles holding pixels where the tip was not tracking (NaN).
// Geometry: nominal_origin_nm is the nominal centre of pixel (0, 0), (x_start_nm, y_start_nm) of
// line 0 (equal to scan::ScanTile::nominal_origin_nm of an in-process run). Images are
// io::Image (row = line, column = pixel), NaN where nothing arrived. Not thread-safe: the
// orchestrator serialises access.

#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "core/dds/messages.hpp"
#include "core/io/image.hpp"
#include "core/stitch/tile.hpp"

namespace stmarray::dds {

struct ScanLayout {
  std::string job_id;
  std::vector<std::int32_t> tip_ids;  // global ids of the target tips
  int n_tiles = 1;                    // per tip
  int tiles_x = 0;  // grid columns (tile m at (m % tiles_x, m / tiles_x)); 0 = n_tiles
  int pixels = 0;
  int lines = 0;
  double pixel_nm = 0.0;
  void validate() const;
};

struct TileImages {
  io::Image topography_nm, current_A, didz_raw_A, didz_A_per_m, barrier_eV;
};

struct AssembledTile {
  std::int32_t tip_id = 0;
  int tile = 0;
  int tile_x = 0, tile_y = 0;  // position in the tip's tile grid
  double pixel_nm = 0.0;
  std::string owner_job;  // the job whose lines fill it
  TileImages forward, backward;
  std::vector<std::uint8_t> have_forward, have_backward;  // per line
  int forward_lines = 0, backward_lines = 0;
  int duplicates = 0;
  bool have_origin = false;
  Eigen::Vector2d nominal_origin_nm{0.0, 0.0};
  double start_time_s = 0.0;  // engine time of line 0 forward
  bool complete(int lines) const noexcept {
    return forward_lines == lines && backward_lines == lines;
  }
};

enum class LineVerdict : std::uint8_t { added, duplicate, stale, unexpected };

struct TileKey {
  std::int32_t tip_id = 0;
  int tile = 0;
  bool operator==(const TileKey&) const = default;
  bool operator<(const TileKey& o) const noexcept {
    return tip_id != o.tip_id ? tip_id < o.tip_id : tile < o.tile;
  }
};

struct AssemblyCounts {
  std::uint64_t added = 0, duplicates = 0, stale = 0, unexpected = 0;
  int complete_tiles = 0, total_tiles = 0;  // complete: every line, no NaN pixel (not missing())
  std::uint64_t lines_expected = 0;  // 2 x lines x tiles x tips; a re-run's lines replace, not add
};

class TileAssembler {
 public:
  explicit TileAssembler(const ScanLayout& layout);

  LineVerdict add(const ScanLineMsg& line);
  // Clear these tiles and hand them to `job_id` (a re-run); unknown keys are ignored.
  void reopen(const std::vector<TileKey>& tiles, const std::string& job_id);

  const ScanLayout& layout() const noexcept { return layout_; }
  const AssembledTile* find(std::int32_t tip_id, int tile) const;
  std::vector<TileKey> missing() const;  // incomplete tiles and tiles with NaN pixels, ascending
  AssemblyCounts counts() const;
  // Complete tiles with finite heights as stitcher input: height = forward topography, channels
  // "current_A", "didz_A_per_m" (forward), tip = tip_id, id = tip_id * n_tiles + tile.
  std::vector<stitch::Tile> stitch_tiles() const;

 private:
  AssembledTile& slot(std::int32_t tip_id, int tile);
  // Complete, and no pixel where the tip was not tracking: what counts_.complete_tiles counts.
  bool delivered(const AssembledTile& t) const;
  ScanLayout layout_;
  std::map<std::int32_t, int> tip_index_;
  std::vector<AssembledTile> tiles_;  // [tip_index * n_tiles + tile]
  AssemblyCounts counts_;
};

}  // namespace stmarray::dds
