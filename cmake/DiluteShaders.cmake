# Each compute shader becomes two headers of SPIR-V words (float32 and float64 variants of the
# same source) behind one library target, so C++ depends on shaders like on any library and no
# .spv file is loaded at run time.
find_program(GLSLANG_VALIDATOR glslangValidator REQUIRED)

# dilute_embed_shaders(TARGET name SOURCES a.comp b.comp DEPENDS x.glsl ...)
function(dilute_embed_shaders)
  cmake_parse_arguments(ARG "" "TARGET" "SOURCES;DEPENDS" ${ARGN})
  set(outdir ${CMAKE_CURRENT_BINARY_DIR}/spirv)
  file(MAKE_DIRECTORY ${outdir})
  set(headers)
  foreach(src ${ARG_SOURCES})
    get_filename_component(stem ${src} NAME_WE)
    foreach(variant fp32 fp64)
      set(defs)
      if(variant STREQUAL "fp64")
        set(defs -DFP64=1)
      endif()
      set(out ${outdir}/${stem}_${variant}.h)
      add_custom_command(
        OUTPUT ${out}
        COMMAND ${GLSLANG_VALIDATOR} -V --target-env vulkan1.1 ${defs}
                -I${CMAKE_CURRENT_SOURCE_DIR} --vn ${stem}_${variant}_spirv
                -o ${out} ${CMAKE_CURRENT_SOURCE_DIR}/${src}
        DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${src} ${ARG_DEPENDS}
        COMMENT "glslang: ${src} (${variant})"
        VERBATIM)
      list(APPEND headers ${out})
    endforeach()
  endforeach()
  add_custom_target(${ARG_TARGET}_spirv DEPENDS ${headers})
  add_library(${ARG_TARGET} INTERFACE)
  add_dependencies(${ARG_TARGET} ${ARG_TARGET}_spirv)
  target_include_directories(${ARG_TARGET} INTERFACE ${outdir} ${CMAKE_CURRENT_SOURCE_DIR})
endfunction()
