"""Regenerate docs/reproduction.md and its figures from the code: the paper's Tables 2-5 and Figs 1-10.

Run as ``flexarm reproduce`` or ``python -m flexarm_ros.reproduction [out_dir]``.
Every number in the report is computed here; the only numbers typed in are
the paper's own (Table 1 inputs, the printed dimensionless constants and the
printed Tables 2-5), which form the reference column. They are kept as the
printed text (``Printed``) and quoted with exactly the paper's digits.
"""

from __future__ import annotations

import datetime as _dt
import math
import sys
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import arm_model, codesign, design, dimensionless, simulation
from .discretization import ModelError
from .parameters import ArmConfig, preset

# --- The paper's printed data (reference column) ---------------------------------------------

class Printed(float):
    """A number the paper prints: a float for arithmetic that renders as the paper's own text.

    str(), repr() and format(x, "") give exactly the printed digits (trailing zeros included, e.g.
    "2540.470"); any explicit format spec formats the value as a plain float. Arithmetic returns
    plain floats, so derived numbers are never mistaken for printed ones.
    """

    text: str

    def __new__(cls, text: str):
        obj = super().__new__(cls, text)
        obj.text = text
        return obj

    def __str__(self) -> str:
        return self.text

    __repr__ = __str__

    def __format__(self, spec: str) -> str:
        return self.text if spec == "" else float(self).__format__(spec)


P = Printed
TABLE1 = {  # Table 1, SI as printed (E printed in "kg/m^2"; "2.713e + 3" etc. without the spaces)
    "M0": P("0.5"), "D0": P("0.44"), "B": P("1.587e-3"), "L": P("1.098"), "a_c": P("0.035"), "rho": P("0.4436"),
    "I_h": P("0.0174"), "gamma": P("2.713e+3"), "J_p": P("1.5e-4"), "M_p": P("0.2"), "E": P("6.63e+9"),
    "H": P("0.103"),
}
PRINTED_CONSTANTS = {"eta": P("0.022"), "kappa": P("0.000214"), "zeta": P("0.035"), "c": P("1.09")}  # section 7
PRINTED_WIDTH_LIMITS = {"max": P("0.003175"), "min": P("0.003965")}  # "H_max = 2*H", "H_min = H/4"

THETA, BOTH = ("theta",), ("theta", "tip")
FEEDBACK_LABEL = {THETA: "{θ}", BOTH: "{θ, z_n−θ}"}
# (feedback, n, Q) -> (uniform J, optimal J, uniform gain, optimal gain); Tables 2-5, digits exactly as printed.
# Tables 4-5 do not state n; Figs 7-8 (the Q = 50 shapes) are n = 4, so n = 4 is assumed.
_PAPER_TEXT = {
    (THETA, 4, 100.0): ("65704", "45957", ("3.674",), ("3.686",)),
    (THETA, 6, 100.0): ("65704", "45964", ("3.674",), ("3.677",)),
    (THETA, 12, 100.0): ("65704", "45956", ("3.674",), ("3.675",)),
    (BOTH, 4, 100.0): ("65424", "45862", ("2.7599", "-422.398"), ("2.498", "-337.071")),
    (BOTH, 6, 100.0): ("65426", "45865", ("2.7599", "-422.398"), ("2.539", "-380.396")),
    (BOTH, 12, 100.0): ("65423", "45863", ("2.7599", "-422.398"), ("2.423", "-378.554")),
    (THETA, 4, 50.0): ("2611.373", "2540.470", ("2.7599",), ("2.7303",)),
    (BOTH, 4, 50.0): ("2174.499", "2098.374", ("2.279", "-395.458"), ("2.096", "-335.370")),
    (THETA, 4, 10.0): ("679.856", "663.834", ("1.659",), ("1.653",)),
    (BOTH, 4, 10.0): ("630.266", "621.442", ("1.604", "-167.576"), ("1.386", "-166.142")),
}
PAPER = {case: (P(ju), P(jo), tuple(map(P, ku)), tuple(map(P, ko)))
         for case, (ju, jo, ku, ko) in _PAPER_TEXT.items()}


def printed_gain(gain) -> str:
    """A printed gain as the paper prints it: "3.674" or "(2.7599, -422.398)"."""
    return str(gain[0]) if len(gain) == 1 else "(" + ", ".join(map(str, gain)) + ")"


def paper_cells(case) -> tuple[str, str, str, str]:
    """The 'paper' cells of one case in Tables 2-5: (J uniform, J optimal, gain uniform, gain optimal)."""
    j_u, j_o, k_u, k_o = PAPER[case]
    return str(j_u), str(j_o), printed_gain(k_u), printed_gain(k_o)


TABLE23_CASES = [(fb, n, 100.0) for fb in (THETA, BOTH) for n in (4, 6, 12)]
TABLE45_CASES = [(fb, 4, q) for q in (50.0, 10.0) for fb in (THETA, BOTH)]

READINGS = {
    "A": {"initial_state": "paper", "state_weight": "full"},
    "B": {"initial_state": "rigid", "state_weight": "elastic"},
}
DAMPING = 0.01  # our addition: 1 % modal structural damping on the paper's plant
GRADIENT_OPTIONS = {"tol": 1e-13}  # see _solve: the default ftol stops SLSQP at the uniform beam on flat J
IHR_OPTIONS = {"seed": 0, "max_evaluations": 600}
STEP_RAD = 1.0


# --- Readings of the setup ----------------------------------------------------------------------

def table1_constants(t: dict = TABLE1) -> dict:
    """Eqs (6)-(8) from Table 1 with M0 as printed (0.5 kg) and with M0 = rho L."""
    out = {}
    for label, m0 in (("M0 = 0.5 kg", t["M0"]), ("M0 = rho L", t["rho"] * t["L"])):
        out[label] = {
            "eta": t["I_h"] / (m0 * t["L"] ** 2),
            "kappa": t["J_p"] / (m0 * t["L"] ** 2),
            "zeta": t["a_c"] / t["L"],
            "mu": t["M_p"] / m0,
            "c": math.sqrt(m0 * t["L"] ** 3 / t["D0"]),
        }
    return out


def arm_inertia_about_hub(config: ArmConfig) -> float:
    """I_H + int rho x^2 dx + M_p (L + a_c)^2 + J_p of the uniform arm, kg m^2."""
    beam, tip = config.beam, config.tip
    length = beam.length_m
    return (config.hub.inertia_kg_m2 + beam.linear_density_kg_per_m * length**3 / 3
            + tip.mass_kg * (length + tip.offset_m) ** 2 + tip.inertia_kg_m2)


