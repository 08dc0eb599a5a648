# The one CLI: every tools/cmd_*.cpp registers a subcommand with tools/cli.h; main.cpp dispatches.
file(GLOB cli_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cpp ${CMAKE_CURRENT_SOURCE_DIR}/cli*.cpp)
add_executable(omniloc ${CMAKE_CURRENT_SOURCE_DIR}/main.cpp ${cli_srcs})
target_link_libraries(omniloc PRIVATE omniloc_localization)
set_target_properties(omniloc PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

# The embedding example (README "Using omniloc on a robot"); the same source builds against an installed omniloc.
add_executable(omniloc_robot_example ${CMAKE_CURRENT_SOURCE_DIR}/examples/robot_localize.cpp)
target_link_libraries(omniloc_robot_example PRIVATE omniloc_localization)
set_target_properties(omniloc_robot_example PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
