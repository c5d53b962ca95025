// sidecar.hpp — the JSON record of a stitch: scan parameters, seeds, per-tile transforms,
// per-pair measurements, residuals and flags, and the summary.
//
// Layout (top-level object, keys in this order):
//   format "stmarray.stitch/1", scan_params {caller's}, seeds {name: uint64},
//   mosaic {pixel_nm, origin_nm [x, y], cols, rows},
//   summary {pairs, ok, ambiguous, no_match, low_overlap, outlier, …, timings in s},
//   tiles [{id, tip, scale, rotation_rad, translation_nm [x, y], z_offset_nm, slope_x, slope_y,
//           connected}],
//   pairs [{i, j, id_i, id_j, flag, measured_offset_nm [x, y], residual_px, peak_ncc,
//           peak_ratio, registrations, windows [{u_a [c, r], u_b [c, r], status}]}]
// Doubles are written so they read back bit-identical (io/json.hpp). Written atomically.
#pragma once

#include <cstdint>
#include <map>
#include <string>

#include "core/io/json.hpp"
#include "core/stitch/stitcher.hpp"

namespace stmarray::stitch {

io::Json stitch_result_json(const StitchResult& result, const io::Json& scan_params,
                            const std::map<std::string, std::uint64_t>& seeds);

void write_stitch_sidecar(const std::string& path, const StitchResult& result,
                          const io::Json& scan_params,
                          const std::map<std::string, std::uint64_t>& seeds);

}  // namespace stmarray::stitch
