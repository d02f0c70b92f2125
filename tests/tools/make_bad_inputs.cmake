# Fixture for the CLI error tests: broken copies of a good synthetic sequence SRC under DST.
#   cmake -DSRC=dir -DDST=dir -P make_bad_inputs.cmake
file(REMOVE_RECURSE "${DST}")
foreach(kind bad_bin bad_calib no_calib no_scans)
  file(COPY "${SRC}/" DESTINATION "${DST}/${kind}")
endforeach()
file(WRITE "${DST}/bad_bin/velodyne/000001.bin" "twenty bytes exactly")  # 20 bytes: not 16k
file(WRITE "${DST}/bad_calib/calib.txt" "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr: 1 0 0 0 0 1 0 0\n")
file(REMOVE "${DST}/no_calib/calib.txt")
file(GLOB scans "${DST}/no_scans/velodyne/*.bin")
file(REMOVE ${scans})
