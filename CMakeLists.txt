cmake_minimum_required(VERSION 3.18)
project(rgm_colmap VERSION 0.7.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

# RGM_TRAINING_ONLY: the `rgm` program with `train` and `export` alone, for a machine that has LibTorch
# (CUDA) but neither OpenCV's codecs nor Ceres, SQLite or COLMAP: OpenCV core and imgproc and the stb
# image headers found under RGM_DEPS_PREFIX (Debian packages unpacked there; scripts/device/).
option(RGM_TRAINING_ONLY "Build rgm with train and export only (a GPU machine)" OFF)
set(RGM_DEPS_PREFIX "" CACHE PATH "where a training-only build finds OpenCV core/imgproc, Eigen and stb (usr/ below it)")

find_package(Torch REQUIRED)
find_package(Threads REQUIRED)
if(RGM_TRAINING_ONLY)
  set(deps_hints "")
  if(RGM_DEPS_PREFIX)
    set(deps_hints HINTS "${RGM_DEPS_PREFIX}/usr")
    list(PREPEND CMAKE_PREFIX_PATH "${RGM_DEPS_PREFIX}/usr")
  endif()
  find_package(Eigen3 REQUIRED NO_MODULE)
  find_path(RGM_OPENCV_INCLUDE opencv2/core.hpp PATH_SUFFIXES include/opencv4 opencv4 ${deps_hints} REQUIRED)
  find_path(RGM_STB_INCLUDE stb_image.h PATH_SUFFIXES include/stb stb ${deps_hints} REQUIRED)
  find_library(RGM_OPENCV_CORE opencv_core PATH_SUFFIXES lib/x86_64-linux-gnu ${deps_hints} REQUIRED)
  find_library(RGM_OPENCV_IMGPROC opencv_imgproc PATH_SUFFIXES lib/x86_64-linux-gnu ${deps_hints} REQUIRED)
  add_library(rgm_opencv INTERFACE)
  target_include_directories(rgm_opencv SYSTEM INTERFACE ${RGM_OPENCV_INCLUDE} ${RGM_STB_INCLUDE})
  target_link_libraries(rgm_opencv INTERFACE ${RGM_OPENCV_IMGPROC} ${RGM_OPENCV_CORE})
  target_compile_definitions(rgm_opencv INTERFACE RGM_TRAINING_ONLY RGM_IMAGE_CODEC_STB)
  if(RGM_DEPS_PREFIX)
    # The unpacked libraries' own dependencies (BLAS and LAPACK under Debian's alternatives folders), at link and run time.
    set(deps_lib "${RGM_DEPS_PREFIX}/usr/lib/x86_64-linux-gnu")
    set(deps_path "${deps_lib}:${deps_lib}/blas:${deps_lib}/lapack")
    target_link_options(rgm_opencv INTERFACE "LINKER:-rpath-link,${deps_path}" "LINKER:-rpath,${deps_path}")
  endif()
  set(OpenCV_LIBS rgm_opencv)
  message(STATUS "training-only build: OpenCV ${RGM_OPENCV_CORE}, stb ${RGM_STB_INCLUDE}")
else()
  find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs calib3d features2d)
  find_package(Eigen3 REQUIRED NO_MODULE)
  find_package(Ceres REQUIRED)
  find_package(SQLite3 REQUIRED)
endif()

set(CMAKE_CXX_FLAGS "${CMAKE_CXX_FLAGS} ${TORCH_CXX_FLAGS}")
add_compile_options(-Wall -Wno-sign-compare)

# Layers (docs/ARCHITECTURE.md): util; synth, matcher and db on it; sfm on db; global on sfm; train on
# matcher, synth and sfm; pipeline on matcher, sfm and global; plugin on pipeline and train.
add_library(rgm_util STATIC
  util/logging.cc util/progress.cc util/image_io.cc util/options.cc util/timer.cc util/threads.cc
  util/plot.cc util/profile.cc util/files.cc util/json.cc util/match_drawing.cc util/allocator.cc)
