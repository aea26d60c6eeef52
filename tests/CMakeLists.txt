find_package(GTest REQUIRED)
include(GoogleTest)

# The throwaway PostgreSQL cluster: started before the tests that need it
# and stopped (its folder removed) after them, also when they fail. Tests
# read its URL from MOCAPDB_PG_STATE_DIR/url (tests/test_backends.h).
set(MOCAPDB_PG_STATE_DIR "${CMAKE_BINARY_DIR}/pg-test")
add_test(NAME pg_cluster_start
  COMMAND ${CMAKE_SOURCE_DIR}/scripts/pg-test-cluster.sh start ${MOCAPDB_PG_STATE_DIR})
add_test(NAME pg_cluster_stop
  COMMAND ${CMAKE_SOURCE_DIR}/scripts/pg-test-cluster.sh stop ${MOCAPDB_PG_STATE_DIR})
set_tests_properties(pg_cluster_start PROPERTIES FIXTURES_SETUP pg_cluster
                     COST 1000)
set_tests_properties(pg_cluster_stop PROPERTIES FIXTURES_CLEANUP pg_cluster)
find_package(PkgConfig REQUIRED)
pkg_check_modules(TEST_LIBPQ REQUIRED IMPORTED_TARGET libpq)

# mocapdb_test(NAME [SHARDS N] [COST S] SOURCES... LIBS...): a GoogleTest
# binary that reads the shared data in place, registered with ctest as N
# entries (NAME/1ofN ...), each running every N-th case (GoogleTest's
# sharding) in one process; COST is a shard's expected seconds, so that
# ctest starts the long ones first on a fresh clone. Not one process per
# case: a binary linking LibTorch takes 1-1.5 s to start (2.4-3 s under
# ASan), which over ~200 cases was a third of CI's test time.
# `NAME --gtest_filter=...` runs single cases.
function(mocapdb_test name)
  cmake_parse_arguments(T "POSTGRES" "SHARDS;COST" "SOURCES;LIBS" ${ARGN})
  if(NOT T_SHARDS)
    set(T_SHARDS 2)
  endif()
  if(NOT T_COST)
    set(T_COST 1)
  endif()
  add_executable(${name} ${T_SOURCES} test_data.cc test_backends.cc)
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest_main
                        PkgConfig::TEST_LIBPQ SQLite::SQLite3 mocapdb_store)
  target_compile_definitions(${name} PRIVATE MOCAPDB_DATA_DIR="${MOCAPDB_DATA_DIR}"
                             MOCAPDB_PG_STATE_DIR="${MOCAPDB_PG_STATE_DIR}")
  math(EXPR last "${T_SHARDS} - 1")
  foreach(i RANGE ${last})
    math(EXPR n "${i} + 1")
    set(test "${name}/${n}of${T_SHARDS}")
    add_test(NAME ${test} COMMAND ${name})
    set_tests_properties(${test} PROPERTIES TIMEOUT 1200 COST ${T_COST}
      ENVIRONMENT "GTEST_TOTAL_SHARDS=${T_SHARDS};GTEST_SHARD_INDEX=${i}")
    if(T_POSTGRES)
      set_tests_properties(${test} PROPERTIES FIXTURES_REQUIRED pg_cluster)
    endif()
  endforeach()
endfunction()

mocapdb_test(motion_tests
  SOURCES motion/analysis_test.cc motion/bvh_malformed_test.cc
          motion/bvh_reader_test.cc motion/bvh_writer_test.cc
          motion/forward_kinematics_test.cc motion/motion_ops_test.cc
          motion/number_parse_test.cc motion/rotations_test.cc
          motion/canonical_body_test.cc
  LIBS mocapdb_motion)

# The .glb writer, read back by tinygltf (a parser sharing no code with the
# writer; mocapdb's copy, engine/io/tinygltf_config.h) and posed in the test.
mocapdb_test(gltf_writer_tests SHARDS 1
  SOURCES io/gltf_writer_test.cc
  LIBS mocapdb_io mocapdb_tinygltf)

# The same exports read back by mocapdb's own glTF reader.
mocapdb_test(gltf_roundtrip_tests SHARDS 1
  SOURCES io/gltf_roundtrip_test.cc
  LIBS mocapdb_io mocapdb_features mocapdb_tinygltf)
