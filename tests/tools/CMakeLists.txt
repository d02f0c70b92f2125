# Tests of the tools: the metric and I/O libraries (Catch2) and the command lines (ctest).
if(NOT TARGET dslo_metrics)  # configured with DSLO_BUILD_TOOLS=OFF
  return()
endif()

# The real KITTI ground truth lives in ../shared beside the repository (CI: <repo>/../shared).
get_filename_component(DSLO_SHARED_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../../../shared ABSOLUTE)

add_executable(test_tools_metrics test_metrics.cpp test_io.cpp test_scan_sequence.cpp
                                  test_synth.cpp test_stats.cpp test_plot.cpp)
target_link_libraries(test_tools_metrics PRIVATE dslo_metrics dslo_synth_lib dslo_tool_util
                                                 dslo_catch_main dslo_warnings)
target_compile_definitions(test_tools_metrics PRIVATE
  DSLO_SHARED_DIR="${DSLO_SHARED_DIR}")
catch_discover_tests(test_tools_metrics TEST_PREFIX "tools.")

# dslo_bench's FLOP count and GEMM timer (bench/frame_gemms, bench/gemm_rate; issue 15).
if(TARGET dslo_bench_gemms)
  add_executable(test_bench_gemms test_frame_gemms.cpp)
  target_link_libraries(test_bench_gemms PRIVATE dslo_bench_gemms dslo_catch_main dslo_warnings)
  catch_discover_tests(test_bench_gemms TEST_PREFIX "tools.")
endif()

# Reading scans (issue 13): the tools' reader (.pcd and .ply through PCL where it was found), and
# scan_io.cpp compiled once more without PCL, where .pcd and .ply must be refused, saying why.
set(tools_with_pcl 0)
if(TARGET dslo_scan_pcl)
  set(tools_with_pcl 1)
endif()
add_executable(test_tools_scan_io test_scan_io.cpp)
target_link_libraries(test_tools_scan_io PRIVATE dslo_scan_io dslo_catch_main dslo_warnings)
target_compile_definitions(test_tools_scan_io PRIVATE DSLO_TEST_WITH_PCL=${tools_with_pcl})
catch_discover_tests(test_tools_scan_io TEST_PREFIX "tools.")
add_executable(test_tools_scan_io_no_pcl test_scan_io.cpp
                                         ${PROJECT_SOURCE_DIR}/tools/common/scan_io.cpp)
target_link_libraries(test_tools_scan_io_no_pcl PRIVATE dslo_io dslo_catch_main dslo_warnings)
target_compile_definitions(test_tools_scan_io_no_pcl PRIVATE DSLO_TEST_WITH_PCL=0
                                                             DSLO_TOOLS_WITH_PCL=0)
catch_discover_tests(test_tools_scan_io_no_pcl TEST_PREFIX "tools.no_pcl.")

# The PCL adapter against the raw-array push (needs the engine, PCL and the small test model).
if(TARGET dslo_pcl)
  add_executable(test_tools_pcl test_pcl.cpp)
  target_link_libraries(test_tools_pcl PRIVATE dslo_pcl dslo_synth_lib dslo_catch_main dslo_warnings)
  get_filename_component(DSLO_TEST_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../data ABSOLUTE)
  target_compile_definitions(test_tools_pcl PRIVATE DSLO_TEST_DATA_DIR="${DSLO_TEST_DATA_DIR}")
  catch_discover_tests(test_tools_pcl TEST_PREFIX "tools.")
endif()

# ---- Command-line smoke tests: --help, a small run, and the error messages of bad inputs ----
set(cli ${CMAKE_CURRENT_BINARY_DIR}/cli)
set(run_cli ${CMAKE_COMMAND} -P ${CMAKE_CURRENT_SOURCE_DIR}/run_cli.cmake)
function(dslo_cli_test name rc regex cmd)
  add_test(NAME tools.cli.${name}
           COMMAND ${CMAKE_COMMAND} -DCMD=${cmd} -DRC=${rc} -DREGEX=${regex} ${ARGN}
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/run_cli.cmake)
endfunction()

