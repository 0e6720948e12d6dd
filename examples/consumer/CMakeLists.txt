# A project that uses an installed chambercal:
#   cmake -S examples/consumer -B build-consumer -DCMAKE_PREFIX_PATH=<prefix>
#   cmake --build build-consumer
#   build-consumer/compensate_samples model.json samples.txt
cmake_minimum_required(VERSION 3.22)
project(chambercal_consumer LANGUAGES CXX)

find_package(chambercal 0.1 REQUIRED)
message(STATUS "chambercal ${chambercal_VERSION} from ${chambercal_DIR}")

add_executable(compensate_samples main.cc)
target_link_libraries(compensate_samples PRIVATE chambercal::compensation)
