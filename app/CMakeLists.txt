find_package(PkgConfig REQUIRED)
pkg_check_modules(CAIRO REQUIRED IMPORTED_TARGET cairo)
add_executable(dilute main.cpp choose_command.cpp fit_command.cpp multiple_scattering.cpp simulate_command.cpp sweep_command.cpp validity_plot.cpp interrupt.cpp)
target_link_libraries(dilute PRIVATE dilute_host dilute_fit CLI11::CLI11 PkgConfig::CAIRO)
