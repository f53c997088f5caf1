"""Local process management: the router and one robot's services as OS processes.

``biped up`` / ``down`` / ``status``, the trial command and the campaign
orchestrator all use this. Logs and pid files live under
``<run_dir>/<robot>/`` (``<service>.log``, ``<service>.pid``); the router's under
``<run_dir>/router.*``. A service is one line in ``SERVICES``.

**Leash** (``leash=True``: trials, campaigns; not ``biped up``, whose stack outlives
it): the child processes die with the orchestrator process however it ends
(kill -9 too). Each child inherits the read end of one pipe whose write end only
this process holds (non-inheritable); a thread in the child blocks reading it, and
EOF (the kernel closes the write end when this process dies) makes the child
SIGTERM itself, then exit after ``LEASH_GRACE_S``. Not PR_SET_PDEATHSIG: it fires
when the *thread* that started the child ends, and campaign workers start stacks
(and restart the router) from threads that end before the process does.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import zenoh

from interfaces import ServiceHealth, keys
from services.runtime import health
from services.runtime.config import RuntimeConfig

#: service name -> module exposing ``serve(config: RuntimeConfig) -> None``
SERVICES: dict[str, str] = {
    "plant": "plant.sim.service",
    "estimation": "services.estimation.service",
    "analytic": "services.analytic.service",
    "learning": "services.learning.service",
    "motion": "services.motion.service",
}
#: the implementations of the `plant` service, chosen by BIPED_PLANT
PLANTS: dict[str, str] = {"sim": "plant.sim.service", "gateway": "plant.gateway.service"}
#: the stack `biped up` starts by default, in start order
DEFAULT_STACK: tuple[str, ...] = ("estimation", "analytic", "learning", "motion", "plant")


def default_run_dir() -> Path:
    return Path(os.environ.get("BIPED_RUN_DIR", "runs/local"))


def available_services() -> list[str]:
    """Services whose module exists in this build."""
    import importlib.util

    return [name for name, module in SERVICES.items() if importlib.util.find_spec(module) is not None]


def endpoint_reachable(endpoint: str, timeout: float = 0.2) -> bool:
    """True if something accepts TCP connections on a ``tcp/host:port`` endpoint."""
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            return True
    except OSError:
        return False


LEASH_GRACE_S = 2.0  # s between a leashed child's SIGTERM to itself and its hard exit
_leash_lock = threading.Lock()
_leash_fds: tuple[int, int] | None = None  # (read, write) of this process's leash pipe


def _leash_fd() -> int:
    """The read end of this process's leash pipe (created once; the write end is never closed)."""
    global _leash_fds
    with _leash_lock:
        if _leash_fds is None:
            _leash_fds = os.pipe()  # both ends non-inheritable: children get the read end via pass_fds only
        return _leash_fds[0]


def leashed_main() -> None:
    """A leashed child: ``python -c ... FD ARGS``; runs ``biped ARGS`` until FD reads EOF (module docstring)."""
    fd, args = int(sys.argv[1]), sys.argv[2:]

    def watch() -> None:
        try:
            while os.read(fd, 64):
                pass
        except OSError:
            pass
        print(f"biped {' '.join(args)}: the orchestrator is gone; stopping", file=sys.stderr, flush=True)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(LEASH_GRACE_S)
        os._exit(75)

    threading.Thread(target=watch, name="leash", daemon=True).start()
    from orchestrator.cli import main

    sys.exit(main(args))


def _spawn(argv: list[str], log_path: Path, pid_path: Path, env: dict[str, str], leash: bool = False) -> subprocess.Popen:
    log_path.parent.mkdir(parents=True, exist_ok=True)
    fds: tuple[int, ...] = ()
    if leash:
        fds = (_leash_fd(),)
        argv = [argv[0], "-c", "from orchestrator.stack import leashed_main; leashed_main()", str(fds[0]), *argv[3:]]
    with open(log_path, "ab") as log:
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True,
                                pass_fds=fds)
    pid_path.write_text(str(proc.pid))
    return proc


def _biped_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "orchestrator.cli", *args]


def start_router(config: RuntimeConfig, run_dir: Path, leash: bool = False) -> subprocess.Popen | None:
    """Start ``biped router`` unless one already listens; wait until it accepts connections (10 s at most).
    ``leash``: it dies with this process (module docstring)."""
    endpoint = config.endpoints[0]
    if endpoint_reachable(endpoint):
        return None
    env = {**os.environ, "BIPED_ZENOH_CONNECT": ",".join(config.endpoints), **config.security_env()}
    proc = _spawn(_biped_argv("router"), run_dir / "router.log", run_dir / "router.pid", env, leash)
    deadline = time.monotonic() + 10.0
    while not endpoint_reachable(endpoint):
        if proc.poll() is not None or time.monotonic() > deadline:
            stop_process(proc, run_dir / "router.pid")
            raise RuntimeError(f"router did not come up on {endpoint}; see {run_dir / 'router.log'}")
        time.sleep(0.05)
    return proc


