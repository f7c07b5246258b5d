"""Run the emulated rig here, as four processes, without the ros2 CLI or launch; record and report a hub step.

No science here: orchestration and reporting. The design comes from ``codesign``,
the offline reference from ``simulation.simulate_step`` and the figures from
``simulation.step_metrics``.

Every child process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a
``ROS_DOMAIN_ID`` chosen here for the run (never taken from the caller's
shell), runs in a process group of its own, and is stopped by SIGINT, then
SIGTERM, then SIGKILL. Fast DDS shared-memory files the run leaves in
/dev/shm (a child that died hard does not remove its own) are removed.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import design_record
from .vision import marker_distance_m

NODES = ("designer", "plant", "tip_tracker", "controller")  # start order: the gain is latched before the controller
PACKAGE = "flexarm_ros"
SHM_DIR = Path("/dev/shm")
SHM_PREFIXES = ("fastrtps_", "sem.fastrtps_", "fast_datasharing", "sem.fast_datasharing")


class RigError(RuntimeError):
    pass


# --------------------------------------------------------------------------- environment and commands

def _domains_in_use() -> set[int]:
    """Domains with a live Fast DDS participant on this machine (its shm port files: port = 7400 + 250 d + ...)."""
    used = set()
    for name in _shm_files():
        digits = name.split("port", 1)[1].split("_", 1)[0] if "port" in name else ""
        if digits.isdigit() and int(digits) >= 7400:
            used.add((int(digits) - 7400) // 250)
    return used


_domain_lock = threading.Lock()
_domains_handed_out: set[int] = set()


def choose_domain_id() -> int:
    """A domain in 1..100 for this run: from the pid, skipping domains already in use on this machine."""
    candidates = list(range(1, 101))
    with _domain_lock:
        busy = _domains_in_use() | _domains_handed_out
        start = os.getpid() % len(candidates)
        for i in range(len(candidates)):
            d = candidates[(start + i) % len(candidates)]
            if d not in busy:
                _domains_handed_out.add(d)
                return d
    raise RigError("no free ROS domain id in 1..100")


def package_prefix(install_dir=None) -> Path | None:
    """install/flexarm_ros of a colcon install dir, when it holds this package's executables."""
    if install_dir is None:
        return None
    prefix = Path(install_dir).resolve() / PACKAGE
    return prefix if (prefix / "lib" / PACKAGE).is_dir() else None


def _dsv_environment(prefix: Path, env: dict) -> None:
    """Apply the package's colcon .dsv hooks (what ``source install/setup.bash`` runs for it) to ``env``."""

    def prepend(name, value):
        parts = [p for p in env.get(name, "").split(os.pathsep) if p and p != value]
        env[name] = os.pathsep.join([value, *parts])

    def apply(dsv: Path, seen: set):
        if dsv in seen or not dsv.is_file():
            return
        seen.add(dsv)
        for line in dsv.read_text().splitlines():
            kind, _, rest = line.partition(";")
            if kind == "source":
                target = prefix / rest
                if target.suffix == ".dsv":
                    apply(target, seen)
                elif target.with_suffix(".dsv").is_file():
                    apply(target.with_suffix(".dsv"), seen)
                continue
            name, _, values = rest.partition(";")
            for value in values.split(";") if values else [""]:
                path = str(prefix / value) if value else str(prefix)
                if kind == "prepend-non-duplicate" or (kind == "prepend-non-duplicate-if-exists" and Path(path).exists()):
                    prepend(name, path)
                elif kind == "set" or (kind == "set-if-unset" and name not in env):
                    env[name] = value

    apply(prefix / "share" / PACKAGE / "package.dsv", set())
    prepend("COLCON_PREFIX_PATH", str(prefix.parent))