target_include_directories(rgm_util PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(rgm_util PUBLIC ${OpenCV_LIBS} Eigen3::Eigen Threads::Threads ${TORCH_LIBRARIES} ${CMAKE_DL_LIBS})

add_library(rgm_synth STATIC
  synth/homography_pairs.cc synth/layer_pairs.cc synth/photo_bank.cc synth/camera.cc synth/scene.cc synth/renderer.cc
  synth/courtyard.cc synth/street.cc)
target_link_libraries(rgm_synth PUBLIC rgm_util)

# The network and its weights (network/: all a training run needs of the
# matcher), and the flow files it reads and writes.
set(RGM_NETWORK_SOURCES
  network/options.cc network/geometry.cc network/extractor.cc network/transformer.cc
  network/attention_kernels.cc network/corr.cc network/corr_kernels.cc network/precision.cc network/update.cc
  network/rgm.cc network/uncertainty.cc network/weights.cc network/flops.cc matcher/flow_io.cc)
add_library(rgm_network STATIC ${RGM_NETWORK_SOURCES})
target_link_libraries(rgm_network PUBLIC rgm_util ${TORCH_LIBRARIES})
target_compile_definitions(rgm_network PRIVATE RGM_SOURCE_DIR="${CMAKE_SOURCE_DIR}")  # where DefaultWeightsPath looks last
# The correspondence pipeline after the network (matcher/).
if(RGM_TRAINING_ONLY)
  add_library(rgm_matcher INTERFACE)
  target_link_libraries(rgm_matcher INTERFACE rgm_network)
else()
  add_library(rgm_matcher STATIC
    matcher/dense_matcher.cc matcher/dense_match.cc matcher/local_geometry.cc matcher/alignment.cc
    matcher/alignment_canvas.cc matcher/alignment_matches.cc matcher/sampling.cc matcher/refinement.cc
    matcher/anchors.cc matcher/masks.cc matcher/guided.cc matcher/keypoint_adjustment.cc matcher/dense_match_store.cc
    matcher/factory.cc)
  target_link_libraries(rgm_matcher PUBLIC rgm_network)
  # at::parallel_for is inline: compiled without OpenMP it runs the whole loop on the calling thread. Debian's
  # LibTorch uses libgomp, as GCC's -fopenmp does, so the kernels share LibTorch's threads. (The device's
  # training-only build keeps them serial: its LibTorch brings its own OpenMP runtime, and there they run on CUDA.)
  find_package(OpenMP REQUIRED)
  target_link_libraries(rgm_network PRIVATE OpenMP::OpenMP_CXX)
  target_link_libraries(rgm_matcher PRIVATE OpenMP::OpenMP_CXX)
endif()

# The git revision of the build, for `rgm --version` (refreshed at every build).
add_custom_target(rgm_git_revision
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_SOURCE_DIR} -DOUT=${CMAKE_BINARY_DIR}/generated/git_revision.h
          -P ${CMAKE_SOURCE_DIR}/cmake/git_revision.cmake
  BYPRODUCTS ${CMAKE_BINARY_DIR}/generated/git_revision.h)

if(RGM_TRAINING_ONLY)
  # Training and export: the synthetic data, the dataset readers (their COLMAP model reader), the trainer.
  add_library(rgm_train STATIC train/loss.cc train/datasets.cc train/readers.cc train/sources.cc train/trainer.cc train/training_state.cc
    sfm/model_io.cc db/camera_models.cc)
  target_link_libraries(rgm_train PUBLIC rgm_matcher rgm_synth)
  add_executable(rgm plugin/main.cc plugin/cmd_train.cc plugin/cmd_export.cc)
  add_dependencies(rgm rgm_git_revision)
  target_include_directories(rgm PRIVATE ${CMAKE_BINARY_DIR}/generated)
  target_compile_definitions(rgm PRIVATE RGM_VERSION="${PROJECT_VERSION}")
  target_link_libraries(rgm PRIVATE rgm_train)
  # LibTorch's CUDA library is reached only through its registration at load time: a linker that drops
  # libraries no symbol needs (Ubuntu's default --as-needed) would leave the program without CUDA.
  target_link_options(rgm PRIVATE "LINKER:--no-as-needed")
  return()
endif()

add_library(rgm_db STATIC db/database.cc db/database_pairs.cc db/schema.cc db/camera_models.cc db/exif.cc)
target_link_libraries(rgm_db PUBLIC rgm_util SQLite::SQLite3 exif)