def start_service(name: str, config: RuntimeConfig, run_dir: Path, extra_env: dict[str, str] | None = None,
                  leash: bool = False) -> subprocess.Popen:
    if name not in SERVICES:
        raise ValueError(f"unknown service {name!r}; known: {', '.join(SERVICES)}")
    env = {
        **os.environ,
        "BIPED_ZENOH_CONNECT": ",".join(config.endpoints),
        "BIPED_ROBOT": config.robot,
        "BIPED_TIMING": config.timing,
        "BIPED_LEASE_MS": str(config.lease_ms),
        **config.security_env(),  # the credentials file; each service logs in as its own role
        **(extra_env or {}),
    }
    d = run_dir / config.robot
    stop_pid_file(d / f"{name}.pid")  # a leftover of a killed orchestrator must not run twice
    return _spawn(_biped_argv("service", name), d / f"{name}.log", d / f"{name}.pid", env, leash)


def stop_pid_file(pid_path: Path, timeout: float = 3.0) -> bool:
    """SIGTERM (and SIGCONT, for a stopped one) the process of a pid file, SIGKILL after ``timeout``; True if
    one was running."""
    try:
        pid = int(pid_path.read_text())
    except (OSError, ValueError):
        return False
    pid_path.unlink(missing_ok=True)
    try:
        os.kill(pid, signal.SIGTERM)
        os.kill(pid, signal.SIGCONT)
    except ProcessLookupError:
        return False
    if _wait_gone(pid, timeout):
        return True
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        return True
    _wait_gone(pid, 2.0)  # it lets go of its ports (a router's) only when it is gone
    return True