def reflected_motor_inertia(config: ArmConfig) -> float:
    """J_m / r^2, kg m^2: the rotor's inertia seen at the hub."""
    return config.motor.rotor_inertia_kg_m2 / config.motor.gear_ratio**2


def first_refused_n(config: ArmConfig, discretization: str, n_max: int = 80) -> tuple[int | None, str]:
    """Smallest n >= 4 whose model arm_model.build refuses, with its message."""
    for n in range(4, n_max + 1):
        try:
            arm_model.build(config, n=n, discretization=discretization)
        except ModelError as err:
            return n, str(err)
    return None, ""


def with_damping(config: ArmConfig, ratio: float) -> ArmConfig:
    return config.model_copy(update={"beam": config.beam.model_copy(update={"structural_damping_ratio": ratio})})


def with_motor(config: ArmConfig, other: ArmConfig) -> ArmConfig:
    return config.model_copy(update={"motor": other.motor})


def case_config(base: ArmConfig, reading: str, feedback, n: int, q: float) -> ArmConfig:
    return base.with_design(n_segments=n, feedback=feedback, q_scale=q, **READINGS[reading])


def least_damping_ratio(a: np.ndarray) -> float:
    """min over oscillatory eigenvalues of -Re(lambda)/|lambda|."""
    lam = np.linalg.eigvals(a)
    lam = lam[np.abs(lam.imag) > 1e-12 * np.max(np.abs(lam))]
    return float(np.min(-lam.real / np.abs(lam)))


def as_printed_refusal(config: ArmConfig, feedback=THETA, n: int = 4) -> str:
    """The code's answer for the plant exactly as printed: the DesignError message (or '' if it designs)."""
    try:
        codesign.codesign(config.with_design(n_segments=n, feedback=feedback), shape="uniform")
    except design.DesignError as err:
        return f"{type(err).__name__}: {err}"
    return ""


def optimal_cost(config: ArmConfig, widths=None) -> design.OutputFeedbackResult:
    """J*(w) of the inner loop for one config (uniform beam unless widths given)."""
    objective = codesign.ShapeObjective(config)
    return objective.solve(np.ones(config.design.n_segments) if widths is None else widths).result


def lqr_problem(config: ArmConfig, widths=None) -> design.Problem:
    """The inner-loop problem (A, B, C, Q, R, X) of one config."""
    objective = codesign.ShapeObjective(config)
    return objective.problem(objective.model(np.ones(config.design.n_segments) if widths is None else widths))


def cost_at_gain(config: ArmConfig, gain, widths=None) -> float:
    """J(K) = 1/2 tr(P X) at a fixed gain (no optimisation)."""
    return design.evaluate(lqr_problem(config, widths), gain).J


# --- Running the study ---------------------------------------------------------------------------

@dataclass
class Outcome:
    gradient: codesign.CodesignResult
    ihr: codesign.CodesignResult | None = None

    @property
    def uniform(self):
        return self.gradient.uniform

    @property
    def best(self):
        """The better of the two optimisers' designs."""
        if self.ihr is not None and self.ihr.solution.J < self.gradient.solution.J:
            return self.ihr.solution
        return self.gradient.solution

    def shape(self, optimal: bool):
        return self.best if optimal else self.uniform

    @property
    def improvement(self) -> float:
        return 1.0 - self.best.J / self.uniform.J


def _solve(config: ArmConfig, with_ihr: bool) -> Outcome:
    grad = codesign.codesign(config, shape="gradient", **GRADIENT_OPTIONS)
    ihr = codesign.codesign(config, shape="ihr", **IHR_OPTIONS) if with_ihr else None
    return Outcome(grad, ihr)


def run_paper_study(base: ArmConfig) -> dict:
    """(reading, feedback, n, Q) -> Outcome on the paper's constants (+ damping), IHR too at n = 4."""
    results = {}
    for reading in READINGS:
        for fb, n, q in TABLE23_CASES + TABLE45_CASES:
            results[reading, fb, n, q] = _solve(case_config(base, reading, fb, n, q), with_ihr=n == 4)
    return results


def run_rig_study(rig: ArmConfig, paper_motor: ArmConfig, ns=(4, 6, 12)) -> dict:
    """(motor, feedback, n) -> Outcome, reading B, for the rig and the rig with the paper's motor."""
    results = {}
    for motor_name, cfg in (("rig", rig), ("paper motor", with_motor(rig, paper_motor))):
        for fb in (THETA, BOTH):
            for n in ns:
                results[motor_name, fb, n] = _solve(cfg.with_design(n_segments=n, feedback=fb, **READINGS["B"]),
                                                    with_ihr=False)
    return results


def step_response(solution: codesign.InnerSolution, outputs, config: ArmConfig, duration_s: float, rate_hz: float):
    model = solution.model
    gain_si = model.gain_to_si(solution.result.K.ravel(), outputs)
    traj = simulation.simulate_step(model, gain_si, STEP_RAD, duration_s, rate_hz, config.motor.max_voltage_v)
    metrics = simulation.step_metrics(traj.t, traj.theta, traj.tip, traj.voltage, STEP_RAD)
    return traj, metrics, gain_si


STEP_HEADER = ["shape", "gain (SI: V/rad, V/m)", "rise 10-90 % [s]", "settling 2 % [s]", "overshoot [%]",
               "peak tip [mm]", "residual tip (last 20 %) [mm]", "peak voltage [V]"]


def step_comparison(outcome: "Outcome", outputs, config: ArmConfig, rate_hz: float):
    """Step responses of the uniform and the optimal design over 6 slowest time constants: (trajectories, rows)."""
    duration = 6 * max(slowest_time_constant_s(s, outputs) for s in (outcome.uniform, outcome.best))
    trajs, rows = {}, []
    for shape, sol in (("uniform", outcome.uniform), ("optimal", outcome.best)):
        traj, met, gain_si = step_response(sol, outputs, config, duration, rate_hz)
        trajs[shape] = traj
        rows.append([shape, _gain(gain_si[[arm_model.OUTPUTS.index(o) for o in outputs]]), f"{met.rise_time_s:.3g}",
                     f"{met.settling_time_s:.3g}", f"{met.overshoot_percent:.2g}", f"{1e3 * met.peak_tip_m:.3g}",
                     f"{1e3 * met.residual_tip_vibration_m:.3g}", f"{met.peak_voltage_v:.3g}"])
    return trajs, rows


def step_study(path: Path, cases, config: ArmConfig, rate_hz: float, title: str) -> list[list[str]]:
    """cases: (row label, column title, Outcome, outputs). Draws the figure; returns the metric rows."""
    columns, metric_rows = [], []
    for label, column, outcome, outputs in cases:
        trajs, rows = step_comparison(outcome, outputs, config, rate_hz)
        metric_rows += [[label, *row] for row in rows]
        columns.append((column, trajs))
    step_figure(path, columns, title)
    return metric_rows