add_library(rgm_sfm STATIC
  sfm/pairing.cc sfm/retrieval.cc sfm/keypoint_merging.cc sfm/relative_pose.cc sfm/pose_eval.cc sfm/two_view_geometry.cc sfm/colmap_runner.cc sfm/model_io.cc
  sfm/metrics.cc sfm/staged_folder.cc sfm/model_carry.cc sfm/absolute_pose.cc)
# LibTorch's matrix products call sgemm_ through libblas.so.3 (Debian's alternative: OpenBLAS, which
# scripts/install_deps.sh installs). Ceres's exported link line also names ATLAS's libf77blas, which
# exports the same symbols; listed first, it took every float32 product of the network (measured in rgm:
# global matching 112 ms a pair through ATLAS, 36-42 through OpenBLAS). The system BLAS is put first, kept even
# where the linker drops unused libraries, so that the dynamic linker finds OpenBLAS first.
# (One flag: CMake would move a library named again by Ceres to Ceres's place.)
target_link_libraries(rgm_sfm PUBLIC rgm_db rgm_util "-Wl,--push-state,--no-as-needed,-l:libblas.so.3,--pop-state"
  Ceres::ceres)

add_library(rgm_global STATIC
  global/view_graph.cc global/view_graph_calibration.cc global/global_positioning.cc global/rotation_averaging.cc global/translation_averaging.cc global/g2o_io.cc
  global/global_mapper.cc global/model_check.cc global/global_bundle_adjustment.cc global/principal_point.cc global/ground_truth_probe.cc)
target_link_libraries(rgm_global PUBLIC rgm_sfm)

add_library(rgm_train STATIC train/loss.cc train/datasets.cc train/readers.cc train/sources.cc train/trainer.cc train/training_state.cc
  train/flow_eval.cc)
target_link_libraries(rgm_train PUBLIC rgm_matcher rgm_synth rgm_sfm)

add_library(rgm_pipeline STATIC
  pipeline/import_images.cc pipeline/match_cache.cc pipeline/match_stage.cc pipeline/match_tracks.cc pipeline/match_setup.cc pipeline/match_options.cc pipeline/verify_stage.cc
  pipeline/map_stage.cc pipeline/localize.cc pipeline/reconstruction.cc pipeline/report_page.cc pipeline/report_pictures.cc pipeline/report_charts.cc)
target_link_libraries(rgm_pipeline PUBLIC rgm_sfm rgm_matcher rgm_db rgm_global)

add_library(rgm_plugin STATIC
  plugin/option_groups.cc plugin/cmd_pipeline.cc plugin/cmd_localize.cc plugin/cmd_pair.cc plugin/cmd_train.cc plugin/cmd_eval.cc plugin/cmd_export.cc
  plugin/cmd_posegraph.cc plugin/cmd_report.cc)
target_link_libraries(rgm_plugin PUBLIC rgm_pipeline rgm_global rgm_train)

add_executable(rgm plugin/main.cc)
add_dependencies(rgm rgm_git_revision)
target_include_directories(rgm PRIVATE ${CMAKE_BINARY_DIR}/generated)
target_compile_definitions(rgm PRIVATE RGM_VERSION="${PROJECT_VERSION}")
target_link_libraries(rgm PRIVATE rgm_plugin)

add_executable(rgm_bench_matcher bench/bench_matcher.cc)
target_link_libraries(rgm_bench_matcher PRIVATE rgm_matcher)
add_executable(rgm_bench_wide bench/bench_wide.cc)
target_link_libraries(rgm_bench_wide PRIVATE rgm_matcher rgm_sfm)
add_executable(rgm_render_collection bench/render_collection.cc)
target_link_libraries(rgm_render_collection PRIVATE rgm_synth rgm_sfm)
add_executable(rgm_bench_refinement bench/bench_refinement.cc)
target_link_libraries(rgm_bench_refinement PRIVATE rgm_matcher)

option(RGM_BUILD_TESTS "Build the tests" ON)
if(RGM_BUILD_TESTS)
  enable_testing()
  if(EXISTS ${CMAKE_SOURCE_DIR}/tests/CMakeLists.txt)
    add_subdirectory(tests)
  endif()
endif()
