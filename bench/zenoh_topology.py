"""Which Zenoh topology loses nothing at startup: the measurement behind "roles are clients".

A subscriber is up; a publisher opens its session and at once puts N reliable,
blocking messages. Three topologies, side by side, each hub on its own loopback port:
clients of a router, peers meeting through a peer hub by gossip, peers connected
to a router with gossip off. Prints how many of the N arrived.

    python bench/zenoh_topology.py            # N = 1000
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import time

ROLE = r"""
import json, sys, time, zenoh
role, endpoint, hub_mode, node_mode, gossip, n = sys.argv[1:7]
c = zenoh.Config()
c.insert_json5("mode", json.dumps(hub_mode if role == "hub" else node_mode))
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("scouting/gossip/enabled", gossip)
if role == "hub":
    c.insert_json5("listen/endpoints", json.dumps([endpoint]))
else:
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    if node_mode == "peer":
        c.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
s = zenoh.open(c)
if role == "hub":
    time.sleep(8)
elif role == "sub":
    got = []
    sub = s.declare_subscriber("bench/**", lambda sample: got.append(1))
    time.sleep(6)
    print(len(got))
else:
    pub = s.declare_publisher("bench/x", congestion_control=zenoh.CongestionControl.BLOCK)
    for _ in range(int(n)):
        pub.put(b"x" * 1000)
    time.sleep(2)
s.close()
"""

CASES = [("clients of a router", "router", "client", "true"),
         ("peers via a peer hub, gossip on", "peer", "peer", "true"),
         ("peers via a router, gossip off", "router", "peer", "false")]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_case(hub_mode: str, node_mode: str, gossip: str, n: int) -> int:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    args = [endpoint, hub_mode, node_mode, gossip, str(n)]
    hub = subprocess.Popen([sys.executable, "-c", ROLE, "hub", *args])
    time.sleep(0.5)
    sub = subprocess.Popen([sys.executable, "-c", ROLE, "sub", *args], stdout=subprocess.PIPE, text=True)
    time.sleep(1.0)
    subprocess.run([sys.executable, "-c", ROLE, "pub", *args], check=True)
    out, _ = sub.communicate(timeout=30)
    hub.wait(timeout=30)
    return int(out.strip() or 0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("messages", nargs="?", type=int, default=1000,
                        help="reliable messages the publisher puts at once after opening its session (default: 1000)")
    n = parser.parse_args().messages
    results = {name: run_case(h, m, g, n) for name, h, m, g in CASES}
    for name, got in results.items():
        print(f"{name:<34} {got:>5}/{n} delivered ({got / n:.0%})")
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
