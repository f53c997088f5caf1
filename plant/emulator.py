"""`biped robot-emulator`: the simulated biped behind the robot's UDP protocol, in real time.

It does what robot firmware does (docs/robot-protocol.md) with the DART biped (``SimPlant``) as its
body, so a lab rehearses the gateway path on it before connecting the real robot:

* every control tick (``dt``, wall clock) it applies the latest JointTargets, steps the body one tick
  and sends the SensorFrame (and, as a motion-capture system would, the GroundTruth, unless
  ``truth`` is off);
* Hold: it holds the joints at their measured angles and ignores JointTargets until a RobotReset;
  its own watchdog does the same when JointTargets stop for ``watchdog`` s (firmware must not trust
  the gateway's alone);
* RobotReset: the standing pose and the new episode, once per episode (repeats are ignored);
* Push: with ``pusher`` on (an emulated push device) the push is applied at its tick and answered by
  a PushApplied; without one it is counted and ignored, as firmware without a pusher does;
* datagrams from any address but the gateway's, malformed or out of order, are counted and dropped.

``Firmware`` is that logic without a socket; ``run`` is the real-time loop around it.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import socket
import time

import numpy as np

from interfaces import Hold, JointTargets, Push, RobotReset
from plant.gateway.core import Address
from plant.gateway.protocol import MAX_DATAGRAM, ProtocolError, SequenceCheck, pack, unpack
from plant.sim.config import SimConfig
from plant.sim.service import SimPlant

log = logging.getLogger("biped.emulator")


@dataclasses.dataclass(frozen=True)
class FirmwareConfig:
    watchdog: float = 0.1  # s without JointTargets (once they flowed) before the firmware holds by itself
    pusher: bool = True  # an emulated push device applies Push datagrams
    truth: bool = True  # send GroundTruth datagrams (a motion-capture system's view)


class Firmware:
    """The robot firmware of the module docstring around ``plant``; ``now`` is monotonic wall time, s."""

    def __init__(self, plant: SimPlant, config: FirmwareConfig, gateway: Address) -> None:
        self.plant, self.config, self.gateway = plant, config, gateway
        self.targets: np.ndarray | None = None  # the latest JointTargets' positions (None: none this episode)
        self.targets_tick = -1
        self.targets_wall: float | None = None
        self.hold: np.ndarray | None = None  # the held joint angles while holding
        self.reset_to: RobotReset | None = None  # a RobotReset to apply at the end of this tick
        self.frame = plant.sensor_frame()
        self.sequence = SequenceCheck()  # the gateway's sequence numbers
        self._seq_out = 0
        self.counts: collections.Counter[str] = collections.Counter()

    def datagram(self, data: bytes, source: Address, now: float) -> None:
        """A datagram from the network: the gateway's are obeyed, the rest counted and dropped."""
        if source != self.gateway:
            self.counts["foreign_source"] += 1
            return
        try:
            _, seq, msg = unpack(data)
        except ProtocolError as exc:
            self.counts[exc.reason] += 1
            return
        if not self.sequence.take(seq):
            self.counts["out_of_order"] += 1
            return
        if self.sequence.restarted:  # a restarted gateway: obey it, from a Hold
            self._hold("the gateway's sequence numbers started again")
        if isinstance(msg, JointTargets):
            if self.hold is not None or msg.tick < self.targets_tick:
                self.counts["targets_ignored"] += 1
                return
            self.targets, self.targets_tick = np.asarray(msg.positions, dtype=float), msg.tick
            self.targets_wall = now
        elif isinstance(msg, Hold):
            self._hold(f"Hold ({msg.reason})")
        elif isinstance(msg, RobotReset):
            if msg.episode > self.plant.episode and (self.reset_to is None or msg.episode != self.reset_to.episode):
                self.reset_to = msg
            else:
                self.counts["reset_repeat"] += 1
        elif isinstance(msg, Push):
            if not self.config.pusher:
                self.counts["push_ignored"] += 1
            elif (reason := self.plant.request_push(msg)) is not None:
                self.counts[f"push_refused_{reason}"] += 1
        else:
            self.counts["direction"] += 1

    def control_tick(self, now: float) -> list[bytes]:
        """One control tick: the joint targets applied, the body stepped; the datagrams to send."""
        if self.targets is not None and self.hold is None and now - self.targets_wall > self.config.watchdog:
            self._hold("watchdog")
        if self.hold is not None:
            command = self.hold
        else:
            command = self.targets if self.targets is not None else self.plant.idle_targets()
        if self.reset_to is not None:
            self.plant.request_reset(self.reset_to.seed)
        self.plant.advance(command)
        out = []
        if self.reset_to is not None:
            self.plant.episode = self.reset_to.episode
            self.reset_to, self.hold, self.targets, self.targets_tick, self.targets_wall = None, None, None, -1, None
        for applied in self.plant.take_applied():
            out.append(self._pack(applied))
        self.frame = self.plant.sensor_frame()
        out.append(self._pack(self.frame))
        if self.config.truth:
            out.append(self._pack(self.plant.ground_truth()))
        return out

    def _hold(self, why: str) -> None:
        if self.hold is None:
            self.hold = np.asarray(self.frame.joint_pos, dtype=float)
            self.counts["holds"] += 1
            log.warning("holding the measured pose: %s", why)

    def _pack(self, msg) -> bytes:
        self._seq_out += 1
        return pack(msg, self._seq_out)


def run(gateway: Address, listen: Address, sim: SimConfig, seed: int, config: FirmwareConfig,
        duration: float | None = None) -> Firmware:
    """Emulate the robot in real time, talking to ``gateway`` from ``listen``, for ``duration`` s (None: until
    interrupted); returns the firmware (its counters)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(listen)
    sock.setblocking(False)
    firmware = Firmware(SimPlant(sim, seed), config, gateway)
    dt = firmware.plant.dt
    start = due = time.monotonic()
    log.info("robot emulator on udp %s:%d -> gateway %s:%d (pusher %s, ground truth %s)", *sock.getsockname(),
             *gateway, "on" if config.pusher else "off", "on" if config.truth else "off")
    try:
        while duration is None or due - start < duration:
            while True:
                try:
                    data, source = sock.recvfrom(MAX_DATAGRAM + 1)
                except (BlockingIOError, InterruptedError):
                    break
                except ConnectionRefusedError:  # an ICMP error of an earlier send: the gateway is not up yet
                    continue
                firmware.datagram(data, source, time.monotonic())
            for data in firmware.control_tick(time.monotonic()):
                try:
                    sock.sendto(data, gateway)
                except OSError:
                    firmware.counts["send_failed"] += 1
            due += dt
            late = time.monotonic() - due
            if late > 5 * dt:  # far behind (the machine stalled): skip ahead rather than burst
                firmware.counts["overruns"] += 1
                due = time.monotonic()
            else:
                time.sleep(max(0.0, -late))
    except KeyboardInterrupt:
        pass
    finally:
        sock.close()
    return firmware