foreach(tool dslo_eval dslo_synth dslo_run dslo_bench)
  if(TARGET ${tool})
    dslo_cli_test(${tool}.help 0 "usage: ${tool}" "$<TARGET_FILE:${tool}>|--help")
    dslo_cli_test(${tool}.bad_option 2 "unknown option --nope.*Try '${tool} --help'"
                  "$<TARGET_FILE:${tool}>|--nope")
  endif()
endforeach()

# A small synthetic sequence for the runs below (fixture), and broken copies of it.
add_test(NAME tools.cli.synth_sequence
         COMMAND dslo_synth ${cli}/seq/00 --frames 4 --columns 360)
set_tests_properties(tools.cli.synth_sequence PROPERTIES FIXTURES_SETUP cli_seq)
add_test(NAME tools.cli.bad_inputs
         COMMAND ${CMAKE_COMMAND} -DSRC=${cli}/seq/00 -DDST=${cli}/bad -P
                 ${CMAKE_CURRENT_SOURCE_DIR}/make_bad_inputs.cmake)
set_tests_properties(tools.cli.bad_inputs PROPERTIES FIXTURES_REQUIRED cli_seq
                                                     FIXTURES_SETUP cli_bad)

dslo_cli_test(dslo_eval.too_short 1 "too short for any segment"
              "$<TARGET_FILE:dslo_eval>|${cli}/seq/00/poses.txt|${cli}/seq/00/poses.txt")
set_tests_properties(tools.cli.dslo_eval.too_short PROPERTIES FIXTURES_REQUIRED cli_seq)
dslo_cli_test(dslo_eval.missing 1 "nope.txt: cannot open pose file"
              "$<TARGET_FILE:dslo_eval>|${cli}/nope.txt|${cli}/nope.txt")
if(EXISTS ${DSLO_SHARED_DIR}/kitti/poses/00.txt)
  dslo_cli_test(dslo_eval.kitti 0 "RTE +0.0000 %.*800 +375"
                "$<TARGET_FILE:dslo_eval>|${DSLO_SHARED_DIR}/kitti/poses/00.txt|${DSLO_SHARED_DIR}/kitti/poses/00.txt|--plot|${cli}/00.svg")
  dslo_cli_test(dslo_eval.json 0 "\"ate_rmse_m\".*\"per_length\".*\"rre_deg_per_100m\".*\"rte_pct\".*\"segments\": 3283"
                "$<TARGET_FILE:dslo_eval>|${DSLO_SHARED_DIR}/kitti/poses/00.txt|${DSLO_SHARED_DIR}/kitti/poses/00.txt|--json")
  dslo_cli_test(dslo_eval.lengths 1 "different lengths: .*01.txt has 1101 poses"
                "$<TARGET_FILE:dslo_eval>|${DSLO_SHARED_DIR}/kitti/poses/01.txt|${DSLO_SHARED_DIR}/kitti/poses/00.txt")
else()
  message(STATUS "tests/tools: ${DSLO_SHARED_DIR}/kitti not found; the KITTI CLI tests are skipped")
endif()

