#!/usr/bin/env bash
# A throwaway PostgreSQL 15 cluster for the tests (ctest's pg_cluster
# fixture calls it; you can too).
#
#   scripts/pg-test-cluster.sh start STATE_DIR   # prints and writes the URL
#   scripts/pg-test-cluster.sh stop STATE_DIR    # stops it, removes its data
#
# The cluster's data and socket live in a fresh folder under $TMPDIR (or
# /tmp), owned by an unprivileged user: initdb refuses to run as root, so
# as root (CI) the cluster runs as $PG_TEST_USER (default: nobody). It
# listens on 127.0.0.1 on a free port with trust authentication, and is
# stopped and removed by `stop`. STATE_DIR/url holds the admin URL
# (postgresql://mocapdb@127.0.0.1:PORT/postgres) the tests read; each test
# makes its own database there.
#
# PG_TEST_FSYNC=on keeps fsync (benchmarks); tests run with fsync off, which
# only matters if the machine crashes, and then the cluster is thrown away.
set -euo pipefail

cmd="${1:-}"
state="${2:-}"
if [ -z "$cmd" ] || [ -z "$state" ]; then
  echo "usage: $0 start|stop STATE_DIR" >&2
  exit 2
fi
bin="${PG_BIN:-/usr/lib/postgresql/15/bin}"
user="${PG_TEST_USER:-nobody}"
mkdir -p "$state"

# Runs a command as the cluster's owner.
as_owner() {
  if [ "$(id -u)" -eq 0 ]; then
    if command -v runuser >/dev/null; then
      runuser -u "$user" -- "$@"
    else
      setpriv --reuid="$user" --regid="$(id -g "$user")" --clear-groups -- "$@"
    fi
  else
    "$@"
  fi
}

stop_cluster() {
  [ -f "$state/datadir" ] || return 0
  local data
  data="$(cat "$state/datadir")"
  if [ -d "$data" ]; then
    as_owner "$bin/pg_ctl" -D "$data/db" -m immediate -w stop >/dev/null 2>&1 || true
    rm -rf "$data"
  fi
  rm -f "$state/datadir" "$state/url"
}

case "$cmd" in
  start)
    if [ ! -x "$bin/initdb" ] || [ ! -x "$bin/pg_ctl" ]; then
      echo "pg-test-cluster: PostgreSQL 15 is not installed ($bin/initdb is missing)." >&2
      echo "Install it: sudo apt-get install postgresql-15 libpq-dev (or run scripts/install-deps.sh)" >&2
      exit 1
    fi
    if [ "$(id -u)" -eq 0 ] && ! id "$user" >/dev/null 2>&1; then
      echo "pg-test-cluster: no user '$user' to run the cluster as (initdb refuses root); set PG_TEST_USER" >&2
      exit 1
    fi
    stop_cluster  # a cluster left by an interrupted run
    data="$(mktemp -d "${TMPDIR:-/tmp}/mocapdb-pg.XXXXXX")"
    chmod 700 "$data"
    if [ "$(id -u)" -eq 0 ]; then chown "$user" "$data"; fi
    echo "$data" > "$state/datadir"
    if ! as_owner "$bin/initdb" -D "$data/db" -U mocapdb --auth=trust -E UTF8 \
        --no-locale -N >"$data/initdb.log" 2>&1; then
      cat "$data/initdb.log" >&2
      stop_cluster
      exit 1
    fi
    fsync="${PG_TEST_FSYNC:-off}"
    # A free port: one nothing answers on; another if the server cannot
    # bind it after all (taken meanwhile).
    started=0
    for attempt in 1 2 3 4 5; do
      port=$(( 20000 + (RANDOM * 32768 + RANDOM) % 40000 ))
      if (exec 3<>"/dev/tcp/127.0.0.1/$port") 2>/dev/null; then continue; fi
      if as_owner "$bin/pg_ctl" -D "$data/db" -l "$data/server.log" -w -t 60 \
          -o "-p $port -k $data -c listen_addresses=127.0.0.1 -c fsync=$fsync -c max_connections=200" \
          start >/dev/null; then
        started=1
        break
      fi
    done
    if [ "$started" -ne 1 ]; then
      cat "$data/server.log" >&2 || true
      stop_cluster
      exit 1
    fi
    url="postgresql://mocapdb@127.0.0.1:$port/postgres"
    echo "$url" > "$state/url"
    echo "$url"
    ;;
  stop)
    stop_cluster
    ;;
  *)
    echo "usage: $0 start|stop STATE_DIR" >&2
    exit 2
    ;;
esac
