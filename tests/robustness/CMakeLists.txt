# Reliability (issue 10): what bad frames, absurd poses and hostile files do to the engine. The
# tests here must stay fast (each well under a few seconds).
set(DSLO_ROBUSTNESS_SCRATCH ${CMAKE_CURRENT_BINARY_DIR}/scratch)
file(MAKE_DIRECTORY ${DSLO_ROBUSTNESS_SCRATCH})
set(sources test_kernels_nonfinite.cpp)
if(TARGET dslo_synth_lib)  # the stream tests feed the project's synthetic sequence (tools/synth)
  list(APPEND sources test_frame_health.cpp)
endif()
add_executable(test_robustness ${sources})
target_link_libraries(test_robustness PRIVATE dslo_internal dslo_catch_main dslo_warnings dslo_arch)
if(TARGET dslo_synth_lib)
  target_link_libraries(test_robustness PRIVATE dslo_synth_lib)
endif()
target_include_directories(test_robustness PRIVATE ${PROJECT_SOURCE_DIR}/tests/engine)
target_compile_definitions(test_robustness PRIVATE
  DSLO_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data"
  DSLO_TEST_SCRATCH_DIR="${DSLO_ROBUSTNESS_SCRATCH}"
  DSLO_MODELS_DIR="${PROJECT_SOURCE_DIR}/models")
# GCC 12 false positive inside avx512fintrin.h when Eigen's fixed-size code is inlined.
target_compile_options(test_robustness PRIVATE -Wno-maybe-uninitialized)
catch_discover_tests(test_robustness TEST_PREFIX "robustness.")

# The soak (scripts/soak.sh runs the long form): frames through one stream, RSS and latency. The
# short form here: 120 frames of the default model, RSS flat and no heap growth after a 40-frame
# warm-up.
if(TARGET dslo_synth_lib)
  add_executable(dslo_soak soak.cpp)
  target_link_libraries(dslo_soak PRIVATE dslo dslo_synth_lib dslo_warnings dslo_arch)
  target_compile_definitions(dslo_soak PRIVATE DSLO_MODELS_DIR="${PROJECT_SOURCE_DIR}/models")
  target_compile_options(dslo_soak PRIVATE -Wno-maybe-uninitialized)
  add_test(NAME robustness.soak_short
           COMMAND dslo_soak --frames 120 --warmup 40 --loop 30 --columns 128 --threads 1 --check)
  # ... and with the scan-to-map refinement (docs/refinement.md): its map is allocated once.
  add_test(NAME robustness.soak_refine_short
           COMMAND dslo_soak --frames 150 --warmup 50 --loop 30 --columns 128 --threads 1 --refine
                   --check)
endif()