def ros_environment(domain_id: int | None = None, install_dir=None) -> dict:
    """os.environ with localhost discovery, this run's domain and, with a colcon install, its package paths."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["ROS_DOMAIN_ID"] = str(choose_domain_id() if domain_id is None else int(domain_id))
    env["PYTHONUNBUFFERED"] = "1"
    prefix = package_prefix(install_dir)
    if prefix is not None:
        _dsv_environment(prefix, env)
    return env


def _ros_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def node_command(name: str, install_dir=None, params: dict | None = None, ros_args=()) -> list[str]:
    """The command ``ros2 run flexarm_ros <name>`` would execute, with ``--ros-args -p k:=v ...``."""
    prefix = package_prefix(install_dir)
    if prefix is not None:
        exe = prefix / "lib" / PACKAGE / name
        if not os.access(exe, os.X_OK):
            raise RigError(f"{exe} is not an executable: is the colcon install complete?")
        cmd = [str(exe)]
    else:
        cmd = [sys.executable, "-m", f"{PACKAGE}.nodes.{name}"]
    extra = [a for k, v in (params or {}).items() for a in ("-p", f"{k}:={_ros_value(v)}")] + list(ros_args)
    return cmd + (["--ros-args", *extra] if extra else [])


# --------------------------------------------------------------------------- processes and shared memory

def _shm_files() -> set[str]:
    try:
        return {p.name for p in SHM_DIR.iterdir() if p.name.startswith(SHM_PREFIXES)}
    except OSError:
        return set()


def _shm_mapped_by(pids=None, fds_only: bool = False) -> set[str]:
    """Fast DDS shm files the given processes (all live ones when None) have open (and, unless fds_only, mapped)."""
    used = set()
    procs = [Path(f"/proc/{p}") for p in pids] if pids is not None else Path("/proc").iterdir()
    for proc in procs:
        if not proc.name.isdigit():
            continue
        try:
            if not fds_only:
                for line in (proc / "maps").read_text().splitlines():
                    if "/dev/shm/" in line:
                        used.add(line.rsplit("/dev/shm/", 1)[1].split(" ", 1)[0])
            for fd in (proc / "fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("/dev/shm/"):
                    used.add(target[len("/dev/shm/"):])
        except OSError:
            continue
    return {u for u in used if u.startswith(SHM_PREFIXES)}


def _segment(name: str) -> str:
    """The segment a file belongs to: ``X`` for ``X``, ``X_el`` (its owner's lock file) and ``sem.X_mutex``."""
    base = name[:-3] if name.endswith("_el") else name
    if base.startswith("sem.") and base.endswith("_mutex"):
        base = base[4:-6]
    return base


class ShmGuard:
    """Attributes Fast DDS shm files to a run, and removes those the run leaves behind as zombies.

    A file is the run's when one of its processes held its segment's ``_el`` lock file open (sampled every
    ``period_s`` and on ``track()``) and it was not there before the run. A segment is alive while
    some process holds its ``_el`` lock file open (its owner does; peers only map the segment): this is the
    test ``fastdds shm clean`` makes. Zombie segments of the run are removed; files of other runs, even new
    ones, are never touched.
    """

    def __init__(self, pids=lambda: [os.getpid()], period_s: float = 0.5):
        self.before = _shm_files()
        self.owned: set[str] = set()
        self._pids = pids
        self._period_s = period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, name="shm-guard", daemon=True)
        self._thread.start()

    def _sample(self):
        while not self._stop.wait(self._period_s):
            self.track()

    def track(self, pids=None):
        pids = list(self._pids()) if pids is None else list(pids)
        # fds only: an owner holds its segments' _el lock files open; reading /proc/<pid>/maps instead would take
        # the process's mmap lock and stall it (measured: encoder gaps > 50 ms in the plant, 0 V blips)
        self.owned |= {_segment(n) for n in _shm_mapped_by(pids, fds_only=True)}

    def cleanup(self) -> dict:
        self._stop.set()
        self._thread.join(timeout=2.0)
        mine = {n for n in _shm_files() - self.before if _segment(n) in self.owned}
        alive = {_segment(n) for n in _shm_mapped_by(fds_only=True) if n.endswith("_el")}
        removed = []
        for name in sorted(n for n in mine if _segment(n) not in alive):
            try:
                (SHM_DIR / name).unlink()
                removed.append(name)
            except FileNotFoundError:
                pass
            except OSError:
                continue
        present = mine & _shm_files()
        shared = sorted(n for n in present if _segment(n) in alive)  # e.g. a port file another run listens on
        remaining = sorted(n for n in present if _segment(n) not in alive)  # zombies that could not be removed
        return {"left_by_run": sorted(mine), "removed": removed, "remaining": remaining,
                "held_by_live_processes": shared}


