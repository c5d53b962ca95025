// Bindings for multiplexer/: offline lock-in and notch bank over NumPy blocks.

#include <pybind11/complex.h>
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <memory>
#include <stdexcept>

#include "multiplexer/biquad.hpp"
#include "multiplexer/lock_in.hpp"
#include "multiplexer/notch_bank.hpp"
#include "python/bindings/bindings.hpp"

namespace py = pybind11;

namespace stmarray::python {

mux::LowpassKind parse_lowpass_kind(const std::string& kind) {
  if (kind == "butterworth") return mux::LowpassKind::butterworth;
  if (kind == "rc_cascade") return mux::LowpassKind::rc_cascade;
  throw std::invalid_argument("lpf_kind must be 'butterworth' or 'rc_cascade', got '" + kind + "'");
}
std::string lowpass_kind_name(mux::LowpassKind kind) {
  return kind == mux::LowpassKind::rc_cascade ? "rc_cascade" : "butterworth";
}

namespace {

// A single-channel notch bank for offline filtering.
class PyNotchBank {
 public:
  PyNotchBank(double fs, std::vector<double> tones, int harmonics, double bandwidth_hz, double depth_db)
      : fs_(fs) {
    if (!(fs > 0)) throw std::invalid_argument("NotchBank: sample_rate_hz must be > 0");
    if (tones.empty()) throw std::invalid_argument("NotchBank: give at least one frequency_hz");
    mux::NotchParams p;
    p.harmonics = harmonics;
    p.bandwidth_hz = bandwidth_hz;
    p.depth_db = depth_db;
    p.validate();
    bank_ = mux::NotchBank(1, fs, static_cast<int>(tones.size()), p);
    bank_.set_tones(0, tones);
  }
  Eigen::ArrayXd process(const Eigen::ArrayXd& x) {
    Eigen::ArrayXd out(x.size());
    Eigen::ArrayXd v(1);
    py::gil_scoped_release release;
    for (Eigen::Index i = 0; i < x.size(); ++i) {
      v[0] = x[i];
      bank_.step(v);
      out[i] = v[0];
    }
    return out;
  }
  std::complex<double> response(double f) const { return bank_.response(0, f); }
  void reset() { bank_.reset(); }
  const mux::NotchParams& params() const { return bank_.params(); }
  const std::vector<double>& tones() const { return bank_.tones(0); }
  double fs() const { return fs_; }

 private:
  double fs_;
  mux::NotchBank bank_;
};

}  // namespace

void bind_errors(py::module_& m) {
  // std::invalid_argument -> ValueError, std::out_of_range -> IndexError, std::logic_error and
  // other std::exception -> RuntimeError (pybind11 defaults); nothing extra yet.
  (void)m;
}

void bind_multiplexer(py::module_& m) {
  py::class_<mux::LockInParams>(m, "LockInParams")
      .def(py::init<>())
      .def_readwrite("frequency_hz", &mux::LockInParams::frequency_hz)
      .def_readwrite("lpf_cutoff_hz", &mux::LockInParams::lpf_cutoff_hz)
      .def_readwrite("lpf_order", &mux::LockInParams::lpf_order)
      .def_readwrite("hpf_cutoff_hz", &mux::LockInParams::hpf_cutoff_hz);

  py::class_<mux::LockIn>(m, "LockIn", "Digital lock-in: HPF -> I/Q mix -> LPF cascade; A = 2 sqrt(X^2+Y^2)")
      .def(py::init([](double fs, double f, double fc, int order, double hpf, const std::string& kind) {
             mux::LockInParams p;
             p.frequency_hz = f;
             p.lpf_cutoff_hz = fc;
             p.lpf_order = order;
             p.hpf_cutoff_hz = hpf;
             p.lpf_kind = parse_lowpass_kind(kind);
             return std::make_unique<mux::LockIn>(fs, p);
           }),
           py::arg("sample_rate_hz") = 1e5, py::arg("frequency_hz") = 2000.0,
           py::arg("lpf_cutoff_hz") = 300.0, py::arg("lpf_order") = 8,
           py::arg("hpf_cutoff_hz") = 20.0, py::arg("lpf_kind") = "butterworth")
      .def("process",
           [](mux::LockIn& self, const Eigen::ArrayXd& x) {
             mux::LockInOutput out;
             {
               py::gil_scoped_release release;
               out = self.process(x);
             }
             return py::make_tuple(out.x, out.y, out.amplitude, out.phase_rad);
           },
           py::arg("x"), "Process a block; returns (X, Y, amplitude, phase_rad) arrays.")
      .def("reset", &mux::LockIn::reset)
      .def_property_readonly("sample_rate_hz", &mux::LockIn::sample_rate_hz)
      .def_property_readonly("frequency_hz", [](const mux::LockIn& s) { return s.params().frequency_hz; })
      .def_property_readonly("lpf_cutoff_hz", [](const mux::LockIn& s) { return s.params().lpf_cutoff_hz; })
      .def_property_readonly("lpf_order", [](const mux::LockIn& s) { return s.params().lpf_order; })
      .def_property_readonly("hpf_cutoff_hz", [](const mux::LockIn& s) { return s.params().hpf_cutoff_hz; });

  py::class_<PyNotchBank>(m, "NotchBank", "Notches at every tone and its harmonics (one channel)")
      .def(py::init<double, std::vector<double>, int, double, double>(), py::arg("sample_rate_hz"),
           py::arg("frequencies_hz"), py::arg("harmonics") = 5, py::arg("bandwidth_hz") = 100.0,
           py::arg("depth_db") = 60.0)
      .def("process", &PyNotchBank::process, py::arg("x"))
      .def("response", &PyNotchBank::response, py::arg("frequency_hz"))
      .def("reset", &PyNotchBank::reset)
      .def_property_readonly("frequencies_hz", &PyNotchBank::tones)
      .def_property_readonly("sample_rate_hz", &PyNotchBank::fs)
      .def_property_readonly("harmonics", [](const PyNotchBank& s) { return s.params().harmonics; })
      .def_property_readonly("bandwidth_hz", [](const PyNotchBank& s) { return s.params().bandwidth_hz; })
      .def_property_readonly("depth_db", [](const PyNotchBank& s) { return s.params().depth_db; });

  m.def("lowpass_response",
        [](const std::string& kind, int order, double fc, double fs, double f) {
          return mux::cascade_response(mux::design_lowpass(parse_lowpass_kind(kind), order, fc, fs), f, fs);
        },
        py::arg("kind"), py::arg("order"), py::arg("cutoff_hz"), py::arg("sample_rate_hz"),
        py::arg("frequency_hz"), "Complex response of a designed lock-in low-pass at frequency_hz.");
}

}  // namespace stmarray::python
