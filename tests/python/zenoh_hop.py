#!/usr/bin/env python3
"""The peer of `lidarflow bench zenoh`, which runs it: one hop of payloads of the
given sizes between two eclipse-zenoh peer sessions over tcp/127.0.0.1, the way
the bench's "payload only" row does it (a fresh copy of the payload per message,
congestion control BLOCK, the same 64 MiB shared-memory pool, or shared memory off).
Prints one JSON object: size in bytes -> [p50 ms, p99 ms].

    python3 tests/python/zenoh_hop.py --sizes 3518000,8850000 --runs 200 [--no-shm]
"""
import argparse, json, socket, statistics, threading, time

import zenoh

SHM_POOL_BYTES = 64 << 20  # src/io/zenoh_session.rs


def conf(shm, listen=None, connect=None):
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("transport/shared_memory/enabled", "true" if shm else "false")
    c.insert_json5("transport/shared_memory/transport_optimization/pool_size", str(SHM_POOL_BYTES))
    if listen:
        c.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{listen}"]))
    if connect:
        c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{connect}"]))
    return c


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="3518000")
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--no-shm", action="store_true")
    args = ap.parse_args()
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    shm = not args.no_shm
    a = zenoh.open(conf(shm, listen=port))
    b = zenoh.open(conf(shm, connect=port))
    ev = threading.Event()
    box = {}

    def cb(sample):
        box["t"] = time.perf_counter()
        box["n"] = len(sample.payload.to_bytes())
        ev.set()

    _sub = b.declare_subscriber("lidarflow-bench/peer", cb)
    pub = a.declare_publisher("lidarflow-bench/peer", congestion_control=zenoh.CongestionControl.BLOCK)
    deadline = time.time() + 10
    while not pub.matching_status.matching:
        if time.time() > deadline:
            raise SystemExit("the two loopback sessions never matched")
        time.sleep(0.02)
    out = {}
    for size in (int(x) for x in args.sizes.split(",")):
        payload = bytes(size)
        times = []
        for _ in range(args.runs):
            ev.clear()
            t0 = time.perf_counter()
            pub.put(bytearray(payload))  # a fresh copy per message, as the bench's clone
            if not ev.wait(5):
                raise SystemExit("a message was lost")
            assert box["n"] == size
            times.append((box["t"] - t0) * 1e3)
        times.sort()
        out[str(size)] = [statistics.median(times), times[min(len(times) - 1, len(times) * 99 // 100)]]
    print(json.dumps(out))
    a.close()
    b.close()


if __name__ == "__main__":
    main()
