#!/usr/bin/env bash
# PostgreSQL beside SQLite, measured in one run on this machine:
#   ingest frames/s with 1 and with 4 processes (store only, no encoding),
#   `serve` start-to-ready on one encoded library in each backend (the
#   PostgreSQL one is a `mocapdb copy` of the SQLite one), and query p50
#   through the server on both.
# Writes benchmarks/results/postgres.md (or OUT) with the command.
#
#   benchmarks/postgres_bench.sh [BUILD_DIR] [TAKES] [QUERIES]
set -euo pipefail
cd "$(dirname "$0")/.."
build="${1:-build}"
takes="${2:-200}"
queries="${3:-60}"
out="${OUT:-benchmarks/results/postgres.md}"
bin="$build/mocapdb"
work="$(mktemp -d /tmp/mocapdb-pgbench.XXXXXX)"
state="$work/pg"
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  scripts/pg-test-cluster.sh stop "$state" >/dev/null 2>&1 || true
  rm -rf "$work"
}
trap cleanup EXIT
chmod 755 "$work"

# fsync on: the figures are a real server's, not a throwaway's.
admin="$(PG_TEST_FSYNC=on scripts/pg-test-cluster.sh start "$state")"
pg_url() { echo "${admin%/postgres}/$1"; }
createdb_() { psql -q "$admin" -c "CREATE DATABASE $1" >/dev/null; }
now() { date +%s.%N; }

# Four folders of distinct takes.
for k in 0 1 2 3; do
  "$bin" synth "$work/data$k" --takes $((takes / 4)) --seed $((100 + k)) >/dev/null
