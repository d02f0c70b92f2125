# Fixture for the CLI tests of dslo_run's other inputs (issue 13), from the synthetic sequence SRC
# (dslo_synth --frames 4 --columns 360) and the generator SYNTH, under DST:
#   plain_bin            SRC's scans in the folder itself (no velodyne/), calib, times, poses
#   plain_bin_no_calib   the same without calib.txt
#   pcd_plain, ply_kitti the same scans as .pcd in a plain folder, as .ply in velodyne/
#   empty, mixed         no scans at all; .bin scans and one .ply
#   bad_pcd, pcd_no_xyz  a .pcd that is not one; a .pcd without x, y, z fields
# and removes the results folder of tools.cli.dslo_run.results (a folder a run: they add up).
#   cmake -DSYNTH=dslo_synth -DSRC=dir -DDST=dir -P make_format_inputs.cmake
file(REMOVE_RECURSE "${DST}" "${DST}/../results")
function(synth dir)
  execute_process(COMMAND ${SYNTH} ${dir} --frames 4 --columns 360 ${ARGN} RESULT_VARIABLE rc
                  OUTPUT_QUIET)
  if(rc)
    message(FATAL_ERROR "dslo_synth ${dir} ${ARGN} failed (${rc})")
  endif()
endfunction()
file(GLOB scans "${SRC}/velodyne/*.bin")
foreach(dir plain_bin plain_bin_no_calib mixed)
  file(COPY ${scans} "${SRC}/calib.txt" "${SRC}/times.txt" "${SRC}/poses.txt"
       DESTINATION "${DST}/${dir}")
endforeach()
file(REMOVE "${DST}/plain_bin_no_calib/calib.txt")
file(MAKE_DIRECTORY "${DST}/empty")
file(WRITE "${DST}/empty/README.txt" "no scans here\n")
synth("${DST}/pcd_plain" --scan-format pcd --layout plain)
synth("${DST}/ply_kitti" --scan-format ply)
file(COPY "${DST}/ply_kitti/velodyne/000001.ply" DESTINATION "${DST}/mixed")
foreach(dir bad_pcd pcd_no_xyz)
  file(COPY "${DST}/pcd_plain/" DESTINATION "${DST}/${dir}")
endforeach()
file(WRITE "${DST}/bad_pcd/000002.pcd" "not a point cloud\n")
file(WRITE "${DST}/pcd_no_xyz/000001.pcd"
     "VERSION 0.7\nFIELDS a b c\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\n"
     "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA ascii\n1 2 3\n")
