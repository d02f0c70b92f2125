# Fixture for the CLI error tests: broken copies of a good synthetic sequence SRC under DST.
#   cmake -DSRC=dir -DDST=dir -P make_bad_inputs.cmake
file(REMOVE_RECURSE "${DST}")
foreach(kind bad_bin bad_calib no_calib no_scans gap stray huge_tr far_tr one_sparse all_sparse)
  file(COPY "${SRC}/" DESTINATION "${DST}/${kind}")
endforeach()
file(WRITE "${DST}/bad_bin/velodyne/000001.bin" "twenty bytes exactly")  # 20 bytes: not 16k
file(WRITE "${DST}/bad_calib/calib.txt" "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr: 1 0 0 0 0 1 0 0\n")
file(REMOVE "${DST}/no_calib/calib.txt")
file(GLOB scans "${DST}/no_scans/velodyne/*.bin")
file(REMOVE ${scans})
# Issue 10: a gap in the numbering, a stray *.bin, a Tr beyond float32 and one the library refuses
# (a translation of 5 km), one sparse frame in the middle, every frame sparse.
file(REMOVE "${DST}/gap/velodyne/000002.bin")
file(COPY_FILE "${SRC}/velodyne/000001.bin" "${DST}/stray/velodyne/000001 (copy).bin")
file(WRITE "${DST}/huge_tr/calib.txt" "Tr: 1 0 0 1e300 0 1 0 0 0 0 1 0\n")
file(WRITE "${DST}/far_tr/calib.txt" "Tr: 0 -1 0 0 0 0 -1 0 1 0 0 5000\n")
set(one_point "AAAA<<<<<<<<<<<<")  # 16 bytes: one point, x = 12.08 m, y = z = 0.0115 m
file(WRITE "${DST}/one_sparse/velodyne/000002.bin" "${one_point}")
file(GLOB all_scans "${DST}/all_sparse/velodyne/*.bin")
foreach(scan ${all_scans})
  file(WRITE "${scan}" "${one_point}")
endforeach()
