// The Python module `chambercal`: the artifact readers of core/artifacts.h
// (python/artifact_dicts.h) and the per-sample compensation of
// thermal/compensator.h, vectorised over numpy arrays. Model.apply calls
// Compensator::Apply for every sample, so its numbers are those of
// `chambercal apply`, bit for bit.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <string>
#include <vector>

#include "core/artifacts.h"
#include "core/error.h"
#include "python/artifact_dicts.h"
#include "thermal/compensator.h"

namespace py = pybind11;

namespace chambercal::python {
namespace {

using InArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

Sensor ToSensor(const std::string& name) {
  Sensor s;
  if (!ParseSensorName(name, &s)) {
    throw py::value_error("sensor must be 'accel' or 'gyro', not '" + name + "'");
  }
  return s;
}

// The number of samples of raw (N, 3) and temp_c (N,); throws ValueError
// when the shapes do not fit.
py::ssize_t SampleCount(const InArray& raw, const InArray& temp_c) {
  if (raw.ndim() != 2 || raw.shape(1) != 3) {
    throw py::value_error("raw must be an (N, 3) array of raw outputs, one sample a row");
  }
  if (temp_c.ndim() != 1 || temp_c.shape(0) != raw.shape(0)) {
    throw py::value_error("temp_c must be an (N,) array, one temperature per row of raw (" +
                          std::to_string(raw.shape(0)) + " rows)");
  }
  return raw.shape(0);
}

// An (N, *tail) array whose row i f(raw row i, temp_c[i], row i) fills, the
// rows computed without the GIL.
template <typename F>
py::array_t<double> MapRows(const InArray& raw, const InArray& temp_c,
                            const std::vector<py::ssize_t>& tail, const F& f) {
  const py::ssize_t n = SampleCount(raw, temp_c);
  std::vector<py::ssize_t> shape{n};
  shape.insert(shape.end(), tail.begin(), tail.end());
  py::array_t<double> out(shape);
  const py::ssize_t stride = n == 0 ? 0 : out.size() / n;
  const double* r = raw.data();
  const double* t = temp_c.data();
  double* o = out.mutable_data();
  {
    py::gil_scoped_release unlocked;
    for (py::ssize_t i = 0; i < n; ++i) {
      f(Eigen::Vector3d(r[3 * i], r[3 * i + 1], r[3 * i + 2]), t[i], o + i * stride);
    }
  }
  return out;
}

// A model.json with the Compensator of thermal/compensator.h.
class Model {
 public:
  explicit Model(const std::string& path) : comp_(ReadModel(path)) {}

  const ThermalModel& model() const { return comp_.model(); }

  // Compensator::Apply of every row: (N, 3), SI units, platform frame; with
  // the rows' specific force (N, 3) [m/s^2], the gyroscope by
  // Compensator::ApplyGyro (the model's g-sensitivity taken off).
  py::array_t<double> Apply(const InArray& raw, const InArray& temp_c, const std::string& sensor,
                            const py::object& specific_force) const {
    const Sensor s = ToSensor(sensor);
    if (s == Sensor::kAccel || specific_force.is_none()) {
      return MapRows(raw, temp_c, {3}, [&](const Eigen::Vector3d& r, double t, double* o) {
        Eigen::Map<Eigen::Vector3d> row(o);
        row = comp_.Apply(s, r, t);
      });
    }
    const py::ssize_t n = SampleCount(raw, temp_c);
    const InArray f = InArray::ensure(specific_force);
    if (!f || f.ndim() != 2 || f.shape(1) != 3 || f.shape(0) != n) {
      throw py::value_error(
          "specific_force must be an (N, 3) array, the accelerometer's apply() output of the "
          "same samples [m/s^2], one row per row of raw");
    }
    const double* fd = f.data();
    py::ssize_t i = 0;  // MapRows visits the rows in order
    return MapRows(raw, temp_c, {3}, [&](const Eigen::Vector3d& r, double t, double* o) {
      Eigen::Map<Eigen::Vector3d> row(o);
      row = comp_.ApplyGyro(r, Eigen::Vector3d(fd[3 * i], fd[3 * i + 1], fd[3 * i + 2]), t);
      ++i;
    });
  }

  // Compensator::ApplyCovariance of every row: (N, 3, 3), SI units^2.
  py::array_t<double> ApplyCovariance(const InArray& raw, const InArray& temp_c,
                                      const std::string& sensor) const {
    const Sensor s = ToSensor(sensor);
    return MapRows(raw, temp_c, {3, 3}, [&](const Eigen::Vector3d& r, double t, double* o) {
      Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> row(o);
      row = comp_.ApplyCovariance(s, r, t);
    });
  }

  // True where temp_c is outside the model's validity range, i.e. where
  // apply() clamped it to the nearest end.
  py::array_t<bool> Clamped(const InArray& temp_c) const {
    py::array_t<bool> out(temp_c.request().shape);
    const double* t = temp_c.data();
    bool* o = out.mutable_data();
    for (py::ssize_t i = 0; i < temp_c.size(); ++i) {
      o[i] = t[i] != std::clamp(t[i], model().t_min_c, model().t_max_c);
    }
    return out;
  }

