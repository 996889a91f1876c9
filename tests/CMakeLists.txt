find_package(GTest REQUIRED)
add_library(dilute_test_support STATIC test_support.cpp)
target_link_libraries(dilute_test_support PUBLIC dilute_host)

# Each test file is its own binary so ctest can run them in parallel.
function(dilute_test name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE dilute_test_support GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE DILUTE_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data")
  add_test(NAME ${name} COMMAND ${name})
endfunction()

dilute_test(forward_accuracy_test)
dilute_test(forward_model_test)
dilute_test(scene_test)
dilute_test(cli_test)
target_compile_definitions(cli_test PRIVATE DILUTE_BINARY="$<TARGET_FILE:dilute>")
add_dependencies(cli_test dilute)