# dslo_run and dslo_bench with the small untrained model of the reference (tests/data).
set(small_model ${CMAKE_CURRENT_SOURCE_DIR}/../data/golden_small_weights.safetensors)
if(TARGET dslo_run AND EXISTS ${small_model})
  set(run "$<TARGET_FILE:dslo_run>")
  dslo_cli_test(dslo_run.small 0 "untrained.*frames +4 \\(3 ok, 1 first, 0 failed the health check\\).*ground truth"
                "${run}|${cli}/seq/00|--weights|${small_model}|--out|${cli}/run.txt|--threads|2"
                -DOUT_FILE=${cli}/run.txt -DOUT_LINES=4)
  dslo_cli_test(dslo_run.tum_range 0 "frames 1..2 of 4"
                "${run}|${cli}/seq/00|--weights|${small_model}|--format|tum|--first|1|--last|2|--out|${cli}/run_tum.txt|--quiet"
                -DOUT_FILE=${cli}/run_tum.txt -DOUT_LINES=2)
  dslo_cli_test(dslo_run.switches 0 "frames +4 \\(3 ok, 1 first, 0 failed the health check\\)"
                "${run}|${cli}/seq/00|--weights|${small_model}|--no-reuse|--no-sequential-init|--no-temporal|--relay|nearest|--quiet|--out|${cli}/run_switches.txt"
                -DOUT_FILE=${cli}/run_switches.txt -DOUT_LINES=4)
  dslo_cli_test(dslo_run.bad_relay 2 "--relay: expected learned or nearest, got 'bogus'"
                "${run}|${cli}/seq/00|--weights|${small_model}|--relay|bogus")
  # The scan-to-map refinement (docs/refinement.md): after the network, and from constant
  # velocity alone; its switches need --refine.
  dslo_cli_test(dslo_run.refine 0 "frames +4 \\(3 ok, 1 first.*refinement +[0-9]+ applied, 1 map_started.*de-skew +on"
                "${run}|${cli}/seq/00|--weights|${small_model}|--refine|--quiet|--out|${cli}/run_refine.txt"
                -DOUT_FILE=${cli}/run_refine.txt -DOUT_LINES=4)
  dslo_cli_test(dslo_run.refine_cv 0 "refinement +3 applied, 1 map_started. 3 from constant velocity"
                "${run}|${cli}/seq/00|--weights|${small_model}|--refine|--refine-prior|cv|--no-deskew|--quiet|--out|${cli}/run_refine_cv.txt"
                -DOUT_FILE=${cli}/run_refine_cv.txt -DOUT_LINES=4)
  dslo_cli_test(dslo_run.refine_needed 2 "--refine-prior, --refine-seed, --deskew and --no-deskew need the refinement"
                "${run}|${cli}/seq/00|--weights|${small_model}|--no-refine|--no-deskew")
  dslo_cli_test(dslo_run.no_refine 0 "frames +4 \\(3 ok, 1 first"
                "${run}|${cli}/seq/00|--weights|${small_model}|--no-refine|--quiet|--out|${cli}/run_no_refine.txt"
                -DNOT_REGEX=refinement -DOUT_FILE=${cli}/run_no_refine.txt -DOUT_LINES=4)
  dslo_cli_test(dslo_run.bad_refine_prior 2 "--refine-prior: expected network or cv, got 'gps'"
                "${run}|${cli}/seq/00|--weights|${small_model}|--refine|--refine-prior|gps")
  # De-skewing: decided from the scans by default (too few moving frames here: it stays on),
  # forced on or off by a flag, not both.
  dslo_cli_test(dslo_run.deskew_on 0 "de-skew +on \\(--deskew\\)"
                "${run}|${cli}/seq/00|--weights|${small_model}|--deskew|--quiet|--out|${cli}/run_deskew.txt")
  dslo_cli_test(dslo_run.deskew_both 2 "--deskew and --no-deskew exclude each other"
                "${run}|${cli}/seq/00|--weights|${small_model}|--deskew|--no-deskew")
  set_tests_properties(tools.cli.dslo_run.small tools.cli.dslo_run.tum_range tools.cli.dslo_run.switches
                       tools.cli.dslo_run.bad_relay tools.cli.dslo_run.refine tools.cli.dslo_run.refine_cv
                       tools.cli.dslo_run.refine_needed tools.cli.dslo_run.bad_refine_prior
                       tools.cli.dslo_run.no_refine tools.cli.dslo_run.deskew_on
                       tools.cli.dslo_run.deskew_both
                       PROPERTIES FIXTURES_REQUIRED cli_seq)
  dslo_cli_test(dslo_run.missing_folder 1 "nowhere: no such sequence folder"
                "${run}|${cli}/nowhere|--weights|${small_model}")
  dslo_cli_test(dslo_run.bad_bin 1 "000001.bin: bad velodyne scan size 20 bytes"
                "${run}|${cli}/bad/bad_bin|--weights|${small_model}|--quiet|--out|${cli}/bad.txt")
  dslo_cli_test(dslo_run.bad_calib 1 "calib.txt:2: malformed Tr line: 8 numbers"
                "${run}|${cli}/bad/bad_calib|--weights|${small_model}")
  # Issue 13: calib.txt is optional (the identity, said so), the sensor-to-body transform can come
  # from the command line instead.
  dslo_cli_test(dslo_run.no_calib 0 "calibration +identity: no calib.txt and no --sensor-to-body.*--sensor-to-body flu"
                "${run}|${cli}/bad/no_calib|--weights|${small_model}|--quiet|--out|${cli}/no_calib.txt"
                -DOUT_FILE=${cli}/no_calib.txt -DOUT_LINES=4)
  dslo_cli_test(dslo_run.no_scans 1 "velodyne: no scans \\(\\*.bin, \\*.pcd or \\*.ply\\) found"
                "${run}|${cli}/bad/no_scans|--weights|${small_model}")
  dslo_cli_test(dslo_run.bad_weights 1 "nope.safetensors"
                "${run}|${cli}/seq/00|--weights|${cli}/nope.safetensors")
  dslo_cli_test(dslo_run.bad_range 1 "frame 9 asked, the sequence has 4 scans"
                "${run}|${cli}/seq/00|--weights|${small_model}|--last|9")
  # Issue 13: no internal prefix in a usage message, a typo gets a suggestion, and a bad --gt
  # fails before any frame runs (no "frames" summary line).
  dslo_cli_test(dslo_run.bad_format 2 "--format: unknown pose format 'tumm'"
                "${run}|${cli}/seq/00|--weights|${small_model}|--format|tumm")
  dslo_cli_test(dslo_run.typo 2 "unknown option --frist .did you mean --first"
                "${run}|${cli}/seq/00|--frist|1")
  dslo_cli_test(dslo_run.bad_gt 1 "nope_gt.txt"
                "${run}|${cli}/seq/00|--weights|${small_model}|--gt|${cli}/nope_gt.txt"
                -DNOT_REGEX=model|frames)
  set_tests_properties(tools.cli.dslo_run.bad_format tools.cli.dslo_run.typo tools.cli.dslo_run.bad_gt
                       PROPERTIES FIXTURES_REQUIRED cli_seq)
  # Issue 10: refused sequences and calibrations name the file; failed frames are counted.
  dslo_cli_test(dslo_run.gap 1 "velodyne: the scan numbering has 1 gap\\(s\\), 1 scan\\(s\\) missing \\(the first: 000002.bin\\)"
                "${run}|${cli}/bad/gap|--weights|${small_model}")
  dslo_cli_test(dslo_run.stray 1 "1 \\*.bin file\\(s\\) not named by a scan number \\(NNNNNN.bin\\): 000001 \\(copy\\).bin"
                "${run}|${cli}/bad/stray|--weights|${small_model}")
  dslo_cli_test(dslo_run.huge_tr 1 "huge_tr/calib.txt:1: malformed Tr line: '1e300' is beyond the float32 range"
                "${run}|${cli}/bad/huge_tr|--weights|${small_model}")
  dslo_cli_test(dslo_run.far_tr 1 "far_tr/calib.txt: Tr refused: Odometry: T_cam_lidar's translation is 5000 m long"
                "${run}|${cli}/bad/far_tr|--weights|${small_model}")
  dslo_cli_test(dslo_run.one_sparse 0 "frame 2 \\([^)]*000002.bin\\): too_few_points \\(1 of 1 points kept\\), constant-velocity guess.*frames +4 \\(2 ok, 1 first, 1 failed the health check: 1 too_few_points\\)"
                "${run}|${cli}/bad/one_sparse|--weights|${small_model}|--out|${cli}/one_sparse.txt"
                -DOUT_FILE=${cli}/one_sparse.txt -DOUT_LINES=4)
  dslo_cli_test(dslo_run.all_sparse 1 "no frame of 4 got an estimate \\(every one failed the health check: 4 too_few_points\\)"
                "${run}|${cli}/bad/all_sparse|--weights|${small_model}|--quiet|--out|${cli}/all_sparse.txt")
  set_tests_properties(tools.cli.dslo_run.bad_bin tools.cli.dslo_run.bad_calib
                       tools.cli.dslo_run.no_calib tools.cli.dslo_run.no_scans
                       tools.cli.dslo_run.gap tools.cli.dslo_run.stray tools.cli.dslo_run.huge_tr
                       tools.cli.dslo_run.far_tr tools.cli.dslo_run.one_sparse
                       tools.cli.dslo_run.all_sparse
                       PROPERTIES FIXTURES_REQUIRED cli_bad)
  set_tests_properties(tools.cli.dslo_run.bad_weights tools.cli.dslo_run.bad_range
                       PROPERTIES FIXTURES_REQUIRED cli_seq)