  // The 12 parameters of eq. 5 at temp_c, clamped to the validity range as
  // apply() does: {name: float} for a number, {name: array} for an array.
  py::dict Parameters(const py::object& temp_c, const std::string& sensor) const {
    const Sensor s = ToSensor(sensor);
    const InArray t = InArray::ensure(temp_c);
    if (!t) throw py::value_error("temp_c must be a number or an array of numbers");
    std::vector<ParamVector> values(static_cast<size_t>(t.size()));
    for (py::ssize_t i = 0; i < t.size(); ++i) {
      const double tc = std::clamp(t.data()[i], model().t_min_c, model().t_max_c);
      values[static_cast<size_t>(i)] = model().Evaluate(s, tc).ToVector();
    }
    py::dict d;
    for (int p = 0; p < kNumParams; ++p) {
      if (t.ndim() == 0) {
        d[ParamNames()[p]] = values[0][p];
        continue;
      }
      py::array_t<double> a(t.request().shape);
      for (size_t i = 0; i < values.size(); ++i) a.mutable_data()[i] = values[i][p];
      d[ParamNames()[p]] = a;
    }
    return d;
  }

 private:
  Compensator comp_;
};

// chambercal::Error as Python exceptions: an I/O error (file missing,
// unreadable) as OSError, every other as chambercal.Error (a ValueError),
// with the message the command line prints.
void RegisterErrors(py::module_& m) {
  static py::exception<Error> error(m, "Error", PyExc_ValueError);
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const Error& e) {
      if (e.kind() == ErrorKind::kIo) {
        PyErr_SetString(PyExc_OSError, e.what());
      } else {
        error(e.what());
      }
    }
  });
}

}  // namespace
}  // namespace chambercal::python

PYBIND11_MODULE(chambercal, m) {
  using namespace chambercal;
  using python::Model;
  m.doc() =
      "chambercal artifacts and temperature compensation.\n\n"
      "read_plateaus/read_fit/read_model return an artifact as a dict of plain values and numpy\n"
      "arrays; Model(path) compensates raw samples with a model.json as `chambercal apply` does.";
  python::RegisterErrors(m);
  py::list names;
  for (const char* n : ParamNames()) names.append(n);
  m.attr("PARAM_NAMES") = py::tuple(names);
  m.attr("__version__") = CHAMBERCAL_VERSION;

  m.def(
      "read_plateaus",
      [](const std::string& path) { return python::PlateausDict(ReadPlateaus(path)); },
      py::arg("path"), "plateaus.json (chambercal ingest) as a dict");
  m.def(
      "read_fit", [](const std::string& path) { return python::FitDict(ReadFit(path)); },
      py::arg("path"), "fit.json (chambercal fit) as a dict");
  m.def(
      "read_model", [](const std::string& path) { return python::ModelDict(ReadModel(path)); },
      py::arg("path"), "model.json (chambercal thermal) as a dict");

  py::class_<Model>(m, "Model",
                    "A temperature model (model.json) and the per-sample compensation of "
                    "chambercal::Compensator.")
      .def(py::init<const std::string&>(), py::arg("path"))
      .def_property_readonly("unit_id", [](const Model& x) { return x.model().unit_id; })
      .def_property_readonly("t_ref_c", [](const Model& x) { return x.model().t_ref_c; })
      .def_property_readonly(
          "t_min_c", [](const Model& x) { return x.model().t_min_c; },
          "lower end of the validity range [degC]")
      .def_property_readonly(
          "t_max_c", [](const Model& x) { return x.model().t_max_c; },
          "upper end of the validity range [degC]")
      .def(
          "to_dict", [](const Model& x) { return python::ModelDict(x.model()); },
          "the model as read_model returns it")
      .def("apply", &Model::Apply, py::arg("raw"), py::arg("temp_c"), py::arg("sensor"),
           py::arg("specific_force") = py::none(),
           "Calibrated values (N, 3) in the platform frame, SI units (m/s^2 or rad/s), of raw\n"
           "outputs raw (N, 3, the log's units) at sensor temperatures temp_c (N,) [degC];\n"
           "sensor 'accel' or 'gyro'. Temperatures outside [t_min_c, t_max_c] are clamped to\n"
           "it (see clamped()). For the gyroscope, specific_force (N, 3) [m/s^2], the\n"
           "accelerometer's apply() output of the same samples, takes the model's\n"
           "g-sensitivity K_g f off the gyro as `chambercal apply` does; without it the\n"
           "gyroscope gets the 12-parameter correction (Compensator::Apply).")
      .def("apply_covariance", &Model::ApplyCovariance, py::arg("raw"), py::arg("temp_c"),
           py::arg("sensor"),
           "Covariance (N, 3, 3) [SI units^2] of apply()'s result that the model's coefficient\n"
           "uncertainty causes (the raw samples' own noise not included).")
      .def("clamped", &Model::Clamped, py::arg("temp_c"),
           "True where temp_c is outside the validity range (apply() clamps it)")
      .def("parameters", &Model::Parameters, py::arg("temp_c"), py::arg("sensor"),
           "The 12 parameters (k_x .. alpha_zy, PARAM_NAMES) at temp_c [degC], clamped to the\n"
           "validity range: {name: float} for a number, {name: array} for an array.");
}
