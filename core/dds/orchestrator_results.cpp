// Orchestrator: what it has collected, for the caller: scan assembly counts and missing tiles,
// assembled tiles for the stitcher, and telemetry. Discovery, jobs and the receive loop are in
// orchestrator.cpp.
#include "core/dds/orchestrator.hpp"

#include <stdexcept>

namespace stmarray::dds {

AssemblyCounts Orchestrator::scan_counts(const std::string& scan_job) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = scans_.find(scan_job);
  if (it == scans_.end() || !it->second.assembler)
    throw std::out_of_range("scan_counts: no tiles for job '" + scan_job + "'");
  return it->second.assembler->counts();
}

std::vector<TileKey> Orchestrator::missing_tiles(const std::string& scan_job) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = scans_.find(scan_job);
  if (it == scans_.end() || !it->second.assembler)
    throw std::out_of_range("missing_tiles: no tiles for job '" + scan_job + "'");
  return it->second.assembler->missing();
}

std::vector<stitch::Tile> Orchestrator::stitch_tiles(const std::string& scan_job) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = scans_.find(scan_job);
  if (it == scans_.end() || !it->second.assembler)
    throw std::out_of_range("stitch_tiles: no tiles for job '" + scan_job + "'");
  return it->second.assembler->stitch_tiles();
}

std::optional<AssembledTile> Orchestrator::tile(const std::string& scan_job, std::int32_t tip_id,
                                                int m) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = scans_.find(scan_job);
  if (it == scans_.end() || !it->second.assembler) return std::nullopt;
  const AssembledTile* t = it->second.assembler->find(tip_id, m);
  if (t == nullptr) return std::nullopt;
  return *t;
}

std::uint64_t Orchestrator::unexpected_lines() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return unexpected_lines_;
}

// --- telemetry ---------------------------------------------------------------------------------

std::optional<TelemetryMsg> Orchestrator::telemetry(const std::string& node_id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = telemetry_.find(node_id);
  if (it == telemetry_.end()) return std::nullopt;
  return it->second;
}

TelemetryStats Orchestrator::telemetry_stats(const std::string& node_id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = telemetry_stats_.find(node_id);
  return it == telemetry_stats_.end() ? TelemetryStats{} : it->second;
}

}  // namespace stmarray::dds
