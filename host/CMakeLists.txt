add_library(dilute_host
  atomic_file.cpp
  cpu_reference.cpp
  exr_io.cpp
  forward_model.cpp
  gauss_legendre.cpp
  noise.cpp
  points_csv.cpp
  scene.cpp
  shader_library.cpp
  vulkan_buffer.cpp
  vulkan_context.cpp
  vulkan_pipeline.cpp)
target_include_directories(dilute_host PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(dilute_host
  PUBLIC Vulkan::Vulkan nlohmann_json::nlohmann_json
  PRIVATE dilute_shaders OpenEXR::OpenEXR)
