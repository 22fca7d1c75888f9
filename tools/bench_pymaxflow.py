#!/usr/bin/env python3
"""Times PyMaxflow (the C++ Boykov-Kolmogorov implementation) on one s-t instance.

Used by `cargo xtask bench graphcut`. Reads the binary exchange format written by
`mesa_graphcut::instances::StInstance::write_binary`:
    b"MFG1", u64 n, u64 m, f64[n] source caps, f64[n] sink caps,
    i32[m] tails, i32[m] heads, f64[m] caps, f64[m] reverse caps   (little-endian)
Times ONLY graph construction + maxflow (best of --repeats runs, wall time and thread CPU time)
and prints one JSON object on stdout:
    {"flow", "source_side", "best_s", "median_s", "best_cpu_s", "repeats", "version"}.
Exit code 3 when PyMaxflow is not installed.
"""
import argparse
import json
import statistics
import sys
import time

import numpy as np

try:
    import maxflow
except ImportError:
    print(json.dumps({"error": "PyMaxflow is not installed"}))
    sys.exit(3)


def load(path):
    with open(path, "rb") as f:
        data = f.read()
    if data[:4] != b"MFG1":
        raise SystemExit(f"{path}: not an MFG1 instance")
    n, m = np.frombuffer(data, dtype="<u8", count=2, offset=4)
    n, m = int(n), int(m)
    off = 20
    def take(dtype, count):
        nonlocal off
        arr = np.frombuffer(data, dtype=dtype, count=count, offset=off)
        off += arr.nbytes
        return np.ascontiguousarray(arr.astype(dtype[1:]))
    src = take("<f8", n)
    snk = take("<f8", n)
    tails = take("<i4", m)
    heads = take("<i4", m)
    caps = take("<f8", m)
    revs = take("<f8", m)
    return n, m, src, snk, tails, heads, caps, revs


def solve(n, m, src, snk, tails, heads, caps, revs, ids):
    g = maxflow.Graph[float](n, m)
    g.add_nodes(n)
    g.add_grid_tedges(ids, src, snk)
    if m:
        g.add_edges(tails, heads, caps, revs)
    flow = g.maxflow()
    return g, flow


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("instance")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    n, m, src, snk, tails, heads, caps, revs = load(args.instance)
    ids = np.arange(n, dtype=np.int64)
    times = []
    cpu_times = []
    g = flow = None
    for _ in range(max(1, args.repeats)):
        del g
        t0, c0 = time.perf_counter(), time.thread_time()
        g, flow = solve(n, m, src, snk, tails, heads, caps, revs, ids)
        cpu_times.append(time.thread_time() - c0)
        times.append(time.perf_counter() - t0)
    sink_side = g.get_grid_segments(ids)  # True = sink segment
    print(json.dumps({
        "flow": float(flow),
        "source_side": int(n - int(np.count_nonzero(sink_side))),
        "best_s": min(times),
        "median_s": statistics.median(times),
        "best_cpu_s": min(cpu_times),
        "repeats": len(times),
        "version": getattr(maxflow, "__version__", "?"),
    }))


if __name__ == "__main__":
    main()
