"""The ``flexarm`` command: model, design, reproduce, rig, demo.

``model --json`` and ``design --json`` print one JSON object each: a contract
other tools script against (see README). Bad arguments or configs exit
non-zero with one line on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from . import arm_model, codesign, design, design_record, sweep_spec
from .discretization import ModelError
from .parameters import ConfigError, resolve_config
from .rig.errors import RigError


class UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, not argparse's usage block
        raise UsageError(message)


def _widths(text: str) -> np.ndarray:
    try:
        return np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise argparse.ArgumentTypeError(f"widths must be comma-separated numbers, got {text!r}") from None


def _feedback(text: str) -> tuple[str, ...]:
    try:
        return arm_model.parse_outputs(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _config(args):
    config = resolve_config(args.config)
    changes = {}
    if getattr(args, "n", None) is not None:
        changes["n_segments"] = args.n
    if getattr(args, "discretization", None):
        changes["discretization"] = args.discretization
    if getattr(args, "feedback", None):
        changes["feedback"] = args.feedback
    if getattr(args, "q_scale", None) is not None:
        changes["q_scale"] = args.q_scale
    return config.with_design(**changes) if changes else config


def _print(obj, as_json: bool):
    if as_json:
        print(json.dumps(design_record.plain(obj)))
    else:
        for key, value in obj.items():
            if key not in ("A", "B", "C", "Q", "R", "X", "history"):
                print(f"{key}: {design_record.plain(value)}")


def cmd_model(args) -> int:
    config = _config(args)
    d = config.design
    model = arm_model.build(config, n=d.n_segments, discretization=d.discretization, widths=args.widths)
    consts = model.consts.as_dict()
    out = {
        "n": model.n,
        "discretization": model.discretization,
        "constants": consts,
        "frequencies": model.frequencies,
        "frequencies_hz": model.frequencies_hz,
        "A": model.dimensionless.A,
        "B": model.dimensionless.B,
        "C": model.dimensionless.C,
    }
    _print(out, args.json)
    return 0


def cmd_design(args) -> int:
    config = _config(args)
    result = codesign.codesign(config, shape=args.shape, seed=args.seed)
    rec = design_record.record(config, result, config_source=args.config)
    if args.order:
        rec = _with_compensator(rec, config, result, args)
    if args.out:
        design_record.write_json_atomic(args.out, rec)
    problem = result.solution.problem
    out = {
        "J": rec["J"],
        "J_uniform": rec["J_uniform"],
        "outputs": rec["outputs"],
        "gain": rec["gain"],
        "gain_si": rec["gain_si"],
        "gain_si_units": rec["gain_si_units"],
        "widths": rec["widths"],
        "evaluations": rec["evaluations"],
        "seconds": rec["seconds"],
        "residual": rec["residual"],
        "shape": args.shape,
        "seed": args.seed,
        "A": problem.A,
        "B": problem.B,
        "C": problem.C,
        "Q": problem.Q,
        "R": problem.R,
        "X": problem.X,
    }
    if "compensator" in rec:
        out["compensator"] = rec["compensator"]
    if args.out:
        out["design_file"] = args.out
    _print(out, args.json)
    return 0


def _with_compensator(rec: dict, config, result, args) -> dict:
    """The record with an order-k compensator designed on its beam (Bryson limits from the options), checked."""
    from . import compensator
    from .weights import BrysonLimits

    limits = BrysonLimits(args.hub_error_rad, args.tip_deflection_m, args.voltage_v)
    return compensator.record_with_compensator(rec, config, result.solution.model, args.order, limits, args.rate)


def cmd_record(args) -> int:
    """The bag_recorder node on the live rig's graph (the caller's ROS environment, as ``ros2 bag record``)."""
    from .nodes import bag_recorder

    return bag_recorder.main(["bag_recorder", "--ros-args", "-p", f"bag_dir:={args.out}",
                              "-p", f"images:={'true' if args.images else 'false'}"])


def cmd_reproduce(args) -> int:
    from . import reproduction

    reproduction.main(out_dir=args.out, workers=args.workers, scheduler=args.scheduler)
    return 0


def cmd_sweep(args) -> int:
    """Designs over a grid of settings (``sweep``): OUT/sweep.csv, OUT/sweep.json, OUT/sweep.png."""
    import time

    from . import parallel, sweep, sweep_spec

    base = resolve_config(args.config)
    grid, points = sweep_spec.load_spec(args.spec) if args.spec else ({}, [])
    if set(grid) & set(args.grid_items):
        raise sweep_spec.SweepSpecError(f"grid keys given both in {args.spec} and --grid: "
                                        f"{sorted(set(grid) & set(args.grid_items))}")
    points = sweep_spec.points_of({**grid, **args.grid_items}, points)
    for point in points:  # every point validated before anything runs or is written
        sweep_spec.case_of(base, point)
    move = sweep.Move(args.step, args.duration, args.rate, args.noise_seed)
    start = time.perf_counter()
    with parallel.Engine(workers=args.workers, scheduler=args.scheduler) as engine:
        rows = sweep.run_sweep(base, points, engine, move)
        ran_on = engine.description
    wall_s = time.perf_counter() - start
    about = {"config_source": args.config, "config": base.model_dump(mode="json"), "move": vars(move),
             "points": len(rows), "engine": ran_on, "wall_s": wall_s}
    written = sweep.write_outputs(rows, args.out, about)
    failed = sum(bool(row["error"]) for row in rows)
    print(f"{len(rows)} designs ({failed} failed, {sum(row['pareto'] for row in rows)} on the Pareto front) in "
          f"{wall_s:.1f} s on {ran_on}: {', '.join(str(p) for p in written)}")
    return 0


def cmd_rig(args) -> int:
    from . import rig

    summary = rig.run(args.config, step_rad=args.step, duration_s=args.duration, out_dir=args.out,
                      install_dir=args.install_dir, control_rate_hz=args.rate, design_file=args.design_file,
                      clock=args.clock, bag=not args.no_bag, bag_images=args.bag_images, plant_config=args.plant_config)
    _print(summary, args.json)
    return 0


def cmd_demo(args) -> int:
    from . import rig

    rig.demo(out_dir=args.out, config=args.config, clock=args.clock)
    return 0


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="flexarm", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def clock_option(sp):
        sp.add_argument("--clock", choices=("sim", "wall"), default="sim",
                        help="sim: lockstep simulated time, the plant owns /clock (deterministic; default); "
                             "wall: real time, as a hardware-in-the-loop rig runs")

    def common(sp, design_options: bool):
        sp.add_argument("--config", default="rig", help="config file, or preset name (rig, paper)")
        sp.add_argument("--n", type=int, help="number of beam segments")
        sp.add_argument("--discretization", choices=sorted(arm_model.DISCRETIZATIONS))
        sp.add_argument("--json", action="store_true", help="print one JSON object")
        if design_options:
            sp.add_argument("--feedback", type=_feedback, help="theta or theta,tip")
            sp.add_argument("--q-scale", type=float, dest="q_scale", help="Q = q_scale * weight")

    m = sub.add_parser("model", help="the state-space model and its natural frequencies")
    common(m, design_options=False)
    m.add_argument("--widths", type=_widths, help="segment widths relative to nominal, hub first")
    m.set_defaults(run=cmd_model)

    d = sub.add_parser("design", help="co-design beam shape and output-feedback gain")
    common(d, design_options=True)
    d.add_argument("--shape", choices=codesign.OPTIMIZERS, default="gradient")
    d.add_argument("--seed", type=int, default=0, help="seed of the IHR search")
    d.add_argument("--out", help="write the design record (JSON, atomically) here")
    d.add_argument("--order", type=int, default=0, choices=range(0, 5),
                   help="also a fixed-order compensator of this many states for the designed beam (0: static only)")
    d.add_argument("--hub-error-rad", type=float, default=0.05, dest="hub_error_rad",
                   help="compensator's Bryson limit on the hub error [rad]")
    d.add_argument("--tip-deflection-m", type=float, default=0.2, dest="tip_deflection_m",
                   help="compensator's Bryson limit on the tip deflection [m]")
    d.add_argument("--voltage-v", type=float, default=12.0, dest="voltage_v",
                   help="compensator's Bryson limit on the voltage [V]")
    d.add_argument("--rate", type=float, default=200.0, help="control rate the compensator is discrete at [Hz]")
    d.set_defaults(run=cmd_design)

    def engine_options(sp):
        sp.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
        sp.add_argument("--scheduler", help="run on this Dask distributed scheduler instead, e.g. tcp://HOST:8786")

    r = sub.add_parser("reproduce", help="regenerate docs/reproduction.md and its figures")
    r.add_argument("--out", default="docs")
    engine_options(r)
    r.set_defaults(run=cmd_reproduce)

    w = sub.add_parser("sweep", help="independent designs over a grid of settings: a table, a figure, the Pareto "
                                     "front in settling time, peak voltage and beam mass")
    w.add_argument("--config", default="rig", help="the base config (file or preset) the points change")
    w.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a setting and its values; repeated: the Cartesian product (keys: "
                        + ", ".join(sweep_spec.SETTINGS) + ")")
    w.add_argument("--spec", help="a YAML file with grid: {KEY: [values]} and/or points: [{KEY: value}, ...]")
    w.add_argument("--out", default="results/sweep", help="directory of sweep.csv, sweep.json, sweep.png")
    w.add_argument("--step", type=float, default=0.5, help="hub step every design is moved by [rad]")
    w.add_argument("--duration", type=float, default=12.0, help="length of the move [s]")
    w.add_argument("--rate", type=float, default=200.0, help="control rate [Hz]")
    w.add_argument("--noise-seed", type=int, default=0, dest="noise_seed", help="seed of the sensors' noise")
    engine_options(w)
    w.set_defaults(run=cmd_sweep)

    b = sub.add_parser("record", help="record the rig's topics (a live rig's drivers, or the emulator) into a "
                                      "rosbag2 (MCAP) until Ctrl-C")
    b.add_argument("--out", required=True, help="the bag directory to create")
    b.add_argument("--images", action="store_true", help="also the camera's images (about 300 kB a frame)")
    b.set_defaults(run=cmd_record)

    g = sub.add_parser("rig", help="run the emulated rig as separate processes and report a hub step")
    g.add_argument("--config", default="rig")
    g.add_argument("--step", type=float, default=0.5, help="hub step [rad]")
    g.add_argument("--duration", type=float, default=12.0, help="record length [s]")
    g.add_argument("--rate", type=float, default=200.0, help="encoder/control rate [Hz]")
    g.add_argument("--out", default="results/rig")
    g.add_argument("--design-file", dest="design_file", help="use this design record instead of designing")
    g.add_argument("--install-dir", dest="install_dir", help="colcon install dir whose executables to run")
    g.add_argument("--json", action="store_true")
    g.add_argument("--plant-config", dest="plant_config", help="the arm the plant emulates, if not --config's (which "
                   "the designer and the controller assume): a mismatch run")
    g.add_argument("--no-bag", action="store_true", dest="no_bag", help="do not record OUT/bag (rosbag2, MCAP)")
    g.add_argument("--bag-images", action="store_true", dest="bag_images", help="record the camera's images too")
    clock_option(g)
    g.set_defaults(run=cmd_rig)

    e = sub.add_parser("demo", help="the main job: design, run the emulated closed loop, report")
    e.add_argument("--config", default="rig")
    e.add_argument("--out", default="results/demo")
    clock_option(e)
    e.set_defaults(run=cmd_demo)
    return p


def main(argv=None) -> int:
    try:
        args = parser().parse_args(argv)
        if args.command == "sweep":
            args.grid_items = sweep_spec.parse_grid(args.grid)
        if getattr(args, "workers", None) is not None and args.workers < 1:
            raise UsageError(f"--workers must be at least 1, got {args.workers}")
        return args.run(args)
    except UsageError as err:
        print(f"flexarm: usage error: {err} (see flexarm --help)", file=sys.stderr)
        return 2
    except (ConfigError, ModelError, design.DesignError, design_record.DesignFileError, ValueError, OSError) as err:
        print(f"flexarm: error: {err}", file=sys.stderr)
        return 1
    except RigError as err:  # a node's log tail may follow the message: one line, its parts joined
        print("flexarm: rig error: " + " | ".join(line.strip() for line in str(err).splitlines() if line.strip()),
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
