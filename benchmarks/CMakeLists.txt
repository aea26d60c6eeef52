add_executable(bvh_parse_bench bvh_parse_bench.cc)
target_link_libraries(bvh_parse_bench PRIVATE mocapdb_motion)
target_compile_definitions(bvh_parse_bench PRIVATE
  MOCAPDB_DATA_DIR="${MOCAPDB_DATA_DIR}"
  MOCAPDB_SOURCE_DIR="${CMAKE_SOURCE_DIR}")

add_executable(model_speed_bench model_speed_bench.cc)
target_link_libraries(model_speed_bench PRIVATE mocapdb_model)
target_compile_definitions(model_speed_bench PRIVATE
  MOCAPDB_DATA_DIR="${MOCAPDB_DATA_DIR}"
  MOCAPDB_SOURCE_DIR="${CMAKE_SOURCE_DIR}")

add_executable(ingest_bench ingest_bench.cc)
target_link_libraries(ingest_bench PRIVATE mocapdb_indexer)
target_compile_definitions(ingest_bench PRIVATE
  MOCAPDB_DATA_DIR="${MOCAPDB_DATA_DIR}"
  MOCAPDB_SOURCE_DIR="${CMAKE_SOURCE_DIR}")

# Query latency and index cost (real library, synthetic growth to 1M).
add_executable(query_bench query_bench.cc)
target_link_libraries(query_bench PRIVATE mocapdb_query)
target_compile_definitions(query_bench PRIVATE
  MOCAPDB_DATA_DIR="${MOCAPDB_DATA_DIR}")

# Label retrieval: learned spaces against DTW and raw-feature kNN.
add_executable(retrieval_bench retrieval_bench.cc)
target_link_libraries(retrieval_bench PRIVATE mocapdb_query)
target_compile_definitions(retrieval_bench PRIVATE
  MOCAPDB_DATA_DIR="${MOCAPDB_DATA_DIR}")

# The same synth motions on every skeleton convention: rank-1 across pairs.
add_executable(cross_skeleton_bench cross_skeleton_bench.cc)
target_link_libraries(cross_skeleton_bench PRIVATE mocapdb_query
                      mocapdb_indexer)

# The thesis grid: train and evaluate every variant and spacing.
add_executable(reconstruction_bench reconstruction_bench.cc)
target_link_libraries(reconstruction_bench PRIVATE mocapdb_indexer)
target_compile_definitions(reconstruction_bench PRIVATE
  MOCAPDB_DATA_DIR="${MOCAPDB_DATA_DIR}")

# mocapdb serve under load: concurrent HTTP clients per route, an ingest in
# another process, a grown library.
add_executable(serve_bench serve_bench.cc)
target_link_libraries(serve_bench PRIVATE mocapdb_server PkgConfig::HTTPLIB
                      nlohmann_json::nlohmann_json)
target_compile_definitions(serve_bench PRIVATE
  MOCAPDB_DATA_DIR="${MOCAPDB_DATA_DIR}")

# Retargeting between the synth conventions: the 13x13 table, identity,
# round trip and foot slide (results/retarget.md).
add_executable(retarget_bench retarget_bench.cc)
target_link_libraries(retarget_bench PRIVATE mocapdb_synth)

# mocapdb serve soaked: clients querying and listing while another process
# ingests a session at a time; memory, descriptors and p99 per minute.
add_executable(soak_bench soak_bench.cc)
target_link_libraries(soak_bench PRIVATE PkgConfig::HTTPLIB
                      nlohmann_json::nlohmann_json)
target_include_directories(soak_bench PRIVATE ${CMAKE_SOURCE_DIR})
