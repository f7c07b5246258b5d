"""plant: the rig emulator. Integrates the arm's physical model exactly and plays its encoder and camera.

Each physics step integrates x' = A x + B v exactly (zero-order hold, simulation.zoh)
over the MEASURED wall-clock time since the last step (on a 10 us grid, whose
exponentials are cached; the remainder carries over), so the emulated arm keeps
real time when the machine stalls (steps longer than ``max_step_s`` are cut to it
and counted as stalls: the arm then lags real time by the difference). The input
over a step is the one applied at its START (held, as a motor driver holds it):
the latest ``motor/voltage`` at the previous step, saturated to ``max_voltage_v``,
0 V when none came for ``command_timeout_s``; a command that arrives during a step
takes effect from the next one, never over time before it arrived. A non-finite
command is a fresh command of 0 V (and is counted).

Outputs: ``hub/joint_states`` every step (quantised to the encoder counts, stamp =
the step's time); ``plant/ground_truth`` every step; at the camera rate a frame of
the marker rendered at the true tip deflection of that instant, published
``latency_s`` (+ ``added_latency_s``) later with the capture stamp, with its
``camera/camera_info``. Fault injection: see the parameters.
"""

from __future__ import annotations

import math
from collections import deque
from functools import partial

import numpy as np
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64

from .. import vision
from ..simulation import zoh
from . import common


STEP_GRID_NS = 10_000  # physics steps are whole multiples of 10 us (ZOH cache key)
ZOH_CACHE_SIZE = 1024