def _wait_gone(pid: int, timeout: float) -> bool:
    """Whether process ``pid`` is gone (or a zombie) within ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            os.kill(pid, 0)
            if process_exited(pid):
                return True
        except ProcessLookupError:
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.02)


def process_exited(pid: int) -> bool:
    """Whether every thread of process ``pid`` has exited (it may be a zombie not reaped yet), so that its files
    and ports are released. Not the leader's state alone: a leader whose thread ended shows Z while the
    process's other threads still run and hold its sockets (a router's listening port)."""
    try:
        threads = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return True
    return all(proc_state(pid, tid) in (None, "Z", "X") for tid in threads)


def proc_state(pid: int, tid: str | int | None = None) -> str | None:
    """The state letter of /proc/<pid>/stat, or of its thread ``tid`` (R, S, T = stopped, Z = zombie ...);
    None if gone."""
    stat = f"/proc/{pid}/stat" if tid is None else f"/proc/{pid}/task/{tid}/stat"
    try:
        return Path(stat).read_text().rsplit(")", 1)[-1].split()[0]
    except (OSError, IndexError):
        return None


def stop_processes(procs: list[tuple[subprocess.Popen, Path | None]], timeout: float = 3.0) -> None:
    """SIGTERM (and SIGCONT, for a stopped one) each process, SIGKILL what still runs after ``timeout`` s,
    reap all; remove each pid file that names its process. Never raises for a process that is gone."""
    for proc, pid_path in procs:
        if pid_path is not None:
            try:
                if int(pid_path.read_text()) == proc.pid:
                    pid_path.unlink()
            except (OSError, ValueError):
                pass
        if proc.poll() is None:
            for sig in (signal.SIGTERM, signal.SIGCONT):
                try:
                    proc.send_signal(sig)
                except ProcessLookupError:
                    pass
    deadline = time.monotonic() + timeout
    for proc, _ in procs:
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:  # unkillable (D state): leave it to init
                pass


def stop_process(proc: subprocess.Popen, pid_path: Path | None = None, timeout: float = 3.0) -> None:
    """``stop_processes`` for one process."""
    stop_processes([(proc, pid_path)], timeout)


def _log_tail(path: Path) -> str:
    """Why a service exited, from the last 2 kB of its log: its last one-line error (``biped ...: ...``),
    else the last non-empty line, or ''."""
    try:
        with open(path, "rb") as f:
            f.seek(max(0, f.seek(0, os.SEEK_END) - 2048))
            lines = [ln.strip() for ln in f.read().decode(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    errors = [ln for ln in lines if ln.startswith("biped ")]
    return (errors or lines or [""])[-1][:300]


class StackDied(RuntimeError):
    """A process of a local stack died or froze (the message names it)."""


def alive_services(session: zenoh.Session, robot: str, timeout: float = 1.0) -> set[str]:
    """The services of ``robot`` whose liveliness token answers on ``session`` within ``timeout`` s."""
    replies = session.liveliness().get(keys.alive_all(robot), timeout=timeout)
    return {keys.service_of_alive_key(str(r.ok.key_expr)) for r in replies if r.ok is not None}


class BusClient:
    """A client session for administration: liveliness and health queries."""

    def __init__(self, config: RuntimeConfig, role: str | None = None) -> None:
        """A session as ``role`` (default the orchestrator's) when credentials are configured."""
        self.config = config
        self.session = zenoh.open(config.zenoh_config("client", role=role))

    def alive(self, robot: str, timeout: float = 1.0) -> set[str]:
        return alive_services(self.session, robot, timeout)

    def health(self, robot: str, service: str, timeout: float = 1.0) -> ServiceHealth | None:
        return health.ask(self.session, robot, service, timeout)

    def wait_alive(self, robot: str, services: list[str] | tuple[str, ...], timeout: float = 30.0) -> set[str]:
        """Block until all ``services`` of ``robot`` are alive; return the missing ones on timeout."""
        deadline = time.monotonic() + timeout
        missing = set(services) - self.alive(robot)
        while missing and time.monotonic() < deadline:
            time.sleep(0.1)
            missing = set(services) - self.alive(robot)
        return missing

    def close(self) -> None:
        self.session.close()


@dataclasses.dataclass
class LocalStack:
    """The router (if none runs) and a robot's services as local processes."""

    config: RuntimeConfig
    services: tuple[str, ...]
    run_dir: Path
    extra_env: dict[str, str] = dataclasses.field(default_factory=dict)
    processes: dict[str, subprocess.Popen] = dataclasses.field(default_factory=dict)
    router: subprocess.Popen | None = None
    leash: bool = False  # the processes die with this one (module docstring); False for `biped up`

    def start(self, wait: float = 60.0) -> None:
        """Start the router (if none listens) and the services; return when all are alive. RuntimeError, with
        everything stopped again, as soon as a process dies or is stopped (``failure``), or after ``wait`` s."""
        self.router = self.router or start_router(self.config, self.run_dir, self.leash)
        try:
            for name in self.services:
                self.start_service(name)
            client = BusClient(self.config)
            try:
                deadline = time.monotonic() + wait
                while (missing := set(self.services) - client.alive(self.config.robot)):
                    if (dead := self.failure()) is not None or time.monotonic() > deadline:
                        break
                    time.sleep(0.1)
            finally:
                client.close()
        except BaseException:
            self.stop()
            raise
        if missing:
            self.stop()
            logs = ", ".join(str(self.run_dir / self.config.robot / f"{m}.log") for m in sorted(missing))
            what = f"{dead} while starting" if dead else f"services not alive after {wait:.0f} s: {', '.join(sorted(missing))}"
            raise RuntimeError(f"{what} (logs: {logs})")

    def start_service(self, name: str) -> None:
        self.processes[name] = start_service(name, self.config, self.run_dir, self.extra_env, self.leash)

    def pids(self) -> dict[str, int]:
        """Service name (and ``router``, if this stack started it) -> pid."""
        return {**{n: p.pid for n, p in self.processes.items()}, **({"router": self.router.pid} if self.router else {})}

    def failure(self, lost: str | None = None) -> str | None:
        """What is wrong with the stack, in one line, or None: this stack's router or a service exited
        (``poll``), a service is stopped (SIGSTOP: /proc state T), or ``lost`` (a service whose liveliness
        token vanished, e.g. a frozen process dropped after the lease) while its process still runs."""
        robot = self.config.robot
        if self.router is not None and self.router.poll() is not None:
            return f"router {self.config.endpoints[0]} died (pid {self.router.pid}, exit {self.router.returncode})"
        for name, proc in self.processes.items():
            if proc.poll() is not None:
                tail = _log_tail(self.run_dir / robot / f"{name}.log") if proc.returncode > 0 else ""
                return f"service {name} of {robot} died (pid {proc.pid}, exit {proc.returncode})" + (
                    f": {tail}" if tail else "")
        for name, proc in self.processes.items():
            if proc_state(proc.pid) in ("T", "t"):
                return f"service {name} of {robot} stopped responding (pid {proc.pid} is stopped, e.g. SIGSTOP)"
        if lost is not None and lost in self.processes:
            return (f"service {lost} of {robot} stopped responding (pid {self.processes[lost].pid}: its liveliness "
                    f"token vanished, lease {self.config.lease_ms} ms)")
        if lost is not None:
            return f"service {lost} of {robot} vanished from the bus"
        return None

    def stop(self) -> None:
        """Stop the services (and this stack's router): SIGTERM, SIGKILL after 3 s; never raises."""
        d = self.run_dir / self.config.robot
        procs, self.processes = self.processes, {}
        stop_processes([(p, d / f"{n}.pid") for n, p in reversed(list(procs.items()))])
        if self.router is not None:
            stop_process(self.router, self.run_dir / "router.pid")
            self.router = None

    def __enter__(self) -> "LocalStack":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
