# Engine tests: weights loader, parity with the reference's golden vectors, stream behaviour.
set(DSLO_ENGINE_SCRATCH ${CMAKE_CURRENT_BINARY_DIR}/scratch)
file(MAKE_DIRECTORY ${DSLO_ENGINE_SCRATCH})

function(dslo_engine_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE dslo_internal dslo_catch_main dslo_warnings dslo_arch)
  target_compile_definitions(${name} PRIVATE
    DSLO_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data"
    DSLO_TEST_SCRATCH_DIR="${DSLO_ENGINE_SCRATCH}")
  # GCC 12 false positive inside avx512fintrin.h when Eigen's fixed-size code is inlined.
  target_compile_options(${name} PRIVATE -Wno-maybe-uninitialized)
  catch_discover_tests(${name})
endfunction()

dslo_engine_test(test_engine_weights test_weights.cpp)
dslo_engine_test(test_engine_parity test_parity.cpp)
# The stream tests feed the project's synthetic sequence (tools/synth).
if(TARGET dslo_synth_lib)
  dslo_engine_test(test_engine_stream test_stream.cpp)
  target_link_libraries(test_engine_stream PRIVATE dslo_synth_lib)
endif()

# find_package(dslo) from an installed tree, in a project built without -march=native.
add_test(NAME engine.install_consumer
  COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${PROJECT_BINARY_DIR} -DSCRATCH=${DSLO_ENGINE_SCRATCH}/install
          -DSOURCE=${CMAKE_CURRENT_SOURCE_DIR}/consumer
          -DWEIGHTS=${PROJECT_SOURCE_DIR}/tests/data/golden_small_weights.safetensors
          -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run.cmake)
set_tests_properties(engine.install_consumer PROPERTIES TIMEOUT 300)