def slowest_time_constant_s(solution: codesign.InnerSolution, outputs) -> float:
    model = solution.model
    gain_si = model.gain_to_si(solution.result.K.ravel(), outputs)
    ss = model.physical
    lam = np.linalg.eigvals(ss.A - ss.B @ gain_si[None, :] @ ss.C)
    return float(1.0 / np.min(-lam.real))


# --- Formatting ----------------------------------------------------------------------------------

def _g(x: float, digits: int = 5) -> str:
    return f"{x:.{digits}g}"


def _gain(k) -> str:
    k = np.ravel(k)
    return _g(k[0], 4) if k.size == 1 else "(" + ", ".join(_g(v, 4) for v in k) + ")"


def _rel(ours: float, paper: float) -> str:
    return f"{100 * (ours - paper) / abs(paper):+.0f} %"


def _rel_gain(ours, paper) -> str:
    return ", ".join(_rel(o, p) for o, p in zip(np.ravel(ours), paper))


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _case_label(fb, n, q) -> str:
    return f"{FEEDBACK_LABEL[fb]}, n={n}, Q={q:g} I"


def _results_tables(results: dict, cases) -> tuple[str, str]:
    """(J table, gain table) for these cases: paper, ours (A), ours (B), relative differences."""
    j_rows, k_rows = [], []
    for fb, n, q in cases:
        paper, cells = PAPER[fb, n, q], paper_cells((fb, n, q))
        for idx, shape in ((0, "uniform"), (1, "optimal")):
            ours = {reading: results[reading, fb, n, q].shape(idx == 1) for reading in READINGS}
            label = f"{_case_label(fb, n, q)}, {shape}"
            j_rows.append([label, cells[idx], _g(ours["A"].J, 6), _rel(ours["A"].J, paper[idx]),
                           _g(ours["B"].J, 6), _rel(ours["B"].J, paper[idx])])
            k_rows.append([label, cells[2 + idx], _gain(ours["A"].result.K),
                           _rel_gain(ours["A"].result.K, paper[2 + idx]),
                           _gain(ours["B"].result.K), _rel_gain(ours["B"].result.K, paper[2 + idx])])
    head = ["case", "paper", "ours (A)", "A vs paper", "ours (B)", "B vs paper"]
    return _table(head, j_rows), _table(head, k_rows)


def _trend(w) -> str:
    w = np.asarray(w)
    ends = "wide" if w[0] > 1 else "narrow", "wide" if w[-1] > 1 else "narrow"
    return f"{ends[0]} at the hub and {ends[1]} at the tip ({_widths(w)})"


def _paper_over_ours(results: dict, cases) -> list[float]:
    """Printed J / our J for every case, reading and shape."""
    return [PAPER[c][i] / results[(r, *c)].shape(i == 1).J for c in cases for r in READINGS for i in (0, 1)]


def _widths(w) -> str:
    return "[" + ", ".join(f"{v:.2f}" for v in w) + "]"


# --- Figures -------------------------------------------------------------------------------------

def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _draw_shape(ax, widths, title: str, lo: float, hi: float):
    """The beam seen from above: half-width +-w/2 (relative), optimal solid, uniform dashed."""
    n = widths.size
    edges = np.linspace(0.0, 1.0, n + 1)
    half = np.concatenate((widths, widths[-1:])) / 2
    for sign in (1, -1):
        ax.step(edges, sign * half, where="post", color="C0", lw=2)
        ax.plot([0, 1], [sign * 0.5, sign * 0.5], "k--", lw=1)
    ax.vlines([0, 1], -half[[0, -1]], half[[0, -1]], color="C0", lw=2)
    ax.set_ylim(-hi / 2 * 1.1, hi / 2 * 1.1)
    ax.set_xlim(-0.02, 1.02)
    ax.axhspan(-lo / 2, lo / 2, color="0.92", zorder=-1)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("ξ = x / L", fontsize=8)
    ax.set_ylabel("± width / (2 B)", fontsize=8)
    ax.tick_params(labelsize=7)


