#!/usr/bin/env python3
"""The peer figure for `lidarflow bench zenoh`: one hop of a 2 MB and a 3.52 MB
payload between two eclipse-zenoh peer sessions over tcp/127.0.0.1 (p50 of 200).

    python3 tests/python/zenoh_hop.py
"""
import time, json, threading, socket, statistics
import zenoh
s = socket.socket(); s.bind(("127.0.0.1", 0)); port = s.getsockname()[1]; s.close()
def conf(listen=None, connect=None):
    c = zenoh.Config(); c.insert_json5("mode", '"peer"'); c.insert_json5("scouting/multicast/enabled", "false")
    if listen: c.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{listen}"]))
    if connect: c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{connect}"]))
    return c
a = zenoh.open(conf(listen=port)); b = zenoh.open(conf(connect=port))
ev = threading.Event(); box = {}
def cb(s):
    box["t"] = time.perf_counter(); ev.set()
sub = b.declare_subscriber("k", cb)
pub = a.declare_publisher("k", congestion_control=zenoh.CongestionControl.BLOCK)
while not pub.matching_status.matching: time.sleep(0.02)
for size in (2_000_000, 3_520_000):
    payload = bytes(size); ts = []
    for i in range(200):
        ev.clear(); t0 = time.perf_counter(); pub.put(payload); ev.wait(5); ts.append((box["t"] - t0) * 1e3)
    print(size, "p50 %.3f ms" % statistics.median(ts))
a.close(); b.close()