@dataclass
class Child:
    name: str
    cmd: list[str]
    log_path: Path
    popen: subprocess.Popen

    @property
    def alive(self) -> bool:
        return self.popen.poll() is None

    def log_tail(self, lines: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


def _die_with_parent():  # in the child, before exec: SIGTERM when the process that started it dies
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def start_process(name: str, cmd: list[str], env: dict, log_dir: Path, cwd=None) -> Child:
    """Start ``cmd`` in a process group (session) of its own, output to ``log_dir/<name>.log``.

    If this process dies without stopping it (SIGKILL, or SIGTERM from a CI timeout), the child gets SIGTERM
    (PR_SET_PDEATHSIG), which the nodes take as a clean shutdown.
    """
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{name}.log"
    with open(log_path, "ab") as log:
        log.write(f"$ {' '.join(cmd)}\n".encode())
        log.flush()
        popen = subprocess.Popen(cmd, env=env, cwd=cwd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                 start_new_session=True, preexec_fn=_die_with_parent)  # a process group of its own, signalled as a whole
    return Child(name, cmd, log_path, popen)


def _signal_group(child: Child, sig) -> None:
    try:
        os.killpg(child.popen.pid, sig)
    except ProcessLookupError:
        pass


def stop_processes(children, sigint_timeout_s: float = 5.0, term_timeout_s: float = 2.0) -> dict:
    """SIGINT every group, then SIGTERM, then SIGKILL the stragglers; returns how each one ended."""
    children = [c for c in children if c is not None]
    how = {}
    for sig, wait_s, label in ((signal.SIGINT, sigint_timeout_s, "sigint"), (signal.SIGTERM, term_timeout_s, "sigterm"),
                               (signal.SIGKILL, 5.0, "sigkill")):
        live = [c for c in children if c.name not in how]
        for c in live:
            if c.popen.poll() is not None:
                how[c.name] = f"exited {c.popen.returncode}"
            else:
                _signal_group(c, sig)
        deadline = time.monotonic() + wait_s
        for c in live:
            if c.name in how:
                continue
            try:
                c.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
                how[c.name] = f"{label} -> {c.popen.returncode}"
            except subprocess.TimeoutExpired:
                pass
    for c in children:  # the group may hold grandchildren after its leader exited
        _signal_group(c, signal.SIGKILL)
    return how


# --------------------------------------------------------------------------- in-process recorder

def open_context(domain_id: int):
    """An rclpy Context of its own on ``domain_id``, with localhost-only discovery in this process too."""
    import rclpy

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # rmw reads it from this process's environment
    os.environ.pop("ROS_STATIC_PEERS", None)
    context = rclpy.Context()
    rclpy.init(args=[], context=context, domain_id=int(domain_id))
    return context


class SpinThread:
    """Spins one node of its own Context in a daemon thread; ``close()`` destroys the node and the Context."""

    def __init__(self, node, context):
        from rclpy.executors import SingleThreadedExecutor

        self.node, self.context = node, context
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(node)
        self._thread = threading.Thread(target=self._spin, name=f"spin-{node.get_name()}", daemon=True)
        self._thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - the context's shutdown ends the spin (ExternalShutdownException and kin)
            pass

    def close(self):
        import rclpy

        try:
            self.executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
        try:
            self.node.destroy_node()
        finally:
            if self.context.ok():
                rclpy.shutdown(context=self.context)
        self._thread.join(timeout=2.0)


class Recorder:
    """An rclpy node in a Context of its own, spun in a background thread; records the rig's topics."""

    def __init__(self, domain_id: int, name: str = "rig_recorder"):
        import rclpy
        from rclpy.qos import (DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data)
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64, Float64MultiArray

        self.context = open_context(domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.lock = threading.RLock()  # wait_for() holds it while its predicate reads the recorder
        self.recording = False
        self.gt, self.enc, self.tip, self.volt = [], [], [], []  # rows of floats, times in ns (ROS system clock)
        self.diag_events = []  # (recv_ns, name, level, message, values) for every status received
        self.controller: dict | None = None
        self.gain: list[float] | None = None
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        n = self.node
        n.create_subscription(JointState, "plant/ground_truth", self._on_gt, qos_profile_sensor_data)
        n.create_subscription(JointState, "hub/joint_states", self._on_enc, qos_profile_sensor_data)
        n.create_subscription(PointStamped, "tip/deflection", self._on_tip, qos_profile_sensor_data)
        n.create_subscription(Float64, "motor/voltage", self._on_volt, reliable)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        n.create_subscription(Float64MultiArray, "controller/gain", self._on_gain, latched)
        self.setpoint_pub = n.create_publisher(Float64, "controller/setpoint", latched)
        self._Float64 = Float64
        self._param_clients = {}
        self.spinner = SpinThread(self.node, self.context)

    @staticmethod
    def _stamp_ns(header) -> int:
        return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec

    def _on_gt(self, msg):
        if not self.recording or len(msg.position) < 2:
            return
        idx = {n: i for i, n in enumerate(msg.name)}
        h, t = idx.get("hub", 0), idx.get("tip", 1)
        vel = list(msg.velocity) if len(msg.velocity) >= 2 else [math.nan, math.nan]
        with self.lock:
            self.gt.append((self._stamp_ns(msg.header), time.time_ns(), msg.position[h], msg.position[t], vel[h], vel[t]))

    def _on_enc(self, msg):
        if self.recording and msg.position:
            with self.lock:
                self.enc.append((self._stamp_ns(msg.header), time.time_ns(), msg.position[0]))

    def _on_tip(self, msg):
        if self.recording:
            with self.lock:
                self.tip.append((self._stamp_ns(msg.header), time.time_ns(), msg.point.y))

    def _on_volt(self, msg):
        now = time.time_ns()
        if self.recording:
            with self.lock:
                self.volt.append((now, msg.data))

    def _on_diag(self, msg):
        now = time.time_ns()
        with self.lock:
            for status in msg.status:
                values = {kv.key: kv.value for kv in status.values}
                self.diag_events.append((now, status.name, int.from_bytes(bytes(status.level), "little")
                                         if isinstance(status.level, (bytes, bytearray)) else int(status.level),
                                         status.message, values))
                if status.name.endswith("controller"):
                    self.controller = values

    def _on_gain(self, msg):
        with self.lock:
            self.gain = list(msg.data)

    # ---- actions

    def publish_setpoint(self, value: float) -> int:
        stamp = time.time_ns()
        self.setpoint_pub.publish(self._Float64(data=float(value)))
        return stamp

    def set_parameters(self, node: str, timeout_s: float = 5.0, **values) -> list:
        """rcl_interfaces/srv/SetParameters on /<node>/set_parameters; returns the per-parameter results."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        service = f"/{node.strip('/')}/set_parameters"
        client = self._param_clients.get(service)
        if client is None:
            client = self._param_clients[service] = self.node.create_client(SetParameters, service)
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise RigError(f"{service} is not available")
        request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        future = client.call_async(request)
        deadline = time.monotonic() + timeout_s
        while not future.done():
            if time.monotonic() > deadline:
                raise RigError(f"{service} did not answer within {timeout_s} s")
            time.sleep(0.01)
        results = future.result().results
        failed = [(k, r.reason) for k, r in zip(values, results) if not r.successful]
        if failed:
            raise RigError(f"{service} refused {failed}")
        return results

    def wait_for(self, predicate, timeout_s: float, what: str, alive=None):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                value = predicate(self)
            if value:
                return value
            if alive is not None:
                alive()
            time.sleep(0.02)
        raise RigError(f"timed out after {timeout_s} s waiting for {what}")

    def start_recording(self):
        with self.lock:
            self.gt, self.enc, self.tip, self.volt = [], [], [], []
            self.recording = True

    def snapshot(self) -> dict:
        """The recording so far as arrays (rows as in ``save_recording``); recording goes on."""
        with self.lock:
            return {k: np.array(getattr(self, k), dtype=float).reshape(-1, w)
                    for k, w in (("gt", 6), ("enc", 3), ("tip", 3), ("volt", 2))}

    def stop_recording(self) -> dict:
        with self.lock:
            self.recording = False
            return self.snapshot()

    def voltages_since(self, since_ns: int) -> np.ndarray:
        with self.lock:
            return np.array([v for v in self.volt if v[0] >= since_ns], dtype=float).reshape(-1, 2)

    def controller_events_since(self, since_ns: int) -> list:
        with self.lock:
            return [e for e in self.diag_events if e[0] >= since_ns and e[1].endswith("controller")]

    def close(self):
        self.spinner.close()


# --------------------------------------------------------------------------- the rig

def _controller_running(rec: Recorder):
    c = rec.controller
    k = _float((c or {}).get("gain_v_per_rad"))
    if c and c.get("state") == "running" and k is not None and math.isfinite(k) and k != 0.0:
        return c
    return None


def _float(text):
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


@dataclass
class RigSettings:
    config: str = "rig"  # config file path or preset name, as the nodes take it
    design_file: str | None = None
    control_rate_hz: float = 200.0
    install_dir: str | None = None
    node_params: dict = field(default_factory=dict)  # per node name: extra ROS parameters


def node_parameters(settings: RigSettings, out_dir=".") -> dict[str, dict]:
    """The ROS parameters each node starts with (see config/rig_params.yaml and docs/interface.md)."""
    config = str(Path(settings.config).resolve()) if Path(settings.config).suffix in (".yaml", ".yml") else settings.config
    params = {
        "designer": {"config_file": config},
        "plant": {"config_file": config, "physics_rate_hz": float(settings.control_rate_hz)},  # = encoder rate
        "tip_tracker": {"config_file": config},
        "controller": {"config_file": config},
    }
    if settings.design_file:
        design = str(Path(settings.design_file).resolve())
        params["designer"]["load_design"] = design  # publish this design's gain instead of designing again
        params["plant"]["design_file"] = design  # and emulate the beam of that design (its widths)
        params["controller"]["design_file"] = design  # and judge gains on that beam
    params["designer"]["design_file"] = str((Path(out_dir) / "designer_design.json").resolve())  # a redesign's record
    for name, extra in settings.node_params.items():
        params.setdefault(name, {}).update(extra)
    return params


class Rig:
    """The four nodes as processes plus an in-process recorder, on a domain of their own; a context manager.

    ``with Rig(settings, out_dir) as rig: rig.wait_running(); t0 = rig.step(0.5); ...``
    Leaving the block stops every process (SIGINT, SIGTERM, SIGKILL) and removes stray Fast DDS shm files.
    """

    def __init__(self, settings: RigSettings, out_dir, domain_id: int | None = None, start_controller: bool = True,
                 nodes=NODES):
        self.settings = settings
        self.out_dir = Path(out_dir).resolve()
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.log_dir = self.out_dir / "logs"
        for old_log in self.log_dir.glob("*.log"):  # this run's logs only (a restarted node appends to its own)
            old_log.unlink()
        self.domain_id = choose_domain_id() if domain_id is None else domain_id
        self.env = ros_environment(self.domain_id, settings.install_dir)
        self.params = node_parameters(settings, self.out_dir)
        self.start_controller = start_controller
        self.nodes = tuple(nodes)
        self.children: dict[str, Child] = {}
        self.stopped: set[str] = set()  # stopped on purpose: check_alive does not complain about them
        self.recorder: Recorder | None = None
        self.shm: ShmGuard | None = None
        self.stop_report: dict = {}

    # ---- lifecycle

    def __enter__(self):
        self.shm = ShmGuard(pids=self._pids)
        try:
            self.recorder = Recorder(self.domain_id)
            for name in self.nodes:
                if name == "controller":
                    if "designer" in self.nodes:
                        self.wait_for_gain()
                    if not self.start_controller:
                        continue
                self.start(name)
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def _pids(self) -> list[int]:
        return [os.getpid(), *(c.popen.pid for c in list(self.children.values()) if c.alive)]

    def start(self, name: str) -> Child:
        if name in self.children and self.children[name].alive:
            raise RigError(f"{name} is already running")
        cmd = node_command(name, self.settings.install_dir, self.params.get(name))
        self.stopped.discard(name)
        self.children[name] = start_process(name, cmd, self.env, self.log_dir, cwd=self.out_dir)
        return self.children[name]

    def stop(self, name: str, hard: bool = False) -> str:
        child = self.children.get(name)
        if child is None:
            return "not started"
        self.stopped.add(name)
        if hard:
            self.shm.track([child.popen.pid])  # what it holds now, it will leave behind
            _signal_group(child, signal.SIGKILL)
            child.popen.wait(timeout=5)
            return f"sigkill -> {child.popen.returncode}"
        return stop_processes([child])[name]

    def close(self):
        if self.shm is not None:
            self.shm.track()
        self.stop_report["processes"] = stop_processes(list(self.children.values()))
        if self.recorder is not None:
            self.recorder.close()
            self.recorder = None
        if self.shm is not None:
            self.stop_report["shm"] = self.shm.cleanup()
            self.shm = None

    def check_alive(self, names=None):
        for name in names or [n for n in self.children if n not in self.stopped]:
            child = self.children[name]
            if not child.alive:
                raise RigError(f"{name} exited with {child.popen.returncode}; end of {child.log_path}:\n{child.log_tail()}")

    # ---- waiting and acting

    def wait_for_gain(self, timeout_s: float = 60.0) -> list[float]:
        return self.recorder.wait_for(lambda r: r.gain, timeout_s, "the latched controller/gain",
                                      alive=lambda: self.check_alive())

    def wait_running(self, timeout_s: float = 30.0) -> dict:
        """Until the controller's diagnostics say ``running`` with a gain."""
        return self.recorder.wait_for(_controller_running, timeout_s, "the controller to report a gain and 'running'",
                                      alive=lambda: self.check_alive())

    def step(self, setpoint_rad: float) -> int:
        """Publish the setpoint (latched); returns the publish time, ns of the ROS system clock."""
        return self.recorder.publish_setpoint(setpoint_rad)

    def set_plant(self, **values):
        return self.recorder.set_parameters("plant", **values)

    def record(self, duration_s: float, setpoint_rad: float | None = None) -> tuple[dict, int]:
        """Record for ``duration_s``, publishing the setpoint at the start when given; returns arrays and t0 [ns]."""
        rec = self.recorder
        rec.start_recording()
        time.sleep(0.25)  # a little of the rest state before the step
        t0 = self.step(setpoint_rad) if setpoint_rad is not None else time.time_ns()
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            self.check_alive()
            time.sleep(0.05)
        return rec.stop_recording(), t0


# --------------------------------------------------------------------------- metrics, agreement, report

def _hold(times, t_values, values, before=0.0):
    """Zero-order hold of (t_values, values) sampled at ``times`` (``before`` until the first value)."""
    if len(t_values) == 0:
        return np.full(len(times), before)
    idx = np.searchsorted(t_values, times, side="right") - 1
    return np.where(idx >= 0, np.asarray(values)[np.clip(idx, 0, None)], before)


def emulated_trajectory(data: dict, t0_ns: int) -> dict:
    """Ground truth from the step on, with the commanded voltage held at the ground-truth times."""
    gt, volt = data["gt"], data["volt"]
    if len(gt) < 10:
        raise RigError(f"only {len(gt)} ground-truth samples recorded: is the plant publishing plant/ground_truth?")
    order = np.argsort(gt[:, 0])
    gt = gt[order]
    before = gt[gt[:, 0] < t0_ns]
    gt = gt[gt[:, 0] >= t0_ns]
    t = (gt[:, 0] - t0_ns) * 1e-9
    tv = (volt[:, 0] - t0_ns) * 1e-9
    return {
        "t": t, "theta": gt[:, 2], "tip": gt[:, 3],
        "voltage": _hold(t, tv, volt[:, 1]),
        "start_rad": float(before[-1, 2]) if len(before) else float(gt[0, 2]),
        "voltage_t": tv[tv >= 0], "voltage_v": volt[tv >= 0, 1],
    }


def safe_episodes(data: dict, diag_events, t0_ns: int) -> dict:
    """How often the controller fell back to 0 V during the record, and why (from its diagnostics)."""
    volt = data["volt"]
    after = volt[volt[:, 0] >= t0_ns]
    zeros = after[:, 1] == 0.0
    reasons: dict[str, int] = {}
    for recv_ns, name, _level, _message, values in diag_events:
        if recv_ns >= t0_ns and name.endswith("controller") and values.get("state") == "safe":
            reasons[values.get("reason", "")] = reasons.get(values.get("reason", ""), 0) + 1
    starts = int(np.sum(np.diff(zeros.astype(int)) == 1) + (1 if zeros.size and zeros[0] else 0))
    return {"zero_commands": int(zeros.sum()), "commands": int(after.shape[0]), "episodes": starts,
            "reasons_in_diagnostics": reasons}


def recorder_latency(data: dict) -> dict:
    """Cross-check at the recorder: command arrival minus the stamp of the latest encoder sample seen before it.

    The recorder receives both messages over DDS as the controller does, so this includes one extra delivery
    (sample to recorder) compared with the controller's own figure; it is an upper estimate.
    """
    enc, volt = data["enc"], data["volt"]
    if len(enc) < 2 or len(volt) < 2:
        return {}
    enc = enc[np.argsort(enc[:, 1])]
    idx = np.searchsorted(enc[:, 1], volt[:, 0], side="right") - 1
    ok = idx >= 0
    lat_ms = (volt[ok, 0] - enc[idx[ok], 0]) * 1e-6
    span_s = (volt[-1, 0] - volt[0, 0]) * 1e-9
    gaps_ms = np.diff(volt[:, 0]) * 1e-6
    enc_gaps = np.diff(np.sort(enc[:, 0])) * 1e-6
    return {
        "latency_median_ms": float(np.median(lat_ms)), "latency_p95_ms": float(np.percentile(lat_ms, 95)),
        "latency_max_ms": float(np.max(lat_ms)),
        "command_rate_hz": float((len(volt) - 1) / span_s) if span_s > 0 else math.nan,
        "encoder_rate_hz": float(1e3 / np.mean(enc_gaps)) if len(enc_gaps) else math.nan,
        "command_interval_std_ms": float(np.std(gaps_ms)), "command_interval_p99_ms": float(np.percentile(gaps_ms, 99)),
    }


METRIC_KEYS = ("rise_time_s", "settling_time_s", "overshoot_percent", "final_error_rad", "residual_tip_vibration_m",
               "peak_voltage_v")


def agreement_tolerance(config, gain_si, offline, offline_camera_rate, reference_rad, rate_hz, latency_s, traj) -> dict:
    """Per-metric bound on |emulated - offline|, from what the emulated loop has and the ideal sampled loop lacks.

    * w is sampled by a camera at ``camera.rate_hz`` and arrives ``latency_s`` + tracking + transport late: its
      effect is estimated by the offline loop run at the camera rate (``offline_camera_rate``), doubled to cover a
      delay of the same order as the camera period;
    * theta is quantised to encoder counts q = 2 pi / counts: a level crossing moves by q / |dtheta/dt| there;
    * the step's time origin is known to about two control periods plus the sensor-to-command latency;
    * the tracker's noise, sigma_w = noise / (gain of the tracker) ~ (metres per pixel) * 0.02 px, drives K_w sigma_w;
    * a relative floor for wall-clock jitter of the emulator's step (2 % of each figure).
    """
    t, theta = traj.t, traj.theta
    q = 2 * math.pi / config.encoder.counts_per_rev if config.encoder else 0.0
    cam = config.camera
    metres_per_px = marker_distance_m(config) / cam.focal_length_px if cam else 0.0
    sigma_w = 0.02 * metres_per_px  # sub-pixel tracker error at the rig's noise (bench/bench_tracker.py: 0.018 px)
    dt_origin = 2.0 / rate_hz + latency_s
    slope = np.abs(np.gradient(theta, t))

    def shift_at(time_s):  # time shift of a crossing of theta at time_s by one count
        if not math.isfinite(time_s) or q == 0:
            return 0.0
        return q / max(float(np.interp(time_s, t, slope)), 1e-3 * abs(reference_rad))

    off = offline.as_dict()
    cam_d = {k: abs(v - offline_camera_rate.as_dict()[k]) for k, v in off.items()}
    progress = lambda level: float(t[np.flatnonzero((theta / reference_rad) >= level)[0]]) if np.any(theta / reference_rad >= level) else math.nan  # noqa: E731
    tol = {
        "rise_time_s": 2 * cam_d["rise_time_s"] + 2 * dt_origin + shift_at(progress(0.1)) + shift_at(progress(0.9))
        + 0.02 * off["rise_time_s"],
        "settling_time_s": 2 * cam_d["settling_time_s"] + 2 * dt_origin + shift_at(off["settling_time_s"])
        + 0.02 * off["settling_time_s"],
        "overshoot_percent": 2 * cam_d["overshoot_percent"] + 100 * q / abs(reference_rad) + 0.5,
        "final_error_rad": 2 * cam_d["final_error_rad"] + q + 0.02 * abs(off["final_error_rad"]),
        "residual_tip_vibration_m": 2 * cam_d["residual_tip_vibration_m"] + 3 * sigma_w
        + 0.5 * off["residual_tip_vibration_m"],
        "peak_voltage_v": 2 * cam_d["peak_voltage_v"] + abs(gain_si[0]) * q + abs(gain_si[1]) * 3 * sigma_w
        + 0.02 * off["peak_voltage_v"],
    }
    why = (
        f"The offline loop is an ideal sampled loop at {rate_hz:g} Hz with y=[theta, w] exact and instant. The emulated "
        f"one measures w with a {cam.rate_hz if cam else 0:g} Hz camera ({(cam.latency_s if cam else 0) * 1e3:g} ms "
        f"exposure-to-image latency, then tracking and transport), theta with a {config.encoder.counts_per_rev if config.encoder else 0}"
        f"-count encoder (q = {q * 1e3:.3g} mrad), runs on wall-clock time, and knows the step's origin to "
        f"~{dt_origin * 1e3:.3g} ms. Bound per metric = 2 x (offline at {rate_hz:g} Hz vs offline at the camera rate: "
        f"the sample-and-hold effect, doubled for a delay of the same order) + the crossing shift of one encoder count "
        f"(q / |dtheta/dt| at that crossing) + 2 x the origin uncertainty (times) + 3 sigma of the tracker's noise "
        f"({sigma_w * 1e6:.3g} um) through K_w (tip, voltage) + a 2 % floor for timing jitter. The settling time has the "
        f"widest bound: the 2 % band is crossed on a slow tail where one count moves the crossing most."
    )
    return {"tolerance": tol, "why": why, "encoder_quantum_rad": q, "origin_uncertainty_s": dt_origin,
            "tracker_noise_m": sigma_w}


def compare(emulated: dict, offline: dict, tolerance: dict) -> dict:
    rows = {}
    for k in METRIC_KEYS:
        e, o, tol = emulated[k], offline[k], tolerance[k]
        diff = e - o
        ok = (math.isnan(e) and math.isnan(o)) or (math.isfinite(diff) and abs(diff) <= tol)
        rows[k] = {"emulated": e, "offline": o, "difference": diff, "tolerance": tol, "agrees": bool(ok)}
    return rows


def save_recording(out_dir: Path, data: dict, traj: dict, t0_ns: int) -> dict:
    npz = out_dir / "recording.npz"
    np.savez_compressed(npz, t0_ns=t0_ns, ground_truth=data["gt"], encoder=data["enc"], tip=data["tip"],
                        voltage=data["volt"],
                        columns=np.array(["gt: stamp_ns recv_ns theta tip theta_dot tip_dot", "enc: stamp_ns recv_ns theta",
                                          "tip: stamp_ns recv_ns w", "voltage: recv_ns v"]))
    csv = out_dir / "step_response.csv"
    np.savetxt(csv, np.column_stack((traj["t"], traj["theta"], traj["tip"], traj["voltage"])), delimiter=",",
               header="t_s,theta_rad,tip_m,voltage_v", comments="", fmt="%.9g")
    return {"npz": str(npz), "csv": str(csv)}


def plot(path: Path, traj: dict, offline, step_rad: float, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    series = (("theta [rad]", traj["theta"], offline.theta), ("tip w [mm]", traj["tip"] * 1e3, offline.tip * 1e3))
    for ax, (label, emu, off) in zip(axes, series):
        ax.plot(offline.t, off, "k--", lw=1.2, label="offline (ideal sampled loop)")
        ax.plot(traj["t"], emu, "C0", lw=1.0, label="emulated rig (4 processes)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].axhline(step_rad, color="grey", lw=0.6)
    axes[2].step(offline.t, offline.voltage, "k--", where="post", lw=1.2, label="offline")
    axes[2].step(traj["voltage_t"], traj["voltage_v"], "C1", where="post", lw=1.0, label="emulated commands")
    axes[2].set_ylabel("voltage [V]")
    axes[2].set_xlabel("time since the step [s]")
    axes[2].grid(alpha=0.3)
    axes[0].legend(loc="lower right")
    axes[2].legend(loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def design_from(config_name: str, out_path: Path):
    """Co-design with the config's design settings and write the design record (atomically)."""
    from . import codesign
    from .parameters import resolve_config

    config = resolve_config(config_name)
    result = codesign.codesign(config)
    record = design_record.record(config, result, config_source=str(config_name))
    design_record.write_json_atomic(out_path, record)
    return record


def run(config_path="rig", step_rad: float = 0.5, duration_s: float = 12.0, out_dir="results/rig", install_dir=None,
        control_rate_hz: float = 200.0, design_file=None) -> dict:
    """Design (unless ``design_file``), run the emulated rig, apply the step, compare with offline; summary.json.

    ``install_dir``: a colcon install whose executables to run (default $FLEXARM_INSTALL_DIR; none: from source).
    """
    from . import arm_model, design_record, simulation
    from .parameters import resolve_config

    started = time.time()
    install_dir = default_install_dir(install_dir)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    config = resolve_config(str(config_path))
    if design_file is None:
        design_file = out_dir / "design.json"
        design_from(str(config_path), design_file)
    design = design_record.load(design_file)
    gain_si = np.asarray(design["gain_si"], dtype=float)
    settings = RigSettings(config=str(config_path), design_file=str(design_file), control_rate_hz=control_rate_hz,
                           install_dir=install_dir)
    with Rig(settings, out_dir) as rig:
        status = rig.wait_running()
        data, t0 = rig.record(duration_s, setpoint_rad=step_rad)
        with rig.recorder.lock:
            status = dict(rig.recorder.controller or status)
        safe = safe_episodes(data, rig.recorder.diag_events, t0)
        commands = [c.cmd for c in rig.children.values()]
        domain = rig.domain_id
    stop_report = rig.stop_report

    traj = emulated_trajectory(data, t0)
    emu = simulation.step_metrics(traj["t"], traj["theta"], traj["tip"], traj["voltage"], step_rad, traj["start_rad"])
    emu = {**emu.as_dict(), "peak_voltage_v": float(np.max(np.abs(traj["voltage_v"]))) if len(traj["voltage_v"]) else 0.0}
    d = config.design
    model = arm_model.build(config, n=d.n_segments, discretization=d.discretization, widths=design["widths"])
    offline_traj = simulation.simulate_step(model, gain_si, step_rad, duration_s, control_rate_hz, config.motor.max_voltage_v)
    offline = simulation.step_metrics(offline_traj.t, offline_traj.theta, offline_traj.tip, offline_traj.voltage, step_rad)
    cam_rate = config.camera.rate_hz if config.camera else control_rate_hz
    offline_cam_traj = simulation.simulate_step(model, gain_si, step_rad, duration_s, cam_rate, config.motor.max_voltage_v)
    offline_cam = simulation.step_metrics(offline_cam_traj.t, offline_cam_traj.theta, offline_cam_traj.tip,
                                          offline_cam_traj.voltage, step_rad)
    cross = recorder_latency(data)
    ctrl_latency_ms = _float(status.get("latency_median_ms"))
    latency_s = (ctrl_latency_ms if ctrl_latency_ms is not None else cross.get("latency_median_ms", 0.0)) * 1e-3
    agreement = agreement_tolerance(config, gain_si, offline, offline_cam, step_rad, control_rate_hz, latency_s,
                                    offline_traj)
    rows = compare(emu, offline.as_dict(), agreement["tolerance"])
    files = save_recording(out_dir, data, traj, t0)
    files["plot"] = str(plot(out_dir / "step_response.png", traj, offline_traj, step_rad,
                             f"{step_rad:g} rad hub step: emulated rig vs offline, {control_rate_hz:g} Hz"))
    files["design"] = str(design_file)
    files["logs"] = str(out_dir / "logs")
    summary = {
        "format": "flexarm_ros/rig-summary/1",
        "config": str(config_path),
        "step_rad": step_rad,
        "duration_s": duration_s,
        "control_rate_hz_nominal": control_rate_hz,
        "ros_domain_id": domain,
        "install_dir": str(install_dir) if install_dir else None,
        "commands": commands,
        "gain_si": gain_si.tolist(),
        "emulated": emu,
        "offline": offline.as_dict(),
        "difference": {k: r["difference"] for k, r in rows.items()},
        "tolerance": {k: r["tolerance"] for k, r in rows.items()},
        "agreement": rows,
        "agreement_why": agreement["why"],
        "agrees_with_offline": all(r["agrees"] for r in rows.values()),
        "achieved_control_rate_hz": _float(status.get("control_rate_hz")),
        "latency_median_ms": ctrl_latency_ms,
        "latency_p95_ms": _float(status.get("latency_p95_ms")),
        "controller_diagnostics": status,
        "recorder_cross_check": cross,
        "safe_state_during_record": safe,
        "samples": {k: int(len(v)) for k, v in data.items()},
        "shutdown": stop_report,
        "files": files,
        "wall_time_s": time.time() - started,
    }
    summary = design_record.plain(summary, nonfinite_as_null=True)  # null: not reached within the record
    design_record.write_json_atomic(out_dir / "summary.json", summary)
    return summary


def report(summary: dict) -> str:
    def fmt(v, scale=1.0, unit=""):
        return "n/a" if v is None else f"{v * scale:.4g}{unit}"

    lines = [f"hub step {summary['step_rad']} rad, {summary['duration_s']} s, control at "
             f"{summary['control_rate_hz_nominal']:g} Hz nominal, ROS domain {summary['ros_domain_id']}",
             f"{'metric':28s} {'emulated':>12s} {'offline':>12s} {'diff':>12s} {'tolerance':>12s}  ok"]
    for k, r in summary["agreement"].items():
        lines.append(f"{k:28s} {fmt(r['emulated']):>12s} {fmt(r['offline']):>12s} {fmt(r['difference']):>12s} "
                     f"{fmt(r['tolerance']):>12s}  {'yes' if r['agrees'] else 'NO'}")
    cc = summary["recorder_cross_check"]
    lines += [
        f"achieved control rate: {fmt(summary['achieved_control_rate_hz'], unit=' Hz')} (controller), "
        f"{fmt(cc.get('command_rate_hz'), unit=' Hz')} (commands seen at the recorder)",
        f"sensor-to-command latency: median {fmt(summary['latency_median_ms'], unit=' ms')}, p95 "
        f"{fmt(summary['latency_p95_ms'], unit=' ms')} (controller); median {fmt(cc.get('latency_median_ms'), unit=' ms')} "
        f"at the recorder (upper estimate)",
        f"safe-state (0 V) commands during the record: {summary['safe_state_during_record']['zero_commands']} of "
        f"{summary['safe_state_during_record']['commands']} in {summary['safe_state_during_record']['episodes']} "
        f"episode(s) {summary['safe_state_during_record']['reasons_in_diagnostics'] or ''}",
        f"agrees with offline: {summary['agrees_with_offline']}",
        f"files: {summary['files']['plot']}, {Path(summary['files']['plot']).with_name('summary.json')}, "
        f"{summary['files']['csv']}, logs in {summary['files']['logs']}",
    ]
    return "\n".join(lines)


def stale_install(install_dir) -> str | None:
    """Why the colcon install's copy of the package is older than this source tree, or None if it is current."""
    prefix = package_prefix(install_dir)
    if prefix is None:
        return "no colcon install"
    source = Path(__file__).resolve().parent
    installed = next(prefix.glob(f"lib/python*/site-packages/{PACKAGE}"), None)
    if installed is None:
        return f"{prefix} has no {PACKAGE} module"
    for src in source.rglob("*.py"):
        copy = installed / src.relative_to(source)
        if not copy.exists() or (copy.read_bytes() != src.read_bytes()):
            return f"{copy} differs from {src} (rebuild with colcon)"
    return None


INSTALL_ENV = "FLEXARM_INSTALL_DIR"  # the colcon install dir, when the caller (Makefile, CI) names one


def default_install_dir(install_dir=None):
    return install_dir or os.environ.get(INSTALL_ENV) or None


def demo(out_dir="results/demo", config="rig", install_dir=None) -> dict:
    """The main job: design the rig's controller, run the emulated rig as four processes, step, report.

    The nodes run from the colcon install at ``install_dir`` (default $FLEXARM_INSTALL_DIR, else ./install) as
    ``ros2 run`` would, when it is there and holds this source tree's code; else as
    ``python -m flexarm_ros.nodes.<node>`` from the source.
    """
    out_dir = Path(out_dir)
    install_dir = default_install_dir(install_dir) or "install"
    design_file = out_dir / "design.json"
    record = design_from(config, design_file)
    print(f"designed {config}: gain_si = {np.round(record['gain_si'], 4).tolist()} [V/rad, V/m], J = {record['J']:.4g} "
          f"(uniform beam {record['J_uniform']:.4g}); design in {design_file}")
    why_not = stale_install(install_dir) if install_dir else "no install dir given"
    if why_not and package_prefix(install_dir) is not None:
        print(f"not using the colcon install {install_dir}: {why_not}; running the nodes from the source tree")
    summary = run(config, step_rad=0.5, duration_s=12.0, out_dir=out_dir, control_rate_hz=200.0,
                  design_file=design_file, install_dir=None if why_not else install_dir)
    print(report(summary))
    return summary
