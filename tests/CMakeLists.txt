find_package(GTest REQUIRED)
include(GoogleTest)

add_executable(rgm_tests
  support/test_util.cc
  support/ground_truth_matcher.cc
  support/test_scene.cc
  db/database_test.cc
  db/schema_test.cc
  db/exif_test.cc
  db/camera_models_test.cc
  sfm/pairing_test.cc
  sfm/keypoint_merging_test.cc
  sfm/two_view_geometry_test.cc
  sfm/metrics_test.cc
  sfm/model_io_test.cc
  sfm/colmap_runner_test.cc
  network/network_test.cc
  matcher/dense_matcher_test.cc
  matcher/alignment_test.cc
  matcher/refinement_test.cc
  matcher/anchors_test.cc
  matcher/keypoint_adjustment_test.cc
  matcher/guided_test.cc
  matcher/sampling_test.cc
  matcher/masks_test.cc
  sfm/absolute_pose_test.cc
  matcher/dense_match_store_test.cc
  synth/renderer_test.cc
  synth/layer_pairs_test.cc
  train/training_test.cc
  train/readers_test.cc
  global/global_mapper_test.cc
  global/courtyard_test.cc
  global/street_test.cc
  global/global_bundle_adjustment_test.cc
  pipeline/end_to_end_test.cc
  pipeline/map_options_test.cc
  pipeline/reliability_test.cc
  pipeline/growth_test.cc
  pipeline/localize_test.cc
  pipeline/shard_test.cc
  pipeline/fingerprint_test.cc
  pipeline/match_cache_test.cc
  util/util_test.cc
  pipeline/slurm_test.cc
  plugin/cli_errors_test.cc)
target_link_libraries(rgm_tests PRIVATE rgm_plugin GTest::gtest GTest::gtest_main)
target_include_directories(rgm_tests PRIVATE ${CMAKE_SOURCE_DIR})
target_compile_definitions(rgm_tests PRIVATE RGM_BINARY="$<TARGET_FILE:rgm>" RGM_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
                           RGM_TEST_VERSION="${PROJECT_VERSION}")
add_dependencies(rgm_tests rgm)
# colmap's help kept between runs (sfm/colmap_runner.cc) in the build tree, not the user's cache.
gtest_discover_tests(rgm_tests DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT 1200
                     ENVIRONMENT "RGM_CACHE_DIR=${CMAKE_BINARY_DIR}/test-cache")

# The tests against COLMAP 3.10 and 4.2.1 (pipeline/colmap_versions_test.cc):
# a binary of their own, after the fixture that installs both versions with
# the project's script (idempotent: seconds when they are there).
add_executable(rgm_colmap_version_tests
  support/test_util.cc
  support/ground_truth_matcher.cc
  support/test_scene.cc
  pipeline/colmap_versions_test.cc)
target_link_libraries(rgm_colmap_version_tests PRIVATE rgm_plugin GTest::gtest GTest::gtest_main)
target_include_directories(rgm_colmap_version_tests PRIVATE ${CMAKE_SOURCE_DIR})
target_compile_definitions(rgm_colmap_version_tests PRIVATE RGM_BINARY="$<TARGET_FILE:rgm>"
                           RGM_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
add_dependencies(rgm_colmap_version_tests rgm)
add_test(NAME install_colmap_versions
         COMMAND bash -c "'${CMAKE_SOURCE_DIR}/scripts/install_colmap.sh' 4.2 && '${CMAKE_SOURCE_DIR}/scripts/install_colmap.sh' 3.10")
set_tests_properties(install_colmap_versions PROPERTIES FIXTURES_SETUP colmap_versions TIMEOUT 1800 RUN_SERIAL TRUE)
gtest_discover_tests(rgm_colmap_version_tests DISCOVERY_TIMEOUT 120
                     PROPERTIES TIMEOUT 1200 FIXTURES_REQUIRED colmap_versions
                     ENVIRONMENT "RGM_CACHE_DIR=${CMAKE_BINARY_DIR}/test-cache")