class Plant(Node):
    def __init__(self, **kwargs):
        super().__init__("plant", **kwargs)
        common.single_threaded_blas()  # the per-step expm must not wait for BLAS threads
        config_file = common.declare(self, "config_file", "", "arm config (YAML path or preset name; '' = rig "
                                     "preset)", read_only=True)
        config = self._config = common.load_config(config_file)
        if config.encoder is None or config.camera is None:
            raise common.ConfigError(f"config {config_file or common.RIG_PRESET!r} needs encoder: and camera: "
                                     "sections to be emulated")
        n = common.declare(self, "n_segments", config.design.n_segments, "segments of the emulated beam",
                           read_only=True, range=(4, 128))
        discretization = common.declare(self, "discretization", config.design.discretization,
                                        "'fd' or 'fe'", read_only=True)
        design_file = common.declare(self, "design_file", "", "design record whose beam widths the emulated "
                                     "arm takes ('' = uniform beam)", read_only=True)
        rate = common.declare(self, "physics_rate_hz", 500.0, "physics step and encoder rate, Hz",
                              read_only=True, range=(10.0, 5000.0))
        self._max_step_s = common.declare(self, "max_step_s", 0.1, "a longer measured step is a stall and is "
                                          "cut to this, s", read_only=True, range=(0.001, 1.0))
        vmax = config.motor.max_voltage_v
        self._vmax = common.declare(self, "max_voltage_v", vmax, "motor voltage saturation, V", range=(0.0, vmax))
        self._command_timeout_s = common.declare(self, "command_timeout_s", 0.1, "0 V when no command came for "
                                                 "this long, s", range=(0.001, 10.0))
        seed = common.declare(self, "seed", 0, "seed of the noise generator", read_only=True, range=(0, 2**31 - 1))
        angle = common.declare(self, "initial_angle_rad", 0.0, "hub angle of the arm at rest at start, rad",
                               read_only=True, range=(-10.0, 10.0))
        self._faults = {
            "encoder_dropout": common.declare(self, "encoder_dropout", False, "fault: publish no encoder samples"),
            "camera_dropout": common.declare(self, "camera_dropout", False, "fault: publish no camera frames"),
            "encoder_frozen": common.declare(self, "encoder_frozen", False, "fault: keep publishing the last "
                                             "encoder value (fresh stamps)"),
            "added_encoder_noise_rad": common.declare(self, "added_encoder_noise_rad", 0.0, "fault: Gaussian "
                                                      "encoder noise before quantisation, rad", range=(0.0, 1.0)),
            "added_camera_noise": common.declare(self, "added_camera_noise", 0.0, "fault: extra pixel noise, grey "
                                                 "levels (adds in quadrature to camera.noise_std)",
                                                 range=(0.0, 100.0)),
            "added_latency_s": common.declare(self, "added_latency_s", 0.0, "fault: extra camera latency, s",
                                              range=(0.0, 1.0)),
        }
        self.add_post_set_parameters_callback(self._on_parameters_set)

        model = common.arm_model_for(self, config, n, discretization, design_file)
        self._A, self._B, self._C = model.physical.A, model.physical.B[:, 0], model.physical.C
        m = self._A.shape[0] // 2
        self._C_pos, self._m = self._C[:, :m], m  # velocities of the outputs: C_pos @ x[m:]
        self._x = angle * model.state_scale * model.rigid_rotation_state()
        self._zoh_cache: dict[int, tuple] = {}

        self._count_rad = 2 * math.pi / config.encoder.counts_per_rev
        cam = config.camera
        self._camera = vision.CameraModel.from_config(cam, vision.marker_distance_m(config))
        self._camera_period_ns = int(round(1e9 / cam.rate_hz))
        self._camera_latency_s = cam.latency_s
        self._rng = np.random.default_rng(seed)
        self._info = self._camera_info()
        self._frames = deque()  # (due_ns, stamp msg, image msg)

        self._voltage = 0.0
        self._command_ns = None
        self._applied_v = 0.0  # the input held over the current step (taken at its start)
        self._nonfinite_commands = 0
        self._stalls = 0
        self._steps = 0
        self._longest_step_s = 0.0
        self._frames_published = 0
        self._frozen_theta = None

        self._encoder_pub = self.create_publisher(JointState, "hub/joint_states", common.SENSOR_QOS)
        self._truth_pub = self.create_publisher(JointState, "plant/ground_truth", common.SENSOR_QOS)
        self._image_pub = self.create_publisher(Image, "camera/image_raw", common.SENSOR_QOS)
        self._info_pub = self.create_publisher(CameraInfo, "camera/camera_info", common.SENSOR_QOS)
        self.create_subscription(Float64, "motor/voltage", self._on_voltage, common.COMMAND_QOS)
        self._encoder_msg = JointState(name=["hub"], position=[0.0])
        self._truth_msg = JointState(name=["hub", "tip"], position=[0.0, 0.0], velocity=[0.0, 0.0])
        self._last_ns = self._next_frame_ns = None
        self._timer = self.create_timer(1.0 / rate, self._step)
        self._diagnostics = common.Diagnostics(self, self._report)
        self.get_logger().info(
            f"emulating {config_file or common.RIG_PRESET} ({discretization}, n={n}"
            f"{', widths of ' + design_file if design_file else ', uniform beam'}) at {rate:g} Hz")

    # ------------------------------------------------------------------ inputs

    def _on_voltage(self, msg: Float64):
        if math.isfinite(msg.data):
            self._voltage = msg.data
        else:  # a broken command stops the motor: never keep driving on the previous one
            self._voltage = 0.0
            self._nonfinite_commands += 1
            self.get_logger().warning(f"non-finite motor/voltage {msg.data}: 0 V", throttle_duration_sec=5.0)
        self._command_ns = self.get_clock().now().nanoseconds

    def _on_parameters_set(self, parameters):
        for p in parameters:
            if p.name in self._faults:
                self._faults[p.name] = p.value
                self.get_logger().warning(f"fault injection: {p.name} = {p.value}")
            elif p.name == "max_voltage_v":
                self._vmax = p.value
            elif p.name == "command_timeout_s":
                self._command_timeout_s = p.value
        if not self._faults["encoder_frozen"]:
            self._frozen_theta = None

    # ------------------------------------------------------------------ physics

    def _input_v(self, now_ns: int) -> float:
        if self._command_ns is None or now_ns - self._command_ns > self._command_timeout_s * 1e9:
            return 0.0
        return min(max(self._voltage, -self._vmax), self._vmax)

    def _discretised(self, ticks: int):
        """The exact ZOH over ``ticks`` * STEP_GRID_NS, cached: a matrix exponential costs 0.3-3 ms here,
        and measured steps fall on a few hundred grid values, so after a second the cache answers all."""
        cached = self._zoh_cache.get(ticks)
        if cached is None:
            ad, bd = zoh(self._A, self._B[:, None], ticks * STEP_GRID_NS * 1e-9)
            cached = (ad, bd[:, 0])
            if len(self._zoh_cache) >= ZOH_CACHE_SIZE:
                self._zoh_cache.pop(next(iter(self._zoh_cache)))
            self._zoh_cache[ticks] = cached
        return cached

    def _step(self):
        now = self.get_clock().now()
        now_ns = now.nanoseconds
        if self._last_ns is None:  # the first tick starts the clock (construction may be long before spinning)
            self._last_ns = self._next_frame_ns = now_ns
            return
        ticks = (now_ns - self._last_ns) // STEP_GRID_NS  # the measured step, on a 10 us grid
        if ticks <= 0:
            return
        dt = ticks * STEP_GRID_NS * 1e-9
        self._last_ns += ticks * STEP_GRID_NS  # the remainder carries to the next step: no drift
        self._longest_step_s = max(self._longest_step_s, dt)
        if dt > self._max_step_s:
            self._stalls += 1
            self.get_logger().warning(f"stall: step of {dt:.3f} s cut to max_step_s {self._max_step_s} s",
                                      throttle_duration_sec=5.0)
            ticks = int(self._max_step_s * 1e9) // STEP_GRID_NS
            self._last_ns = now_ns
        ad, bd = self._discretised(ticks)
        self._x = ad @ self._x + bd * self._applied_v  # held since the step's start
        self._applied_v = self._input_v(now_ns)  # the latest command, for the next step
        self._steps += 1
        theta, w = self._C @ self._x
        stamp = Time(nanoseconds=self._last_ns, clock_type=now.clock_type).to_msg()  # the instant x refers to
        self._publish_encoder(theta, stamp)
        truth = self._truth_msg
        truth.header.stamp = stamp
        truth.position = [float(theta), float(w)]
        truth.velocity = (self._C_pos @ self._x[self._m:]).tolist()
        self._truth_pub.publish(truth)
        if now_ns >= self._next_frame_ns:
            self._capture(now_ns, stamp, float(w))
        while self._frames and self._frames[0][0] <= now_ns:
            _, image, info = self._frames.popleft()
            self._image_pub.publish(image)
            self._info_pub.publish(info)
            self._frames_published += 1

    def _publish_encoder(self, theta: float, stamp):
        if self._faults["encoder_dropout"]:
            return
        if self._faults["encoder_frozen"] and self._frozen_theta is not None:
            value = self._frozen_theta
        else:
            noise = self._faults["added_encoder_noise_rad"]
            if noise > 0:
                theta = theta + noise * self._rng.standard_normal()
            value = round(theta / self._count_rad) * self._count_rad
            self._frozen_theta = value
        self._encoder_msg.header.stamp = stamp
        self._encoder_msg.position = [value]
        self._encoder_pub.publish(self._encoder_msg)

    def _capture(self, now_ns: int, stamp, w: float):
        self._next_frame_ns += self._camera_period_ns
        if self._next_frame_ns <= now_ns:  # fell behind (a stall): resynchronise rather than burst
            self._next_frame_ns = now_ns + self._camera_period_ns
        if self._faults["camera_dropout"]:
            return
        noise = math.hypot(self._config.camera.noise_std, self._faults["added_camera_noise"])
        frame = vision.render_marker(self._camera, w, noise, self._rng)
        image = Image(height=frame.shape[0], width=frame.shape[1], encoding="mono8", is_bigendian=0,
                      step=frame.shape[1])
        image.header.stamp = stamp
        image.header.frame_id = "camera"
        image.data = frame.tobytes()
        info = CameraInfo()
        info.header = image.header
        info.height, info.width, info.distortion_model = self._info.height, self._info.width, "plumb_bob"
        info.d, info.k, info.r, info.p = self._info.d, self._info.k, self._info.r, self._info.p
        latency_s = self._camera_latency_s + self._faults["added_latency_s"]
        self._frames.append((now_ns + int(latency_s * 1e9), image, info))

    def _camera_info(self) -> CameraInfo:
        cam = self._camera
        f, cx, cy = cam.focal_length_px, cam.cx_px, cam.cy_px
        info = CameraInfo(height=cam.height_px, width=cam.width_px, distortion_model="plumb_bob")
        info.d = [0.0] * 5
        info.k = [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0]
        info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        info.p = [f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
        return info

    # ------------------------------------------------------------------ diagnostics

    def _report(self):
        now_ns = self.get_clock().now().nanoseconds
        commanded = self._command_ns is not None and now_ns - self._command_ns <= self._command_timeout_s * 1e9
        values = {
            "steps": self._steps,
            "stalls": self._stalls,
            "longest_step_ms": self._longest_step_s * 1e3,
            "frames": self._frames_published,
            "voltage_v": self._applied_v,
            "commanded": commanded,
            "nonfinite_commands": self._nonfinite_commands,
            **{k: v for k, v in self._faults.items()},
        }
        faults = [k for k, v in self._faults.items() if v]
        if faults:
            return common.WARN, "fault injection: " + ", ".join(faults), values
        return common.OK, "emulating" if commanded else "emulating, no command (0 V)", values


main = partial(common.run, Plant)  # console script entry point: main(args=None) -> exit code


if __name__ == "__main__":
    raise SystemExit(main())
