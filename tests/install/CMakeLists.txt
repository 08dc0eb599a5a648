# A robot's own project: finds an installed omniloc and builds the embedding example against it.
cmake_minimum_required(VERSION 3.25)
project(omniloc_consumer CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(omniloc REQUIRED)
add_executable(robot ${OMNILOC_EXAMPLE_SOURCE})
target_link_libraries(robot PRIVATE omniloc::omniloc)
