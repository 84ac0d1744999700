cmake_minimum_required(VERSION 3.25)
project(tether VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(TETHER_WERROR "Treat compiler warnings as errors (on in CI)" OFF)
option(TETHER_BUILD_BENCHMARKS "Build Google Benchmark targets" ON)
option(TETHER_FUZZERS "Build the libFuzzer targets (needs clang: preset fuzz)" OFF)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(TetherHelpers)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(absl REQUIRED)
find_package(GTest REQUIRED)
find_package(Threads REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
# The embedded operator database (server/identity); target SQLite::SQLite3.
find_package(SQLite3 REQUIRED)
# Perception (server/perception) runs its networks with OpenCV DNN (Debian 12: 4.6).
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs dnn objdetect)
if(TETHER_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
endif()

enable_testing()
include(GoogleTest)

# Where the shared test assets live (models, photos, UWB logs). Overridable at
# run time with TETHER_ASSETS_DIR; tests skip with a message when absent.
set(TETHER_DEFAULT_ASSETS_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../shared/assets"
    CACHE PATH "Default location of the shared test assets")

# clients/conformance last: it runs every client's conformance runner.
foreach(dir proto server tools/loadgen clients/python clients/typescript clients/go clients/dashboard tests
            clients/conformance)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
