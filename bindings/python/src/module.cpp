// dslo._dslo: the extension behind `import dslo` (bindings/python/dslo/__init__.py).
#include <nanobind/nanobind.h>

#include "bindings.hpp"
#include "dslo/error.hpp"
#include "dslo/version.hpp"

NB_MODULE(_dslo, m) {
  m.doc() = "libdslo: DSLO LiDAR odometry (Model, Odometry) and its selection kernels";
  m.attr("__version__") = DSLO_VERSION_STRING;
  // Every dslo::Error (a bad weights file, bad options, a bad T_cam_lidar) is a dslo.Error with
  // the library's message; std::invalid_argument from the kernels is a ValueError (nanobind).
  nanobind::exception<dslo::Error>(m, "Error", PyExc_RuntimeError);
  dslo::python::bind_odometry(m);
  dslo::python::bind_selection(m);
  dslo::python::bind_training(m);
}
