file(GLOB DILUTE_SHADER_INCLUDES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.glsl ${CMAKE_CURRENT_SOURCE_DIR}/*.h)
dilute_embed_shaders(TARGET dilute_shaders
  SOURCES points.comp image.comp fill.comp fit_reduce.comp fit_project.comp monte_carlo.comp monte_carlo_image.comp
  DEPENDS ${DILUTE_SHADER_INCLUDES})
