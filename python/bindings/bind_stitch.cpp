// Bindings for core/stitch and core/io: tiles from NumPy, StitchOptions, stitch() without the
// GIL, StitchResult as NumPy views, GSF in/out and the JSON sidecar.
//
// Layout mirrors the C++ tree: _core.stitch.{Tile, StitchOptions, stitch, …} and
// _core.io.{GsfMeta, write_gsf, read_gsf}. Images are io::Image (row-major float32, row = scan
// line); tile images are copied once into the C++ Tile, result images are handed out as
// read-only NumPy views that keep the StitchResult alive (no copy). Errors: std::invalid_argument
// → ValueError with the C++ message; a malformed GSF → ValueError; a file system failure while
// writing → OSError.

#include <Python.h>
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "core/io/gsf.hpp"
#include "core/io/json.hpp"
#include "core/stitch/export_gsf.hpp"
#include "core/stitch/sidecar.hpp"
#include "core/stitch/stitcher.hpp"
#include "core/stitch/synthetic_lattice.hpp"
#include "core/stitch/tile.hpp"
#include "python/bindings/bindings.hpp"

namespace py = pybind11;

namespace stmarray::python {

void bind_stitch(py::module_& m);

namespace {

using io::Image;

// Read-only NumPy view of an Image owned by `owner` (which the view keeps alive).
py::array image_view(const Image& im, py::handle owner) {
  const auto rows = static_cast<py::ssize_t>(im.rows()), cols = static_cast<py::ssize_t>(im.cols());
  py::array_t<float> a(
      {rows, cols},
      {static_cast<py::ssize_t>(sizeof(float)) * cols, static_cast<py::ssize_t>(sizeof(float))},
      im.data(), owner);
  py::detail::array_proxy(a.ptr())->flags &= ~py::detail::npy_api::NPY_ARRAY_WRITEABLE_;
  return a;
}

// Moves an Image into a NumPy array that owns it.
py::array image_to_numpy(Image&& im) {
  auto* heap = new Image(std::move(im));
  py::capsule owner(heap, [](void* p) { delete static_cast<Image*>(p); });
  const auto rows = static_cast<py::ssize_t>(heap->rows()),
             cols = static_cast<py::ssize_t>(heap->cols());
  return py::array_t<float>(
      {rows, cols},
      {static_cast<py::ssize_t>(sizeof(float)) * cols, static_cast<py::ssize_t>(sizeof(float))},
      heap->data(), owner);
}

// Python value → io::Json, for the caller's scan parameters in the sidecar. `where` names the
// value in errors ("metadata['speeds'][2]"). NaN and infinities are refused: JSON cannot spell
// them and io::Json would write null, so the sidecar would silently hold something else.
io::Json to_json(py::handle h, const std::string& where = "metadata", int depth = 0) {
  if (depth > 64) throw std::invalid_argument("metadata is nested more than 64 levels deep");
  if (h.is_none()) return io::Json(nullptr);
  if (py::isinstance<py::bool_>(h)) return io::Json(h.cast<bool>());
  if (py::isinstance<py::int_>(h)) {
    int overflow = 0;
    const long long v = PyLong_AsLongLongAndOverflow(h.ptr(), &overflow);
    if (overflow == 0) return io::Json(v);
    if (overflow > 0) {
      const unsigned long long u = PyLong_AsUnsignedLongLong(h.ptr());
      if (!PyErr_Occurred()) return io::Json(u);
      PyErr_Clear();
    }
    throw std::invalid_argument(where + " = " + py::str(h).cast<std::string>() +
                                " does not fit in 64 bits");
  }
  if (py::isinstance<py::float_>(h)) {
    const double v = h.cast<double>();
    if (!std::isfinite(v))
      throw std::invalid_argument(where + " = " + py::str(h).cast<std::string>() +
                                  ": JSON has no NaN or infinity (it would be written as null); "
                                  "pass None for a missing value, or a string");
    return io::Json(v);
  }
  if (py::isinstance<py::str>(h)) return io::Json(h.cast<std::string>());
  if (py::isinstance<py::dict>(h)) {
    io::Json o = io::Json::object();
    for (auto kv : h.cast<py::dict>()) {
      if (!py::isinstance<py::str>(kv.first))
        throw std::invalid_argument("metadata keys must be strings, got " +
                                    py::repr(kv.first).cast<std::string>());
      const std::string key = kv.first.cast<std::string>();
      o[key] =
          to_json(kv.second, where + "[" + py::repr(kv.first).cast<std::string>() + "]", depth + 1);
    }
    return o;
  }
  if (py::isinstance<py::list>(h) || py::isinstance<py::tuple>(h)) {
    io::Json a = io::Json::array();
    std::size_t i = 0;
    for (auto item : h)
      a.push_back(to_json(item, where + "[" + std::to_string(i++) + "]", depth + 1));
    return a;
  }
  // NumPy scalars and arrays, pathlib paths
  if (py::hasattr(h, "tolist")) return to_json(h.attr("tolist")(), where, depth + 1);
  if (py::hasattr(h, "__fspath__"))
    return io::Json(py::str(h.attr("__fspath__")()).cast<std::string>());
  throw std::invalid_argument(where + ": a value of type " +
                              py::str(h.get_type().attr("__name__")).cast<std::string>() +
                              " cannot be written to JSON; use None, bool, int, float, str, "
                              "list, tuple, dict or NumPy values");
}

std::map<std::string, std::uint64_t> to_seeds(const py::object& seeds) {
  std::map<std::string, std::uint64_t> out;
  if (seeds.is_none()) return out;
  for (auto kv : seeds.cast<py::dict>()) {
    const std::string name = py::str(kv.first).cast<std::string>();
    const py::object v = py::reinterpret_borrow<py::object>(kv.second).attr("__index__")();
    const unsigned long long u = PyLong_AsUnsignedLongLong(v.ptr());
    if (PyErr_Occurred()) {
      PyErr_Clear();
      throw std::invalid_argument("seed '" + name + "' = " + py::str(v).cast<std::string>() +
                                  " is not an unsigned 64-bit integer");
    }
    out[name] = u;
  }
  return out;
}

[[noreturn]] void raise_os_error(const std::exception& e) {
  PyErr_SetString(PyExc_OSError, e.what());
  throw py::error_already_set();
}

// A single tile is validated as stitch() validates each of a list, named "Tile" (stitch() in
// Python says which element of the list it was).
stitch::Tile make_tile(Image height_nm, double pixel_nm, const Eigen::Vector2d& nominal_origin_nm,
                       int tip, int id, std::map<std::string, Image> channels) {
  stitch::Tile t;
  t.height_nm = std::move(height_nm);
  t.pixel_nm = pixel_nm;
  t.nominal_origin_nm = nominal_origin_nm;
  t.tip = tip;
  t.id = id;
  t.channels = std::move(channels);
  stitch::validate_tile(t, "Tile");
  return t;
}

std::string describe(const stitch::Tile& t) {
  std::string s = "Tile(id=" + std::to_string(t.id) + ", tip=" + std::to_string(t.tip) + ", " +
                  std::to_string(t.height_nm.rows()) + "x" + std::to_string(t.height_nm.cols()) +
                  " px, pixel_nm=" + std::to_string(t.pixel_nm) + ", channels=[";
  bool first = true;
  for (const auto& kv : t.channels) {
    s += (first ? "'" : ", '") + kv.first + "'";
    first = false;
  }
  return s + "])";
}

void bind_options(py::module_& s) {
  using LO = stitch::LevelOptions;
  py::class_<LO>(s, "LevelOptions", "Height levelling (levelling.hpp): offset + plane per tile.")
      .def(py::init<>())
      .def_readwrite("stride_px", &LO::stride_px)
      .def_readwrite("huber_k", &LO::huber_k)
      .def_readwrite("irls_iterations", &LO::irls_iterations)
      .def_readwrite("edge_margin_px", &LO::edge_margin_px)
      .def_readwrite("threads", &LO::threads);
  using BO = stitch::BlendOptions;
  py::class_<BO>(s, "BlendOptions", "Feather blending (blend.hpp).")
      .def(py::init<>())
      .def_readwrite("pixel_nm", &BO::pixel_nm, "mosaic pixel; 0 = mean tile pixel size")
      .def_readwrite("feather_px", &BO::feather_px, "0 = a quarter of the smaller tile side")
      .def_readwrite("threads", &BO::threads);

  using SO = stitch::StitchOptions;
  py::class_<SO> so(s, "StitchOptions",
                    "Options of stitch() (stitcher.hpp). Construct with keywords, e.g. "
                    "StitchOptions(ambiguity_ratio=2.0, windows_per_pair=4); unknown names raise "
                    "TypeError. Values are checked by stitch().");
  so.def(py::init<>())
      .def(py::init([](const py::kwargs& kw) {
        SO o;
        py::object view = py::cast(&o, py::return_value_policy::reference);
        for (auto kv : kw) {
          const std::string name = kv.first.cast<std::string>();
          if (name.rfind("__", 0) == 0 || !py::hasattr(view, name.c_str())) {
            PyErr_SetString(PyExc_TypeError,
                            ("StitchOptions has no option '" + name + "'").c_str());
            throw py::error_already_set();
          }
          py::setattr(view, name.c_str(), kv.second);
        }
        return o;
      }))
      .def_readwrite("search_radius_nm", &SO::search_radius_nm,
                     "(x, y) nm; 0 = from prior_uncertainty_nm, else the lattice period")
      .def_readwrite("prior_uncertainty_nm", &SO::prior_uncertainty_nm,
                     "(x, y) nm: σ of each tile's nominal position error; 0 = unknown")
      .def_readwrite("prior_uncertainty_k", &SO::prior_uncertainty_k)
      .def_readwrite("refine_margin_px", &SO::refine_margin_px)
      .def_readwrite("max_shear", &SO::max_shear)
      .def_readwrite("shear_floor_px", &SO::shear_floor_px)
      .def_readwrite("radius_fraction_of_period", &SO::radius_fraction_of_period)
      .def_readwrite("fallback_radius_px", &SO::fallback_radius_px)
      .def_readwrite("ambiguity_ratio", &SO::ambiguity_ratio)
      .def_readwrite("min_peak_margin", &SO::min_peak_margin)
      .def_readwrite("min_peak_ncc", &SO::min_peak_ncc)
      .def_readwrite("registration_blur_px", &SO::registration_blur_px)
      .def_readwrite("windows_per_pair", &SO::windows_per_pair)
      .def_readwrite("min_window_px", &SO::min_window_px)
      .def_readwrite("min_overlap_px", &SO::min_overlap_px)
      .def_readwrite("min_overlap_area_px", &SO::min_overlap_area_px)
      .def_readwrite("prior_sigma_nm", &SO::prior_sigma_nm)
      .def_readwrite("scale_prior_sigma", &SO::scale_prior_sigma)
      .def_readwrite("estimate_similarity", &SO::estimate_similarity)
      .def_readwrite("outlier_k", &SO::outlier_k)
      .def_readwrite("min_outlier_px", &SO::min_outlier_px)
      .def_readwrite("reregister_flagged", &SO::reregister_flagged)
      .def_readwrite("level", &SO::level)
      .def_readwrite("levelling", &SO::levelling)
      .def_readwrite("make_mosaic", &SO::make_mosaic)
      .def_readwrite("blend", &SO::blend)
      .def_readwrite("threads", &SO::threads, "0 = up to 2")
      .def("__copy__", [](const SO& o) { return o; })
      .def(
          "__deepcopy__", [](const SO& o, const py::dict&) { return o; }, py::arg("memo"));
}

void bind_results(py::module_& s) {
  py::enum_<stitch::PairFlag>(s, "PairFlag")
      .value("ok", stitch::PairFlag::kOk)
      .value("ambiguous", stitch::PairFlag::kAmbiguous)
      .value("no_match", stitch::PairFlag::kNoMatch)
      .value("low_overlap", stitch::PairFlag::kLowOverlap)
      .value("outlier", stitch::PairFlag::kOutlier)
      .value("sheared", stitch::PairFlag::kSheared);
  py::enum_<stitch::WindowStatus>(s, "WindowStatus")
      .value("ok", stitch::WindowStatus::kOk)
      .value("ambiguous", stitch::WindowStatus::kAmbiguous)
      .value("no_peak", stitch::WindowStatus::kNoPeak)
      .value("low_quality", stitch::WindowStatus::kLowQuality)
      .value("refine_failed", stitch::WindowStatus::kRefineFailed)
      .value("out_of_bounds", stitch::WindowStatus::kOutOfBounds);

  using TT = stitch::TileTransform;
  py::class_<TT>(s, "TileTransform", "p(c, r) = T + s·R(θ)·[c, r]·pixel_nm (tile.hpp)")
      .def(py::init<>())
      .def_readwrite("id", &TT::id)
      .def_readwrite("tip", &TT::tip)
      .def_readwrite("scale", &TT::scale)
      .def_readwrite("rotation_rad", &TT::rotation_rad)
      .def_readwrite("translation_nm", &TT::translation_nm)
      .def_readwrite("z_offset_nm", &TT::z_offset_nm)
      .def_readwrite("slope_x", &TT::slope_x)
      .def_readwrite("slope_y", &TT::slope_y)
      .def_readwrite("connected", &TT::connected)
      .def("to_mosaic", &TT::to_mosaic, py::arg("u_px"), py::arg("pixel_nm"))
      .def("to_tile", &TT::to_tile, py::arg("p_nm"), py::arg("pixel_nm"));

  using WM = stitch::WindowMatch;
  py::class_<WM>(s, "WindowMatch")
      .def_readonly("u_a", &WM::u_a)
      .def_readonly("u_b", &WM::u_b)
      .def_readonly("information", &WM::information)
      .def_readonly("peak_ncc", &WM::peak_ncc)
      .def_readonly("second_ncc", &WM::second_ncc)
      .def_readonly("peak_ratio", &WM::peak_ratio)
      .def_readonly("lk_iterations", &WM::lk_iterations)
      .def_readonly("own_shift_px", &WM::own_shift_px)
      .def_readonly("own_unique", &WM::own_unique)
      .def_readonly("status", &WM::status);

  using PR = stitch::PairResult;
  py::class_<PR>(s, "PairResult")
      .def_readonly("i", &PR::i)
      .def_readonly("j", &PR::j)
      .def_readonly("id_i", &PR::id_i)
      .def_readonly("id_j", &PR::id_j)
      .def_readonly("flag", &PR::flag)
      .def_property_readonly("flag_name", [](const PR& p) { return stitch::to_string(p.flag); })
      .def_readonly("measured_offset_nm", &PR::measured_offset_nm)
      .def_readonly("residual_px", &PR::residual_px)
      .def_readonly("peak_ncc", &PR::peak_ncc)
      .def_readonly("peak_ratio", &PR::peak_ratio)
      .def_readonly("registrations", &PR::registrations)
      .def_readonly("windows", &PR::windows);

  using SS = stitch::StitchSummary;
  py::class_<SS>(s, "StitchSummary")
      .def_readonly("pairs", &SS::pairs)
      .def_readonly("ok", &SS::ok)
      .def_readonly("ambiguous", &SS::ambiguous)
      .def_readonly("no_match", &SS::no_match)
      .def_readonly("low_overlap", &SS::low_overlap)
      .def_readonly("outlier", &SS::outlier)
      .def_readonly("sheared", &SS::sheared)
      .def_readonly("reregistered_ok", &SS::reregistered_ok)
      .def_readonly("disconnected_tiles", &SS::disconnected_tiles)
      .def_readonly("residual_rms_px", &SS::residual_rms_px)
      .def_readonly("residual_max_px", &SS::residual_max_px)
      .def_readonly("overlap_height_rms_nm", &SS::overlap_height_rms_nm)
      .def_readonly("search_radius_nm", &SS::search_radius_nm)
      .def_readonly("prior_uncertainty_nm", &SS::prior_uncertainty_nm)
      .def_readonly("lattice_period_nm", &SS::lattice_period_nm)
      .def_readonly("window_holds_several_periods", &SS::window_holds_several_periods)
      .def_readonly("registration_blur_px", &SS::registration_blur_px)
      .def_readonly("registration_s", &SS::registration_s)
      .def_readonly("solve_s", &SS::solve_s)
      .def_readonly("level_s", &SS::level_s)
      .def_readonly("blend_s", &SS::blend_s)
      .def_readonly("total_s", &SS::total_s)
      .def_readonly("tile_pixels", &SS::tile_pixels)
      .def_readonly("mosaic_pixels", &SS::mosaic_pixels);

  using SR = stitch::StitchResult;
  py::class_<SR>(s, "StitchResult",
                 "Images are read-only NumPy views (rows = y, nm heights) sharing this result's "
                 "memory.")
      .def_property_readonly(
          "mosaic_height_nm",
          [](py::object self) { return image_view(self.cast<const SR&>().mosaic_height_nm, self); })
      .def_property_readonly(
          "weight", [](py::object self) { return image_view(self.cast<const SR&>().weight, self); })
      .def_property_readonly("mosaic_channels",
                             [](py::object self) {
                               py::dict d;
                               for (const auto& [name, im] : self.cast<const SR&>().mosaic_channels)
                                 d[py::str(name)] = image_view(im, self);
                               return d;
                             })
      .def_readonly("pixel_nm", &SR::pixel_nm)
      .def_readonly("origin_nm", &SR::origin_nm)
      .def_readonly("transforms", &SR::transforms)
      .def_readonly("pairs", &SR::pairs)
      .def_readonly("summary", &SR::summary);
}

void bind_tiles(py::module_& s) {
  using T = stitch::Tile;
  py::class_<T>(s, "Tile",
                "A topography image with its nominal position (tile.hpp). height_nm and channels "
                "are copied to float32 once; the properties are read-only views.")
      .def(py::init(&make_tile), py::arg("height_nm"), py::kw_only(), py::arg("pixel_nm"),
           py::arg("nominal_origin_nm"), py::arg("tip") = 0, py::arg("id") = 0,
           py::arg("channels") = std::map<std::string, Image>{})
      .def_property_readonly(
          "height_nm",
          [](py::object self) { return image_view(self.cast<const T&>().height_nm, self); })
      .def_property_readonly("channels",
                             [](py::object self) {
                               py::dict d;
                               for (const auto& [name, im] : self.cast<const T&>().channels)
                                 d[py::str(name)] = image_view(im, self);
                               return d;
                             })
      .def_readonly("pixel_nm", &T::pixel_nm)
      .def_readonly("nominal_origin_nm", &T::nominal_origin_nm)
      .def_readwrite("tip", &T::tip)
      .def_readwrite("id", &T::id)
      .def_property_readonly(
          "shape",
          [](const T& t) { return py::make_tuple(t.height_nm.rows(), t.height_nm.cols()); })
      .def("__repr__", &describe);

  s.def(
      "stitch",
      [](const std::vector<T>& tiles, const stitch::StitchOptions& options, py::object progress) {
        stitch::StitchProgress report;
        if (!progress.is_none())
          report = [&progress](double fraction, const char* stage) {
            py::gil_scoped_acquire gil;
            progress(fraction, stage);
          };
        py::gil_scoped_release release;
        return stitch::stitch(tiles, options, report);
      },
      py::arg("tiles"), py::arg("options") = stitch::StitchOptions{},
      py::arg("progress") = py::none(),
      "Register, solve, level and blend (stitcher.hpp). Runs without the GIL; progress(fraction, "
      "stage), if given, is called per registered pair and at every stage (with the GIL, never "
      "concurrently); an exception it raises aborts the stitch. Raises ValueError for invalid "
      "tiles or options.");

  using SP = stitch::SyntheticLatticeParams;
  py::class_<SP>(s, "SyntheticLatticeParams",
                 "Seeded Si(100)-like test tiles (synthetic_lattice.hpp)")
      .def(py::init<>())
      .def_readwrite("dimer_spacing_nm", &SP::dimer_spacing_nm)
      .def_readwrite("row_spacing_nm", &SP::row_spacing_nm)
      .def_readwrite("h_separation_nm", &SP::h_separation_nm)
      .def_readwrite("corrugation_nm", &SP::corrugation_nm)
      .def_readwrite("bump_sigma_nm", &SP::bump_sigma_nm)
      .def_readwrite("vacancy_fraction", &SP::vacancy_fraction)
      .def_readwrite("dangling_bond_fraction", &SP::dangling_bond_fraction)
      .def_readwrite("dangling_bond_height_nm", &SP::dangling_bond_height_nm)
      .def_readwrite("dangling_bond_sigma_nm", &SP::dangling_bond_sigma_nm)
      .def_readwrite("step_x_nm", &SP::step_x_nm)
      .def_readwrite("step_height_nm", &SP::step_height_nm)
      .def_readwrite("step_width_nm", &SP::step_width_nm)
      .def_readwrite("rows_turn_at_steps", &SP::rows_turn_at_steps)
      .def_readwrite("tips_x", &SP::tips_x)
      .def_readwrite("tips_y", &SP::tips_y)
      .def_readwrite("tiles_per_tip_x", &SP::tiles_per_tip_x)
      .def_readwrite("tiles_per_tip_y", &SP::tiles_per_tip_y)
      .def_readwrite("tile_cols", &SP::tile_cols)
      .def_readwrite("tile_rows", &SP::tile_rows)
      .def_readwrite("pixel_nm", &SP::pixel_nm)
      .def_readwrite("overlap_fraction", &SP::overlap_fraction)
      .def_readwrite("prior_error_nm", &SP::prior_error_nm)
      .def_readwrite("drift_px", &SP::drift_px)
      .def_readwrite("tip_scale_error", &SP::tip_scale_error)
      .def_readwrite("tip_rotation_error_rad", &SP::tip_rotation_error_rad)
      .def_readwrite("z_offset_range_nm", &SP::z_offset_range_nm)
      .def_readwrite("slope_range", &SP::slope_range)
      .def_readwrite("noise_nm", &SP::noise_nm)
      .def_readwrite("didz_channel", &SP::didz_channel)
      .def_readwrite("seed", &SP::seed);
  s.def(
      "make_synthetic_tiles",
      [](const SP& p) {
        stitch::SyntheticTiles syn;
        {
          py::gil_scoped_release release;
          syn = stitch::make_synthetic_tiles(p);
        }
        return py::make_tuple(std::move(syn.tiles), std::move(syn.truth));
      },
      py::arg("params"), "Returns (tiles, truth transforms).");
}

void bind_export(py::module_& s) {
  s.def(
      "stitch_result_json",
      [](const stitch::StitchResult& r, const py::object& scan_params, const py::object& seeds) {
        return stitch::stitch_result_json(r, to_json(scan_params), to_seeds(seeds)).dump(2);
      },
      py::arg("result"), py::arg("scan_params") = py::none(), py::arg("seeds") = py::none(),
      "The sidecar document (sidecar.hpp) as JSON text.");
  s.def(
      "write_stitch_sidecar",
      [](const std::string& path, const stitch::StitchResult& r, const py::object& scan_params,
         const py::object& seeds) {
        const io::Json params = to_json(scan_params);
        const auto seed_map = to_seeds(seeds);
        try {
          py::gil_scoped_release release;
          stitch::write_stitch_sidecar(path, r, params, seed_map);
        } catch (const std::runtime_error& e) {
          raise_os_error(e);
        }
      },
      py::arg("path"), py::arg("result"), py::arg("scan_params") = py::none(),
      py::arg("seeds") = py::none(), "Writes the JSON sidecar atomically.");
  s.def(
      "write_stitch_gsf",
      [](const std::string& dir, const std::string& stem, const std::vector<stitch::Tile>& tiles,
         const stitch::StitchResult& r, const std::map<std::string, std::string>& units) {
        try {
          py::gil_scoped_release release;
          return stitch::write_stitch_gsf(dir, stem, tiles, r, units);
        } catch (const std::runtime_error& e) {  // the GIL is back: `release` was unwound
          raise_os_error(e);
        }
      },
      py::arg("dir"), py::arg("stem"), py::arg("tiles"), py::arg("result"),
      py::arg("channel_units") = std::map<std::string, std::string>{},
      "Every channel of the mosaic and of every tile as .gsf (export_gsf.hpp); returns the paths.");
}

void bind_io(py::module_& i) {
  using GM = io::GsfMeta;
  py::class_<GM>(i, "GsfMeta", "Gwyddion Simple Field header (gsf.hpp); lengths in metres.")
      .def(py::init<>())
      .def_readwrite("x_real_m", &GM::x_real_m)
      .def_readwrite("y_real_m", &GM::y_real_m)
      .def_readwrite("x_offset_m", &GM::x_offset_m)
      .def_readwrite("y_offset_m", &GM::y_offset_m)
      .def_readwrite("xy_units", &GM::xy_units)
      .def_readwrite("z_units", &GM::z_units)
      .def_readwrite("title", &GM::title)
      .def_readwrite("extra", &GM::extra);
  i.def(
      "write_gsf",
      [](const std::string& path, const Image& data, const GM& meta) {
        try {
          py::gil_scoped_release release;
          io::write_gsf(path, data, meta);
        } catch (const std::runtime_error& e) {  // the GIL is back: `release` was unwound
          raise_os_error(e);
        }
      },
      py::arg("path"), py::arg("data"), py::arg("meta"),
      "Writes float32 data (rows = y) atomically. ValueError for invalid metadata.");
  i.def(
      "read_gsf",
      [](const std::string& path) {
        io::GsfField f;
        try {
          py::gil_scoped_release release;
          f = io::read_gsf(path);
        } catch (const std::runtime_error& e) {
          throw py::value_error(e.what());
        }
        return py::make_tuple(image_to_numpy(std::move(f.data)), std::move(f.meta));
      },
      py::arg("path"),
      "Returns (float32 array, GsfMeta). ValueError for unreadable or malformed files.");
}

}  // namespace

void bind_stitch(py::module_& m) {
  py::module_ s = m.def_submodule("stitch", "core/stitch: tiles in, mosaic, transforms, flags out");
  py::module_ i = m.def_submodule("io", "core/io: Gwyddion Simple Field files");
  bind_options(s);
  bind_results(s);
  bind_tiles(s);
  bind_export(s);
  bind_io(i);
}

}  // namespace stmarray::python
