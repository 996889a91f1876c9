add_library(dilute_host
  atomic_file.cpp
  cpu_reference.cpp
  exr_io.cpp
  forward_model.cpp
  monte_carlo.cpp
  gauss_legendre.cpp
  material_catalogue.cpp
  noise.cpp
  points_csv.cpp
  radial_interpolation.cpp
  scene.cpp
  shader_library.cpp
  vulkan_buffer.cpp
  vulkan_context.cpp
  vulkan_pipeline.cpp)
target_include_directories(dilute_host PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(dilute_host
  PUBLIC Vulkan::Vulkan nlohmann_json::nlohmann_json
  PRIVATE dilute_shaders OpenEXR::OpenEXR)

# Table 1 embedded as a string, so the binary needs no data files at run time.
set(DILUTE_TABLE1 ${CMAKE_SOURCE_DIR}/data/table1.json)
set(DILUTE_TABLE1_HEADER ${CMAKE_CURRENT_BINARY_DIR}/generated/table1_json.h)
add_custom_command(OUTPUT ${DILUTE_TABLE1_HEADER}
  COMMAND ${CMAKE_COMMAND} -DIN=${DILUTE_TABLE1} -DOUT=${DILUTE_TABLE1_HEADER} -P ${CMAKE_SOURCE_DIR}/cmake/EmbedText.cmake
  DEPENDS ${DILUTE_TABLE1} ${CMAKE_SOURCE_DIR}/cmake/EmbedText.cmake)
target_sources(dilute_host PRIVATE ${DILUTE_TABLE1_HEADER})
target_include_directories(dilute_host PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
