# libFuzzer targets: any input may be refused (dilute::Error, exit code 4 on the command line);
# anything else - a crash, a sanitizer report, another exception - is a finding.
foreach(name scene_fuzzer exr_fuzzer)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE dilute_host)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
endforeach()
