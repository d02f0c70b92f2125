# Fuzz targets (issue 10; fuzz/README.md): the weights loader and a stream of scans.
#   DSLO_BUILD_FUZZERS=ON (clang with -fsanitize=fuzzer-no-link; scripts/fuzz.sh sets it up):
#     fuzz_weights, fuzz_stream, linked with libFuzzer.
#   Otherwise: fuzz_weights_replay, fuzz_stream_replay, linked with replay_main.cpp, run the
#     committed corpus and every kept crash under ctest with any compiler; and, when clang++ is
#     installed, fuzz.smoke runs each libFuzzer target for a few seconds (scripts/fuzz.sh).
option(DSLO_BUILD_FUZZERS "Build the libFuzzer targets (needs clang)" OFF)

set(targets weights)
if(TARGET dslo_synth_lib)  # the stream target starts from the synthetic sequence (tools/synth)
  list(APPEND targets stream)
endif()

foreach(target ${targets})
  if(DSLO_BUILD_FUZZERS)
    set(exe fuzz_${target})
    add_executable(${exe} fuzz_${target}.cpp)
    target_link_options(${exe} PRIVATE -fsanitize=fuzzer)
  else()
    set(exe fuzz_${target}_replay)
    add_executable(${exe} fuzz_${target}.cpp replay_main.cpp)
    add_test(NAME fuzz.replay.${target}
             COMMAND ${exe} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${target}
                     ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${target})
  endif()
  target_link_libraries(${exe} PRIVATE dslo_internal dslo_warnings dslo_arch)
  if(target STREQUAL "stream")
    target_link_libraries(${exe} PRIVATE dslo_synth_lib)
  endif()
  target_include_directories(${exe} PRIVATE ${PROJECT_SOURCE_DIR}/tests/engine)
  target_compile_definitions(${exe} PRIVATE DSLO_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data")
  # GCC 12 false positive inside avx512fintrin.h when Eigen's fixed-size code is inlined.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
    target_compile_options(${exe} PRIVATE -Wno-maybe-uninitialized)
  endif()
endforeach()

if(NOT DSLO_BUILD_FUZZERS)
  find_program(DSLO_CLANGXX NAMES clang++ clang++-14)
  if(DSLO_CLANGXX)
    # Builds build/fuzz-clang once (a few minutes; later runs rebuild only what changed), then
    # runs each target for 5 s on the committed corpus.
    add_test(NAME fuzz.smoke
             COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/fuzz.sh --seconds 5
                     --build-dir ${PROJECT_BINARY_DIR}/fuzz-clang)
    set_tests_properties(fuzz.smoke PROPERTIES TIMEOUT 1500 RUN_SERIAL TRUE)
  else()
    message(STATUS "fuzz: clang++ not found; the short libFuzzer run (fuzz.smoke) is skipped")
  endif()
endif()
