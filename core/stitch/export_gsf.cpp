#include "core/stitch/export_gsf.hpp"

#include <charconv>
#include <stdexcept>

#include "core/io/gsf.hpp"

namespace stmarray::stitch {

namespace {

constexpr double kNmToM = 1e-9;

std::string num(double v) {
  char buf[40];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);
  return std::string(buf, r.ptr);
}

io::GsfMeta field_meta(const Image& im, double pixel_nm, const Eigen::Vector2d& origin_nm,
                       const std::string& title, const std::string& z_units) {
  io::GsfMeta m;
  m.x_real_m = im.cols() * pixel_nm * kNmToM;
  m.y_real_m = im.rows() * pixel_nm * kNmToM;
  m.x_offset_m = (origin_nm.x() - 0.5 * pixel_nm) * kNmToM;
  m.y_offset_m = (origin_nm.y() - 0.5 * pixel_nm) * kNmToM;
  m.title = title;
  m.z_units = z_units;
  return m;
}

std::string units_of(const std::map<std::string, std::string>& u, const std::string& name) {
  const auto it = u.find(name);
  return it == u.end() ? std::string() : it->second;
}

}  // namespace

std::vector<std::string> write_stitch_gsf(const std::string& dir, const std::string& stem,
                                          const std::vector<Tile>& tiles, const StitchResult& r,
                                          const std::map<std::string, std::string>& channel_units) {
  if (r.mosaic_height_nm.size() == 0)
    throw std::invalid_argument("write_stitch_gsf: result has no mosaic (make_mosaic was off)");
  if (r.transforms.size() != tiles.size())
    throw std::invalid_argument("write_stitch_gsf: result has " +
                                std::to_string(r.transforms.size()) + " transforms for " +
                                std::to_string(tiles.size()) + " tiles");
  std::vector<std::string> written;
  const std::string base = (dir.empty() ? std::string(".") : dir) + "/" + stem;
  auto put = [&](const std::string& path, const Image& im, const io::GsfMeta& m) {
    io::write_gsf(path, im, m);
    written.push_back(path);
  };
  {
    const Image h_m = r.mosaic_height_nm * static_cast<float>(kNmToM);
    put(base + "_mosaic_height.gsf", h_m,
        field_meta(h_m, r.pixel_nm, r.origin_nm, "mosaic height", "m"));
    put(base + "_mosaic_weight.gsf", r.weight,
        field_meta(r.weight, r.pixel_nm, r.origin_nm, "mosaic weight", ""));
    for (const auto& [name, im] : r.mosaic_channels)
      put(base + "_mosaic_" + name + ".gsf", im,
          field_meta(im, r.pixel_nm, r.origin_nm, "mosaic " + name, units_of(channel_units, name)));
  }
  for (std::size_t k = 0; k < tiles.size(); ++k) {
    const Tile& t = tiles[k];
    const TileTransform& tr = r.transforms[k];
    const std::string tb = base + "_tile" + std::to_string(t.id);
    auto meta = [&](const Image& im, const std::string& title, const std::string& units) {
      io::GsfMeta m = field_meta(im, t.pixel_nm, tr.translation_nm, title, units);
      m.extra = {{"Id", std::to_string(t.id)},
                 {"Tip", std::to_string(t.tip)},
                 {"Scale", num(tr.scale)},
                 {"RotationRad", num(tr.rotation_rad)}};
      return m;
    };
    const Image h_m = t.height_nm * static_cast<float>(kNmToM);
    put(tb + "_height.gsf", h_m, meta(h_m, "tile " + std::to_string(t.id) + " height", "m"));
    for (const auto& [name, im] : t.channels)
      put(tb + "_" + name + ".gsf", im,
          meta(im, "tile " + std::to_string(t.id) + " " + name, units_of(channel_units, name)));
  }
  return written;
}

}  // namespace stmarray::stitch
