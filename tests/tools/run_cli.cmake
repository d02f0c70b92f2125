# Runs one command line and checks its exit code and output (ctest driver for the CLI tests).
#   cmake -DCMD="prog|arg1|arg2" -DRC=0 [-DREGEX=re] [-DNOT_REGEX=re] [-DOUT_FILE=f -DOUT_LINES=n]
#         -P run_cli.cmake
# NOT_REGEX: the output must not match it (e.g. a run that must fail before its first frame).
# CMD is '|'-separated so that it survives add_test's list handling.
string(REPLACE "|" ";" command "${CMD}")
execute_process(COMMAND ${command} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
set(all "${out}${err}")
if(NOT "${rc}" STREQUAL "${RC}")
  message(FATAL_ERROR "exit code ${rc}, expected ${RC}\n--- output:\n${all}")
endif()
if(DEFINED REGEX AND NOT all MATCHES "${REGEX}")
  message(FATAL_ERROR "output does not match '${REGEX}'\n--- output:\n${all}")
endif()
if(DEFINED NOT_REGEX AND all MATCHES "${NOT_REGEX}")
  message(FATAL_ERROR "output matches '${NOT_REGEX}', which it must not\n--- output:\n${all}")
endif()
if(DEFINED OUT_FILE)
  file(STRINGS "${OUT_FILE}" lines)
  list(LENGTH lines n)
  if(NOT n EQUAL OUT_LINES)
    message(FATAL_ERROR "${OUT_FILE}: ${n} lines, expected ${OUT_LINES}")
  endif()
endif()
message(STATUS "ok (exit ${rc})")
