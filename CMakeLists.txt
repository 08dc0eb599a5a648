cmake_minimum_required(VERSION 3.25)
project(omniloc VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
# -O3 without -ffast-math: the parity tests against PyTorch rely on IEEE semantics (erf-GELU, NaN checks).
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")
set(CMAKE_CXX_FLAGS_RELWITHDEBINFO "-O2 -g -DNDEBUG")

option(OMNILOC_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(OMNILOC_FUZZ "Build the libFuzzer targets (needs clang)" OFF)
option(OMNILOC_BUILD_TESTS "Build the test suite" ON)
option(OMNILOC_BUILD_BENCH "Build the Google Benchmark programs" ON)

add_compile_options(-Wall -Wextra)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  # GCC 12's -Wrestrict misfires inside libstdc++'s std::string at -O3 (GCC bug 105329); no project code is
  # affected, and the warning is clean on GCC 13 and clang.
  add_compile_options(-Wno-restrict)
endif()
if(OMNILOC_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(OMNILOC_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(OpenMP REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Eigen3 3.3 NO_MODULE)

# Per-ISA translation units: a source named *_avx2.cpp or *_avx512.cpp gets that ISA's flags and nothing else
# does, so the binary runs on any x86-64 and picks its kernels at start-up (engine/kernels/cpu_features.h).
set(OMNILOC_AVX2_FLAGS -mavx2 -mfma -mf16c)
# GCC 12 warns falsely inside its own avx512fintrin.h (_mm512_undefined_*): silenced for these files only.
set(OMNILOC_AVX512_FLAGS -mavx2 -mfma -mf16c -mavx512f -mavx512bw -mavx512vl -mavx512dq -mavx512bf16
    -Wno-maybe-uninitialized)
function(omniloc_isa_flags)
  foreach(src ${ARGN})
    if(src MATCHES "_avx512\\.cpp$")
      set_source_files_properties(${src} PROPERTIES COMPILE_OPTIONS "${OMNILOC_AVX512_FLAGS}")
    elseif(src MATCHES "_avx2\\.cpp$")
      set_source_files_properties(${src} PROPERTIES COMPILE_OPTIONS "${OMNILOC_AVX2_FLAGS}")
    endif()
  endforeach()
endfunction()

# Every module is one static library made of the .cpp files in its folder (sub-folders included), linked
# PUBLIC to the modules it depends on: omniloc_module(NAME FOLDER DEPS dep...).
function(omniloc_module name dir)
  cmake_parse_arguments(M "" "" "DEPS" ${ARGN})
  file(GLOB_RECURSE srcs CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/${dir}/*.cpp)
  list(FILTER srcs EXCLUDE REGEX "/fuzz_[^/]*\\.cpp$")
  if(NOT srcs)
    # A module whose sources have not landed yet is headers only.
    add_library(${name} INTERFACE)
    target_include_directories(${name} INTERFACE $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}>)
    target_link_libraries(${name} INTERFACE ${M_DEPS})
    return()
  endif()
  omniloc_isa_flags(${srcs})
  add_library(${name} STATIC ${srcs})
  target_include_directories(${name} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}>
    $<INSTALL_INTERFACE:include/omniloc>)
  target_link_libraries(${name} PUBLIC ${M_DEPS})
endfunction()

add_subdirectory(engine)
add_subdirectory(layers)
add_subdirectory(models)
add_subdirectory(weights_converter)
add_subdirectory(imaging)
add_subdirectory(localization)
add_subdirectory(tools)
if(OMNILOC_BUILD_BENCH)
  find_package(benchmark)
  if(benchmark_FOUND)
    add_subdirectory(bench)
  endif()
endif()
if(OMNILOC_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
if(OMNILOC_FUZZ)
  add_subdirectory(fuzz)
endif()

# ---- install: headers, static libraries, the CLI and a CMake package (find_package(omniloc)) -------------
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
set(OMNILOC_LIBS omniloc_engine omniloc_layers omniloc_models omniloc_converter omniloc_imaging omniloc_localization)
add_library(omniloc_all INTERFACE)
target_link_libraries(omniloc_all INTERFACE omniloc_localization)
set_target_properties(omniloc_all PROPERTIES EXPORT_NAME omniloc)
foreach(lib ${OMNILOC_LIBS})
  set_target_properties(${lib} PROPERTIES EXPORT_NAME ${lib})
endforeach()
if(OMNILOC_SANITIZE)
  # A sanitizer build's libraries call the ASan/UBSan runtimes, so whatever links them (a robot's project via
  # find_package, the Install test's consumer) must link the runtimes too: the exported targets carry it.
  target_link_options(omniloc_engine INTERFACE -fsanitize=address,undefined)
endif()
install(TARGETS ${OMNILOC_LIBS} omniloc_all EXPORT omniloc-targets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/omniloc)
install(TARGETS omniloc RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
foreach(dir engine layers models weights_converter imaging localization)
  install(DIRECTORY ${CMAKE_SOURCE_DIR}/${dir}/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/omniloc/${dir}
          FILES_MATCHING PATTERN "*.h")
endforeach()
install(FILES ${CMAKE_SOURCE_DIR}/tools/examples/robot_localize.cpp DESTINATION ${CMAKE_INSTALL_DATADIR}/omniloc/examples)
install(EXPORT omniloc-targets NAMESPACE omniloc:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/omniloc)
configure_package_config_file(${CMAKE_SOURCE_DIR}/cmake/omniloc-config.cmake.in
  ${CMAKE_BINARY_DIR}/omniloc-config.cmake INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/omniloc)
write_basic_package_version_file(${CMAKE_BINARY_DIR}/omniloc-config-version.cmake COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_BINARY_DIR}/omniloc-config.cmake ${CMAKE_BINARY_DIR}/omniloc-config-version.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/omniloc)
