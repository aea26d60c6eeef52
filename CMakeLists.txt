cmake_minimum_required(VERSION 3.20)
project(mocapdb VERSION 0.1.0 LANGUAGES CXX)

option(MOCAPDB_BUILD_TESTS "Build the GoogleTest suite" ON)
option(MOCAPDB_BUILD_BENCHMARKS "Build the benchmark programs" ON)
option(MOCAPDB_SANITIZE "Build with AddressSanitizer and UBSan" OFF)
option(MOCAPDB_WERROR "Treat warnings as errors" OFF)
option(MOCAPDB_FUZZ "Build libFuzzer targets (needs clang)" OFF)
set(MOCAPDB_DATA_DIR "${CMAKE_SOURCE_DIR}/../shared/data" CACHE PATH
    "Shared BVH data read in place by tests and benchmarks")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
endif()

add_compile_options(-Wall -Wextra)
if(CMAKE_UNITY_BUILD AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  # A unity file includes each .cc, so GCC sees a class of the .cc (a
  # pimpl's Impl) holding an anonymous-namespace type as a header would.
  add_compile_options(-Wno-subobject-linkage)
endif()
if(MOCAPDB_WERROR)
  add_compile_options(-Werror)
endif()
if(MOCAPDB_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all
                      -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
  add_compile_definitions(MOCAPDB_SANITIZED=1)  # tests scale their trials
  # GCC 12 reports -Wmaybe-uninitialized false positives inside libstdc++
  # (<regex>, <functional>) once ASan instruments it; the Release build keeps
  # the warning as an error.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
    add_compile_options(-Wno-maybe-uninitialized)
  endif()
endif()
if(MOCAPDB_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "MOCAPDB_FUZZ needs clang: -DCMAKE_CXX_COMPILER=clang++")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Boost 1.74 REQUIRED COMPONENTS program_options)
find_package(nlohmann_json 3 REQUIRED)

# ---- engine ---------------------------------------------------------------
add_library(mocapdb_motion STATIC
  engine/base/file_io.cc
  engine/base/progress.cc
  engine/motion/analysis.cc
  engine/motion/bvh_reader.cc
  engine/motion/bvh_writer.cc
  engine/motion/canonical_body.cc
  engine/motion/motion_ops.cc
  engine/motion/retarget.cc
  engine/motion/skeleton_map.cc
  engine/motion/skeleton_map_names.cc
)
target_include_directories(mocapdb_motion PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(mocapdb_motion PUBLIC Eigen3::Eigen
                      PRIVATE nlohmann_json::nlohmann_json)

# Readers of every supported motion format (engine/io): BVH through
# mocapdb_motion; FBX and glTF through one adapter each, in a child process.
# Assimp is confined to fbx_reader.cc, tinygltf to
# gltf_reader.cc; both run in the mocapdb-reader child unless a caller asks
# for in-process parsing.
find_package(assimp 5.2 REQUIRED)
# tinygltf's implementation is compiled into mocapdb_tinygltf (see
# engine/io/tinygltf_impl.cc); link it, not Debian's libtinygltf.so.
add_library(mocapdb_tinygltf STATIC engine/io/tinygltf_impl.cc)
target_include_directories(mocapdb_tinygltf PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(mocapdb_tinygltf PUBLIC nlohmann_json::nlohmann_json)
set_target_properties(mocapdb_tinygltf PROPERTIES POSITION_INDEPENDENT_CODE ON)
add_library(mocapdb_io STATIC
  engine/io/fbx_reader.cc
  engine/io/gltf_reader.cc
  engine/io/gltf_writer.cc
  engine/io/isolated_reader.cc
  engine/io/motion_file.cc
  engine/io/reader_wire.cc
  engine/io/scene_clips.cc
)
target_link_libraries(mocapdb_io PUBLIC mocapdb_motion
                      PRIVATE assimp::assimp mocapdb_tinygltf
                              nlohmann_json::nlohmann_json)
# The helper is looked up beside the running binary, then here.
set_source_files_properties(engine/io/isolated_reader.cc PROPERTIES
  COMPILE_DEFINITIONS "MOCAPDB_READER_DIR=\"${CMAKE_BINARY_DIR}\"")
add_executable(mocapdb-reader app/reader_main.cc)
target_link_libraries(mocapdb-reader PRIVATE mocapdb_io)

# Model: LibTorch is confined to libmocapdb_torch.so (torch_model.cc and
# torch_net.cc; torch_net.h is internal), which KeyframeModel loads the
# first time a model is made or read, so commands without a model start
# without LibTorch. The public headers are torch-free.
find_package(Torch REQUIRED)
find_library(XXHASH_LIBRARY xxhash REQUIRED)
add_library(mocapdb_features STATIC
  engine/model/canonical_motion.cc
  engine/model/features.cc
  engine/model/model_config.cc
)
target_link_libraries(mocapdb_features PUBLIC mocapdb_motion
                      PRIVATE nlohmann_json::nlohmann_json)
# Linked into the shared backend as well as into the binaries.
set_target_properties(mocapdb_motion mocapdb_features PROPERTIES
                      POSITION_INDEPENDENT_CODE ON)
add_library(mocapdb_torch SHARED
  engine/model/torch_model.cc
  engine/model/torch_net.cc
)
target_link_libraries(mocapdb_torch PUBLIC mocapdb_features
                      PRIVATE ${TORCH_LIBRARIES} ${XXHASH_LIBRARY}
                              nlohmann_json::nlohmann_json)
target_include_directories(mocapdb_torch SYSTEM PRIVATE ${TORCH_INCLUDE_DIRS})
# Beside the mocapdb binary, where the loader looks first.
set_target_properties(mocapdb_torch PROPERTIES
                      LIBRARY_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}")
add_library(mocapdb_model STATIC engine/model/keyframe_model.cc)
target_link_libraries(mocapdb_model PUBLIC mocapdb_features
                      PRIVATE ${CMAKE_DL_LIBS} ${XXHASH_LIBRARY})
target_compile_definitions(mocapdb_model PRIVATE
                           MOCAPDB_BACKEND_DIR="${CMAKE_BINARY_DIR}")
add_dependencies(mocapdb_model mocapdb_torch)

# Store: SQLite is confined to library.cc; migrations from schema/ are
# embedded at build time.
find_package(SQLite3 REQUIRED)
file(GLOB MOCAPDB_MIGRATIONS CONFIGURE_DEPENDS
     "${CMAKE_SOURCE_DIR}/schema/[0-9][0-9][0-9]_*.sql")
set(MOCAPDB_MIGRATIONS_INC "${CMAKE_BINARY_DIR}/generated/schema_migrations.inc")
add_custom_command(
  OUTPUT "${MOCAPDB_MIGRATIONS_INC}"
  COMMAND ${CMAKE_COMMAND} -DSCHEMA_DIR=${CMAKE_SOURCE_DIR}/schema
          -DOUT=${MOCAPDB_MIGRATIONS_INC}
          -P ${CMAKE_SOURCE_DIR}/cmake/embed_schema.cmake
  DEPENDS ${MOCAPDB_MIGRATIONS} ${CMAKE_SOURCE_DIR}/cmake/embed_schema.cmake
  COMMENT "Embedding schema migrations")
# PostgreSQL (libpq) is confined to pg_library.cc, its migrations (the
# same numbers in PostgreSQL's dialect) from schema/pg/.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBPQ REQUIRED IMPORTED_TARGET libpq)
file(GLOB MOCAPDB_PG_MIGRATIONS CONFIGURE_DEPENDS
     "${CMAKE_SOURCE_DIR}/schema/pg/[0-9][0-9][0-9]_*.sql")
set(MOCAPDB_PG_MIGRATIONS_INC
    "${CMAKE_BINARY_DIR}/generated/pg_schema_migrations.inc")
add_custom_command(
  OUTPUT "${MOCAPDB_PG_MIGRATIONS_INC}"
  COMMAND ${CMAKE_COMMAND} -DSCHEMA_DIR=${CMAKE_SOURCE_DIR}/schema/pg
          -DOUT=${MOCAPDB_PG_MIGRATIONS_INC} -DPREFIX=Pg
          -P ${CMAKE_SOURCE_DIR}/cmake/embed_schema.cmake
  DEPENDS ${MOCAPDB_PG_MIGRATIONS} ${CMAKE_SOURCE_DIR}/cmake/embed_schema.cmake
  COMMENT "Embedding PostgreSQL schema migrations")
add_library(mocapdb_store STATIC
  engine/store/library.cc
  engine/store/library_open.cc
  engine/store/motion_blob.cc
  engine/store/pg_library.cc
  "${MOCAPDB_MIGRATIONS_INC}"
  "${MOCAPDB_PG_MIGRATIONS_INC}"
)
target_include_directories(mocapdb_store PRIVATE "${CMAKE_BINARY_DIR}/generated")
target_link_libraries(mocapdb_store PUBLIC mocapdb_features
                      PRIVATE SQLite::SQLite3 PkgConfig::LIBPQ ${XXHASH_LIBRARY})

# Search: FLANN is header-only and confined to ann_index.cc; it needs lz4
# (not its pkg-config line, which drags in hdf5).
find_library(LZ4_LIBRARY lz4 REQUIRED)
add_library(mocapdb_search STATIC
  engine/search/ann_index.cc
  engine/search/ivf_adc.cc
  engine/search/pq_scan.cc
  engine/search/space_index.cc
)
target_link_libraries(mocapdb_search PUBLIC mocapdb_store
                      PRIVATE ${LZ4_LIBRARY} ${XXHASH_LIBRARY})

# ---- offline side -----------------------------------------------------------
# Synthetic takes: motion only, so torch-free tests can use them.
add_library(mocapdb_synth STATIC indexer/synth.cc indexer/synth_skeletons.cc)
target_link_libraries(mocapdb_synth PUBLIC mocapdb_motion)

# PNG plots (eval) and contact sheets (browse).
find_package(PkgConfig REQUIRED)
pkg_check_modules(Cairo REQUIRED IMPORTED_TARGET cairo)
add_library(mocapdb_plot STATIC engine/plot/canvas.cc)
target_link_libraries(mocapdb_plot PUBLIC mocapdb_motion
                      PRIVATE PkgConfig::Cairo)

add_library(mocapdb_indexer STATIC
  indexer/copy.cc
  indexer/default_model.cc
  indexer/encode.cc
  indexer/eval_plots.cc
  indexer/evaluate.cc
  indexer/ingest.cc
  indexer/library_check.cc
  indexer/train.cc
)
target_link_libraries(mocapdb_indexer PUBLIC mocapdb_io mocapdb_model mocapdb_store
                      mocapdb_search mocapdb_synth mocapdb_plot
                      PRIVATE nlohmann_json::nlohmann_json)
# Whatever ingests FBX or glTF needs the reader helper built beside it.
add_dependencies(mocapdb_indexer mocapdb-reader)
# The shipped default model (models/default.mkf) is assembled into the
# binary (.incbin); a build without the file ships none.
set(MOCAPDB_DEFAULT_MODEL "${CMAKE_SOURCE_DIR}/models/default.mkf")
if(EXISTS "${MOCAPDB_DEFAULT_MODEL}")
  # The file's hash is in the compile line, so a new model is never served
  # from ccache's copy of the old object; a changed file re-runs cmake.
  file(SHA256 "${MOCAPDB_DEFAULT_MODEL}" MOCAPDB_DEFAULT_MODEL_SHA256)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS
               "${MOCAPDB_DEFAULT_MODEL}")
  set_source_files_properties(indexer/default_model.cc PROPERTIES
    COMPILE_DEFINITIONS
      "MOCAPDB_HAS_DEFAULT_MODEL=1;MOCAPDB_DEFAULT_MODEL_FILE=\"${MOCAPDB_DEFAULT_MODEL}\";MOCAPDB_DEFAULT_MODEL_SHA256=\"${MOCAPDB_DEFAULT_MODEL_SHA256}\""
    OBJECT_DEPENDS "${MOCAPDB_DEFAULT_MODEL}")
else()
  set_source_files_properties(indexer/default_model.cc PROPERTIES
    COMPILE_DEFINITIONS
      "MOCAPDB_HAS_DEFAULT_MODEL=0;MOCAPDB_DEFAULT_MODEL_SHA256=\"\"")
endif()

# ---- runtime side -----------------------------------------------------------
add_library(mocapdb_query STATIC
  query/browse.cc
  query/browse_render.cc
  query/far_thresholds.cc
  query/inspect.cc
  query/retarget_export.cc
  query/search_query.cc
  query/shard_windows.cc
)
target_link_libraries(mocapdb_query PUBLIC mocapdb_motion mocapdb_search
                      mocapdb_indexer mocapdb_plot PRIVATE nlohmann_json::nlohmann_json)

# ---- serving: JSON shapes, player geometry, the browser UI, the HTTP API ----
# The UI's files under web/ are compiled into the binary (no network at run
# time); browse --html writes the same take page with its data inlined.
file(GLOB MOCAPDB_WEB_FILES CONFIGURE_DEPENDS "${CMAKE_SOURCE_DIR}/web/*.html"
     "${CMAKE_SOURCE_DIR}/web/*.css" "${CMAKE_SOURCE_DIR}/web/*.js")
set(MOCAPDB_WEB_CC "${CMAKE_BINARY_DIR}/generated/web_assets.cc")
add_custom_command(
  OUTPUT "${MOCAPDB_WEB_CC}"
  COMMAND ${CMAKE_COMMAND} -DWEB_DIR=${CMAKE_SOURCE_DIR}/web
          -DOUT=${MOCAPDB_WEB_CC} -P ${CMAKE_SOURCE_DIR}/cmake/embed_web.cmake
  DEPENDS ${MOCAPDB_WEB_FILES} ${CMAKE_SOURCE_DIR}/cmake/embed_web.cmake
  COMMENT "Embedding the web UI")
add_library(mocapdb_web STATIC "${MOCAPDB_WEB_CC}" query/web_assets.cc)
target_include_directories(mocapdb_web PUBLIC ${CMAKE_SOURCE_DIR})
target_sources(mocapdb_query PRIVATE query/api_json.cc query/player.cc)
target_link_libraries(mocapdb_query PUBLIC nlohmann_json::nlohmann_json
                      mocapdb_web)

# The HTTP server (cpp-httplib: Debian's compiled build, its pkg-config flags).
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
add_library(mocapdb_server STATIC
  query/server/server.cc
  query/server/snapshot.cc
  query/server/metrics.cc
  query/server/task_queue.cc
  query/server/request_parse.cc
  query/server/conn_guard.cc
  query/server/warmup.cc
  query/server/front.cc
  query/server/shard_rounds.cc
)
target_link_libraries(mocapdb_server PUBLIC mocapdb_query
                      PRIVATE PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)

# ---- the CLI ----------------------------------------------------------------
add_executable(mocapdb
  app/main.cc
  app/cmd_browse.cc
  app/cmd_copy.cc
  app/cmd_inspect.cc
  app/cmd_eval.cc
  app/cmd_library.cc
  app/cmd_query.cc
  app/cmd_retarget.cc
  app/cmd_train.cc
)
target_compile_definitions(mocapdb PRIVATE
  MOCAPDB_VERSION="${PROJECT_VERSION}")
target_link_libraries(mocapdb PRIVATE mocapdb_query mocapdb_indexer
                      Boost::program_options nlohmann_json::nlohmann_json)
target_sources(mocapdb PRIVATE app/cmd_serve.cc app/cmd_front.cc)
target_link_libraries(mocapdb PRIVATE mocapdb_server)

if(MOCAPDB_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(MOCAPDB_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()
