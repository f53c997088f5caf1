"""`biped bench bus`: the middleware's cost on the control path.

A SensorFrame-sized message goes around a chain of 4 real service processes over
a real router, the plant -> estimation -> analytic -> motion -> plant shape: this
process plays the plant (publishes tick k, waits for tick k to come back, then
publishes k+1), three relay processes the others. ``inproc`` is the same four
handlers (decode, relay, encode) called in one process: the cost without the bus.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from bench.relay import relay
from interfaces import SensorFrame, decode, encode
from orchestrator.arguments import positive_int
from orchestrator.stack import BusClient, start_router, stop_pid_file
from services.runtime import RuntimeConfig, Service

CHAIN = ("estimation", "analytic", "motion")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ticks", type=positive_int, default=2000, help="ticks to time")
    parser.add_argument("--port", type=int, default=7461, help="router port on 127.0.0.1 (a private router)")


def _frame(tick: int) -> SensorFrame:
    q = [0.01 * i for i in range(12)]
    return SensorFrame(tick=tick, t=tick * 0.01, episode=0, joint_pos=q, joint_vel=q,
                       imu_quat=[1.0, 0.0, 0.0, 0.0], imu_gyro=[0.0, 0.0, 0.0], imu_acc=[0.0, 0.0, 9.81])


def _keys(robot: str) -> list[str]:
    return [f"biped/{robot}/bench/hop{i}" for i in range(len(CHAIN) + 1)]


def inproc_ms(ticks: int) -> np.ndarray:
    """Per-tick time of the 4 handlers (3 relays + the plant's decode) in one process, ms."""
    out = np.empty(ticks)
    for k in range(ticks):
        start = time.perf_counter()
        data = encode(_frame(k))
        for _ in CHAIN:
            data = encode(relay(decode(data, SensorFrame)))
        decode(data, SensorFrame)
        out[k] = (time.perf_counter() - start) * 1e3
    return out


def chain_ms(ticks: int, port: int) -> np.ndarray:
    """Per-tick round trip through the relay processes over the router, ms."""
    config = RuntimeConfig(endpoints=(f"tcp/127.0.0.1:{port}",), robot="bench")
    run_dir = Path(tempfile.mkdtemp(prefix="biped-bench-bus-"))
    router = start_router(config, run_dir)
    env = {**os.environ, "BIPED_ZENOH_CONNECT": config.endpoints[0], "BIPED_ROBOT": config.robot}
    hops = _keys(config.robot)
    relays = [subprocess.Popen([sys.executable, "-m", "bench.relay", "--name", name, "--in", hops[i], "--out", hops[i + 1]],
                               env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
              for i, name in enumerate(CHAIN)]
    try:
        admin = BusClient(config)
        missing = admin.wait_alive(config.robot, CHAIN, timeout=30)
        admin.close()
        if missing:
            raise RuntimeError(f"relays not alive: {missing}")
        plant = Service("plant", config=config)
        pub = plant.publisher(hops[0])
        back = threading.Event()
        got: list[int] = []
        plant.on_tick({"in": (hops[-1], SensorFrame)}, lambda tick, m: (got.append(tick), back.set()), trigger="in")
        worker = threading.Thread(target=plant.run, kwargs={"install_signals": False}, daemon=True)
        worker.start()
        warmup = 200
        out = np.empty(ticks)
        for k in range(ticks + warmup):
            back.clear()
            start = time.perf_counter()
            pub.put(_frame(k))
            while not back.wait(1.0):  # a lost tick is re-sent, as the lockstep plant does
                pub.put(_frame(k))
            if k >= warmup:
                out[k - warmup] = (time.perf_counter() - start) * 1e3
        plant.stop()
        worker.join(timeout=5)
        return out
    finally:
        for p in relays:
            p.terminate()
        for p in relays:
            p.wait(timeout=5)
        if router is not None:
            stop_pid_file(run_dir / "router.pid")


def run(args: argparse.Namespace) -> dict:
    inproc = inproc_ms(args.ticks)
    chain = chain_ms(args.ticks, args.port)
    return {
        "chain_p50_ms": round(float(np.percentile(chain, 50)), 4),
        "chain_p99_ms": round(float(np.percentile(chain, 99)), 4),
        "chain_max_ms": round(float(chain.max()), 4),
        "inproc_p50_ms": round(float(np.percentile(inproc, 50)), 4),
        "inproc_p99_ms": round(float(np.percentile(inproc, 99)), 4),
        "ticks": args.ticks,
        "hops": len(CHAIN) + 1,
    }