done
mkdir -p "$work/all"
for k in 0 1 2 3; do
  for f in "$work/data$k"/*.bvh; do ln -s "$f" "$work/all/${k}_$(basename "$f")"; done
done

frames_of() { "$bin" stats --db "$1" --json | python3 -c 'import json,sys; print(json.load(sys.stdin)["frames"])'; }

ingest1() {  # DB -> seconds
  local t0 t1
  t0=$(now)
  "$bin" ingest --db "$1" --session s --quiet --no-encode "$work/all" >/dev/null
  t1=$(now)
  echo "$t1 - $t0" | bc -l
}
ingest4() {
  local t0 t1 ps=()
  "$bin" stats --db "$1" >/dev/null 2>&1 || true
  t0=$(now)
  for k in 0 1 2 3; do
    "$bin" ingest --db "$1" --session "s$k" --quiet --no-encode "$work/data$k" >/dev/null &
    ps+=($!)
  done
  for p in "${ps[@]}"; do wait "$p"; done
  t1=$(now)
  echo "$t1 - $t0" | bc -l
}

# The 4-process SQLite case starts from a made library, as PostgreSQL does.
"$bin" sessions --db "$work/made.db" >/dev/null 2>&1 || true
createdb_ i1
createdb_ i4
s1=$(ingest1 "$work/i1.db")
p1=$(ingest1 "$(pg_url i1)")
"$bin" ingest --db "$work/i4.db" --session warm --quiet /dev/null >/dev/null 2>&1 || true
"$bin" ingest --db "$(pg_url i4)" --session warm --quiet /dev/null >/dev/null 2>&1 || true
s4=$(ingest4 "$work/i4.db")
p4=$(ingest4 "$(pg_url i4)")
frames=$(frames_of "$work/i1.db")
[ "$frames" = "$(frames_of "$(pg_url i1)")" ]
[ "$frames" = "$(frames_of "$(pg_url i4)")" ]
[ "$frames" = "$(frames_of "$work/i4.db")" ]

# An encoded library (the shipped model), and its copy on PostgreSQL.
"$bin" ingest --db "$work/q.db" --session s --quiet "$work/data0" >/dev/null
"$bin" reindex --db "$work/q.db" --quiet >/dev/null
createdb_ q
"$bin" copy --from "$work/q.db" --to "$(pg_url q)" --quiet >/dev/null
take=$("$bin" takes --db "$work/q.db" --json | python3 -c 'import json,sys; print(json.load(sys.stdin)[0]["id"])')

serve_ready() {  # DB PORT -> seconds to /v1/ready (the server stays up)
  local t0 t1
  t0=$(now)
  "$bin" serve --db "$1" --port "$2" >/dev/null 2>&1 &
  pids+=($!)
  until curl -sf "http://127.0.0.1:$2/v1/ready" >/dev/null; do sleep 0.02; done
  t1=$(now)
  echo "$t1 - $t0" | bc -l
}
sready=$(serve_ready "$work/q.db" 18431)
pready=$(serve_ready "$(pg_url q)" 18432)
# Queries alternate between the two servers, so the machine's load falls
# on both alike; the first 5 of each warm the caches.
cat > "$work/query.py" <<'EOF'
import json, sys, time, urllib.request
take, n = int(sys.argv[1]), int(sys.argv[2])
body = json.dumps({"take": take, "start_s": 0.5, "end_s": 2.5}).encode()
times = {18431: [], 18432: []}
for i in range(n + 5):
    for port in (18431, 18432):
        req = urllib.request.Request(f"http://127.0.0.1:{port}/v1/query",
                                     data=body,
                                     headers={"Content-Type": "application/json"})
        t = time.perf_counter()
        urllib.request.urlopen(req).read()
        if i >= 5:
            times[port].append(1000 * (time.perf_counter() - t))
p50 = {p: sorted(v)[len(v) // 2] for p, v in times.items()}
print(f"{p50[18431]:.2f} {p50[18432]:.2f}")
EOF
read -r sq pq <<<"$(python3 "$work/query.py" "$take" "$queries")"

# Reload: one more encoded take ingested into each library by another
# process; each server's poll sees the new generation and opens a new
# engine (model, every window read, index files grown by the new windows).
"$bin" synth "$work/more" --takes 1 --seed 999 >/dev/null
cat > "$work/reload.py" <<'EOF'
import json, subprocess, sys, time, urllib.request
bin_, port, db, more = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
def ready():
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/v1/ready") as r:
        return json.load(r)
def metric(name):
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/v1/metrics") as r:
        for line in r.read().decode().splitlines():
            if line.startswith(name + " "):
                return float(line.split()[1])
before = ready()
subprocess.run([bin_, "ingest", "--db", db, "--session", "more", "--quiet",
                more], check=True, stdout=subprocess.DEVNULL)
t0 = time.perf_counter()
while True:
    r = ready()
    if r["windows"] > before["windows"]:
        break
    time.sleep(0.01)
print(f"{1000 * (time.perf_counter() - t0):.0f} "
      f"{metric('mocapdb_library_last_reload_ms'):.0f} "
      f"{r['engine_open_ms']:.0f}")
EOF
read -r sseen sreload sopen <<<"$(python3 "$work/reload.py" "$bin" 18431 "$work/q.db" "$work/more")"
read -r pseen preload popen <<<"$(python3 "$work/reload.py" "$bin" 18432 "$(pg_url q)" "$work/more")"

fps() { echo "$frames / $1" | bc -l | xargs printf '%.0f'; }
ratio() { echo "$1 / $2" | bc -l | xargs printf '%.2f'; }
{
  echo "# PostgreSQL beside SQLite"
  echo
  echo "Command: \`benchmarks/postgres_bench.sh $build $takes $queries\` ($(date -u +%F), $(nproc) cores, shared with other builds: compare the ratios)."
  echo "PostgreSQL 15 on this machine (a throwaway cluster over TCP 127.0.0.1, fsync on); SQLite in WAL mode on local disk."
  echo
  echo "| figure | SQLite | PostgreSQL | PostgreSQL / SQLite |"
  echo "|---|---|---|---|"
  echo "| ingest, 1 process, $takes synth takes, $frames frames (store only), frames/s | $(fps "$s1") | $(fps "$p1") | $(ratio "$(fps "$p1")" "$(fps "$s1")") |"
  echo "| ingest, 4 processes on 4 folders at once, frames/s (all four) | $(fps "$s4") | $(fps "$p4") | $(ratio "$(fps "$p4")" "$(fps "$s4")") |"
  echo "| serve start-to-ready, $((takes / 4)) encoded takes, s | $(printf '%.3f' "$sready") | $(printf '%.3f' "$pready") | $(ratio "$pready" "$sready") |"
  echo "| query p50 through the server (take $take, 0.5-2.5 s, $queries queries, alternating between the two servers), ms | $sq | $pq | $(ratio "$pq" "$sq") |"
  echo "| reload after another process ingests 1 encoded take: the new engine's open (model, every window, index files grown), ms | $sopen | $popen | $(ratio "$popen" "$sopen") |"
  echo "| ... the whole reload (listings, engine open, warm-up), ms | $sreload | $preload | $(ratio "$preload" "$sreload") |"
  echo "| ... from the ingest's exit to the new windows in /v1/ready (--poll 1), ms | $sseen | $pseen | $(ratio "$pseen" "$sseen") |"
  echo
  echo "The PostgreSQL library of the serve and query rows is a \`mocapdb copy\`"
  echo "of the SQLite one, so both build the same index in memory."
  echo
  echo "A query of a library take reads the take's motion and mapping once per"
  echo "engine (QueryEngine::TakeMotion, cached by take id, 256 takes; refined"
  echo "candidates were cached already, 1024 takes), so after the first query"
  echo "neither backend asks the library anything: what is left is the same"
  echo "search on the same index. Ingest on PostgreSQL commits with fsync"
  echo "(SQLite's WAL at synchronous=NORMAL does not), and its writers run at"
  echo "once. A reload reads every window of the model again and loads the"
  echo "model; the index files are grown by the new windows, not rebuilt."
} > "$out"
cat "$out"