endif()
# Issue 13: the other inputs of dslo_run (plain folders, .pcd and .ply, the sensor-to-body
# transform of the command line), its results folder, and dslo_eval pairing TUM files by time.
if(TARGET dslo_run AND EXISTS ${small_model})
  add_test(NAME tools.cli.format_inputs
           COMMAND ${CMAKE_COMMAND} -DSYNTH=$<TARGET_FILE:dslo_synth> -DSRC=${cli}/seq/00
                   -DDST=${cli}/formats -P ${CMAKE_CURRENT_SOURCE_DIR}/make_format_inputs.cmake)
  set_tests_properties(tools.cli.format_inputs PROPERTIES FIXTURES_REQUIRED cli_seq
                                                         FIXTURES_SETUP cli_formats)
  set(formats ${cli}/formats)
  dslo_cli_test(dslo_run.plain_bin 0 "plain layout, .bin scans.*calibration +[^\n]*plain_bin/calib.txt \\(Tr\\).*frames +4 \\(3 ok, 1 first"
                "${run}|${formats}/plain_bin|--weights|${small_model}|--quiet|--out|${cli}/plain_bin.txt"
                -DOUT_FILE=${cli}/plain_bin.txt -DOUT_LINES=4)
  dslo_cli_test(dslo_run.no_scans_plain 1 "empty: no scans: no velodyne/ folder \\(KITTI layout\\), and no \\*.bin, \\*.pcd or \\*.ply files"
                "${run}|${formats}/empty|--weights|${small_model}")
  dslo_cli_test(dslo_run.mixed_formats 1 "mixed: scans of more than one format: 4 .bin \\(000000.bin\\), 1 .ply \\(000001.ply\\)"
                "${run}|${formats}/mixed|--weights|${small_model}")
  dslo_cli_test(dslo_run.sensor_to_body 0 "calibration +--sensor-to-body flu \\(overrides [^)]*calib.txt\\).*frames +4"
                "${run}|${cli}/seq/00|--weights|${small_model}|--sensor-to-body|flu|--quiet|--out|${cli}/flu.txt"
                -DOUT_FILE=${cli}/flu.txt -DOUT_LINES=4)
  dslo_cli_test(dslo_run.sensor_to_body_12 0 "calibration +--sensor-to-body 0 -1 0 0 0 0 -1 0 1 0 0 0"
                "${run}|${formats}/plain_bin_no_calib|--weights|${small_model}|--sensor-to-body|0 -1 0 0 0 0 -1 0 1 0 0 0|--quiet|--out|${cli}/s2b12.txt"
                -DNOT_REGEX=overrides -DOUT_FILE=${cli}/s2b12.txt -DOUT_LINES=4)
  dslo_cli_test(dslo_run.calib_flag 0 "calibration +[^\n]*seq/00/calib.txt \\(Tr\\)"
                "${run}|${formats}/plain_bin_no_calib|--weights|${small_model}|--calib|${cli}/seq/00/calib.txt|--quiet|--out|${cli}/calib_flag.txt"
                -DOUT_FILE=${cli}/calib_flag.txt -DOUT_LINES=4)
  dslo_cli_test(dslo_run.bad_sensor_to_body 2 "--sensor-to-body: 3 numbers; expected 12 \\(3x4 row-major"
                "${run}|${cli}/seq/00|--weights|${small_model}|--sensor-to-body|1 2 3")
  dslo_cli_test(dslo_run.sensor_to_body_and_calib 2 "--sensor-to-body and --calib exclude each other"
                "${run}|${cli}/seq/00|--sensor-to-body|flu|--calib|${cli}/seq/00/calib.txt")
  # The results folder: both pose formats, the settings, the latency, the metrics, the summary;
  # no poses on standard output (settings.json etc. are checked in test_tools_run).
  dslo_cli_test(dslo_run.results 0 "results +[^\n]*results/00_[0-9]+_[0-9]+"
                "${run}|${cli}/seq/00|--weights|${small_model}|--quiet|--results|${cli}/results"
                "-DNOT_REGEX=[0-9]e[-+][0-9][0-9]" -DOUT_FILE=${cli}/results/latest/poses_tum.txt -DOUT_LINES=4
                "-DEXPECT_FILES=${cli}/results/latest/poses_kitti.txt|${cli}/results/latest/settings.json|${cli}/results/latest/latency.json|${cli}/results/latest/metrics.json|${cli}/results/latest/frames.csv|${cli}/results/latest/summary.txt")
  set_tests_properties(tools.cli.dslo_run.sensor_to_body tools.cli.dslo_run.bad_sensor_to_body
                       tools.cli.dslo_run.sensor_to_body_and_calib
                       PROPERTIES FIXTURES_REQUIRED cli_seq)
  set_tests_properties(tools.cli.dslo_run.results tools.cli.dslo_run.plain_bin
                       tools.cli.dslo_run.no_scans_plain
                       tools.cli.dslo_run.mixed_formats tools.cli.dslo_run.sensor_to_body_12
                       tools.cli.dslo_run.calib_flag
                       PROPERTIES FIXTURES_REQUIRED "cli_seq;cli_formats")
  if(TARGET dslo_scan_pcl)
    dslo_cli_test(dslo_run.pcd_plain 0 "plain layout, .pcd scans.*frames +4 \\(3 ok, 1 first"
                  "${run}|${formats}/pcd_plain|--weights|${small_model}|--quiet|--out|${cli}/pcd_plain.txt"
                  -DOUT_FILE=${cli}/pcd_plain.txt -DOUT_LINES=4 -DSAME_AS=${cli}/plain_bin.txt)
    dslo_cli_test(dslo_run.ply_kitti 0 "KITTI layout, .ply scans.*frames +4 \\(3 ok, 1 first"
                  "${run}|${formats}/ply_kitti|--weights|${small_model}|--quiet|--out|${cli}/ply_kitti.txt"
                  -DOUT_FILE=${cli}/ply_kitti.txt -DOUT_LINES=4 -DSAME_AS=${cli}/plain_bin.txt)
    dslo_cli_test(dslo_run.bad_pcd 1 "bad_pcd/000002.pcd: unreadable PCD file: no PCD header"
                  "${run}|${formats}/bad_pcd|--weights|${small_model}|--quiet|--out|${cli}/bad_pcd.txt")
    dslo_cli_test(dslo_run.pcd_no_xyz 1 "000001.pcd: PCD file without numeric x, y and z fields \\(fields: a b c\\)"
                  "${run}|${formats}/pcd_no_xyz|--weights|${small_model}|--quiet|--out|${cli}/pcd_no_xyz.txt")
    set_tests_properties(tools.cli.dslo_run.pcd_plain tools.cli.dslo_run.ply_kitti
                         tools.cli.dslo_run.bad_pcd tools.cli.dslo_run.pcd_no_xyz
                         PROPERTIES FIXTURES_REQUIRED "cli_seq;cli_formats")
    # Compared with the .bin run of the same scans: run after it.
    set_tests_properties(tools.cli.dslo_run.pcd_plain tools.cli.dslo_run.ply_kitti
                         PROPERTIES DEPENDS tools.cli.dslo_run.plain_bin)
  endif()
