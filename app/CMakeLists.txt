add_executable(dilute main.cpp fit_command.cpp simulate_command.cpp)
target_link_libraries(dilute PRIVATE dilute_host dilute_fit CLI11::CLI11)
