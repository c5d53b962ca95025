// Bindings for sim/ parameters and surfaces (the physics a simulated tip bank is built from).

#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <memory>

#include "python/bindings/bindings.hpp"
#include "sim/hv_amplifier_bank.hpp"
#include "sim/junction.hpp"
#include "sim/preamp_bank.hpp"
#include "sim/quantizer.hpp"
#include "sim/surface.hpp"
#include "sim/z_actuator_bank.hpp"

namespace py = pybind11;

namespace stmarray::python {

void bind_sim(py::module_& m) {
  py::class_<sim::SurfaceSample>(m, "SurfaceSample")
      .def_readonly("height_nm", &sim::SurfaceSample::height_nm)
      .def_readonly("barrier_eV", &sim::SurfaceSample::barrier_eV)
      .def_readonly("conductance_S", &sim::SurfaceSample::conductance_S)
      .def("__repr__", [](const sim::SurfaceSample& s) {
        return "SurfaceSample(height_nm=" + std::to_string(s.height_nm) + ", barrier_eV=" +
               std::to_string(s.barrier_eV) + ", conductance_S=" + std::to_string(s.conductance_S) + ")";
      });

  py::class_<sim::Surface, std::shared_ptr<sim::Surface>>(m, "Surface")
      .def("sample", &sim::Surface::sample, py::arg("x_nm"), py::arg("y_nm"))
      .def("sample_many",
           [](const sim::Surface& s, const Eigen::ArrayXd& x, const Eigen::ArrayXd& y) {
             if (x.size() != y.size()) throw std::invalid_argument("sample_many: x_nm and y_nm differ in length");
             Eigen::ArrayXd h(x.size()), phi(x.size()), sigma(x.size());
             {
               py::gil_scoped_release release;
               s.sample_many(x, y, h, phi, sigma);
             }
             return py::make_tuple(h, phi, sigma);
           },
           py::arg("x_nm"), py::arg("y_nm"), "Returns (height_nm, barrier_eV, conductance_S) arrays.");

  using CP = sim::CorrugatedSurface::Params;
  py::class_<CP>(m, "CorrugatedSurfaceParams")
      .def(py::init<>())
      .def_readwrite("period_x_nm", &CP::period_x_nm)
      .def_readwrite("period_y_nm", &CP::period_y_nm)
      .def_readwrite("amplitude_x_nm", &CP::amplitude_x_nm)
      .def_readwrite("amplitude_y_nm", &CP::amplitude_y_nm)
      .def_readwrite("barrier_eV", &CP::barrier_eV)
      .def_readwrite("conductance_S", &CP::conductance_S)
      .def_readwrite("barrier_rel", &CP::barrier_rel)
      .def_readwrite("conductance_rel", &CP::conductance_rel)
      .def_readwrite("step_x_nm", &CP::step_x_nm)
      .def_readwrite("step_nm", &CP::step_nm);
  py::class_<sim::CorrugatedSurface, sim::Surface, std::shared_ptr<sim::CorrugatedSurface>>(
      m, "CorrugatedSurface")
      .def(py::init<const CP&>(), py::arg("params"))
      .def_property_readonly("params", &sim::CorrugatedSurface::params);

  py::enum_<sim::ActuatorKind>(m, "ActuatorKind")
      .value("piezotube", sim::ActuatorKind::piezotube)
      .value("mems", sim::ActuatorKind::mems);

  using AP = sim::ZActuatorParams;
  py::class_<AP>(m, "ZActuatorParams")
      .def(py::init<>())
      .def_static("piezotube", &AP::piezotube)
      .def_static("mems", &AP::mems)
      .def_readwrite("kind", &AP::kind)
      .def_readwrite("resonance_hz", &AP::resonance_hz)
      .def_readwrite("quality_factor", &AP::quality_factor)
      .def_readwrite("stiffness_N_per_m", &AP::stiffness_N_per_m)
      .def_readwrite("temperature_K", &AP::temperature_K)
      .def_readwrite("sensitivity_nm_per_V", &AP::sensitivity_nm_per_V)
      .def_readwrite("gap_nm", &AP::gap_nm)
      .def_readwrite("electrode_area_m2", &AP::electrode_area_m2)
      .def_readwrite("bias_V", &AP::bias_V)
      .def("validate", &AP::validate);

  py::class_<sim::HvAmplifierParams>(m, "HvAmplifierParams")
      .def(py::init<>())
      .def_readwrite("gain", &sim::HvAmplifierParams::gain)
      .def_readwrite("pole_hz", &sim::HvAmplifierParams::pole_hz);

  py::class_<sim::PreampParams>(m, "PreampParams")
      .def(py::init<>())
      .def_readwrite("gain_V_per_A", &sim::PreampParams::gain_V_per_A)
      .def_readwrite("cutoff_hz", &sim::PreampParams::cutoff_hz)
      .def_readwrite("order", &sim::PreampParams::order)
      .def_readwrite("quality_factor", &sim::PreampParams::quality_factor)
      .def_readwrite("input_noise_A_per_rtHz", &sim::PreampParams::input_noise_A_per_rtHz);

  py::class_<sim::Quantizer>(m, "Quantizer")
      .def(py::init<>())
      .def_readwrite("bits", &sim::Quantizer::bits)
      .def_readwrite("range_V", &sim::Quantizer::range_V)
      .def("quantize", &sim::Quantizer::quantize, py::arg("v"))
      .def("lsb_V", &sim::Quantizer::lsb_V);

  m.def("junction_current_A", py::overload_cast<double, double, double, double>(&sim::Junction::current_A), py::arg("gap_nm"), py::arg("barrier_eV"),
        py::arg("conductance_S"), py::arg("bias_V"),
        "i = sigma V_b exp(-10.25 sqrt(phi) gap[nm]); contact (gap <= 0) saturates at sigma V_b.");
  m.def("two_kappa_per_nm", &sim::Junction::two_kappa_per_nm, py::arg("barrier_eV"));
}

}  // namespace stmarray::python
