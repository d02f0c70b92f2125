# The Python module `dslo` (nanobind): dslo._dslo wraps libdslo's public API (Model, Odometry,
# OdometryOptions, FrameResult) and the selection kernels (FPS, kNN, ball query). Built when
# DSLO_PYTHON is on, which bindings/python/pyproject.toml (scikit-build-core) sets; the wheel
# holds the package (bindings/python/dslo/), the extension, libdslo.so beside it and the default model.
find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
# scikit-build-core puts nanobind on CMAKE_PREFIX_PATH; a plain CMake build asks the Python that
# CMake found (Python_EXECUTABLE) where its nanobind is.
find_package(nanobind CONFIG QUIET)
if(NOT nanobind_FOUND)
  execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
    OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE)
  find_package(nanobind CONFIG REQUIRED)
endif()

nanobind_add_module(_dslo NB_STATIC NB_SUPPRESS_WARNINGS
  src/module.cpp
  src/odometry.cpp
  src/selection.cpp
  src/training.cpp)
# The selection kernels are linked in from their static library (they are not libdslo's API,
# although libdslo.so happens to export them), hence before dslo on the link line; their symbols
# stay inside the extension, so they never interpose on libdslo's own copies.
target_link_libraries(_dslo PRIVATE dslo_kernels dslo dslo_warnings)
target_link_options(_dslo PRIVATE -Wl,--exclude-libs,ALL)
target_compile_options(_dslo PRIVATE -O3)
target_compile_definitions(_dslo PRIVATE DSLO_PYTHON_VERSION="${PROJECT_VERSION}")
# libdslo.so sits beside the extension in the installed package.
set_target_properties(_dslo PROPERTIES INSTALL_RPATH "$ORIGIN")

# Only this component goes into the wheel (pyproject.toml: install.components).
install(TARGETS _dslo LIBRARY DESTINATION dslo COMPONENT python)
# One file under the library's SONAME (a wheel cannot hold the symlinks of the versioned names).
get_target_property(dslo_soversion dslo SOVERSION)
install(FILES $<TARGET_FILE:dslo> DESTINATION dslo RENAME libdslo.so.${dslo_soversion}
  COMPONENT python)
install(FILES ${PROJECT_SOURCE_DIR}/models/dslo_default.safetensors
              ${PROJECT_SOURCE_DIR}/models/MODEL_CARD.md
  DESTINATION dslo/models COMPONENT python)
