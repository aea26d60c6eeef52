#include "tests/test_backends.h"

#include <gtest/gtest.h>
#include <libpq-fe.h>
#include <sqlite3.h>

#include <cctype>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "engine/store/library.h"

namespace mocapdb::testing {
namespace {

constexpr const char* kHowToGetPostgres =
    "the PostgreSQL tests need a PostgreSQL 15 cluster: install it with "
    "'sudo apt-get install postgresql-15 libpq-dev' (scripts/install-deps.sh)"
    " and run the tests through ctest, whose pg_cluster fixture starts one "
    "(scripts/pg-test-cluster.sh start " MOCAPDB_PG_STATE_DIR
    "), or set MOCAPDB_TEST_PG_URL";

bool PgExec(const std::string& url, const std::string& sql) {
  PGconn* c = PQconnectdb(url.c_str());
  if (PQstatus(c) != CONNECTION_OK) {
    ADD_FAILURE() << "cannot connect to " << url << ": " << PQerrorMessage(c)
                  << "\n"
                  << kHowToGetPostgres;
    PQfinish(c);
    return false;
  }
  PGresult* r = PQexec(c, sql.c_str());
  const ExecStatusType st = PQresultStatus(r);
  const bool ok = st == PGRES_COMMAND_OK || st == PGRES_TUPLES_OK;
  if (!ok) ADD_FAILURE() << sql << ": " << PQerrorMessage(c);
  PQclear(r);
  PQfinish(c);
  return ok;
}

// The URL with its database (the path after host:port) replaced.
std::string WithDatabase(const std::string& url, const std::string& db) {
  const auto scheme = url.find("://");
  const auto slash = url.find('/', scheme + 3);
  const auto query = url.find('?', scheme + 3);
  std::string out = url.substr(0, slash == std::string::npos ? query : slash);
  out += "/" + db;
  if (query != std::string::npos) out += url.substr(query);
  return out;
}

}  // namespace

const char* BackendName(Backend b) {
  return b == Backend::kSqlite ? "sqlite" : "postgresql";
}

std::string PgAdminUrl() {
  if (const char* env = std::getenv("MOCAPDB_TEST_PG_URL");
      env != nullptr && *env != '\0')
    return env;
  std::ifstream f(std::string(MOCAPDB_PG_STATE_DIR) + "/url");
  std::string url;
  if (!(f >> url) || url.empty()) {
    ADD_FAILURE() << "no PostgreSQL test cluster (" << MOCAPDB_PG_STATE_DIR
                  << "/url is missing): " << kHowToGetPostgres;
    return "";
  }
  return url;
}

std::string FreshLibrary(Backend b, const std::string& name) {
  if (b == Backend::kSqlite) {
    const std::filesystem::path dir =
        std::filesystem::path(::testing::TempDir()) / "mocapdb_backend_tests";
    std::filesystem::create_directories(dir);
    const std::string p = (dir / (name + ".db")).string();
    for (const char* s : {"", "-wal", "-shm"}) std::filesystem::remove(p + s);
    return p;
  }
  const std::string admin = PgAdminUrl();
  if (admin.empty()) return "";
  std::string db = "t_";
  for (char c : name)
    db += std::isalnum(static_cast<unsigned char>(c))
              ? static_cast<char>(std::tolower(static_cast<unsigned char>(c)))
              : '_';
  if (db.size() > 60)
    db = db.substr(0, 44) + "_" + ContentHash(db).substr(0, 15);
  if (!PgExec(admin, "DROP DATABASE IF EXISTS " + db + " WITH (FORCE)") ||
      !PgExec(admin, "CREATE DATABASE " + db))
    return "";
  return WithDatabase(admin, db);
}

bool ExecSql(const std::string& location, const std::string& sql) {
  if (IsPostgresLocation(location)) return PgExec(location, sql);
  sqlite3* db = nullptr;
  if (sqlite3_open(location.c_str(), &db) != SQLITE_OK) {
    ADD_FAILURE() << location << ": " << sqlite3_errmsg(db);
    sqlite3_close(db);
    return false;
  }
  char* err = nullptr;
  const bool ok = sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err) == 0;
  if (!ok) ADD_FAILURE() << sql << ": " << (err ? err : "?");
  sqlite3_free(err);
  sqlite3_close(db);
  return ok;
}

}  // namespace mocapdb::testing