add_dependencies(gltf_roundtrip_tests mocapdb-reader)

# The same exports imported by Debian's Blender glTF importer, headless
# (tests/blender/check_glb_import.py), and by three.js's GLTFLoader in Node
# (tests/three/, scripts/install-three.sh); a missing importer is a failure
# naming the install command, never a skip.
find_program(MOCAPDB_BLENDER_PROGRAM blender)
find_program(MOCAPDB_GLTF_NODE_PROGRAM node)
mocapdb_test(gltf_import_tests SHARDS 2 COST 15
  SOURCES io/gltf_import_test.cc
  LIBS mocapdb_io mocapdb_features nlohmann_json::nlohmann_json)
target_compile_definitions(gltf_import_tests PRIVATE
  MOCAPDB_BLENDER="${MOCAPDB_BLENDER_PROGRAM}"
  MOCAPDB_NODE="${MOCAPDB_GLTF_NODE_PROGRAM}"
  MOCAPDB_SOURCE_DIR="${CMAKE_SOURCE_DIR}")

# Retargeting between the synth conventions and the shared CMU takes.
mocapdb_test(retarget_tests
  SOURCES motion/retarget_test.cc
  LIBS mocapdb_motion mocapdb_synth)

# The skeleton mapper on the shared takes and on every synth convention.
mocapdb_test(skeleton_map_tests
  SOURCES motion/skeleton_map_test.cc
  LIBS mocapdb_motion mocapdb_synth)

mocapdb_test(cli_tests SHARDS 3
  SOURCES query/inspect_test.cc
  LIBS mocapdb_query nlohmann_json::nlohmann_json)
target_compile_definitions(cli_tests PRIVATE MOCAPDB_BINARY="$<TARGET_FILE:mocapdb>")
add_dependencies(cli_tests mocapdb)

mocapdb_test(store_tests POSTGRES
  SOURCES store/library_test.cc
  LIBS mocapdb_store mocapdb_synth SQLite::SQLite3)
target_compile_definitions(store_tests PRIVATE
  MOCAPDB_SOURCE_DIR="${CMAKE_SOURCE_DIR}")

# Ingest drives the mocapdb binary too (kill -9 trials, exit codes).
mocapdb_test(ingest_tests POSTGRES SHARDS 4 COST 40
  SOURCES indexer/ingest_test.cc indexer/ingest_clips_test.cc
          indexer/library_fixtures.cc
  LIBS mocapdb_indexer SQLite::SQLite3 nlohmann_json::nlohmann_json)
target_compile_definitions(ingest_tests PRIVATE MOCAPDB_BINARY="$<TARGET_FILE:mocapdb>")
add_dependencies(ingest_tests mocapdb)

mocapdb_test(search_tests
  SOURCES search/search_test.cc search/align_test.cc
  LIBS mocapdb_search)

if(NOT MOCAPDB_SANITIZE)
  # Trains a model on bandai1 and searches it (LibTorch is not instrumented).
  # One ctest entry, not one per case: the model is trained once per
  # process (about 70 s), shared by all cases.
  add_executable(query_tests query/search_query_test.cc test_data.cc)
  target_link_libraries(query_tests PRIVATE mocapdb_query GTest::gtest_main
                        nlohmann_json::nlohmann_json PkgConfig::Cairo)
  target_compile_definitions(query_tests PRIVATE
    MOCAPDB_DATA_DIR="${MOCAPDB_DATA_DIR}")
  add_test(NAME query_tests COMMAND query_tests)
  set_tests_properties(query_tests PROPERTIES TIMEOUT 900 COST 60)

  # FBX and glTF through ingest, inspect and query on the shared files
  # (the CMU query encodes 9 takes with the shipped model).
  mocapdb_test(formats_tests SHARDS 1 COST 30
    SOURCES query/formats_test.cc
    LIBS mocapdb_query)
endif()

