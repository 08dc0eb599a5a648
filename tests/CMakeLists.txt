# One GoogleTest executable per module folder (tests/<module>/*.cpp), sharing tests/common.
file(GLOB common_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/common/*.cpp)
add_library(omniloc_test_common STATIC ${common_srcs})
target_include_directories(omniloc_test_common PUBLIC ${CMAKE_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}
  ${CMAKE_CURRENT_SOURCE_DIR}/common)
target_link_libraries(omniloc_test_common PUBLIC omniloc_localization GTest::gtest)
target_compile_definitions(omniloc_test_common PUBLIC
  OMNILOC_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
  OMNILOC_TEST_PY_DIR="${CMAKE_CURRENT_SOURCE_DIR}/python"
  OMNILOC_TEST_TMP="${CMAKE_BINARY_DIR}/test_tmp"
  OMNILOC_BIN="$<TARGET_FILE:omniloc>")

foreach(module engine layers models weights_converter imaging localization tools)
  file(GLOB test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/*.cpp)
  if(test_srcs)
    add_executable(test_${module} ${test_srcs})
    target_link_libraries(test_${module} PRIVATE omniloc_test_common GTest::gtest_main)
    add_dependencies(test_${module} omniloc)
    # One CTest entry per program (not per test): suites generate their PyTorch references once in
    # SetUpTestSuite, which per-test processes would repeat, and race on, for every test.
    add_test(NAME test_${module} COMMAND test_${module} --gtest_brief=1 WORKING_DIRECTORY ${CMAKE_BINARY_DIR})
    set_tests_properties(test_${module} PROPERTIES TIMEOUT 3600)
  endif()
endforeach()

# cmake --install, then a robot's own project finds the package and builds the embedding example against it.
add_test(NAME Install.FindPackageConsumerBuilds
  COMMAND ${CMAKE_COMMAND}
    -DBUILD_DIR=${CMAKE_BINARY_DIR} -DSOURCE_DIR=${CMAKE_SOURCE_DIR} -DWORK_DIR=${CMAKE_BINARY_DIR}/test_tmp/install
    -P ${CMAKE_CURRENT_SOURCE_DIR}/install/check_install.cmake)
set_tests_properties(Install.FindPackageConsumerBuilds PROPERTIES TIMEOUT 600)
