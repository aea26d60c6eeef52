#!/usr/bin/env python3
"""The shard simulation measured: one `mocapdb serve` over the whole library
against N `serve --shard i/N` processes behind `mocapdb front`, on the same
queries: p50/p99 latency, each process's RSS and load time, and whether the
top-10 hits are identical (same takes and ranges). One node runs alone, then
the shards and the front (never both at once: they would share the CPU).
Writes benchmarks/results/shards.md with the exact command.

With --exact, the whole comparison runs a second time with every serve
started with --exact (an exact scan of each space): the front over shards
must then give one node's hits exactly (identical top-10s: all of them).

  benchmarks/shard_bench.py --bin build/mocapdb --db LIB [--shards 4]
      [--queries 200] [--seed 1] [--port 18300] [--out FILE] [--exact]
      [--merge exact|hits]
"""
import argparse
import json
import os
import random
import shlex
import subprocess
import sys
import time
import urllib.error
import urllib.request


def http(url, body=None, timeout=600):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(
        url, data=data, headers={"Content-Type": "application/json"})
    t0 = time.perf_counter()
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            status, text = r.status, r.read()
    except urllib.error.HTTPError as e:
        status, text = e.code, e.read()
    ms = (time.perf_counter() - t0) * 1000
    return status, json.loads(text or b"null"), ms


