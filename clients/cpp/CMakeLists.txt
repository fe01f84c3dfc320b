# lfd C++ client: a small library over the generated lfd.v1 gRPC stubs, an
# example and a smoke test. Builds against the system gRPC and protobuf
# (Debian: libgrpc++-dev, protobuf-compiler-grpc, cmake, g++).
#
#   cmake -S clients/cpp -B build/cpp && cmake --build build/cpp -j2
#   LFD_SERVER=127.0.0.1:50051 ctest --test-dir build/cpp --output-on-failure
cmake_minimum_required(VERSION 3.16)
project(lfd_client VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_program(LFD_GRPC_CPP_PLUGIN grpc_cpp_plugin REQUIRED)

# The API definition: the repository's proto/ (override with -DLFD_PROTO_DIR=...).
set(LFD_PROTO_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../../proto" CACHE PATH "directory holding lfd/v1/*.proto")
set(LFD_PROTO "${LFD_PROTO_DIR}/lfd/v1/skill_service.proto")
if(NOT EXISTS "${LFD_PROTO}")
  message(FATAL_ERROR "lfd: ${LFD_PROTO} not found; set -DLFD_PROTO_DIR to the directory holding lfd/v1/")
endif()

set(GEN "${CMAKE_CURRENT_BINARY_DIR}/gen")
set(GEN_SRCS
  "${GEN}/lfd/v1/skill_service.pb.cc" "${GEN}/lfd/v1/skill_service.pb.h"
  "${GEN}/lfd/v1/skill_service.grpc.pb.cc" "${GEN}/lfd/v1/skill_service.grpc.pb.h")
add_custom_command(
  OUTPUT ${GEN_SRCS}
  COMMAND ${CMAKE_COMMAND} -E make_directory "${GEN}"
  COMMAND protobuf::protoc
    "-I${LFD_PROTO_DIR}" "-I${Protobuf_INCLUDE_DIRS}"
    "--cpp_out=${GEN}" "--grpc_out=${GEN}"
    "--plugin=protoc-gen-grpc=${LFD_GRPC_CPP_PLUGIN}"
    lfd/v1/skill_service.proto
  DEPENDS "${LFD_PROTO}"
  COMMENT "protoc: lfd/v1/skill_service.proto -> C++ messages and gRPC stubs")

add_library(lfd_client src/client.cc src/csv.cc src/obstacles.cc ${GEN_SRCS})
target_include_directories(lfd_client PUBLIC
  "${CMAKE_CURRENT_SOURCE_DIR}/include" "${GEN}")
target_link_libraries(lfd_client PUBLIC gRPC::grpc++ protobuf::libprotobuf)
target_compile_options(lfd_client PRIVATE -Wall -Wextra)

add_executable(lfd_sweep examples/sweep.cc)
target_link_libraries(lfd_sweep PRIVATE lfd_client)

add_executable(lfd_smoke tests/smoke.cc)
target_link_libraries(lfd_smoke PRIVATE lfd_client)

# Both need a running lfd-server at $LFD_SERVER (tests/run-all.sh and
# clients/cpp/test.sh start one on a free port).
enable_testing()
set(LFD_EXAMPLES "${CMAKE_CURRENT_SOURCE_DIR}/../../examples/paper-sweep")
add_test(NAME smoke COMMAND lfd_smoke "${LFD_EXAMPLES}")
add_test(NAME example_sweep COMMAND lfd_sweep --examples "${LFD_EXAMPLES}")
