"""The far end of the fan-out benchmark: a zenoh subscriber in its own process.

``python -m gcs.bench.subscriber --connect LOCATOR --key KEYEXPR`` subscribes (peer
mode, no scouting), prints ``ready``, and on ``stop`` (stdin) prints one JSON line:
per key prefix (the segment after ``antijam/<swarm>/``), the samples received, their
span and the latency of each (receive wall time minus the payload's ``t``, which the
benchmark sets to the sender's wall time; one machine, one clock).
"""
from __future__ import annotations

import argparse
import json
import sys
import threading
import time

import zenoh


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m gcs.bench.subscriber")
    ap.add_argument("--connect", required=True)
    ap.add_argument("--key", required=True)
    args = ap.parse_args()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    lock = threading.Lock()
    seen: dict[str, list[tuple[float, float]]] = {}

    def on_sample(s: zenoh.Sample) -> None:
        now = time.time()
        try:
            t = float(json.loads(s.payload.to_bytes())["t"])
        except (ValueError, KeyError, TypeError):
            return
        kind = str(s.key_expr).split("/")[2]
        with lock:
            seen.setdefault(kind, []).append((now, now - t))

    with zenoh.open(conf) as session:
        sub = session.declare_subscriber(args.key, on_sample)
        time.sleep(0.5)  # let the routes settle before the sender starts
        print("ready", flush=True)
        for line in sys.stdin:
            if line.strip() == "stop":
                break
        time.sleep(0.3)
        sub.undeclare()
        with lock:
            out = {k: {"count": len(v), "span_s": (v[-1][0] - v[0][0]) if len(v) > 1 else 0.0,
                       "latency_ms": sorted(round(x[1] * 1e3, 4) for x in v)} for k, v in seen.items()}
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