if(MOCAPDB_FUZZ)
  add_executable(bvh_reader_fuzzer fuzz/bvh_reader_fuzzer.cc)
  target_link_libraries(bvh_reader_fuzzer PRIVATE mocapdb_motion)
  target_link_options(bvh_reader_fuzzer PRIVATE -fsanitize=fuzzer)
  # The server's request parsers, compiled in (the server library would pull
  # LibTorch and FLANN into the fuzz build).
  add_executable(request_parse_fuzzer fuzz/request_parse_fuzzer.cc
    ${CMAKE_SOURCE_DIR}/query/server/request_parse.cc)
  target_link_libraries(request_parse_fuzzer PRIVATE mocapdb_motion
    nlohmann_json::nlohmann_json)
  target_link_options(request_parse_fuzzer PRIVATE -fsanitize=fuzzer)
  foreach(reader fbx gltf)
    add_executable(${reader}_reader_fuzzer fuzz/${reader}_reader_fuzzer.cc)
    target_link_libraries(${reader}_reader_fuzzer PRIVATE mocapdb_io)
    target_link_options(${reader}_reader_fuzzer PRIVATE -fsanitize=fuzzer)
  endforeach()
endif()

mocapdb_test(feature_tests
  SOURCES model/features_test.cc model/canonical_motion_test.cc
          eval/metrics_test.cc eval/references_test.cc
  LIBS mocapdb_features mocapdb_synth)

# LibTorch is not built with sanitizers, and its tests are slow under them:
# the sanitizer build covers everything that does not train or run the
# networks (see docs/building.md, "Sanitizers").
if(NOT MOCAPDB_SANITIZE)
mocapdb_test(model_tests POSTGRES SHARDS 6 COST 50
  SOURCES model/model_test.cc indexer/train_test.cc
          indexer/ingest_model_test.cc indexer/library_fixtures.cc
          query/query_cli_test.cc query/browse_test.cc
  LIBS mocapdb_indexer mocapdb_query mocapdb_torch SQLite::SQLite3 ${TORCH_LIBRARIES} ${XXHASH_LIBRARY}
       nlohmann_json::nlohmann_json PkgConfig::Cairo mocapdb_tinygltf)
target_include_directories(model_tests SYSTEM PRIVATE ${TORCH_INCLUDE_DIRS})
target_compile_definitions(model_tests PRIVATE MOCAPDB_BINARY="$<TARGET_FILE:mocapdb>")
add_dependencies(model_tests mocapdb)

# The README quickstart flow at a small size (encodes with the shipped model).
mocapdb_test(quickstart_tests
  SOURCES app/quickstart_test.cc
  LIBS mocapdb_store nlohmann_json::nlohmann_json)
