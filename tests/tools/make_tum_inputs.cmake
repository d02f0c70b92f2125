# Fixture for dslo_eval's timestamp pairing (issue 13): a synthetic sequence of 40 frames at
# 50 m/s (DST/seq, with poses_tum.txt), and estimates in TUM format cut from its ground truth:
#   part.txt        frames 5..30 (t = 0.5 .. 3.0 s): a dslo_run --first 5 --last 30 would write
#   part_late.txt   the same, its last pose 40 ms late: no ground-truth pose within 10 ms
#   cmake -DSYNTH=dslo_synth -DDST=dir -P make_tum_inputs.cmake
file(REMOVE_RECURSE "${DST}")
execute_process(COMMAND ${SYNTH} ${DST}/seq --frames 40 --speed 50 --columns 60
                RESULT_VARIABLE rc OUTPUT_QUIET)
if(rc)
  message(FATAL_ERROR "dslo_synth failed (${rc})")
endif()
file(STRINGS "${DST}/seq/poses_tum.txt" lines)
list(SUBLIST lines 5 26 part)
string(REPLACE ";" "\n" text "${part}")
file(WRITE "${DST}/part.txt" "# t tx ty tz qx qy qz qw\n${text}\n")
list(GET part 25 last)
string(REGEX REPLACE "^([0-9]+\\.[0-9])00000 " "\\140000 " late "${last}")
list(REMOVE_AT part 25)
list(APPEND part "${late}")
string(REPLACE ";" "\n" text "${part}")
file(WRITE "${DST}/part_late.txt" "${text}\n")
