#include "core/stitch/sidecar.hpp"

#include "core/io/atomic_file.hpp"

namespace stmarray::stitch {

namespace {

io::Json vec2(const Eigen::Vector2d& v) {
  io::Json a = io::Json::array();
  a.push_back(v.x());
  a.push_back(v.y());
  return a;
}

}  // namespace

io::Json stitch_result_json(const StitchResult& r, const io::Json& scan_params,
                            const std::map<std::string, std::uint64_t>& seeds) {
  using io::Json;
  Json doc = Json::object();
  doc["format"] = "stmarray.stitch/1";
  doc["scan_params"] = scan_params.is_null() ? Json::object() : scan_params;
  Json& s = doc["seeds"] = Json::object();
  for (const auto& [name, seed] : seeds) s[name] = static_cast<unsigned long long>(seed);

  Json& m = doc["mosaic"] = Json::object();
  m["pixel_nm"] = r.pixel_nm;
  m["origin_nm"] = vec2(r.origin_nm);
  m["cols"] = static_cast<long long>(r.mosaic_height_nm.cols());
  m["rows"] = static_cast<long long>(r.mosaic_height_nm.rows());

  const StitchSummary& u = r.summary;
  Json& sm = doc["summary"] = Json::object();
  sm["pairs"] = u.pairs;
  sm["ok"] = u.ok;
  sm["ambiguous"] = u.ambiguous;
  sm["no_match"] = u.no_match;
  sm["low_overlap"] = u.low_overlap;
  sm["outlier"] = u.outlier;
  sm["sheared"] = u.sheared;
  sm["reregistered_ok"] = u.reregistered_ok;
  sm["disconnected_tiles"] = u.disconnected_tiles;
  sm["residual_rms_px"] = u.residual_rms_px;
  sm["residual_max_px"] = u.residual_max_px;
  sm["overlap_height_rms_nm"] = u.overlap_height_rms_nm;
  sm["search_radius_nm"] = vec2(u.search_radius_nm);
  sm["prior_uncertainty_nm"] = vec2(u.prior_uncertainty_nm);
  sm["window_holds_several_periods"] = u.window_holds_several_periods;
  sm["lattice_period_nm"] = vec2(u.lattice_period_nm);
  sm["registration_blur_px"] = u.registration_blur_px;
  sm["registration_s"] = u.registration_s;
  sm["solve_s"] = u.solve_s;
  sm["level_s"] = u.level_s;
  sm["blend_s"] = u.blend_s;
  sm["total_s"] = u.total_s;
  sm["tile_pixels"] = u.tile_pixels;
  sm["mosaic_pixels"] = u.mosaic_pixels;

  Json& tiles = doc["tiles"] = Json::array();
  for (const TileTransform& t : r.transforms) {
    Json o = Json::object();
    o["id"] = t.id;
    o["tip"] = t.tip;
    o["scale"] = t.scale;
    o["rotation_rad"] = t.rotation_rad;
    o["translation_nm"] = vec2(t.translation_nm);
    o["z_offset_nm"] = t.z_offset_nm;
    o["slope_x"] = t.slope_x;
    o["slope_y"] = t.slope_y;
    o["connected"] = t.connected;
    tiles.push_back(std::move(o));
  }
  Json& pairs = doc["pairs"] = Json::array();
  for (const PairResult& p : r.pairs) {
    Json o = Json::object();
    o["i"] = p.i;
    o["j"] = p.j;
    o["id_i"] = p.id_i;
    o["id_j"] = p.id_j;
    o["flag"] = to_string(p.flag);
    o["measured_offset_nm"] = vec2(p.measured_offset_nm);
    o["residual_px"] = p.residual_px;
    o["peak_ncc"] = p.peak_ncc;
    o["peak_ratio"] = p.peak_ratio;
    o["registrations"] = p.registrations;
    Json& ws = o["windows"] = Json::array();
    for (const WindowMatch& w : p.windows) {
      Json wo = Json::object();
      wo["u_a"] = vec2(w.u_a);
      wo["u_b"] = vec2(w.u_b);
      wo["status"] = to_string(w.status);
      ws.push_back(std::move(wo));
    }
    pairs.push_back(std::move(o));
  }
  return doc;
}

void write_stitch_sidecar(const std::string& path, const StitchResult& result,
                          const io::Json& scan_params,
                          const std::map<std::string, std::uint64_t>& seeds) {
  io::write_file_atomic(path, stitch_result_json(result, scan_params, seeds).dump(2) + "\n");
}

}  // namespace stmarray::stitch
