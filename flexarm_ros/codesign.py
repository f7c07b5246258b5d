"""Concurrent design of beam shape and controller, section 6 (the outer loop, OLO).

J*(w) = min over K of J(K; A(w), B(w), C) (eqs 41-43) is minimised over the
segment widths w (relative to nominal) at constant beam volume, sum(w) = n,
within [min_width_ratio, max_width_ratio].

Two optimisers:

* ``improving_hit_and_run``: the paper's modified IHR (OLO steps 1-11), with
  two misprints mended. Step 8 as printed keeps the step if J got *larger*;
  a minimiser keeps it if J got smaller. Step 9 as printed shrinks MUL only
  "if J_{j+1} > J_j", which after step 8 never happens; what is meant is to
  shrink the step multiplier after a rejected trial, by
  TRIM = FACTOR |J_trial - J_j| / J_j (capped at 1/2 so MUL stays positive).
  Step 6's feasible set is L_j (printed as D_j).
* ``gradient_descent``: SLSQP on the same set, with the shape gradient from
  the adjoint: at the optimal gain dJ*/dK = 0, so (envelope theorem)
  dJ*/dw_k = tr(S P dAc/dw_k), Ac = A - B K C, with P and S of the converged
  inner solve; dA/dw_k and dB/dw_k are central differences of the model
  (cheap: no Lyapunov solve).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize as sopt

from . import arm_model, design, performance_index
from .parameters import ArmConfig


@dataclass
class InnerSolution:
    widths: np.ndarray
    model: arm_model.ArmModel
    result: design.OutputFeedbackResult
    problem: design.Problem

    @property
    def J(self) -> float:
        return self.result.J


@dataclass
class ShapeObjective:
    """J*(w) for one config and design settings, warm-started from the last good gain."""

    config: ArmConfig
    method: str = "bfgs"
    evaluations: int = 0
    lyapunov_pairs: int = 0
    best: InnerSolution | None = None
    _last_gain: np.ndarray | None = None

    @property
    def outputs(self) -> tuple[str, ...]:
        """The fed-back outputs, e.g. ("theta", "tip") (eq 30's C)."""
        return tuple(self.config.design.feedback)

    def model(self, widths) -> arm_model.ArmModel:
        """The arm (eqs 24-29) with these segment widths.

        Parameters
        ----------
        widths : array_like
            Segment widths relative to nominal, one per segment (``design.n_segments``).

        Returns
        -------
        arm_model.ArmModel
            Built with the config's discretisation.

        Raises
        ------
        arm_model.ModelError
            Widths the model refuses, or a spurious mode.
        """
        d = self.config.design
        return arm_model.build(self.config, n=d.n_segments, discretization=d.discretization, widths=widths)

    def weights(self, model: arm_model.ArmModel):
        """(Q, R, X) of eqs (31), (37) for this model (``performance_index.weights``).

        Parameters
        ----------
        model : arm_model.ArmModel
            The arm.

        Returns
        -------
        tuple of numpy.ndarray
            Q (2N, 2N), R (1, 1), X (2N, 2N).
        """
        d = self.config.design
        return performance_index.weights(model, d.q_scale, d.r_scale, d.initial_state, d.state_weight,
                                         d.deflection_weight)

    def problem(self, model: arm_model.ArmModel) -> design.Problem:
        """The inner-loop problem of one model, built (and checked) once per shape.

        Parameters
        ----------
        model : arm_model.ArmModel
            The arm.

        Returns
        -------
        design.Problem
            Its dimensionless A, B (eq 28), the fed-back outputs' C (eq 30) and Q, R, X (eqs 31, 37).
        """
        return design.Problem.of(model.dimensionless.A, model.dimensionless.B, model.output_matrix(self.outputs),
                                 *self.weights(model))

    def solve(self, widths) -> InnerSolution:
        """J*(w): the ILO at these widths (eqs 41-43), warm-started from the last good gain.

        Parameters
        ----------
        widths : array_like
            Segment widths relative to nominal.

        Returns
        -------
        InnerSolution
            The widths, model, optimal-gain result and Problem; also kept as ``best`` if J is the lowest so far.

        Raises
        ------
        design.DesignError
            No stabilising gain, or a J that fails its checks.
        arm_model.ModelError
            The model refuses these widths.
        """
        self.evaluations += 1
        model = self.model(widths)
        problem = self.problem(model)
        result = design.output_feedback_lqr(problem, K0=self._last_gain, method=self.method)
        self.lyapunov_pairs += result.evaluations
        self._last_gain = result.K
        solution = InnerSolution(np.asarray(widths, dtype=float), model, result, problem)
        if self.best is None or solution.J < self.best.J:
            self.best = solution
        return solution

    def try_solve(self, widths) -> InnerSolution | None:
        """``solve``, or None where it raises DesignError or ModelError (no J for the outer loop)."""
        try:
            return self.solve(widths)
        except (design.DesignError, arm_model.ModelError):
            return None

    def shape_gradient(self, solution: InnerSolution, step: float = 1e-6) -> np.ndarray:
        """dJ*/dw by the adjoint at the converged gain (see module docstring).

        Parameters
        ----------
        solution : InnerSolution
            A converged inner solve.
        step : float
            Central-difference step of dA/dw_k and dB/dw_k (the model only; no Lyapunov solve).

        Returns
        -------
        numpy.ndarray
            dJ*/dw_k = tr(S P dAc/dw_k), one per segment (envelope theorem: dJ/dK = 0 at the optimum).
        """
        result = solution.result
        c = solution.model.output_matrix(self.outputs)
        sp = result.S @ result.P
        kc = result.K @ c
        grad = np.zeros(solution.widths.size)
        for k in range(solution.widths.size):
            dw = np.zeros_like(solution.widths)
            dw[k] = step
            plus, minus = self.model(solution.widths + dw).dimensionless, self.model(solution.widths - dw).dimensionless
            d_ac = ((plus.A - minus.A) - (plus.B - minus.B) @ kc) / (2 * step)
            grad[k] = float(np.sum(sp.T * d_ac))  # tr(S P dAc)
        return grad


@dataclass
class CodesignResult:
    optimizer: str
    widths: np.ndarray
    solution: InnerSolution
    uniform: InnerSolution
    history: list = field(default_factory=list)  # (evaluation, best J so far)
    evaluations: int = 0
    lyapunov_pairs: int = 0
    seconds: float = 0.0
    seed: int | None = None
    converged: bool = False


def width_bounds(config: ArmConfig) -> tuple[float, float]:
    """(min_width_ratio, max_width_ratio): the box of every segment's relative width."""
    return config.beam.min_width_ratio, config.beam.max_width_ratio


def _feasible_steps(widths, direction, lo, hi) -> tuple[float, float]:
    """L_j of step 6: the open interval of s with lo < w + s d < hi."""
    s_lo, s_hi = -np.inf, np.inf
    for w, d in zip(widths, direction):
        if d > 0:
            s_lo, s_hi = max(s_lo, (lo - w) / d), min(s_hi, (hi - w) / d)
        elif d < 0:
            s_lo, s_hi = max(s_lo, (hi - w) / d), min(s_hi, (lo - w) / d)
    return s_lo, s_hi


def volume_preserving_direction(n: int, rng: np.random.Generator) -> np.ndarray:
    """Steps 4-5: +x on a random half of the segments, -x (the same samples) on the other half.

    Parameters
    ----------
    n : int
        Number of segments.
    rng : numpy.random.Generator
        The run's generator.

    Returns
    -------
    numpy.ndarray
        A direction d with sum(d) = 0 (odd n: the segment left over gets 0), so sum(w) = n is kept.
    """
    order = rng.permutation(n)
    half = n // 2
    samples = rng.standard_normal(half)
    direction = np.zeros(n)
    direction[order[:half]] = samples
    direction[order[half:2 * half]] = -samples  # odd n: the one left over stays 0
    return direction


def improving_hit_and_run(config: ArmConfig, seed: int = 0, max_evaluations: int = 300, factor: float = 1.0,
                          mul_tol: float = 1e-6, inner_method: str = "bfgs") -> CodesignResult:
    """OLO of section 6 (steps 1-11), misprints mended as the module docstring says.

    Parameters
    ----------
    config : ArmConfig
        The arm and design settings (``design.n_segments``, feedback, weights).
    seed : int
        Seed of the random directions and steps (a run is reproducible).
    max_evaluations : int
        Inner solves allowed (step 10).
    factor : float
        FACTOR of step 9's TRIM.
    mul_tol : float
        Stop when the step multiplier MUL falls below this (step 10).
    inner_method : str
        The ILO's method (``design.METHODS``).

    Returns
    -------
    CodesignResult
        The best shape, its and the uniform beam's inner solutions, the history (evaluation, J) and counts;
        ``converged`` when MUL fell below ``mul_tol``.
    """
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    objective = ShapeObjective(config, method=inner_method)
    n = config.design.n_segments
    lo, hi = width_bounds(config)
    current = objective.solve(np.ones(n))  # step 2: the uniform beam
    uniform = current
    mul = 1.0  # step 1
    history = [(objective.evaluations, current.J)]
    while objective.evaluations < max_evaluations and mul > mul_tol:  # step 10
        direction = volume_preserving_direction(n, rng)
        s_lo, s_hi = _feasible_steps(current.widths, direction, lo, hi)
        if not s_lo < s_hi:
            continue  # step 6: L_j empty
        step = rng.uniform(s_lo, s_hi) * mul  # steps 6-7
        trial = objective.try_solve(current.widths + step * direction)  # step 8
        if trial is not None and trial.J < current.J:
            current = trial
        else:
            trial_j = trial.J if trial is not None else 2 * current.J
            trim = min(factor * abs(trial_j - current.J) / current.J, 0.5)  # step 9, as meant
            mul -= mul * trim
        objective._last_gain = current.result.K  # warm start from the accepted design
        history.append((objective.evaluations, current.J))
    return CodesignResult(
        optimizer="ihr", widths=current.widths, solution=current, uniform=uniform, history=history,
        evaluations=objective.evaluations, lyapunov_pairs=objective.lyapunov_pairs,
        seconds=time.perf_counter() - start, seed=seed, converged=mul <= mul_tol,
    )


def gradient_descent(config: ArmConfig, max_iterations: int = 100, tol: float = 1e-9,
                     inner_method: str = "bfgs", objective=None) -> CodesignResult:
    """SLSQP on the constant-volume box with the adjoint shape gradient.

    Parameters
    ----------
    config : ArmConfig
        The arm and design settings.
    max_iterations : int
        SLSQP iterations.
    tol : float
        SLSQP's ftol on the scaled J (below).
    inner_method : str
        The ILO's method (``design.METHODS``).
    objective : optional
        What J*(w) is, if not ``ShapeObjective(config, method=inner_method)``: anything with its ``solve``,
        ``try_solve``, ``shape_gradient``, ``best``, ``evaluations`` and ``lyapunov_pairs`` (e.g.
        ``robust.SetObjective``, a set of arms).

    Returns
    -------
    CodesignResult
        The best shape seen, its and the uniform beam's inner solutions, history and counts; ``converged``
        as SLSQP reports.

    Notes
    -----

    J is scaled by its slope at the uniform beam (along the constant-volume
    plane), so that ``tol`` means the same for a plant where the shape buys
    30 % (the rig) as for one where it buys 0.003 % (the paper's motor):
    scaled by J itself, SLSQP would call the latter converged at the start.
    """
    start = time.perf_counter()
    objective = objective if objective is not None else ShapeObjective(config, method=inner_method)
    n = config.design.n_segments
    lo, hi = width_bounds(config)
    uniform = objective.solve(np.ones(n))
    uniform_gradient = objective.shape_gradient(uniform)
    slope = uniform_gradient - uniform_gradient.mean()  # the part along sum(w) = n
    scale = max(float(np.max(np.abs(slope))), 1e-12 * uniform.J)
    history = [(objective.evaluations, uniform.J)]
    # the last point's solution and (once asked for) shape gradient: SLSQP asks for both at each point
    cache: dict[bytes, list] = {uniform.widths.tobytes(): [uniform, uniform_gradient]}

    def solution_at(w):
        key = np.asarray(w, dtype=float).tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = [objective.try_solve(np.asarray(w, dtype=float)), None]
            best = objective.best.J if objective.best is not None else uniform.J
            history.append((objective.evaluations, best))
        return cache[key]

    def fun(w):
        sol, _ = solution_at(w)
        return np.inf if sol is None else sol.J / scale

    def jac(w):
        entry = solution_at(w)
        if entry[0] is None:
            return np.zeros(n)
        if entry[1] is None:
            entry[1] = objective.shape_gradient(entry[0])
        return entry[1] / scale

    res = sopt.minimize(
        fun, np.ones(n), jac=jac, method="SLSQP", bounds=[(lo, hi)] * n,
        constraints=[{"type": "eq", "fun": lambda w: np.sum(w) - n, "jac": lambda w: np.ones(n)}],
        options={"maxiter": max_iterations, "ftol": tol},
    )
    best = objective.best
    return CodesignResult(
        optimizer="gradient", widths=best.widths, solution=best, uniform=uniform, history=history,
        evaluations=objective.evaluations, lyapunov_pairs=objective.lyapunov_pairs,
        seconds=time.perf_counter() - start, seed=None, converged=bool(res.success),
    )


OPTIMIZERS = ("uniform", "ihr", "gradient")


def codesign(config: ArmConfig, shape: str = "gradient", seed: int = 0, **options) -> CodesignResult:
    """The co-design by one of ``OPTIMIZERS``.

    Parameters
    ----------
    config : ArmConfig
        The arm and design settings.
    shape : {"uniform", "ihr", "gradient"}
        "uniform": the ILO on the uniform beam only; "ihr": ``improving_hit_and_run``; "gradient":
        ``gradient_descent``.
    seed : int
        IHR's seed.
    **options
        Passed to the optimiser.

    Returns
    -------
    CodesignResult

    Raises
    ------
    ValueError
        An unknown shape optimiser.
    """
    if shape == "ihr":
        return improving_hit_and_run(config, seed=seed, **options)
    if shape == "gradient":
        return gradient_descent(config, **options)
    if shape == "uniform":
        start = time.perf_counter()
        objective = ShapeObjective(config)
        sol = objective.solve(np.ones(config.design.n_segments))
        return CodesignResult("uniform", sol.widths, sol, sol, [(1, sol.J)], 1, objective.lyapunov_pairs,
                              time.perf_counter() - start, None, True)
    raise ValueError(f"shape must be one of {OPTIMIZERS}, got {shape!r}")