endif()
if(TARGET dslo_eval AND TARGET dslo_synth)
  # 40 frames at 50 m/s (200 m); the estimate is the ground truth of frames 5..30 (125 m), in TUM
  # format: paired by timestamp with the whole ground truth, an error of zero.
  add_test(NAME tools.cli.tum_inputs
           COMMAND ${CMAKE_COMMAND} -DSYNTH=$<TARGET_FILE:dslo_synth> -DDST=${cli}/tum
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/make_tum_inputs.cmake)
  set_tests_properties(tools.cli.tum_inputs PROPERTIES FIXTURES_SETUP cli_tum)
  set(eval "$<TARGET_FILE:dslo_eval>")
  dslo_cli_test(dslo_eval.tum_by_timestamp 0 "by timestamp: 26 poses to ground-truth poses 5..30 of 40.*RTE +0.0000 %.*ATE \\(rigid, RMSE\\) +0.0000 m"
                "${eval}|${cli}/tum/part.txt|${cli}/tum/seq/poses_tum.txt|--plot|${cli}/tum/part.svg")
  dslo_cli_test(dslo_eval.tum_by_timestamp_json 0 "\"alignment\": {[^}]*\"by\": \"timestamp\"[^}]*\"first_matched\": 5"
                "${eval}|${cli}/tum/part.txt|${cli}/tum/seq/poses_tum.txt|--json")
  dslo_cli_test(dslo_eval.tum_by_index 1 "different lengths: [^\n]*part.txt has 26 poses, [^\n]*poses_tum.txt has 40"
                "${eval}|${cli}/tum/part.txt|${cli}/tum/seq/poses_tum.txt|--by-index")
  dslo_cli_test(dslo_eval.kitti_part 1 "different lengths: .*\\(two TUM files would be paired by timestamp\\)"
                "${eval}|${cli}/tum/part.txt|${cli}/tum/seq/poses.txt")
  dslo_cli_test(dslo_eval.tum_no_match 1 "estimate pose 25 \\(t = 3.040000 s\\) has no ground-truth pose within 0.010000 s \\(the nearest: t = 3.000000 s"
                "${eval}|${cli}/tum/part_late.txt|${cli}/tum/seq/poses_tum.txt")
  # dslo_run's own TUM output of frames 1..2 against the sequence's whole TUM ground truth: paired
  # (the run's timestamps are the scans'), then too short for a segment, not "different lengths".
  if(TARGET dslo_run AND EXISTS ${small_model})
    dslo_cli_test(dslo_eval.run_part 1 "poses_tum.txt: trajectory too short for any segment"
                  "${eval}|${cli}/run_tum.txt|${cli}/seq/00/poses_tum.txt"
                  "-DNOT_REGEX=different lengths")
    set_tests_properties(tools.cli.dslo_eval.run_part PROPERTIES FIXTURES_REQUIRED cli_seq
                                                                 DEPENDS tools.cli.dslo_run.tum_range)
  endif()
  set_tests_properties(tools.cli.dslo_eval.tum_by_timestamp tools.cli.dslo_eval.tum_by_timestamp_json
                       tools.cli.dslo_eval.tum_by_index tools.cli.dslo_eval.kitti_part
                       tools.cli.dslo_eval.tum_no_match PROPERTIES FIXTURES_REQUIRED cli_tum)
