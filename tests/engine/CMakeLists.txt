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
  target_link_libraries(test_engine_stream PRIVATE dslo_synth_lib dslo_test_alloc_counter)
  # The stream with the scan-to-map refinement (its own binary: it counts allocations too).
  dslo_engine_test(test_engine_stream_refine test_stream_refine.cpp)
  target_link_libraries(test_engine_stream_refine PRIVATE dslo_synth_lib dslo_test_alloc_counter)
endif()

# The installed tree as a user meets it: find_package(dslo) consumers (plain, and with PCL when
# dslo::pcl is built), a pkg-config consumer, the installed tools and default model, and the
# examples/ programs. The consumers get this build's CMAKE_CXX_FLAGS (a sanitizer build's flags),
# never -march=native.
set(consumer_pcl "")
if(TARGET dslo_pcl)
  set(consumer_pcl ${CMAKE_CURRENT_SOURCE_DIR}/consumer_pcl)
endif()
add_test(NAME engine.install_consumer
  COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${PROJECT_BINARY_DIR} -DSCRATCH=${DSLO_ENGINE_SCRATCH}/install
          -DSOURCE=${CMAKE_CURRENT_SOURCE_DIR}/consumer -DPCL_SOURCE=${consumer_pcl}
          -DEXAMPLES=${PROJECT_SOURCE_DIR}/examples
          -DWEIGHTS=${PROJECT_SOURCE_DIR}/tests/data/golden_small_weights.safetensors
          -DCXX=${CMAKE_CXX_COMPILER} "-DCXX_FLAGS=${CMAKE_CXX_FLAGS}"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run.cmake)
set_tests_properties(engine.install_consumer PROPERTIES TIMEOUT 600)
