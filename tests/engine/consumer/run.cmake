# ctest driver: install the build tree into a scratch prefix, then use it as a user would:
#   1. a plain find_package(dslo) consumer (dslo::dslo), built without -march=native;
#   2. a PCL consumer (find_package(dslo COMPONENTS pcl), dslo::pcl), when PCL_SOURCE is given;
#   3. the plain consumer built by hand from `pkg-config --cflags --libs dslo`;
#   4. the installed tools: dslo_synth writes a sequence, dslo_run runs it with the installed
#      default model (share/dslo), found without --weights;
#   5. examples/ (EXAMPLES): built against the install, robot_odometry runs that sequence with the
#      model the package names (DSLO_DEFAULT_MODEL).
# -D: BUILD_DIR SCRATCH SOURCE WEIGHTS [PCL_SOURCE] [EXAMPLES] [CXX] [CXX_FLAGS]
function(run what)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(rc)
    message(FATAL_ERROR "${what} failed (${rc}):\n${out}\n${err}")
  endif()
  set(last_output "${out}${err}" PARENT_SCOPE)
endfunction()

set(prefix ${SCRATCH}/prefix)
file(REMOVE_RECURSE ${prefix} ${SCRATCH}/consumer ${SCRATCH}/consumer_pcl ${SCRATCH}/pkgconfig
     ${SCRATCH}/seq ${SCRATCH}/examples)
run("installing" ${CMAKE_COMMAND} --install ${BUILD_DIR} --prefix ${prefix})
foreach(f include/dslo/dslo.hpp include/dslo/pcl.hpp include/dslo/version.hpp
          share/dslo/dslo_default.safetensors bin/dslo_run bin/dslo_eval bin/dslo_synth)
  if(NOT EXISTS ${prefix}/${f})
    message(FATAL_ERROR "the install lacks ${f}")
  endif()
endforeach()

# 1. find_package(dslo), dslo::dslo.
run("configuring the consumer" ${CMAKE_COMMAND} -S ${SOURCE} -B ${SCRATCH}/consumer
    -DCMAKE_PREFIX_PATH=${prefix} -DCMAKE_BUILD_TYPE=Release "-DCMAKE_CXX_FLAGS=${CXX_FLAGS}")
run("building the consumer" ${CMAKE_COMMAND} --build ${SCRATCH}/consumer)
run("the consumer" ${SCRATCH}/consumer/dslo_consumer ${WEIGHTS})

# 2. find_package(dslo COMPONENTS pcl), dslo::pcl.
if(PCL_SOURCE)
  run("configuring the PCL consumer" ${CMAKE_COMMAND} -S ${PCL_SOURCE} -B ${SCRATCH}/consumer_pcl
      -DCMAKE_PREFIX_PATH=${prefix} -DCMAKE_BUILD_TYPE=Release "-DCMAKE_CXX_FLAGS=${CXX_FLAGS}")
  run("building the PCL consumer" ${CMAKE_COMMAND} --build ${SCRATCH}/consumer_pcl)
  run("the PCL consumer" ${SCRATCH}/consumer_pcl/dslo_consumer_pcl ${WEIGHTS})
endif()

# 3. pkg-config.
find_program(PKG_CONFIG pkg-config)
if(PKG_CONFIG AND CXX)
  set(ENV{PKG_CONFIG_PATH} ${prefix}/lib/pkgconfig)
  run("pkg-config" ${PKG_CONFIG} --cflags --libs dslo)
  string(STRIP "${last_output}" flags)
  separate_arguments(flags UNIX_COMMAND "${flags}")
  separate_arguments(extra UNIX_COMMAND "${CXX_FLAGS}")
  file(MAKE_DIRECTORY ${SCRATCH}/pkgconfig)
  run("building the consumer with pkg-config's flags" ${CXX} -std=c++17 -O2 ${extra}
      ${SOURCE}/main.cpp ${flags} -o ${SCRATCH}/pkgconfig/dslo_consumer)
  run("the pkg-config consumer" ${SCRATCH}/pkgconfig/dslo_consumer ${WEIGHTS})
endif()

# 4. The installed tools and the installed default model.
run("the installed dslo_synth" ${prefix}/bin/dslo_synth ${SCRATCH}/seq --frames 3 --columns 200)
run("the installed dslo_run" ${prefix}/bin/dslo_run ${SCRATCH}/seq --out ${SCRATCH}/seq/est.txt)
string(FIND "${last_output}" "${prefix}/share/dslo/dslo_default.safetensors" at)
if(at EQUAL -1)
  message(FATAL_ERROR "the installed dslo_run did not use the installed model:\n${last_output}")
endif()

# 5. The examples, as a robot stack builds them.
if(EXAMPLES)
  run("configuring the examples" ${CMAKE_COMMAND} -S ${EXAMPLES} -B ${SCRATCH}/examples
      -DCMAKE_PREFIX_PATH=${prefix} -DCMAKE_BUILD_TYPE=Release "-DCMAKE_CXX_FLAGS=${CXX_FLAGS}")
  run("building the examples" ${CMAKE_COMMAND} --build ${SCRATCH}/examples)
  # The synthetic scans are instantaneous: no de-skewing.
  run("the robot_odometry example" ${SCRATCH}/examples/robot_odometry ${SCRATCH}/seq --no-deskew)
  string(FIND "${last_output}" "odom->base_link" at)
  string(FIND "${last_output}" "${prefix}/share/dslo/dslo_default.safetensors" model_at)
  if(at EQUAL -1 OR model_at EQUAL -1)
    message(FATAL_ERROR "robot_odometry did not publish with the installed model:\n${last_output}")
  endif()
endif()
message(STATUS "installed, and used as a consumer, a PCL consumer, a pkg-config consumer, the tools and the examples")
