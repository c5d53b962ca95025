// export_gsf.hpp — every channel of every tile and of the mosaic as Gwyddion .gsf files.
//
// Files (in `dir`, names from `stem`):
//   <stem>_mosaic_height.gsf        levelled, blended topography; ZUnits m
//   <stem>_mosaic_weight.gsf        feather-weight sum (coverage: 0 = no data); ZUnits ""
//   <stem>_mosaic_<channel>.gsf     channels present in every tile
//   <stem>_tile<id>_height.gsf      raw tile topography; ZUnits m
//   <stem>_tile<id>_<channel>.gsf   raw tile channels
// Lateral sizes: XReal = XRes·pixel, XOffset = position of the field's left edge = pixel (0, 0)
// centre − ½ pixel, in metres; a tile is placed by its solved translation (its solved scale and
// rotation, which GSF cannot express, go to the extra keys Scale, RotationRad, plus Tip, Id).
// Heights are written in metres (nm·1e-9, rounded to float32). Channel units come from
// `channel_units` (name → unit string; missing = unitless).
#pragma once

#include <map>
#include <string>
#include <vector>

#include "core/stitch/stitcher.hpp"

namespace stmarray::stitch {

// Returns the paths written. Throws like io::write_gsf; std::invalid_argument if `result`
// has no mosaic or its transforms do not match `tiles`.
std::vector<std::string> write_stitch_gsf(
    const std::string& dir, const std::string& stem, const std::vector<Tile>& tiles,
    const StitchResult& result, const std::map<std::string, std::string>& channel_units = {});

}  // namespace stmarray::stitch