endif()

if(TARGET dslo_bench AND EXISTS ${small_model})
  dslo_cli_test(dslo_bench.small 0 "\"gflop_per_s\".*\"peak_rss_mb\""
                "$<TARGET_FILE:dslo_bench>|--weights|${small_model}|--frames|2|--warmup|2|--threads|1|--schedules|full,no-seq|--columns|120|--json")
  dslo_cli_test(dslo_bench.short_sequence 1 "4 scans, the benchmark needs warm-up \\+ timed = 102"
                "$<TARGET_FILE:dslo_bench>|${cli}/seq/00|--weights|${small_model}|--warmup|2")
  set_tests_properties(tools.cli.dslo_bench.short_sequence PROPERTIES FIXTURES_REQUIRED cli_seq)
  # Issue 15: executed FLOPs, the GEMM bound, p99/p50, and several N in one run (the small
  # model's config scaled; N = 128 breaks its coarse cost volume's k_query = 16).
  set(bench_quick "--frames|2|--warmup|2|--threads|1|--schedules|full|--columns|120|--gemm-reps|1")
  dslo_cli_test(dslo_bench.points 0 "N = 512, levels 128/64/32/16 \\(scaled.*N  1024  threads 1  full .*p99/p50 [0-9.]+.*bound [0-9.]+ ms, p50/bound [0-9.]+.*executed \\(pyramid.*nominal.*GEMM bound.*GFLOP/s.*latency spread.*scaling.*full +1 +512 .*full +1 +1024 "
                "$<TARGET_FILE:dslo_bench>|--weights|${small_model}|${bench_quick}|--points|512,1024")
  dslo_cli_test(dslo_bench.points_json 0 "\"flops_nominal_unsplit\".*\"gemm_bound\": {[^}]*\"p50_over_bound\".*\"p99_over_p50\".*\"points\": 512"
                "$<TARGET_FILE:dslo_bench>|--weights|${small_model}|${bench_quick}|--points|512|--json")
  dslo_cli_test(dslo_bench.no_gemm 0 "\"gemm_bound\": null"
                "$<TARGET_FILE:dslo_bench>|--weights|${small_model}|${bench_quick}|--no-gemm|--json")
  dslo_cli_test(dslo_bench.points_refused 1 "N = 128: the model's config \\(N = 1024\\) scaled to levels 32/16/8/4 \\(every k unchanged\\) is one the engine refuses: config: coarse_cv.k_query = 16 must be in \\[1, 8\\]"
                "$<TARGET_FILE:dslo_bench>|--weights|${small_model}|--points|1024,128")
  dslo_cli_test(dslo_bench.bad_points 2 "--points expects an integer"
                "$<TARGET_FILE:dslo_bench>|--weights|${small_model}|--points|2048,many")
endif()

# dslo_run end to end against the library on the same files (needs the engine and the model).
if(TARGET dslo_run AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/../data/golden_small_weights.safetensors)
  add_executable(test_tools_run test_run_tool.cpp)
  target_link_libraries(test_tools_run PRIVATE dslo dslo_synth_lib nlohmann_json::nlohmann_json
                                              dslo_catch_main dslo_warnings)
  get_filename_component(DSLO_TEST_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../data ABSOLUTE)
  target_compile_definitions(test_tools_run PRIVATE DSLO_TEST_DATA_DIR="${DSLO_TEST_DATA_DIR}"
                                                    DSLO_RUN_EXE="$<TARGET_FILE:dslo_run>"
                                                    DSLO_TEST_WITH_PCL=${tools_with_pcl})
  add_dependencies(test_tools_run dslo_run)
  catch_discover_tests(test_tools_run TEST_PREFIX "tools.")
endif()
