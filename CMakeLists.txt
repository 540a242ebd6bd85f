cmake_minimum_required(VERSION 3.18)
project(rgm_colmap LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Torch REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(Ceres REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(Threads REQUIRED)

set(CMAKE_CXX_FLAGS "${CMAKE_CXX_FLAGS} ${TORCH_CXX_FLAGS}")
add_compile_options(-Wall -Wno-sign-compare)

# Layers, lowest first: util -> synth -> matcher -> db -> sfm -> train -> plugin.
add_library(rgm_util STATIC
  util/logging.cc util/progress.cc util/image_io.cc util/options.cc util/timer.cc util/threads.cc)
target_include_directories(rgm_util PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(rgm_util PUBLIC ${OpenCV_LIBS} Eigen3::Eigen Threads::Threads ${TORCH_LIBRARIES} ${CMAKE_DL_LIBS})

add_library(rgm_synth STATIC synth/homography_pairs.cc synth/photo_bank.cc)
target_link_libraries(rgm_synth PUBLIC rgm_util)

add_library(rgm_matcher STATIC
  matcher/options.cc matcher/geometry.cc matcher/extractor.cc matcher/transformer.cc
  matcher/corr.cc matcher/update.cc matcher/rgm.cc matcher/uncertainty.cc matcher/weights.cc)
target_link_libraries(rgm_matcher PUBLIC rgm_util ${TORCH_LIBRARIES})

add_library(rgm_train STATIC train/loss.cc train/datasets.cc train/sources.cc train/trainer.cc)
target_link_libraries(rgm_train PUBLIC rgm_matcher rgm_synth)

add_library(rgm_plugin STATIC plugin/cmd_train.cc)
target_link_libraries(rgm_plugin PUBLIC rgm_train rgm_matcher)

add_executable(rgm plugin/main.cc)
target_link_libraries(rgm PRIVATE rgm_plugin)

option(RGM_BUILD_TESTS "Build the tests" ON)
if(RGM_BUILD_TESTS)
  enable_testing()
  if(EXISTS ${CMAKE_SOURCE_DIR}/tests/CMakeLists.txt)
    add_subdirectory(tests)
  endif()
endif()
