add_library(dilute_fit estimator.cpp nelder_mead.cpp fit_mask.cpp result_json.cpp)
target_include_directories(dilute_fit PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(dilute_fit PUBLIC dilute_host PRIVATE Eigen3::Eigen)
