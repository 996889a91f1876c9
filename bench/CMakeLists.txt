find_package(benchmark REQUIRED)
add_executable(forward_bench forward_bench.cpp)
target_link_libraries(forward_bench PRIVATE dilute_host benchmark::benchmark)
