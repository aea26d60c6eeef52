// Libraries on both backends for tests: an SQLite file in the test's
// temporary folder, or a fresh database in the throwaway PostgreSQL cluster
// that ctest's pg_cluster fixture starts (scripts/pg-test-cluster.sh).
#pragma once

#include <string>

namespace mocapdb::testing {

enum class Backend { kSqlite, kPostgres };

// "sqlite" / "postgresql", for test names.
const char* BackendName(Backend b);

// The cluster's admin URL: $MOCAPDB_TEST_PG_URL, else the URL the fixture
// wrote. Without one the calling test fails, saying how to get one (never
// a silent skip).
std::string PgAdminUrl();

// A new, empty library location named after `name` (unique per test): a
// file path whose old file is removed, or the URL of a newly made database
// (an old one of that name is dropped). Empty after a test failure.
std::string FreshLibrary(Backend b, const std::string& name);

// Runs SQL on the location's database directly (test set-up: damage, old
// versions, foreign tables). False with a test failure when it fails.
bool ExecSql(const std::string& location, const std::string& sql);

}  // namespace mocapdb::testing
