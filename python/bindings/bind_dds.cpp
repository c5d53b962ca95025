// Bindings for core/dds: the node (a simulated chip driven over DDS) and the orchestrator.
//
// Layout mirrors the C++ tree: _core.dds.{SimulatedChipSpec, NodeConfig, Node, Orchestrator,
// run_node_main}. Long waits (Orchestrator.wait, synchronise, Node.stop, run_node_main) release
// the GIL; a progress callable passed to wait() is called with the GIL held, and Ctrl-C ends the
// wait with KeyboardInterrupt (the job keeps running on the nodes: the Python layer withdraws).
// Plain data comes back as dicts and NumPy arrays; jobs are addressed by their job_id string.
// Compiled only into a module built with DDS (STMARRAY_HAVE_DDS; bind_extras.cpp calls it).

#ifdef STMARRAY_HAVE_DDS

#include <Python.h>
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstring>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "core/dds/job_requests.hpp"
#include "core/dds/node.hpp"
#include "core/dds/node_options.hpp"
#include "core/dds/orchestrator.hpp"
#include "python/bindings/bindings.hpp"

namespace py = pybind11;

namespace stmarray::python {

void bind_dds(py::module_& m);

namespace {

using namespace stmarray::dds;

py::array_t<float> image(const io::Image& img) {
  py::array_t<float> a(
      {static_cast<py::ssize_t>(img.rows()), static_cast<py::ssize_t>(img.cols())});
  std::memcpy(a.mutable_data(), img.data(), sizeof(float) * static_cast<std::size_t>(img.size()));
  return a;
}

py::dict channels(const TileImages& t, const std::vector<std::uint8_t>& have) {
  py::dict d;
  d["topography_nm"] = image(t.topography_nm);
  d["current_A"] = image(t.current_A);
  d["didz_raw_A"] = image(t.didz_raw_A);
  d["didz_A_per_m"] = image(t.didz_A_per_m);
  d["barrier_eV"] = image(t.barrier_eV);
  std::vector<bool> valid(have.begin(), have.end());
  d["line_received"] = valid;
  return d;
}

py::dict node_dict(const NodeRecord& r) {
  py::dict d;
  d["node_id"] = r.info.node_id;
  d["state"] = to_string(r.state);
  d["reason"] = r.reason;
  d["tip_ids"] = r.info.tip_ids;
  std::vector<std::pair<double, double>> pos;
  for (const auto& p : r.info.tip_positions) pos.emplace_back(p.x_nm, p.y_nm);
  d["tip_positions_nm"] = pos;
  d["hostname"] = r.info.hostname;
  d["sample_rate_hz"] = r.info.sample_rate_hz;
  d["software_version"] = r.info.software_version;
  std::vector<std::string> by;  // more than one: the id is in conflict
  for (const auto& [pub, info] : r.announcers) by.push_back(info.software_version);
  d["announced_by"] = by;
  d["incarnations"] = r.incarnations;
  d["engine_sample"] = r.engine_sample;
  return d;
}

py::dict job_dict(const JobRecord& j) {
  py::dict d;
  d["job_id"] = j.job_id;
  d["kind"] = to_string(j.kind);
  d["phase"] = to_string(j.phase());
  d["finished"] = j.finished();
  d["progress"] = j.progress();
  d["reason"] = j.reason();
  py::list nodes;
  for (const auto& n : j.nodes) {
    py::dict e;
    e["node_id"] = n.node_id;
    e["phase"] = to_string(n.phase);
    e["reason"] = n.reason;
    e["progress"] = n.status.progress;
    e["engine_time_s"] = n.status.engine_time_s;
    e["items_done"] = n.status.items_done;
    e["items_total"] = n.status.items_total;
    e["tips_failed"] = n.status.tips_failed;
    nodes.append(e);
  }
  d["nodes"] = nodes;
  return d;
}

JobKind parse_kind(const std::string& k) {
  for (JobKind kind : {JobKind::approach, JobKind::switch_over, JobKind::scan, JobKind::litho,
                       JobKind::withdraw, JobKind::set_parameters, JobKind::run})
    if (k == to_string(kind)) return kind;
  throw std::invalid_argument(
      "unknown job kind '" + k +
      "' (approach, switch_over, scan, litho, withdraw, set_parameters, run)");
}

}  // namespace

void bind_dds(py::module_& parent) {
  py::module_ m = parent.def_submodule("dds", "Nodes and the orchestrator over Cyclone DDS");

  using S = SimulatedChipSpec;
  py::class_<S>(m, "SimulatedChipSpec")
      .def(py::init<>())
      .def_readwrite("n_tips_total", &S::n_tips_total)
      .def_readwrite("seed", &S::seed)
      .def_readwrite("grid_cols", &S::grid_cols)
      .def_readwrite("pitch_nm", &S::pitch_nm)
      .def_readwrite("field_nm", &S::field_nm)
      .def_readwrite("calibration_errors", &S::calibration_errors)
      .def_property(
          "surface", [](const S& s) { return std::string(to_string(s.surface)); },
          [](S& s, const std::string& v) { s.surface = parse_surface_kind(v); })
      .def_readwrite("surface_seed", &S::surface_seed)
      .def_property(
          "actuator", [](const S& s) { return std::string(to_string(s.actuator)); },
          [](S& s, const std::string& v) { s.actuator = parse_actuator(v); })
      .def_property(
          "channels", [](const S& s) { return std::string(to_string(s.channels)); },
          [](S& s, const std::string& v) { s.channels = parse_channels(v); })
      .def_readwrite("tips_per_channel", &S::tips_per_channel)
      .def_readwrite("sample_rate_hz", &S::sample_rate_hz)
      .def_readwrite("initial_gap_nm", &S::initial_gap_nm)
      .def_readwrite("bias_V", &S::bias_V)
      .def_readwrite("noise", &S::noise)
      .def_readwrite("quantization", &S::quantization)
      .def_readwrite("modulation_V", &S::modulation_V)
      .def_readwrite("modulation_nm", &S::modulation_nm)
      .def_readwrite("dac_dither", &S::dac_dither)
      .def_readwrite("threads", &S::threads)
      .def("validate", &S::validate);

  py::class_<NodeConfig>(m, "NodeConfig")
      .def(py::init<>())
      .def_readwrite("node_id", &NodeConfig::node_id)
      .def_readwrite("chip", &NodeConfig::chip)
      .def_readwrite("first_tip", &NodeConfig::first_tip)
      .def_readwrite("n_tips", &NodeConfig::n_tips)
      .def_readwrite("telemetry_rate_hz", &NodeConfig::telemetry_rate_hz)
      .def_property(
          "domain_id", [](const NodeConfig& c) { return c.loopback.domain_id; },
          [](NodeConfig& c, std::uint32_t v) { c.loopback.domain_id = v; })
      .def_property(
          "tag", [](const NodeConfig& c) { return c.loopback.discovery_tag; },
          [](NodeConfig& c, const std::string& v) { c.loopback.discovery_tag = v; })
      .def_property(
          "local_domain_id",
          [](const NodeConfig& c) {
            return c.loopback.local_domain_id.value_or(c.loopback.domain_id);
          },
          [](NodeConfig& c, std::uint32_t v) { c.loopback.local_domain_id = v; })
      .def_property(
          "lease_s", [](const NodeConfig& c) { return c.qos.liveliness_lease_s; },
          [](NodeConfig& c, double v) { c.qos.liveliness_lease_s = v; })
      .def("validate", &NodeConfig::validate);

  py::class_<Node>(m, "Node")
      .def(py::init<const NodeConfig&>(), py::arg("config"))
      .def("start", &Node::start)
      .def("request_stop", &Node::request_stop)
      .def("stop", &Node::stop, py::call_guard<py::gil_scoped_release>(),
           "Cancel the running job, withdraw every tip, say goodbye, dispose NodeInfo.")
      .def_property_readonly("node_id", [](const Node& n) { return n.config().node_id; })
      .def_property_readonly("tip_ids", [](const Node& n) { return n.info().tip_ids; })
      .def_property_readonly("engine_sample", &Node::engine_sample)
      .def("counters", [](const Node& n) {
        const NodeCounters c = n.counters();
        py::dict d;
        d["commands_seen"] = c.commands_seen;
        d["jobs_accepted"] = c.jobs_accepted;
        d["jobs_rejected"] = c.jobs_rejected;
        d["jobs_done"] = c.jobs_done;
        d["jobs_failed"] = c.jobs_failed;
        d["lines_published"] = c.lines_published;
        d["telemetry_published"] = c.telemetry_published;
        return d;
      });

  m.def(
      "run_node_main",
      [](const std::vector<std::string>& args) {
        const NodeOptions o = parse_node_options(args);
        if (o.help) {
          py::print(node_usage());
          return 0;
        }
        py::gil_scoped_release release;
        return run_node_main(o);
      },
      py::arg("args"),
      "Run a node with stmarray-node's command line until SIGINT/SIGTERM; returns the exit code.");
  m.def("node_usage", &node_usage);

  py::class_<Orchestrator>(m, "Orchestrator")
      .def(py::init([](std::uint32_t domain_id, const std::string& tag, py::object local_domain_id,
                       double lease_s, double resend_s) {
             OrchestratorOptions o;
             o.loopback.domain_id = domain_id;
             o.loopback.discovery_tag = tag;
             if (!local_domain_id.is_none())
               o.loopback.local_domain_id = local_domain_id.cast<std::uint32_t>();
             o.qos.liveliness_lease_s = lease_s;
             o.resend_s = resend_s;
             return std::make_unique<Orchestrator>(o);
           }),
           py::arg("domain_id"), py::arg("tag") = "", py::arg("local_domain_id") = py::none(),
           py::arg("lease_s") = 1.0, py::arg("resend_s") = 0.5)
      .def("wait_for_nodes", &Orchestrator::wait_for_nodes, py::arg("count"), py::arg("timeout_s"),
           py::call_guard<py::gil_scoped_release>())
      .def("nodes",
           [](const Orchestrator& o) {
             py::list l;
             for (const auto& r : o.nodes()) l.append(node_dict(r));
             return l;
           })
      .def(
          "submit",
          [](Orchestrator& o, const std::string& kind, const std::map<std::string, double>& values,
             const std::vector<std::int32_t>& tips, const std::vector<std::string>& nodes,
             const std::string& job_id, const std::vector<int>& tiles) {
            JobRequest r;
            r.kind = parse_kind(kind);
            for (const auto& [k, v] : values) r.values.push_back({k, v});
            for (int t : tiles) r.values.push_back({"tile", static_cast<double>(t)});
            r.tips = tips;
            r.nodes = nodes;
            r.job_id = job_id;
            return o.submit(r);
          },
          py::arg("kind"), py::arg("values") = std::map<std::string, double>{},
          py::arg("tips") = std::vector<std::int32_t>{},
          py::arg("nodes") = std::vector<std::string>{}, py::arg("job_id") = "",
          py::arg("tiles") = std::vector<int>{},
          "Send a job; values are named parameters with their units (core/dds/node_job.hpp).")
      .def(
          "submit_scan",
          [](Orchestrator& o, double tile_nm, int pixels, int lines, double speed_nm_per_s,
             double overlap, int tiles_x, int tiles_y, double line_settle_s, double tile_settle_s,
             double tile_move_speed_nm_per_s, const std::vector<std::int32_t>& tips,
             const std::vector<std::string>& nodes, const std::string& job_id) {
            scan::ScanJobSpec s;
            s.tile_nm = tile_nm;
            s.pixels = pixels;
            s.lines = lines;
            s.speed_nm_per_s = speed_nm_per_s;
            s.overlap = overlap;
            s.tiles_x = tiles_x;
            s.tiles_y = tiles_y;
            s.line_settle_s = line_settle_s;
            s.tile_settle_s = tile_settle_s;
            s.tile_move_speed_nm_per_s = tile_move_speed_nm_per_s;
            JobRequest r = scan_request(s);
            r.tips = tips;
            r.nodes = nodes;
            r.job_id = job_id;
            return o.submit(r);
          },
          py::arg("tile_nm"), py::arg("pixels"), py::arg("lines"), py::arg("speed_nm_per_s"),
          py::arg("overlap"), py::arg("tiles_x"), py::arg("tiles_y"), py::arg("line_settle_s"),
          py::arg("tile_settle_s"), py::arg("tile_move_speed_nm_per_s"),
          py::arg("tips") = std::vector<std::int32_t>{},
          py::arg("nodes") = std::vector<std::string>{}, py::arg("job_id") = "")
      .def(
          "wait",
          [](const Orchestrator& o, const std::string& job_id, double timeout_s,
             py::object progress) {
            bool interrupted = false;
            const std::function<void(const JobRecord&)> cb = [&](const JobRecord& j) {
              py::gil_scoped_acquire acquire;
              if (PyErr_CheckSignals() != 0) {
                PyErr_Clear();
                interrupted = true;
                return;
              }
              if (!progress.is_none()) progress(j.progress());
            };
            JobRecord rec;
            {
              py::gil_scoped_release release;
              // Short slices so Ctrl-C is seen even when nothing changes.
              const double t_end = Orchestrator::now_s() + timeout_s;
              for (;;) {
                rec =
                    o.wait(job_id, std::min(0.2, std::max(0.0, t_end - Orchestrator::now_s())), cb);
                if (rec.finished() || interrupted || Orchestrator::now_s() >= t_end) break;
                py::gil_scoped_acquire acquire;
                if (PyErr_CheckSignals() != 0) {
                  PyErr_Clear();
                  interrupted = true;
                  break;
                }
              }
            }
            if (interrupted) {
              PyErr_SetNone(PyExc_KeyboardInterrupt);
              throw py::error_already_set();
            }
            return job_dict(rec);
          },
          py::arg("job_id"), py::arg("timeout_s"), py::arg("progress") = py::none())
      .def(
          "job", [](const Orchestrator& o, const std::string& id) { return job_dict(o.job(id)); },
          py::arg("job_id"))
      .def("synchronise", &Orchestrator::synchronise, py::arg("timeout_s") = 60.0,
           py::call_guard<py::gil_scoped_release>())
      .def(
          "scan_counts",
          [](const Orchestrator& o, const std::string& id) {
            const AssemblyCounts c = o.scan_counts(id);
            py::dict d;
            d["added"] = c.added;
            d["duplicates"] = c.duplicates;
            d["stale"] = c.stale;
            d["unexpected"] = c.unexpected;
            d["complete_tiles"] = c.complete_tiles;
            d["total_tiles"] = c.total_tiles;
            d["lines_expected"] = c.lines_expected;
            return d;
          },
          py::arg("job_id"))
      .def(
          "missing_tiles",
          [](const Orchestrator& o, const std::string& id) {
            std::vector<std::pair<int, int>> out;
            for (const auto& k : o.missing_tiles(id)) out.emplace_back(k.tip_id, k.tile);
            return out;
          },
          py::arg("job_id"))
      .def("rescan_missing", &Orchestrator::rescan_missing, py::arg("job_id"))
      .def(
          "tile",
          [](const Orchestrator& o, const std::string& id, std::int32_t tip, int m) -> py::object {
            const auto t = o.tile(id, tip, m);
            if (!t) return py::none();
            py::dict d;
            d["tip_id"] = t->tip_id;
            d["tile"] = t->tile;
            d["tile_x"] = t->tile_x;
            d["tile_y"] = t->tile_y;
            d["pixel_nm"] = t->pixel_nm;
            d["owner_job"] = t->owner_job;
            d["forward"] = channels(t->forward, t->have_forward);
            d["backward"] = channels(t->backward, t->have_backward);
            d["forward_lines"] = t->forward_lines;
            d["backward_lines"] = t->backward_lines;
            d["duplicates"] = t->duplicates;
            d["nominal_origin_nm"] =
                std::make_pair(t->nominal_origin_nm.x(), t->nominal_origin_nm.y());
            d["start_time_s"] = t->start_time_s;
            d["complete"] = t->complete(static_cast<int>(t->have_forward.size()));
            return d;
          },
          py::arg("job_id"), py::arg("tip_id"), py::arg("tile"))
      .def(
          "telemetry",
          [](const Orchestrator& o, const std::string& node) -> py::object {
            const auto t = o.telemetry(node);
            if (!t) return py::none();
            py::dict d;
            d["node_id"] = t->node_id;
            d["sequence_number"] = t->sequence_number;
            d["time_s"] = t->time_s;
            d["z_nm"] =
                py::array_t<float>(static_cast<py::ssize_t>(t->z_nm.size()), t->z_nm.data());
            d["current_A"] = py::array_t<float>(static_cast<py::ssize_t>(t->current_A.size()),
                                                t->current_A.data());
            d["didz_raw_A"] = py::array_t<float>(static_cast<py::ssize_t>(t->didz_raw_A.size()),
                                                 t->didz_raw_A.data());
            d["error"] =
                py::array_t<float>(static_cast<py::ssize_t>(t->error.size()), t->error.data());
            d["mode"] =
                py::array_t<std::uint8_t>(static_cast<py::ssize_t>(t->mode.size()), t->mode.data());
            d["status"] = py::array_t<std::uint8_t>(static_cast<py::ssize_t>(t->status.size()),
                                                    t->status.data());
            const TelemetryStats s = o.telemetry_stats(node);
            d["received"] = s.received;
            d["sequence_gaps"] = s.sequence_gaps;
            return d;
          },
          py::arg("node_id"));
}

}  // namespace stmarray::python

#endif  // STMARRAY_HAVE_DDS