def rss_mb(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return 0


def start(cmd, log):
    return subprocess.Popen(["nice", "-n", "10"] + cmd, stdout=log,
                            stderr=subprocess.STDOUT)


def wait_ready(port, proc, limit_s=3600):
    t0 = time.time()
    while time.time() - t0 < limit_s:
        if proc.poll() is not None:
            sys.exit(f"process on port {port} exited ({proc.returncode})")
        try:
            status, body, _ = http(f"http://127.0.0.1:{port}/v1/ready",
                                   timeout=5)
            if status == 200:
                return time.time() - t0, body
        except (urllib.error.URLError, ConnectionError, OSError):
            pass
        time.sleep(1)
    sys.exit(f"port {port}: not ready in {limit_s} s")


def stop(procs):
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(60)
        except subprocess.TimeoutExpired:
            p.kill()


def pct(values, q):
    v = sorted(values)
    return v[min(len(v) - 1, int(round(q / 100 * (len(v) - 1))))]


def run_queries(port, queries):
    """Each query once to warm (far calibration, caches), then timed."""
    for q in queries[: min(len(queries), 20)]:
        http(f"http://127.0.0.1:{port}/v1/query", q)
    out, times = [], []
    for q in queries:
        status, body, ms = http(f"http://127.0.0.1:{port}/v1/query", q)
        out.append((status, body))
        times.append(ms)
    return out, times


def hit_keys(body):
    return [(h["take_id"], h["start_frame"], h["end_frame"])
            for h in (body or {}).get("hits", [])]


def measure(a, queries, log, exact):
    """One node alone, then the shards and the front, on the queries."""
    flags = ["--exact"] if exact else []
    m = {}
    p0 = a.port
    one = start([a.bin, "serve", "--db", a.db, "--port", str(p0)] + flags,
                log)
    m["one_load_s"], m["one_ready"] = wait_ready(p0, one)
    m["one_rss"] = rss_mb(one.pid)
    m["one_out"], m["one_ms"] = run_queries(
        p0, [dict(q, k=a.one_k) for q in queries])
    for status, body in m["one_out"]:
        if status == 200:
            body["hits"] = body["hits"][:10]
    m["one_rss_after"] = rss_mb(one.pid)
    stop([one])

    shard_cmds = [[a.bin, "serve", "--db", a.db, "--port", str(p0 + 1 + i),
                   "--shard", f"{i}/{a.shards}"] + flags
                  for i in range(a.shards)]
    shards = [start(c, log) for c in shard_cmds]
    m["shard_load"] = [wait_ready(p0 + 1 + i, p) for i, p in enumerate(shards)]
    m["shard_rss"] = [rss_mb(p.pid) for p in shards]
    urls = ",".join(f"http://127.0.0.1:{p0 + 1 + i}" for i in range(a.shards))
    front = start([a.bin, "front", "--shards", urls, "--port", str(p0 + 100),
                   "--deadline", str(a.deadline), "--merge", a.merge], log)
    wait_ready(p0 + 100, front)
    m["front_out"], m["front_ms"] = run_queries(p0 + 100, queries)
    m["shard_rss_after"] = [rss_mb(p.pid) for p in shards]
    m["front_rss"] = rss_mb(front.pid)
    stop([front] + shards)
    return m


def report(a, title, m):
    """One run's table and top-10 comparison, as markdown lines."""
    one_out, front_out = m["one_out"], m["front_out"]
    one_ms, front_ms = m["one_ms"], m["front_ms"]
    shard_load = m["shard_load"]
    ok = [i for i in range(len(one_out))
          if one_out[i][0] == 200 and front_out[i][0] == 200]
    identical = sum(hit_keys(one_out[i][1]) == hit_keys(front_out[i][1])
                    for i in ok)
    same_takes = sum([k[0] for k in hit_keys(one_out[i][1])] ==
                     [k[0] for k in hit_keys(front_out[i][1])] for i in ok)
    hits_total = sum(len(hit_keys(one_out[i][1])) for i in ok)
    hits_same = sum(sum(x == y for x, y in zip(hit_keys(one_out[i][1]),
                                               hit_keys(front_out[i][1])))
                    for i in ok)
    front_better = front_worse = 0
    for i in ok:
        for x, y in zip(one_out[i][1]["hits"], front_out[i][1]["hits"]):
            if y["match"] < x["match"] - 1e-9:
                front_better += 1
            elif y["match"] > x["match"] + 1e-9:
                front_worse += 1
    partial = sum(bool(front_out[i][1].get("partial")) for i in ok)
    shard_server = [max(s.get("server_ms", 0) for s in front_out[i][1]["shards"])
                    for i in ok] or [0]
    one_server = [one_out[i][1]["timings_ms"]["server"] for i in ok] or [0]
    windows = m["one_ready"].get("windows", 0)
    lines = [
        f"## {title}",
        "",
        "| | processes | windows each | ready after (s) | RSS at ready "
        "(MiB) | RSS after the queries (MiB) | p50 (ms) | p99 (ms) |",
        "|---|---|---|---|---|---|---|---|",
        f"| one node | 1 | {windows:,} | {m['one_load_s']:.0f} | "
        f"{m['one_rss']:.0f} | {m['one_rss_after']:.0f} | "
        f"{pct(one_ms, 50):.1f} | {pct(one_ms, 99):.1f} |",
        f"| front over {a.shards} shards | {a.shards} + 1 | "
        + " / ".join(f"{s[1].get('windows', 0):,}" for s in shard_load)
        + f" | {max(s[0] for s in shard_load):.0f} | "
        + " / ".join(f"{r:.0f}" for r in m["shard_rss"]) + " | "
        + " / ".join(f"{r:.0f}" for r in m["shard_rss_after"])
        + f" (front {m['front_rss']:.0f}) | {pct(front_ms, 50):.1f} | "
        f"{pct(front_ms, 99):.1f} |",
        "",
        f"Server-side time (the engine's own): one node p50 "
        f"{pct(one_server, 50):.1f} ms; the slowest shard of each query p50 "
        f"{pct(shard_server, 50):.1f} ms, p99 {pct(shard_server, 99):.1f} ms "
        "(the exact front: summed over its rounds). "
        f"Front over one node, p50: {pct(front_ms, 50) / pct(one_ms, 50):.2f}x.",
    ]
    rounds = [front_out[i][1].get("timings_ms", {}) for i in ok]
    if rounds and "neighbours" in rounds[0]:
        lines.append("")
        lines.append(
            "The exact front's rounds, p50 (ms, the front's wall time): " +
            ", ".join(f"{r} {pct([t.get(r, 0) for t in rounds], 50):.1f}"
                      for r in ("neighbours", "vote", "align", "place",
                                "front")) + ".")
    lines += [
        "",
        f"Top-10 against one node, {len(ok)} queries answered by both "
        f"({partial} partial): **{identical} identical** (same takes and "
        f"ranges, in order), {same_takes} with the same takes in order; "
        f"{hits_same} of {hits_total} hits identical; at a rank where they "
        f"differ the front's match is lower (better) {front_better} times and "
        f"higher {front_worse} times.",
        "",
    ]
    return lines


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--db", required=True)
    ap.add_argument("--shards", type=int, default=4)
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--port", type=int, default=18300)
    ap.add_argument("--deadline", type=float, default=30)
    ap.add_argument("--out", default="benchmarks/results/shards.md")
    # One node asked for this many hits (its first 10 compared): k sets its
    # candidates (max(64, 6k)) and placed ones (max(16, 2k)), so k = 40
    # gives one node about what 4 shards of k = 10 align and place together.
    ap.add_argument("--one-k", type=int, default=10)
    # Also run every serve with --exact and compare again.
    ap.add_argument("--exact", action="store_true")
    ap.add_argument("--merge", choices=["exact", "hits"], default="exact")
    a = ap.parse_args()
    # The servers' output, for when one fails: beside the temporary files.
    log = open(os.path.join(os.environ.get("TMPDIR", "/tmp"),
                            "shard_bench.log"), "w")
    stats = json.loads(subprocess.check_output(
        [a.bin, "stats", "--db", a.db, "--json"]))
    takes = json.loads(subprocess.check_output(
        [a.bin, "takes", "--db", a.db, "--json"]))
    if isinstance(takes, dict):
        takes = takes.get("takes", [])
    rng = random.Random(a.seed)
    long_takes = [t for t in takes if t.get("duration_s", 0) >= 4]
    queries = []
    for t in rng.sample(long_takes, min(a.queries, len(long_takes))):
        s = rng.uniform(0, t["duration_s"] - 3)
        queries.append({"take": str(t["id"]), "start_s": round(s, 3),
                        "end_s": round(s + 3, 3), "k": 10})

    runs = [("Approximate search (the spaces' indexes)",
             measure(a, queries, log, exact=False))]
    if a.exact:
        runs.append(("Exact search (every serve --exact)",
                     measure(a, queries, log, exact=True)))
    first = runs[0][1]
    windows = first["one_ready"].get("windows", 0)
    cmd = " ".join(shlex.quote(x) for x in sys.argv)
    lines = [
        "# The shard simulation: one node against "
        f"{a.shards} shards behind a front",
        "",
        "Made by (the large library: `benchmarks/shard_library.sh`):",
        "",
        "```",
        cmd,
        "```",
        "",
        f"Library: {stats['takes']} takes, {stats['hours']:.1f} h of motion, "
        f"{windows:,} windows (model {first['one_ready'].get('model')}), "
        f"{stats['db_bytes'] / 2**30:.2f} GiB on disk. Queries: "
        f"{len(queries)} ranges of 3 s from random takes (seed {a.seed}), "
        f"latent, k = 10 (one node: k = {a.one_k}, its first 10 compared), "
        "one client, sequential; each process warmed on the "
        "first 20 first. The one node ran alone, then the shards and the "
        f"front (`--merge {a.merge}`); all on this 2-core machine shared "
        "with other sessions "
        f"(load average {os.getloadavg()[0]:.1f} at the end), at nice 10.",
        "",
    ]
    for title, m in runs:
        lines += report(a, title, m)
    with open(a.out, "w") as f:
        f.write("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
