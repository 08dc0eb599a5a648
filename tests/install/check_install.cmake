# Installs the build into WORK_DIR/prefix, configures tests/install as an outside project with
# find_package(omniloc), builds it and runs the program (no arguments: it must print its usage and exit 2).
file(REMOVE_RECURSE ${WORK_DIR})
execute_process(COMMAND ${CMAKE_COMMAND} --install ${BUILD_DIR} --prefix ${WORK_DIR}/prefix
                RESULT_VARIABLE rc OUTPUT_QUIET)
if(rc)
  message(FATAL_ERROR "cmake --install failed: ${rc}")
endif()
foreach(f include/omniloc/localization/localizer.h include/omniloc/engine/tensor.h bin/omniloc
          lib/cmake/omniloc/omniloc-config.cmake share/omniloc/examples/robot_localize.cpp)
  if(NOT EXISTS ${WORK_DIR}/prefix/${f})
    message(FATAL_ERROR "not installed: ${f}")
  endif()
endforeach()
execute_process(COMMAND ${CMAKE_COMMAND} -S ${SOURCE_DIR}/tests/install -B ${WORK_DIR}/consumer
                        -DCMAKE_PREFIX_PATH=${WORK_DIR}/prefix -DCMAKE_BUILD_TYPE=Release
                        -DOMNILOC_EXAMPLE_SOURCE=${WORK_DIR}/prefix/share/omniloc/examples/robot_localize.cpp
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(rc)
  message(FATAL_ERROR "configuring a find_package(omniloc) project failed:\n${out}\n${err}")
endif()
execute_process(COMMAND ${CMAKE_COMMAND} --build ${WORK_DIR}/consumer RESULT_VARIABLE rc OUTPUT_VARIABLE out
                ERROR_VARIABLE err)
if(rc)
  message(FATAL_ERROR "building against the installed omniloc failed:\n${out}\n${err}")
endif()
execute_process(COMMAND ${WORK_DIR}/consumer/robot RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL 2 OR NOT err MATCHES "usage:")
  message(FATAL_ERROR "the consumer program did not print its usage (exit ${rc}): ${out}${err}")
endif()
message(STATUS "find_package(omniloc) consumer built and ran")