def shape_figure(path: Path, panels: list[tuple[str, np.ndarray]], lo: float, hi: float, suptitle: str, ncols: int = 4):
    plt = _pyplot()
    nrows = math.ceil(len(panels) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.2 * ncols, 2.6 * nrows), squeeze=False)
    for ax, (title, widths) in zip(axes.flat, panels):
        _draw_shape(ax, np.asarray(widths), title, lo, hi)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    fig.suptitle(textwrap.fill(suptitle, 120), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def step_figure(path: Path, columns: list[tuple[str, dict]], suptitle: str):
    """columns: (title, {"uniform": Trajectory, "optimal": Trajectory}); rows: hub angle, tip deflection."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, len(columns), figsize=(5.0 * len(columns), 6.0), squeeze=False)
    for col, (title, trajs) in enumerate(columns):
        for row, (attr, label, scale) in enumerate((("theta", "hub angle θ [rad]", 1.0),
                                                     ("tip", "tip deflection w(L) [mm]", 1e3))):
            ax = axes[row, col]
            for shape, style in (("uniform", "k--"), ("optimal", "C0-")):
                tr = trajs[shape]
                ax.plot(tr.t, getattr(tr, attr) * scale, style, lw=1.3, label=shape)
            ax.set_xlabel("t [s]")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(title, fontsize=9)
                ax.legend(fontsize=8)
    fig.suptitle(textwrap.fill(suptitle, 110), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def improvement_figure(path: Path, rig_results: dict, ns, motor_labels: dict[str, str]):
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    x = np.arange(len(ns))
    for ax, fb in zip(axes, (THETA, BOTH)):
        for k, (motor, colour) in enumerate((("rig", "C0"), ("paper motor", "C3"))):
            vals = [100 * rig_results[motor, fb, n].improvement for n in ns]
            bars = ax.bar(x + (k - 0.5) * 0.38, vals, 0.38, color=colour, label=f"{motor} (J_m/r² = "
                          f"{motor_labels[motor]})")
            for b, v in zip(bars, vals):
                ax.annotate(f"{v:.3g} %", (b.get_x() + b.get_width() / 2, b.get_height()), ha="center",
                            va="bottom", fontsize=7)
        ax.set_xticks(x, [f"n = {n}" for n in ns])
        ax.set_title(f"feedback {FEEDBACK_LABEL[fb]}", fontsize=9)
        ax.set_ylabel("J* improvement, optimal vs uniform [%]")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Same beam, hub and tip (rig preset, reading B, Q = 100 I): the shape pays only with a small motor",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --- The report ----------------------------------------------------------------------------------

def main(out_dir: str | Path = "docs") -> Path:
    start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paper = preset("paper")
    rig = preset("rig")
    damped = with_damping(paper, DAMPING)
    md: list[str] = []
    add = md.append

    # 1. Setup and readings ------------------------------------------------------------------
    derived = table1_constants()
    consts_paper = dimensionless.constants(paper)
    consts_rig = dimensionless.constants(rig)
    jm_reflected = reflected_motor_inertia(paper)
    j_arm_table1 = arm_inertia_about_hub(rig)  # rig = Table 1 beam, hub and tip (rho = 0.4436)
    j_arm_paper = arm_inertia_about_hub(paper)  # rho = M0 / L
    jm_rig = reflected_motor_inertia(rig)
    t1 = TABLE1
    ei_si = t1["E"] * t1["H"] * t1["B"] ** 3 / 12
    arm_dimless = j_arm_paper / (paper.beam.mass_kg * paper.beam.length_m**2)

    add("## 1. Setup, and what Table 1 actually gives\n")
    add("Section 7 prints η = 0.022, κ = 0.000214, ζ = 0.035, c = 1.09 and says they follow from Table 1 "
        "by eqs (6)-(8). They do not:\n")
    rows = []
    for key in ("eta", "kappa", "zeta", "mu", "c"):
        printed = PRINTED_CONSTANTS.get(key, consts_paper.mu if key == "mu" else None)
        rows.append([key, str(printed) if key != "mu" else f"{printed:g} (not printed; M_p/M0)"]
                    + [_g(d[key], 4) for d in derived.values()]
                    + [_rel(derived["M0 = 0.5 kg"][key], printed) if key != "mu" else "—"])
    add(_table(["constant", "printed", *[f"Table 1, {k}" for k in derived], "Table 1 (M0 = 0.5) vs printed"], rows))
    add(f"\nOther Table 1 checks: ρ = γ B H = {t1['gamma'] * t1['B'] * t1['H']:.4f} kg/m (printed {t1['rho']}), "
        f"so M0 = ρ L = {t1['rho'] * t1['L']:.3f} kg, not 0.5 kg; E H B³/12 = {ei_si:.3f} N m² with E read as Pa, "
        f"{ei_si * 9.80665:.2f} N m² with E read as kgf/m² (the printed unit 'kg/m²'), against the printed "
        f"D0 = {t1['D0']}. The code takes D0 = 0.44 N m² as given and never uses E. "
        "The `paper` preset uses the printed dimensionless constants (config/paper.yaml `dimensionless:`), "
        "the `rig` preset computes them from the physical data.\n")
    add("**Motor.** Eq (29) prints k0 = J_m L/(r² D0) and k1 = L(B_m + K_b K_m/R)/(r² D0): with the time "
        "scaling t = c t_new of eq (6) the rotor's inertia and viscous torques pick up 1/c² and 1/c, which the "
        "printed k0, k1 omit. The printed input map u = J_m L/(r² R D0) v_c is dimensionally inconsistent "
        "(J_m/(r² R) has units kg m² Ω⁻¹, not N m V⁻¹). We derive both again from eq (24) "
        "(flexarm_ros/dimensionless.py): k0 = J_m L/(r² D0 c²), k1 = (B_m + K_b K_m/R) L/(r² D0 c), "
        "u = K_m L/(r R D0) v_c. With the paper's constants: "
        f"k0 = {consts_paper.k0:.1f} (printed formula: {consts_paper.k0 * consts_paper.c_s**2:.1f}), "
        f"k1 = {consts_paper.k1:.1f} (printed formula: {consts_paper.k1 * consts_paper.c_s:.1f}), "
        f"u per volt = {consts_paper.u_per_volt:.2f}.\n")
    add(f"**Reflected motor inertia.** J_m/r² = {paper.motor.rotor_inertia_kg_m2} × 47² = {jm_reflected:.0f} kg m², "
        f"while the arm about the hub, I_H + ∫ρx² dx + M_p(L+a_c)² + J_p, is {j_arm_table1:.3f} kg m² "
        f"(Table 1 ρ; {j_arm_paper:.3f} kg m² with ρ = M0/L as in the paper preset). The rotor is "
        f"{jm_reflected / j_arm_paper:.0f} times the arm: in dimensionless units k0 = {consts_paper.k0:.0f} against "
        f"{arm_dimless:.3f} for the arm, so the whole arm, and a fortiori any change of its shape at constant mass, "
        f"is {100 * arm_dimless / consts_paper.k0:.2f} % of the inertia the controller moves. Consequences: (i) the "
        "hub is nearly a pinned, heavy, heavily damped (k1) rotor; the flexible modes are almost clamped-free "
        "modes that the hub can hardly feel, so they get essentially no damping through the hub (section 3); "
        "(ii) J is dominated by the slow rigid rotation, so reshaping the beam can barely change it under a "
        "sensible reading (reading B below). The rig preset uses a realistic gearmotor instead "
        f"(J_m/r² = {jm_rig:.4f} kg m², k0 = {consts_rig.k0:.3f}).\n")

    # 2. Misprints ---------------------------------------------------------------------------
    fd_n, fd_msg = first_refused_n(paper, "fd")
    fe_n, fe_msg = first_refused_n(paper, "fe")
    centroid = paper.model_copy(update={"tip": paper.tip.model_copy(update={"inertia_about": "centroid"})})
    fe_c_n, _ = first_refused_n(centroid, "fe", n_max=64)
    kappa_p, mu_zeta2 = PRINTED_CONSTANTS["kappa"], consts_paper.mu * consts_paper.zeta**2
    add("## 2. Misprints and how the code handles them\n")
    misprints = [
        ["eq (21): z_{n−2} coefficient printed −2(β_{n−1} + 4β_{n−2})",
         "−2(β_{n−1} + β_{n−2}); as printed the rigid rotation is not a zero-stiffness mode",
         "finite_difference.py (moment differences build every row; docstring)"],
        ["eq (12)/(19): κ ż'(1) in the tip moment condition",
         "κ z̈'(1), an inertia torque", "finite_difference.py `tip_moment`; finite_element.py `tip_body`"],
        ["eq (15): rotary-inertia term uses α_0δ_0 / α_1δ_1 shifted by one segment vs eqs (16)-(17)",
         "segment values on [ξ_{i−1}, ξ_i] throughout (δ ≈ 1.7e-7, so numerically negligible)",
         "finite_difference.py `ad`"],
        ["eq (5): tip moment condition has J_p v̈' + a_c M_p v̈, no parallel-axis term M_p a_c²",
         f"with the printed κ = {kappa_p} < μζ² = {mu_zeta2:.5f} the tip's kinetic energy is indefinite, giving a "
         f"spurious mode: arm_model.build on preset('paper') refuses FD from n = {fd_n} and FE from n = {fe_n} "
         "(with the tip inertia about its centroid, FE "
         f"{'builds every n up to 64' if fe_c_n is None else f'is refused from n = {fe_c_n}'})",
         "parameters.Tip.inertia_about (`centroid` adds μζ² in dimensionless.constants; the paper preset keeps "
         "`beam_end`); arm_model._modal_decomposition refuses"],
        ["IHR step 8: keeps the step 'if J(A_j + S D_j) > J_j'", "keep it if J decreased (a minimiser)",
         "codesign.improving_hit_and_run"],
        ["IHR step 9: shrinks MUL 'if J_{j+1} > J_j', which after step 8 never happens",
         "shrink MUL after a rejected trial by TRIM = FACTOR |J_trial − J_j|/J_j (capped at 1/2)",
         "codesign.improving_hit_and_run"],
        ["IHR step 6: the feasible step set is named L_j, then defined as D_j (the direction's name)",
         "L_j = {S: A_min < A_j + S D_j < A_max}", "codesign._feasible_steps"],
        [f"H_min = H/4 printed as {PRINTED_WIDTH_LIMITS['min']} m; H_max = 2H = {PRINTED_WIDTH_LIMITS['max']} m",
         f"the reshaped dimension is the width B = {t1['B']} m ('H' in the text, 'B' in Table 1): "
         f"2B = {2 * t1['B']:.6f} m, B/4 = {t1['B'] / 4:.6f} m (the printed H_min is 10× too large and above H_max)",
         "Beam.min_width_ratio = 0.25, max_width_ratio = 2.0 (relative widths)"],
        ["Table 1: E in 'kg/m²'", "a modulus is N/m²; E is not needed (D0 given)", "not used"],
        ["after eq (33): the closed-loop system 'given by Eq. (34)'", "eq (32)", "design.evaluate (stability check)"],
        [f"Tables 2 vs 4: J = {PAPER[THETA, 4, 100.0][0]} (Q = 100 I) but {PAPER[THETA, 4, 50.0][0]} (Q = 50 I), "
         f"{{θ}}, n = 4",
         "impossible for any fixed model: J*(2Q) ≤ 2 J*(Q) (proof below); computed check in §3",
         "test/test_reproduction.py"],
        [f"Table 5: {{θ}}, Q = 50 I, uniform gain {PAPER[THETA, 4, 50.0][2][0]}",
         f"the same digits as Table 3's uniform {{θ, w}} θ-gain at Q = 100 I ({PAPER[BOTH, 4, 100.0][2][0]}): "
         "probably copied", "—"],
    ]
    add(_table(["printed", "what is meant / consequence", "where in the code"], misprints))
    add("\nProof of J*(2Q) ≤ 2 J*(Q): for a fixed stabilising gain K, P_2Q solves "
        "A_cᵀP + PA_c + 2Q + CᵀKᵀRKC = 0 and 2P_Q solves the same with 2CᵀKᵀRKC ⪰ CᵀKᵀRKC, so "
        "P_2Q ⪯ 2P_Q and J(K; 2Q) ≤ 2J(K; Q). Taking K = K*_Q: J*(2Q) ≤ J(K*_Q; 2Q) ≤ 2J*(Q). (Also "
        "J*(Q) ≤ J*(2Q), so J*/Q is non-increasing in Q.) The same holds after minimising over shapes. "
        f"The paper has J/Q = {PAPER[THETA, 4, 100.0][0] / 100:.0f} at Q = 100 I and "
        f"{PAPER[THETA, 4, 50.0][0] / 50:.1f} at Q = 50 I ({{θ}}, n = 4).\n")
    add(f"FD refusal message (n = {fd_n}): `{fd_msg}`\n")
    add(f"FE refusal message (n = {fe_n}): `{fe_msg}`\n")

    # 3. The paper's tables --------------------------------------------------------------------
    refusal = as_printed_refusal(paper)
    m4 = arm_model.build(paper, n=4)
    zeta_open = least_damping_ratio(m4.dimensionless.A)
    add("## 3. The paper's plant: Tables 2-5\n")
    add("### As printed: no answer\n")
    add("The model of sections 2-4 has no structural damping. The flexible modes are then damped only through "
        f"the hub, whose reflected inertia is huge (§1): at n = 4 the least damped open-loop mode has damping ratio "
        f"{zeta_open:.2g} (frequencies {', '.join(f'{f:.3g}' for f in m4.frequencies_hz)} Hz), and no output "
        "gain can move it measurably: the closed-loop damping stays at that level, below what rounding can tell "
        "from zero, so P and S of eqs (38)-(39) (which grow like 1/damping) cannot be trusted. The code refuses "
        "(preset('paper'), n = 4, {θ}):\n")
    add(f"```\n{refusal}\n```\n")
    add("This refusal is the honest result for the paper 'as printed'. Every number below uses the paper's "
        f"constants plus **{100 * DAMPING:g} % modal structural damping on every flexible mode** "
        "(beam.structural_damping_ratio, our addition), under two readings of the weights:\n")
    add("* **(A) literal**: q(0) = [1, 0, …, 0] (θ = 1 with every z_i = 0: a beam bent back to the "
        "undeflected line while the hub has turned, since z is the *total* displacement), Q = q I on the total "
        "displacements (initial_state 'paper', state_weight 'full').\n"
        "* **(B) sensible**: q(0) = the arm turned rigidly by 1 rad, Q on θ and the deflections relative to the "
        "rigid line (initial_state 'rigid', state_weight 'elastic'; performance_index.py).\n")
    add(f"Optimal shapes from the SLSQP adjoint-gradient optimiser (codesign.gradient_descent, tol = "
        f"{GRADIENT_OPTIONS['tol']:g}); at n = 4 also the paper's IHR (seed {IHR_OPTIONS['seed']}, "
        f"{IHR_OPTIONS['max_evaluations']} inner solves), the better of the two is tabulated. FD, R = 1, J and "
        "gains dimensionless (u per the corrected map of §1), as the paper prints them.\n")
    paper_results = run_paper_study(damped)
    j23, k23 = _results_tables(paper_results, TABLE23_CASES)
    j45, k45 = _results_tables(paper_results, TABLE45_CASES)
    add("**Table 2** (performance index, Q = 100 I)\n")
    add(j23)
    add("\n**Table 3** (optimal gains (k_θ, k_w), Q = 100 I)\n")
    add(k23)
    add("\n**Table 4** (performance index, n = 4, Q = 50 I and 10 I)\n")
    add(j45)
    add("\n**Table 5** (optimal gains, n = 4, Q = 50 I and 10 I)\n")
    add(k45)

    # optimiser agreement and shapes
    rows = []
    for reading in READINGS:
        for fb, n, q in TABLE23_CASES + TABLE45_CASES:
            out_ = paper_results[reading, fb, n, q]
            if out_.ihr is None:
                continue
            g, h = out_.gradient, out_.ihr
            rows.append([reading, _case_label(fb, n, q), _g(g.uniform.J, 8), _g(g.solution.J, 8), _g(h.solution.J, 8),
                         f"{(h.solution.J - g.solution.J) / g.solution.J:+.1e}", _widths(g.widths), _widths(h.widths)])
    add("\n**Gradient vs IHR at n = 4**\n")
    add(_table(["reading", "case", "J uniform", "J gradient", "J IHR", "IHR vs gradient", "widths (gradient)",
                "widths (IHR)"], rows))
    shape_rows = []
    for reading in READINGS:
        for fb, n, q in TABLE23_CASES + TABLE45_CASES:
            out_ = paper_results[reading, fb, n, q]
            shape_rows.append([reading, _case_label(fb, n, q), f"{100 * out_.improvement:.4g} %",
                               _widths(out_.best.widths)])
    add("\n**Optimal relative widths (hub → tip) and improvement of J over the uniform beam**\n")
    add(_table(["reading", "case", "improvement", "widths"], shape_rows))

    # consistency checks and discussion
    def jq(reading, fb, q, which="uniform"):
        return paper_results[reading, fb, 4, q].shape(which == "optimal").J

    rows = []
    for fb in (THETA, BOTH):
        for which, idx in (("uniform", 0), ("optimal", 1)):
            rows.append([f"{FEEDBACK_LABEL[fb]}, {which}",
                         _g(PAPER[fb, 4, 100.0][idx] / PAPER[fb, 4, 50.0][idx], 4),
                         _g(jq("A", fb, 100.0, which) / jq("A", fb, 50.0, which), 4),
                         _g(jq("B", fb, 100.0, which) / jq("B", fb, 50.0, which), 4)])
    add("\n**J*(100 I) / J*(50 I) at n = 4** (must lie in [1, 2])\n")
    add(_table(["case", "paper", "ours (A)", "ours (B)"], rows))

    def j_n(reading, fb):
        return [paper_results[reading, fb, n, 100.0].uniform.J for n in (4, 6, 12)]

    a_theta, b_theta = j_n("A", THETA), j_n("B", THETA)
    imp_a = [100 * paper_results["A", fb, 4, 100.0].improvement for fb in (THETA, BOTH)]
    imp_b = [100 * paper_results["B", fb, n, 100.0].improvement for fb in (THETA, BOTH) for n in (4, 6, 12)]
    k_b = paper_results["B", THETA, 4, 100.0].uniform.result.K.ravel()[0]
    tau_b = slowest_time_constant_s(paper_results["B", THETA, 4, 100.0].uniform, THETA)
    slowdown = (PAPER[THETA, 4, 100.0][0] / 100) / (PAPER[THETA, 4, 50.0][0] / 50)
    t2_ratios = _paper_over_ours(paper_results, TABLE23_CASES)
    t4_ratios = _paper_over_ours(paper_results, TABLE45_CASES)
    bounds_hold = all(
        1.0 <= jq(r, fb, 100.0, w) / jq(r, fb, 50.0, w) <= 2.0 for r in READINGS for fb in (THETA, BOTH)
        for w in ("uniform", "optimal"))
    ihr_b = [abs(o.ihr.solution.J - o.gradient.solution.J) / o.gradient.solution.J
             for (r, *_), o in paper_results.items() if r == "B" and o.ihr is not None]
    width_spread_b = max(np.max(np.abs(o.ihr.widths - o.gradient.widths))
                         for (r, *_), o in paper_results.items() if r == "B" and o.ihr is not None)
    w_a_both = paper_results["A", BOTH, 4, 100.0].best.widths
    w_a_theta = paper_results["A", THETA, 4, 100.0].best.widths

    def gain_of(reading, q):
        return paper_results[reading, THETA, 4, q].uniform.result.K.ravel()[0]

    scaling = {name: (k(100.0) / k(50.0), k(50.0) / k(10.0)) for name, k in (
        ("paper", lambda q: PAPER[THETA, 4, q][2][0]), ("A", lambda q: gain_of("A", q)),
        ("B", lambda q: gain_of("B", q)))}
    add("\n### Why ours differ from the paper\n")
    add(f"* **Magnitudes.** J/Q is ∫|q|² dt in dimensionless time (plus the control term): the paper's J/Q "
        f"is {PAPER[THETA, 4, 100.0][0] / 100:.0f} at Q = 100 I, {PAPER[THETA, 4, 50.0][0] / 50:.1f} at 50 I and "
        f"{PAPER[THETA, 4, 10.0][0] / 10:.1f} at 10 I, i.e. the state would take {slowdown:.1f} times longer to decay "
        "with the larger weight, which no LQR does (J*/Q is non-increasing in Q). Table 2 and Table 4 cannot come "
        "from the same model; ours satisfy 1 ≤ J*(100 I)/J*(50 I) ≤ 2 under both readings: "
        f"{'yes' if bounds_hold else 'NO (a bug)'}. The printed Table 2 values are {min(t2_ratios):.1f} to "
        f"{max(t2_ratios):.0f} times ours, the printed Table 4 values {min(t4_ratios):.2f} to {max(t4_ratios):.2f} "
        "times ours.\n"
        "* **n-dependence.** Under reading A the uniform-beam J changes with n "
        f"({', '.join(_g(v, 5) for v in a_theta)} "
        "for n = 4, 6, 12, {θ}): the literal q(0) puts all the bend in the first segment (curvature ~ n) and Q = qI "
        "weights n+1 total displacements, each carrying the rigid rotation. Under reading B it is practically "
        f"independent of n ({', '.join(_g(v, 7) for v in b_theta)}), as the paper claims for its numbers: J is then "
        f"the cost of regulating the rigid rotation (slowest closed-loop time constant {tau_b:.0f} s), which the "
        "discretisation does not change.\n"
        f"* **Shape improvement.** The paper finds 30 %. Under reading B, with this motor, the optimal shape "
        f"improves J by {min(imp_b):.2g} to {max(imp_b):.2g} %: the shape can only change the arm's share of the "
        f"inertia, {100 * arm_dimless / consts_paper.k0:.2f} % of the total (§1), and J is dominated by the rigid "
        f"rotation. The J landscape is flat: gradient and IHR agree on J to {max(ihr_b):.1g} (relative) and their "
        f"widths differ by up to {width_spread_b:.2f}, so at this level the optimal widths are "
        f"{'ill-determined' if width_spread_b > 0.1 else 'still well determined'}. Under reading A "
        f"it improves J by {imp_a[0]:.0f} % ({{θ}}) and {imp_a[1]:.0f} % ({{θ, w}}) at n = 4, but the gain comes from "
        "how the artificial bent initial state relaxes: the {θ} shape is "
        f"{_trend(w_a_theta)} and the {{θ, w}} shape {_trend(w_a_both)} (the paper: {{θ}} wide at the hub and narrow "
        "at the tip, {θ, w} narrow at both ends), and it is a worse arm in the time domain (§4).\n"
        f"* **Gains.** Our θ-gain is {k_b / PAPER[THETA, 4, 100.0][2][0]:.1f}× the paper's under reading B. From "
        "Q = 50 I to 100 I and from 10 I to 50 I it grows by "
        + "; ".join(f"{a:.2f}, {b:.2f} ({name})" for name, (a, b) in scaling.items())
        + f", against √2 = {math.sqrt(2):.2f} and √5 = {math.sqrt(5):.2f} for a heavily damped rigid rotor "
        f"(K ∝ √Q). The paper's large negative tip gain ({PAPER[BOTH, 4, 100.0][2][1]} on the uniform beam) "
        "is not reproduced: with this plant the tip "
        "deflection is barely felt at the hub and its optimal gain is small. Part of the gain difference may come "
        "from the paper's inconsistent input map (§1), which cannot be reproduced.\n")

    # 4. Figures --------------------------------------------------------------------------------
    lo, hi = paper.beam.min_width_ratio, paper.beam.max_width_ratio
    figure_cases = [(THETA, 4, 100.0), (THETA, 6, 100.0), (THETA, 12, 100.0), (BOTH, 4, 100.0), (BOTH, 6, 100.0),
                    (BOTH, 12, 100.0), (THETA, 4, 50.0), (BOTH, 4, 50.0)]
    add("## 4. Figures: the paper's Figs 1-10\n")
    for reading in READINGS:
        name = f"fig_shapes_paper_{reading}.png"
        panels = [(f"Fig {i + 1}: {_case_label(fb, n, q)}", paper_results[reading, fb, n, q].best.widths)
                  for i, (fb, n, q) in enumerate(figure_cases)]
        shape_figure(out / name, panels, lo, hi,
                     f"Optimal widths, paper's constants + {100 * DAMPING:g} % damping, reading {reading} "
                     "(solid: optimal, dashed: uniform, grey: below the minimum width)")
        add(f"![Optimal shapes, reading {reading}]({name})\n")
        add(f"*Figs 1-8 analogues, reading {reading}: the beam seen from above (relative half-width ±w/2B) "
            "from hub (ξ = 0) to tip; solid optimal, dashed uniform.*\n")
        add(f"Reading {reading}, n = 12, Q = 100 I: the {{θ}} shape is "
            f"{_trend(paper_results[reading, THETA, 12, 100.0].best.widths)}, the {{θ, w}} shape "
            f"{_trend(paper_results[reading, BOTH, 12, 100.0].best.widths)}. The paper: {{θ}} shapes larger at the hub "
            "and smaller at the tip, {θ, w} shapes smaller at both ends.\n")

    # step responses, (theta, w), n = 4, Q = 100
    rate_paper = 100.0
    metric_rows = step_study(
        out / "fig_step_paper.png",
        [(reading, f"reading {reading}", paper_results[reading, BOTH, 4, 100.0], BOTH) for reading in READINGS],
        damped, rate_paper,
        f"Figs 9-10 analogues: {STEP_RAD:g} rad step of the hub reference, {{θ, w}}, n = 4, Q = 100 I, paper's "
                f"constants + {100 * DAMPING:g} % damping (physical time, ZOH at {rate_paper:g} Hz)")
    add("![Step responses, paper](fig_step_paper.png)\n")
    add(f"*Figs 9-10 analogues: hub angle and tip deflection after a {STEP_RAD:g} rad step of the hub reference, "
        f"{{θ, w}} feedback, n = 4, Q = 100 I, gains of Table 3 (ours) converted to volts by ArmModel.gain_to_si, "
        f"simulated on the physical model (simulation.simulate_step, exact ZOH at {rate_paper:g} Hz, "
        f"±{damped.motor.max_voltage_v:g} V). Time in seconds: t = c t_new with c = {consts_paper.c_s} s. "
        "Left reading A, right reading B; dashed uniform, solid optimal.*\n")
    add(_table(["reading", *STEP_HEADER], metric_rows))
    pm = {(row[0], row[1]): row for row in metric_rows}
    add(f"\nWith the paper's motor the hub follows with the time constant of the geared rotor: 10-90 % rise in "
        f"{pm['B', 'uniform'][3]} s (reading B) and {pm['A', 'uniform'][3]} s (reading A) for the uniform beam, "
        f"{pm['B', 'optimal'][3]} s and {pm['A', 'optimal'][3]} s for the optimal ones, with at most "
        f"{max(float(r[8]) for r in metric_rows):.2g} V. The "
        f"voltage step excites the flexible modes (peak tip deflection {pm['B', 'uniform'][6]} mm uniform, "
        f"{pm['B', 'optimal'][6]} mm optimal under reading B), which ring down at the 1 % structural damping, not "
        f"through the controller. Reading A's optimal {{θ, w}} beam "
        f"({_widths(paper_results['A', BOTH, 4, 100.0].best.widths)}) "
        f"swings its tip by {pm['A', 'optimal'][6]} mm against {pm['A', 'uniform'][6]} mm: its lower J is bought "
        "with a softer root that the literal initial state rewards. The paper's Figs 9-10 (faster rise of the hub and "
        "faster settling of the tip for the optimal shape) are not reproduced with its motor.\n")

    # 5. The rig ------------------------------------------------------------------------------
    ns = (4, 6, 12)
    rig_results = run_rig_study(rig, paper, ns)
    add("## 5. The same study on the rig preset\n")
    add(f"config/rig.yaml: Table 1's beam, hub and tip computed from the physical data (M0 = ρL, η = "
        f"{consts_rig.eta:.4f}, κ = {consts_rig.kappa:.3g} incl. the parallel-axis term, ζ = {consts_rig.zeta:.4f}, "
        f"μ = {consts_rig.mu:.3f}, c = {consts_rig.c_s:.3f} s), a realistic gearmotor (J_m/r² = {jm_rig:.4f} kg m², "
        f"k0 = {consts_rig.k0:.3f}, k1 = {consts_rig.k1:.3f}), {100 * rig.beam.structural_damping_ratio:g} % damping, "
        f"reading B with the deflection weighted {rig.design.deflection_weight:g}× (design.deflection_weight), "
        f"Q scale {rig.design.q_scale:g}, FD.\n")
    rows = []
    for fb in (THETA, BOTH):
        o = rig_results["rig", fb, 12]
        rows.append([FEEDBACK_LABEL[fb], _g(o.uniform.J, 6), _gain(o.uniform.result.K), _g(o.best.J, 6),
                     _gain(o.best.result.K), f"{100 * o.improvement:.1f} %", _widths(o.best.widths)])
    add(_table(["feedback (n = 12)", "J uniform", "gain uniform", "J optimal", "gain optimal", "improvement",
                "optimal widths"], rows))
    shape_figure(out / "fig_shapes_rig.png",
                 [(f"rig, {_case_label(fb, 12, 100.0)}", rig_results["rig", fb, 12].best.widths)
                  for fb in (THETA, BOTH)],
                 lo, hi, "Optimal widths, rig preset, reading B (solid: optimal, dashed: uniform)", ncols=2)
    add("\n![Optimal shapes, rig](fig_shapes_rig.png)\n")
    rate_rig = 200.0
    metric_rows = step_study(
        out / "fig_step_rig.png",
        [(FEEDBACK_LABEL[fb], f"rig, feedback {FEEDBACK_LABEL[fb]}, n = 12", rig_results["rig", fb, 12], fb)
         for fb in (THETA, BOTH)],
        rig, rate_rig,
        f"Rig: {STEP_RAD:g} rad step of the hub reference, Q = 100 I, reading B (ZOH at {rate_rig:g} Hz, "
                f"±{rig.motor.max_voltage_v:g} V)")
    add("![Step responses, rig](fig_step_rig.png)\n")
    add(f"*Rig step responses ({STEP_RAD:g} rad, exact ZOH at {rate_rig:g} Hz, ±{rig.motor.max_voltage_v:g} V "
        "saturation; the camera's 30 Hz rate and latency are not modelled here). Dashed uniform, solid optimal. "
        "Gains in V/rad and V/m.*\n")
    add(_table(["feedback", *STEP_HEADER], metric_rows))
    improvement_figure(out / "fig_improvement_rig_vs_paper_motor.png", rig_results, ns,
                       {"rig": f"{jm_rig:.3g} kg m²", "paper motor": f"{jm_reflected:.0f} kg m²"})
    rows = []
    for fb in (THETA, BOTH):
        for n in ns:
            rows.append([FEEDBACK_LABEL[fb], str(n)] + [f"{100 * rig_results[m, fb, n].improvement:.3g} %"
                                                       for m in ("rig", "paper motor")])
    add("\n**Co-design matters only when the arm is a sizeable part of the driven inertia.** Same beam, hub, tip, "
        "damping and reading; only the motor differs:\n")
    add(_table(["feedback", "n", "improvement, rig motor", "improvement, paper's motor"], rows))
    add("\n![Improvement, rig vs paper motor](fig_improvement_rig_vs_paper_motor.png)\n")
    rig_imp = [100 * o.improvement for (m, *_), o in rig_results.items() if m == "rig"]
    pm_imp = [100 * o.improvement for (m, *_), o in rig_results.items() if m == "paper motor"]
    add(f"With the rig's gearmotor (J_m/r² = {jm_rig:.3g} kg m², {100 * jm_rig / j_arm_table1:.0f} % of the arm) the "
        f"optimal beam, {_trend(rig_results['rig', THETA, 12].best.widths)} for {{θ}}, lowers J by "
        f"{min(rig_imp):.1f} to {max(rig_imp):.1f} %; with the paper's motor the same optimisation is worth "
        f"{min(pm_imp):.2g} to {max(pm_imp):.2g} %. That is the paper's co-design point, but it only holds for a "
        "motor that does not swamp the arm.\n")
    # the rig's deflection weight: what it buys and costs, on the demo's 0.5 rad step
    demo_step, demo_rate = 0.5, 200.0
    weight_rows = []
    for weight in sorted({1.0, rig.design.deflection_weight}):
        sol = codesign.codesign(rig.with_design(deflection_weight=weight), shape="gradient").solution
        gain_si = sol.model.gain_to_si(sol.result.K.ravel(), rig.design.feedback)
        traj = simulation.simulate_step(sol.model, gain_si, demo_step, 12.0, demo_rate, rig.motor.max_voltage_v)
        met = simulation.step_metrics(traj.t, traj.theta, traj.tip, traj.voltage, demo_step)
        weight_rows.append([f"{weight:g}", _gain(gain_si), f"{met.rise_time_s:.3g}", f"{met.settling_time_s:.3g}",
                            f"{1e3 * met.peak_tip_m:.3g}", f"{1e3 * met.residual_tip_vibration_m:.3g}"])
    add(f"**The deflection weight.** A static output gain cannot make the hub fast and damp the tip at once; "
        f"design.deflection_weight sets the trade. Co-designed ({{θ, w}}, n = {rig.design.n_segments}) for each "
        f"weight, a {demo_step:g} rad step simulated for 12 s at {demo_rate:g} Hz (the demo's):\n")
    add(_table(["deflection_weight", "gain (V/rad, V/m)", "rise 10-90 % [s]", "settling 2 % [s]", "peak tip [mm]",
                "residual tip (last 20 %) [mm]"], weight_rows))
    add("")
    fe_fd = []
    for disc in ("fd", "fe"):
        for n in (4, 12, 24):
            sol = codesign.codesign(rig.with_design(n_segments=n, discretization=disc, feedback=THETA), shape="uniform")
            fe_fd.append([disc, str(n), _g(sol.solution.J, 6), f"{sol.solution.model.frequencies_hz[0]:.4f}"])
    add("The rig's uniform-beam J as the mesh is refined, both discretisations (the elastic weight integrates the "
        "deflection along the beam, performance_index.elastic_weight, so J converges; FD converges to the FE value "
        "at first order, as its frequencies do):\n")
    add(_table(["discretization", "n", "J uniform, {θ}", "first frequency [Hz]"], fe_fd))
    add("")

    elapsed = time.perf_counter() - start
    header = [
        "# Reproduction of the paper's numerical results\n",
        f"Generated by `flexarm reproduce` (python -m flexarm_ros.reproduction) on "
        f"{_dt.datetime.now().strftime('%Y-%m-%d %H:%M')}; do not edit by hand. Run time {elapsed:.0f} s.\n",
        "Paper: *Optimal construction and control of flexible manipulators: a case study based on LQR output "
        "feedback* (2000). Every number here is computed by flexarm_ros from config/paper.yaml and "
        "config/rig.yaml, except the paper's printed values in the 'paper' columns.\n",
    ]
    path = out / "reproduction.md"
    path.write_text("\n".join(header + md) + "\n")
    return path


if __name__ == "__main__":
    print(main(*sys.argv[1:2]))
