"""`biped bench realtime`: the analytic stack on the wall clock, walking in place under pushes.

A private router (unless one listens on ``--port``) and the analytic mode's services
(estimation, analytic, motion, plant) as leashed processes with timing ``realtime``: the
plant steps every 10 ms with the latest JointTargets, and a tick without JointTargets of
its own tick is a deadline miss (plant/shell.py). The bench commands analytic walking in
place, resets, then runs ``--duration`` s of wall time with a push of ``--impulse`` N s from
behind every ``--push-every`` s but in the last second (scheduled 0.3 s after the plant's
latest tick, counted when the plant's PushApplied arrives, waited for up to 3 s).

ticks, late_ticks, late_fraction   the plant's ticks over the run and its deadline misses (health)
previewed_ticks                    the late ticks the plant stepped through with the latest targets'
                                   preview (plant/shell.py; the others held the targets)
chain_ms                           sensors -> targets: wall time of JointTargets(k) minus that of
                                   SensorFrame(k), both as received by this bench's client session
                                   through the router (``chain_measured_at``)
handlers                           per service: handler p50/p99/max (ms, health: the last 4096 calls
                                   of all its handlers), deadline misses, ticks/s
rtf                                plant ticks x 10 ms / wall time of the run
cpu_ms_per_tick, cpu_cores_used    CPU time (user + system) of each process of the stack (the router
                                   if the bench started it, the bench itself) per plant tick, and of
                                   all of them per wall second
peer_links                         per service: the services its session links to directly (the
                                   peers' admin space; empty with links ``router``)
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import msgspec
import numpy as np
import zenoh

from interfaces import FallEvent, GroundTruth, PushApplied, keys, mode_services
from interfaces.robot import CONTROL_DT
from orchestrator.arguments import non_negative_int, positive_float
from orchestrator.link import Liveliness, RobotLink
from orchestrator.params import StackParams, service_env, to_builtins
from orchestrator.stack import BusClient, LocalStack, StackDied
from services.runtime.config import LINKS, RuntimeConfig

MODE = "analytic"
PUSH_LEAD_S = 0.3  # s between the plant's latest tick and the push's tick
APPLY_TIMEOUT_S = 3.0  # s after which a push without PushApplied counts as not applied
LAST_PUSH_S = 1.0  # no push in the last s of the run


class _Tick(msgspec.Struct):
    tick: int


class ChainProbe:
    """Wall times (perf_counter, s) at which SensorFrame(k) and JointTargets(k) reach a client session."""

    def __init__(self, session: zenoh.Session, robot: str) -> None:
        self.active = False
        self.sensors: dict[int, float] = {}
        self.targets: dict[int, float] = {}
        self._decoder = msgspec.msgpack.Decoder(_Tick)
        self._subs = [session.declare_subscriber(keys.sensors(robot), self._recorder(self.sensors)),
                      session.declare_subscriber(keys.joint_targets(robot), self._recorder(self.targets))]

    def _recorder(self, into: dict[int, float]):
        def on_sample(sample: zenoh.Sample) -> None:
            now = time.perf_counter()
            if self.active:
                try:
                    into.setdefault(self._decoder.decode(sample.payload.to_bytes()).tick, now)
                except msgspec.DecodeError:
                    pass

        return on_sample

    def chain_ms(self) -> np.ndarray:
        """targets(k) - sensors(k) in ms for every tick seen on both keys."""
        both = sorted(set(self.sensors) & set(self.targets))
        return np.array([(self.targets[k] - self.sensors[k]) * 1e3 for k in both])

    def sensor_intervals_ms(self) -> np.ndarray:
        """Wall time between consecutive SensorFrames as received, ms (the plant's pacing seen here)."""
        walls = [self.sensors[k] for k in sorted(self.sensors)]
        return np.diff(walls) * 1e3 if len(walls) > 1 else np.zeros(0)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


def peer_links(session: zenoh.Session, robot: str, timeout: float = 2.0) -> dict[str, list[str]]:
    """Service -> the services of ``robot`` its session has a direct peer session with, from the peers'
    admin space ``@/<zid>/peer`` (services/runtime/config.py); {} when the services are clients."""
    infos = []
    for reply in session.get("@/*/peer", timeout=timeout):
        if reply.ok is None:
            continue
        try:
            infos.append(json.loads(reply.ok.payload.to_bytes()))
        except ValueError:
            continue
    names = {i.get("zid"): (i.get("metadata") or {}) for i in infos}
    ours = {zid: m.get("name") for zid, m in names.items() if m.get("robot") == robot and m.get("name")}
    out: dict[str, list[str]] = {}
    for info in infos:
        if info.get("zid") not in ours:
            continue
        out[ours[info["zid"]]] = sorted(ours[s["peer"]] for s in info.get("sessions", [])
                                        if s.get("whatami") == "peer" and s.get("peer") in ours)
    return out


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a process so far, s (/proc/<pid>/stat); None if it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _pct(a: np.ndarray, q: float) -> float | None:
    return round(float(np.percentile(a, q)), 3) if len(a) else None


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=positive_float, default=60.0,
                        help="wall time of the run, s (default %(default)s)")
    parser.add_argument("--impulse", type=float, default=1.5,
                        help="push impulse from behind, N s (default %(default)s)")
    parser.add_argument("--push-every", type=positive_float, default=10.0,
                        help="s between pushes (default %(default)s)")
    parser.add_argument("--links", choices=LINKS, default=None,
                        help="Zenoh links of the services (default BIPED_ZENOH_LINKS or router)")
    parser.add_argument("--port", type=int, default=7463, help="router port on 127.0.0.1 (default %(default)s)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="the plant's noise seed (default %(default)s)")


def run(args: argparse.Namespace) -> dict:
    config = RuntimeConfig.from_env(endpoints=(f"tcp/127.0.0.1:{args.port}",), robot=f"rtb{os.getpid()}",
                                    timing="realtime", links=args.links)
    params = StackParams()
    load = os.getloadavg()
    run_dir = Path(tempfile.mkdtemp(prefix="biped-bench-realtime-"))
    stack = LocalStack(config, mode_services(MODE), run_dir, {"BIPED_SEED": str(args.seed), **service_env(params)},
                       leash=True)
    robot = config.robot
    opened: list = []
    try:
        stack.start()
        session = zenoh.open(config.zenoh_config("client"))
        opened.append(session.close)
        link = RobotLink(session, robot)
        opened.append(link.close)
        live = Liveliness(session, robot)
        opened.append(live.close)
        probe = ChainProbe(session, robot)
        opened.append(probe.close)
        admin = BusClient(config)
        opened.append(admin.close)

        def check() -> None:
            if (dead := stack.failure(live.lost)) is not None:
                raise StackDied(dead)

        link.command(MODE, (0.0, 0.0, 0.0))
        link.reset(args.seed)
        latest = link.wait_episode_start(1)
        start = admin.health(robot, "plant")
        if start is None:
            raise StackDied(f"plant of {robot} did not answer its health")
        pids = {**stack.pids(), "bench": os.getpid()}
        cpu0 = {name: cpu_seconds(pid) for name, pid in pids.items()}
        probe.active = True
        wall0 = time.monotonic()
        end = wall0 + args.duration
        push_times = [k * args.push_every for k in range(1, int(args.duration / args.push_every) + 1)
                      if k * args.push_every <= args.duration - LAST_PUSH_S]
        sent: dict[int, float] = {}  # push_id -> wall time sent
        applied: dict[int, int] = {}  # push_id -> applied tick
        falls: list[dict] = []
        last_check = wall0
        while (now := time.monotonic()) < end or any(i not in applied and now - s < APPLY_TIMEOUT_S
                                                     for i, s in sent.items()):
            if len(sent) < len(push_times) and now >= wall0 + push_times[len(sent)] and now < end:
                push_id = len(sent)
                link.push(latest.tick + round(PUSH_LEAD_S / CONTROL_DT), args.impulse, (1.0, 0.0), push_id=push_id)
                sent[push_id] = now
            ev = link.next_event(0.05)
            if isinstance(ev, GroundTruth):
                latest = ev
            elif isinstance(ev, PushApplied) and ev.push_id in sent:
                applied[ev.push_id] = ev.tick
            elif isinstance(ev, FallEvent):
                last = max(applied.values(), default=None)
                falls.append({"t": round(time.monotonic() - wall0, 2), "reason": ev.reason,
                              "after_push_s": None if last is None else round((ev.tick - last) * CONTROL_DT, 2)})
            if now - last_check > 0.5:
                check()
                last_check = now
        plant = admin.health(robot, "plant")
        wall = time.monotonic() - wall0
        probe.active = False
        cpu = {name: (c1 - cpu0[name]) for name, pid in pids.items()
               if (c1 := cpu_seconds(pid)) is not None and cpu0[name] is not None}
        if plant is None:
            raise StackDied(f"plant of {robot} did not answer its health at the end")
        health = {s: plant if s == "plant" else admin.health(robot, s) for s in stack.services}
        links_of = peer_links(session, robot)
        ticks = plant.tick - start.tick
        late = plant.deadline_misses - start.deadline_misses
        previewed = int(plant.info.get("previewed_ticks", "0")) - int(start.info.get("previewed_ticks", "0"))
        chain = probe.chain_ms()
        intervals = probe.sensor_intervals_ms()
        unanswered = len(set(probe.sensors) - set(probe.targets))
        return {
            "links": config.links,
            "duration_s": round(wall, 2),
            "ticks": ticks,
            "late_ticks": late,
            "late_fraction": round(late / ticks, 5) if ticks else None,
            "previewed_ticks": previewed,
            "rtf": round(ticks * CONTROL_DT / wall, 3),
            "plant_tick_rate_hz": round(ticks / wall, 1),
            "chain_ms": {"p50": _pct(chain, 50), "p99": _pct(chain, 99),
                         "max": round(float(chain.max()), 3) if len(chain) else None, "n": int(len(chain)),
                         "unanswered": unanswered},
            "chain_measured_at": "a client session of the bench, through the router: wall time of JointTargets(k) "
                                 "minus SensorFrame(k) as received there",
            "sensor_interval_ms": {"p50": _pct(intervals, 50), "p99": _pct(intervals, 99),
                                   "max": round(float(intervals.max()), 3) if len(intervals) else None},
            "fell": bool(falls),
            "falls": falls,
            "pushes": {"sent": len(sent), "applied": len(applied), "impulse": args.impulse,
                       "every_s": args.push_every},
            "handlers": {s: None if h is None else {
                "p50_ms": round(h.handler_p50_ms, 3), "p99_ms": round(h.handler_p99_ms, 3),
                "max_ms": round(h.handler_max_ms, 3), "deadline_misses": h.deadline_misses,
                "tick_rate": round(h.tick_rate, 1)} for s, h in health.items()},
            "cpu_ms_per_tick": {name: round(1e3 * c / ticks, 3) for name, c in cpu.items()} if ticks else {},
            "cpu_cores_used": round(sum(cpu.values()) / wall, 3),
            "peer_links": links_of,
            "direct_peer_links": sum(len(v) for v in links_of.values()) // 2,
            "loadavg_start": [round(x, 2) for x in load],
            "loadavg_end": [round(x, 2) for x in os.getloadavg()],
            "cpus": os.cpu_count(),
            "mode": MODE,
            "params": to_builtins(params),
        }
    finally:
        for close in reversed(opened):
            try:
                close()
            except Exception:  # a session of a dead router; the stack still has to stop
                pass
        stack.stop()
