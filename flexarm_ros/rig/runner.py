"""The rig: the four nodes as processes plus the recorder, on a domain of their own; run, demo.

No science here: orchestration. The design comes from ``codesign``, the offline
reference from ``simulation.simulate_step`` and the figures from
``simulation.step_metrics``.
"""

from __future__ import annotations

import math
import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import design_record
from .analysis import agreement_tolerance, compare, emulated_trajectory, recorder_latency, safe_episodes, save_recording
from .errors import RigError
from .processes import (Child, _signal_group, choose_domain_id, default_install_dir, node_command, package_prefix,
                        ros_environment, stale_install, start_process, stop_processes)
from .recorder import Recorder
from .report import plot, report
from .shm import ShmGuard

NODES = ("designer", "plant", "tip_tracker", "controller")  # start order: the gain is latched before the controller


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


def design_from(config_name: str, out_path: Path):
    """Co-design with the config's design settings and write the design record (atomically)."""
    from .. import codesign
    from ..parameters import resolve_config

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
    from .. import arm_model, design_record, simulation
    from ..parameters import resolve_config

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
