# Writes OUT: a C++ array of the migrations in SCHEMA_DIR (NNN_*.sql, sorted),
# so that the library's schema travels inside the binary.
# PREFIX (optional) names the struct and array: ${PREFIX}EmbeddedMigration,
# k${PREFIX}Migrations, so two sets can share a unity build.
if(NOT DEFINED PREFIX)
  set(PREFIX "")
endif()
file(GLOB files "${SCHEMA_DIR}/[0-9][0-9][0-9]_*.sql")
list(SORT files)
set(body "// Generated from schema/*.sql by cmake/embed_schema.cmake; do not edit.\n")
string(APPEND body "struct ${PREFIX}EmbeddedMigration { int version; const char* name; const char* sql; };\n")
string(APPEND body "constexpr ${PREFIX}EmbeddedMigration k${PREFIX}Migrations[] = {\n")
foreach(f ${files})
  get_filename_component(name "${f}" NAME)
  string(SUBSTRING "${name}" 0 3 num)
  math(EXPR version "${num}")
  file(READ "${f}" sql)
  string(APPEND body "  {${version}, \"${name}\", R\"mocapdb_sql(${sql})mocapdb_sql\"},\n")
endforeach()
string(APPEND body "};\n")
file(WRITE "${OUT}.tmp" "${body}")
file(COPY_FILE "${OUT}.tmp" "${OUT}" ONLY_IF_DIFFERENT)