target_compile_definitions(quickstart_tests PRIVATE
  MOCAPDB_BINARY="$<TARGET_FILE:mocapdb>" MOCAPDB_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
add_dependencies(quickstart_tests mocapdb)
endif()

# mocapdb retarget end to end (files, library takes, errors).
mocapdb_test(retarget_cli_tests SHARDS 1
  SOURCES app/retarget_cli_test.cc indexer/library_fixtures.cc
  LIBS mocapdb_indexer SQLite::SQLite3 nlohmann_json::nlohmann_json)
target_compile_definitions(retarget_cli_tests PRIVATE MOCAPDB_BINARY="$<TARGET_FILE:mocapdb>")
add_dependencies(retarget_cli_tests mocapdb)

# ---- mocapdb serve ------------------------------------------------------------
# The HTTP layer against a server on an ephemeral port, without a model: every
# route and error code, limits, tokens, malformed and slow clients, hot
# visibility of takes another process ingests. Runs under the sanitizers too.
mocapdb_test(server_tests POSTGRES SHARDS 3 COST 20
  SOURCES server/server_http_test.cc indexer/library_fixtures.cc
  LIBS mocapdb_server mocapdb_indexer PkgConfig::HTTPLIB SQLite::SQLite3
       nlohmann_json::nlohmann_json mocapdb_tinygltf)
target_compile_definitions(server_tests PRIVATE MOCAPDB_BINARY="$<TARGET_FILE:mocapdb>")
add_dependencies(server_tests mocapdb)

# The server under abuse: malformed and slow clients, huge heads, bodies
# and values, concurrent uploads at the body limit, its memory.
mocapdb_test(server_abuse_tests SHARDS 2 COST 30
  SOURCES server/server_abuse_test.cc indexer/library_fixtures.cc
  LIBS mocapdb_server mocapdb_indexer PkgConfig::HTTPLIB SQLite::SQLite3
       nlohmann_json::nlohmann_json)
target_compile_definitions(server_abuse_tests PRIVATE
  MOCAPDB_BINARY="$<TARGET_FILE:mocapdb>")
add_dependencies(server_abuse_tests mocapdb)

if(NOT MOCAPDB_SANITIZE)
  # Queries through the server (a random model encodes: LibTorch runs).
  mocapdb_test(server_query_tests SHARDS 2
    SOURCES server/server_query_test.cc indexer/library_fixtures.cc
    LIBS mocapdb_server mocapdb_indexer PkgConfig::HTTPLIB SQLite::SQLite3
         nlohmann_json::nlohmann_json)
  target_compile_definitions(server_query_tests PRIVATE
    MOCAPDB_BINARY="$<TARGET_FILE:mocapdb>")
  add_dependencies(server_query_tests mocapdb)

  # The shard simulation: serve --shard, the front's merge, dead shards.
  mocapdb_test(shard_tests SHARDS 2 COST 30
    SOURCES server/shard_test.cc indexer/library_fixtures.cc
    LIBS mocapdb_server mocapdb_indexer PkgConfig::HTTPLIB SQLite::SQLite3
         nlohmann_json::nlohmann_json)
  target_compile_definitions(shard_tests PRIVATE
    MOCAPDB_BINARY="$<TARGET_FILE:mocapdb>")
  add_dependencies(shard_tests mocapdb)

  # The UI in Debian's headless Chromium (tests/web/browser_test.mjs over the
  # DevTools protocol); screenshots go to test-artifacts/screenshots.
  find_program(MOCAPDB_NODE_PROGRAM node REQUIRED)
  mocapdb_test(web_tests SHARDS 2 COST 25
    SOURCES web/web_test.cc indexer/library_fixtures.cc
    LIBS mocapdb_indexer SQLite::SQLite3)
  target_compile_definitions(web_tests PRIVATE
    MOCAPDB_BINARY="$<TARGET_FILE:mocapdb>"
    MOCAPDB_NODE="${MOCAPDB_NODE_PROGRAM}"
    MOCAPDB_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
    MOCAPDB_ARTIFACTS="${CMAKE_BINARY_DIR}/test-artifacts")
  add_dependencies(web_tests mocapdb)

  # The Blender add-on in Debian's headless Blender against `mocapdb serve`
  # (tests/blender/): find, apply hit 1, bones against the server's BVH; the
  # zip installed as a user does; the modal path in the UI under Xvfb. Fails
  # with the install command when Blender is missing. About 80 s.
  add_test(NAME blender_addon_test
    COMMAND bash ${CMAKE_SOURCE_DIR}/tests/blender/run_addon_test.sh
            $<TARGET_FILE:mocapdb> ${MOCAPDB_DATA_DIR})
  set_tests_properties(blender_addon_test PROPERTIES COST 80 TIMEOUT 400)
  # Its HTTP client and BVH parser without Blender (early 401s, timeouts,
  # refused connections, the server's error messages, parse errors).
  find_program(MOCAPDB_PYTHON3 python3 REQUIRED)
  add_test(NAME blender_client_test
    COMMAND ${MOCAPDB_PYTHON3} ${CMAKE_SOURCE_DIR}/tests/blender/client_test.py
            ${MOCAPDB_DATA_DIR}/cmu131/131_01.bvh)
endif()

# The contact sheet's legend: measured text, no overlaps (cairo only).
mocapdb_test(plot_tests
  SOURCES plot/legend_test.cc
  LIBS mocapdb_query mocapdb_synth)

# Backups while another process ingests; stats --check on damaged BLOBs.
mocapdb_test(integrity_tests COST 20
  SOURCES store/integrity_test.cc indexer/library_fixtures.cc
  LIBS mocapdb_indexer SQLite::SQLite3)
target_compile_definitions(integrity_tests PRIVATE
  MOCAPDB_BINARY="$<TARGET_FILE:mocapdb>")
add_dependencies(integrity_tests mocapdb)

# The FBX and glTF readers on the shared interchange files, their isolation
# in the mocapdb-reader child, and the game-rig mapping.
mocapdb_test(io_tests SHARDS 2 COST 10
  SOURCES io/interchange_test.cc io/game_rig_mapping_test.cc
  LIBS mocapdb_io mocapdb_features)
add_dependencies(io_tests mocapdb-reader)
