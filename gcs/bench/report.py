"""The performance table: ``antijam bench``'s results as Markdown, and the machine they ran on."""
from __future__ import annotations

import os
import platform
import subprocess
from typing import Any

# The goals (docs/PERFORMANCE.md): tick latency by swarm size (ms), ingest rate and ratio.
TICK_GOAL_MS = {"6": 2.0, "1000": 50.0}
INGEST_GOAL_MSGS_PER_S = 20000
INGEST_GOAL_RATIO = 0.7


def machine() -> dict[str, Any]:
    """CPU model, cores, load, Python, numpy, torch and pymavlink versions."""
    import numpy
    import pymavlink

    info: dict[str, Any] = {"python": platform.python_version(), "numpy": numpy.__version__,
                            "pymavlink": getattr(pymavlink, "__version__", "?"), "cores": os.cpu_count(),
                            "platform": platform.platform()}
    try:
        import torch

        info["torch"] = torch.__version__
        info["torch_threads"] = torch.get_num_threads()
    except ImportError:
        info["torch"] = "absent"
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5).stdout
        info["cpu"] = next((line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name")), "?")
    except (OSError, subprocess.TimeoutExpired):
        info["cpu"] = platform.processor() or "?"
    info["load_avg_1m"] = round(os.getloadavg()[0], 2)
    return info


def _row(cells: list[Any]) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _table(head: list[str], rows: list[list[Any]]) -> list[str]:
    return [_row(head), _row(["---"] * len(head))] + [_row(r) for r in rows]


def _ok(flag: bool | None) -> str:
    return "n/a" if flag is None else ("met" if flag else "MISSED")


def goals(res: dict[str, Any]) -> list[dict[str, Any]]:
    """Each goal of the issue: what, the figure, met or not."""
    out = []
    for n, goal in TICK_GOAL_MS.items():
        t = res.get("tick_ms", {}).get(n)
        out.append({"goal": f"tick, {n} vehicles, median < {goal:g} ms", "value": t and t["median"],
                    "met": None if not t else t["median"] < goal})
    ing = res.get("ingest") or {}
    if ing.get("gcs_msgs_per_s") is not None:
        out.append({"goal": f"ingest > {INGEST_GOAL_MSGS_PER_S:,} msg/s on one core (per CPU second)",
                    "value": ing["gcs_msgs_per_cpu_s"], "met": ing["gcs_msgs_per_cpu_s"] > INGEST_GOAL_MSGS_PER_S})
        out.append({"goal": f"ingest ratio GCS / bare pymavlink >= {INGEST_GOAL_RATIO}", "value": ing["ratio"],
                    "met": ing["ratio"] >= INGEST_GOAL_RATIO})
    return out


def markdown(res: dict[str, Any]) -> str:
    """The whole table set, in the order of the issue."""
    m = res["machine"]
    flag = {"quick": " --quick", "smoke": " --smoke"}.get(res.get("preset", "quick" if res.get("quick") else "full"), "")
    lines = [f"## antijam bench{flag}", "",
             f"Machine: {m.get('cpu')}, {m.get('cores')} cores, load {m.get('load_avg_1m')} at start; "
             f"Python {m.get('python')}, numpy {m.get('numpy')}, torch {m.get('torch')} "
             f"({m.get('torch_threads')} threads), pymavlink {m.get('pymavlink')}. "
             f"Reference workload: {res.get('reference_ms')} ms.", ""]
    for name in ("tick", "graph", "ingest", "upload", "fanout", "simspeed"):
        lines += SECTIONS[name](res) + [""]
    lines += ["### Goals", ""] + _table(["goal", "measured", ""], [[g["goal"], g["value"], _ok(g["met"])] for g in goals(res)])
    return "\n".join(lines) + "\n"


def _error(res: dict[str, Any], key: str) -> list[str] | None:
    err = res.get("errors", {}).get(key)
    return [f"_not measured: {err}_"] if err else None


def _tick(res: dict[str, Any]) -> list[str]:
    head = ["### 1. Tick latency (graph + estimator + planning decision)", ""]
    rows = [[n, t["ticks"], t["median"], t["p99"], t["cpu_median"], t["cpu_p99"], t["estimator_median"],
             t["estimator_p99"], t["replans"], t["window_measurements"], t["median_in_reference_units"]]
            for n, t in res.get("tick_ms", {}).items()]
    return head + (_error(res, "tick") or _table(
        ["vehicles", "ticks", "median ms", "p99 ms", "CPU median ms", "CPU p99 ms", "estimator median ms",
         "estimator p99 ms", "re-plans", "window measurements", "median / reference"], rows))


def _graph(res: dict[str, Any]) -> list[str]:
    head = ["### Graph: dense N x N adjacency against a sparse cell list", ""]
    rows = [[g["n"], g["dense_ms"], g["sparse_ms"], g["edges"]] for g in res.get("graph", [])]
    return head + (_error(res, "graph") or _table(["vehicles", "dense ms", "sparse ms", "edges"], rows))


def _ingest(res: dict[str, Any]) -> list[str]:
    head = ["### 2. Telemetry ingest (UDP, 250 sysids x 4 rates = 1,000 vehicles' traffic)", ""]
    i = res.get("ingest")
    if not i:
        return head + (_error(res, "ingest") or ["_not measured_"])
    rows = [["GCS receive path (gcs.edge.link + gcs.fleet.swarm/vehicle)", i["gcs_msgs_per_s"], i["gcs_msgs_per_cpu_s"]],
            ["bare pymavlink recv_msg (baseline)", i["pymavlink_msgs_per_s"], i["pymavlink_msgs_per_cpu_s"]],
            ["pymavlink parse_buffer in memory (ceiling)", i["parse_buffer_msgs_per_s"], i["parse_buffer_msgs_per_cpu_s"]],
            ["ratio GCS / bare", i["ratio"], i["ratio_cpu"]]]
    paced = [[k, f"{v['received_share']:.1%}", f"{v['cpu_share']:.0%}", v["vehicles_seen"]] for k, v in i["paced"].items()]
    return head + _table(["receiver", "msg/s (wall, busy)", "msg/s per CPU second"], rows) + [
        "", f"Real time, {i['offered_msgs_per_s']:,} msg/s offered:", ""] + _table(
        ["GCS socket receive buffer", "received", "CPU of one core", "sysids seen"], paced)


def _upload(res: dict[str, Any]) -> list[str]:
    head = ["### 3. Mission upload through a lossy relay (against the stub; uploads of a row side by side)", ""]
    rows = [[u["items"], f"{u['loss']:.0%}", u["delay_ms"], u["timers"], u["median_s"], u["p90_s"], u["max_s"],
             u["retries_mean"], u["restarts_mean"], u["rtt_ms"], u.get("srtt_ms"), u["ideal_s"], u["over_ideal"],
             f"{u['ok']}/{u['runs']}"] for u in res.get("upload", [])]
    return head + (_error(res, "upload") or _table(
        ["items", "loss each way", "delay ms (one way)", "timers", "median s", "p90 s", "max s", "retries (mean)",
         "restarts (mean)", "RTT ms (idle link)", "SRTT ms (learned in the row)", "ideal s", "median / ideal",
         "succeeded"], rows) + ["", "ideal = (items + 1) x RTT / (1 - loss)^2 with the idle link's RTT; timers: rto = "
                                "paced by gcs.protocol.rtt, fixed = the spec's (TransferTimeouts.from_link), the baseline."])


def _fanout(res: dict[str, Any]) -> list[str]:
    head = ["### 4. Fan-out: ZenohSink to a subscriber process", ""]
    f = res.get("fanout")
    if not f:
        return head + (_error(res, "fanout") or ["_not measured_"])
    rows = [[f["offered_per_s"], f["published_per_s"], f["received_per_s"], f["latency_ms"]["median"],
             f["latency_ms"]["p99"], f["sink_call_us_mean"], f["raw_put_per_s"], f["raw_latency_ms"]["median"],
             f["raw_latency_ms"]["p99"]]]
    return head + _table(["offered reports/s", "published/s", "received/s", "latency median ms", "latency p99 ms",
                          "sink call us (control thread)", "bare put/s (baseline)", "bare latency median ms",
                          "bare latency p99 ms"], rows) + [
        "", f"The sink publishes each vehicle's telemetry at most {f['rate_limit_hz_per_vehicle']:g} Hz (latest value);"
        " its latency includes that hold."]


def _simspeed(res: dict[str, Any]) -> list[str]:
    head = ["### 5. Simulation speed of the stub (streaming to a client)", ""]
    rows = [[s["vehicles"], s["asked_speed"], s["sim_per_wall"], s["msgs_per_s"]] for s in res.get("simspeed", [])]
    return head + (_error(res, "simspeed") or _table(["vehicles", "--speed asked", "simulated s per wall s",
                                                      "telemetry msg/s received"], rows))


SECTIONS = {"tick": _tick, "graph": _graph, "ingest": _ingest, "upload": _upload, "fanout": _fanout, "simspeed": _simspeed}
