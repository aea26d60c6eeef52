find_package(GTest REQUIRED)
include(GoogleTest)

add_executable(motion_tests
  motion/analysis_test.cc
  motion/bvh_malformed_test.cc
  motion/bvh_reader_test.cc
  motion/bvh_writer_test.cc
  motion/forward_kinematics_test.cc
  motion/motion_ops_test.cc
  motion/number_parse_test.cc
  motion/rotations_test.cc
  test_data.cc
)
target_link_libraries(motion_tests PRIVATE mocapdb_motion GTest::gtest_main)
target_compile_definitions(motion_tests PRIVATE
  MOCAPDB_DATA_DIR="${MOCAPDB_DATA_DIR}")
gtest_discover_tests(motion_tests DISCOVERY_TIMEOUT 60)

add_executable(cli_tests
  query/inspect_test.cc
  test_data.cc
)
target_link_libraries(cli_tests PRIVATE mocapdb_query GTest::gtest_main
                      nlohmann_json::nlohmann_json)
target_compile_definitions(cli_tests PRIVATE
  MOCAPDB_DATA_DIR="${MOCAPDB_DATA_DIR}"
  MOCAPDB_BINARY="$<TARGET_FILE:mocapdb>")
add_dependencies(cli_tests mocapdb)
gtest_discover_tests(cli_tests DISCOVERY_TIMEOUT 60)

if(MOCAPDB_FUZZ)
  add_executable(bvh_reader_fuzzer fuzz/bvh_reader_fuzzer.cc)
  target_link_libraries(bvh_reader_fuzzer PRIVATE mocapdb_motion)
  target_link_options(bvh_reader_fuzzer PRIVATE -fsanitize=fuzzer)
endif()

add_executable(model_tests
  model/features_test.cc
  model/model_test.cc
  test_data.cc
)
target_link_libraries(model_tests PRIVATE mocapdb_model ${TORCH_LIBRARIES} ${XXHASH_LIBRARY}
                      GTest::gtest_main)
target_include_directories(model_tests SYSTEM PRIVATE ${TORCH_INCLUDE_DIRS})
target_compile_definitions(model_tests PRIVATE
  MOCAPDB_DATA_DIR="${MOCAPDB_DATA_DIR}")
gtest_discover_tests(model_tests DISCOVERY_TIMEOUT 120)
