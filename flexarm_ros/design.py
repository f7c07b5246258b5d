"""Static output-feedback LQR, eqs (30)-(40): the paper's inner loop (ILO).

For  q' = A q + B u,  y = C q,  u = -K y  and the cost (eqs 31, 37)

    J(K) = 1/2 tr(P X),   Ac^T P + P Ac + Q + C^T K^T R K C = 0   (eq 38)
    Ac = A - B K C                                                 (eq 32)

the gradient follows from the adjoint (Lagrange multiplier) S of eq (39),

    Ac S + S Ac^T + X = 0                                          (eq 39)
    dJ/dK = R K C S C^T - B^T P S C^T,

and eq (40) is its stationarity condition. ``output_feedback_lqr`` is a plain
function usable on any system, like ``control.lqr``.

Both Lyapunov equations share one real Schur form of Ac (Bartels-Stewart:
one ``schur``, two triangular Sylvester solves). Each cost is checked twice:
the Lyapunov residual, and tr(P X) against tr(S Qbar), which must agree for
any stable Ac; a J that fails either, is not finite or not positive is
rejected (``NumericalError``), never optimised towards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.optimize as sopt
from scipy.linalg import lapack

METHODS = ("moerder-calise", "bfgs")
STALLED_GTOL = 1e-5  # eq (40) residual accepted when J is flat to rounding along the search direction


class DesignError(RuntimeError):
    """No acceptable gain: none stabilising found, or the numbers cannot be trusted."""


class UnstableGain(DesignError):
    """A - B K C is not asymptotically stable, so J is infinite."""


class NumericalError(DesignError):
    """A Lyapunov solution that fails its residual or cross-check."""


@dataclass(frozen=True)
class Evaluation:
    """J, its gradient and the Lyapunov solutions at one gain."""

    K: np.ndarray
    J: float
    gradient: np.ndarray
    P: np.ndarray
    S: np.ndarray
    abscissa: float  # largest real part of the closed-loop eigenvalues


@dataclass(frozen=True)
class OutputFeedbackResult:
    K: np.ndarray
    J: float
    P: np.ndarray
    S: np.ndarray
    iterations: int
    converged: bool
    residual: float  # ||R K C S C^T - B^T P S C^T|| / ||B^T P S C^T||: eq (40) stationarity
    evaluations: int  # cost evaluations (each is one Schur form and two triangular solves)
    method: str
    abscissa: float

    @property
    def gradient_norm(self) -> float:
        return self.residual


@dataclass(frozen=True)
class Problem:
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    X: np.ndarray

    @classmethod
    def of(cls, A, B, C, Q, R, X) -> "Problem":
        A, B, C, Q, R, X = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, C, Q, R, X))
        n = A.shape[0]
        shapes = {"A": (A, (n, n)), "B": (B, (n, B.shape[1])), "C": (C, (C.shape[0], n)), "Q": (Q, (n, n)),
                  "R": (R, (B.shape[1], B.shape[1])), "X": (X, (n, n))}
        for name, (m, shape) in shapes.items():
            if m.shape != shape:
                raise ValueError(f"{name} has shape {m.shape}, expected {shape}")
            if not np.all(np.isfinite(m)):
                raise ValueError(f"{name} has non-finite entries")
        for name, m in (("Q", Q), ("R", R), ("X", X)):
            if not np.allclose(m, m.T, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(m).max())):
                raise ValueError(f"{name} must be symmetric")
        if np.linalg.eigvalsh(R).min() <= 0:
            raise ValueError("R must be positive definite")
        return cls(A, B, C, Q, R, X)

    def gain_shape(self) -> tuple[int, int]:
        return self.B.shape[1], self.C.shape[0]

    @property
    def stability_margin(self) -> float:
        """How far left of the imaginary axis every closed-loop pole must be to count as stable.

        Rounding puts an undamped pole at about eps * ||A|| either side of the
        axis, so anything closer than this cannot be told from undamped and its
        J (which grows like 1 / margin) from garbage.
        """
        return 1e-10 * max(1.0, np.linalg.norm(self.A, 1))


def _lyapunov_pair(ac: np.ndarray, qbar: np.ndarray, x: np.ndarray, margin: float):
    """P and S of eqs (38)-(39) from one real Schur form of Ac, plus Ac's spectral abscissa."""
    t, u = sla.schur(ac, output="real")
    abscissa = float(np.max(np.diag(t)))  # standardised real Schur form: 2x2 blocks carry the real part on the diagonal
    if not abscissa < -margin:
        raise UnstableGain(f"closed loop not asymptotically stable (max Re(eig) = {abscissa:.3g})")
    c_p = -(u.T @ qbar @ u)
    p_t, scale_p, info_p = lapack.dtrsyl(t, t, c_p, trana="T", tranb="N")  # T^T P + P T = C
    c_s = -(u.T @ x @ u)
    s_t, scale_s, info_s = lapack.dtrsyl(t, t, c_s, trana="N", tranb="T")  # T S + S T^T = C
    if info_p < 0 or info_s < 0:
        raise NumericalError("LAPACK trsyl rejected its arguments")
    p = u @ (p_t / scale_p) @ u.T
    s = u @ (s_t / scale_s) @ u.T
    return 0.5 * (p + p.T), 0.5 * (s + s.T), abscissa


def evaluate(problem: Problem, K, check_tol: float = 1e-6) -> Evaluation:
    """J(K) and dJ/dK, or UnstableGain / NumericalError."""
    K = np.asarray(K, dtype=float).reshape(problem.gain_shape())
    if not np.all(np.isfinite(K)):
        raise NumericalError("gain has non-finite entries")
    A, B, C, Q, R, X = problem.A, problem.B, problem.C, problem.Q, problem.R, problem.X
    ac = A - B @ K @ C  # eq (32)
    kc = K @ C
    qbar = Q + kc.T @ R @ kc
    P, S, abscissa = _lyapunov_pair(ac, qbar, X, problem.stability_margin)
    j_p = 0.5 * float(np.sum(P * X))  # eq (37): 1/2 tr(P X)
    j_s = 0.5 * float(np.sum(S * qbar))  # the same cost from the adjoint
    residual = np.linalg.norm(ac.T @ P + P @ ac + qbar) / max(np.linalg.norm(qbar), 1e-300)
    if not (np.isfinite(j_p) and j_p > 0):
        raise NumericalError(f"J = {j_p!r} is not a finite positive number")
    if abs(j_p - j_s) > check_tol * abs(j_p) or residual > check_tol:
        raise NumericalError(
            f"Lyapunov solution not trustworthy: tr(PX)/2 = {j_p:.6g} vs tr(S Qbar)/2 = {j_s:.6g}, "
            f"relative residual {residual:.2g} (closed loop too close to undamped?)"
        )
    scs = C @ S @ C.T
    gradient = R @ K @ scs - B.T @ P @ S @ C.T
    return Evaluation(K=K, J=j_p, gradient=gradient, P=P, S=S, abscissa=abscissa)


def stationarity_residual(problem: Problem, ev: Evaluation) -> float:
    target = problem.B.T @ ev.P @ ev.S @ problem.C.T
    return float(np.linalg.norm(ev.gradient) / max(np.linalg.norm(target), 1e-300))


def spectral_abscissa(problem: Problem, K) -> float:
    K = np.asarray(K, dtype=float).reshape(problem.gain_shape())
    return float(np.max(np.linalg.eigvals(problem.A - problem.B @ K @ problem.C).real))


def stabilizing_gain(problem: Problem, K0=None) -> np.ndarray:
    """A gain with A - B K C asymptotically stable, with margin.

    Uses K0 if it stabilises. Otherwise minimises the closed-loop spectral
    abscissa from K0 (or zero) with Nelder-Mead (derivative-free: the abscissa
    is not smooth where eigenvalues cross) and returns the most stable gain it
    finds: starting the cost descent from a barely stable gain would start it
    from an ill-conditioned Lyapunov solution.
    """
    shape = problem.gain_shape()
    start = np.zeros(shape) if K0 is None else np.asarray(K0, dtype=float).reshape(shape)
    if spectral_abscissa(problem, start) < -problem.stability_margin:
        return start
    x0 = start.reshape(-1)
    scale = max(1.0, np.linalg.norm(x0))
    simplex = np.vstack([x0] + [x0 + 0.1 * scale * e for e in np.eye(x0.size)])
    best = sopt.minimize(lambda k: spectral_abscissa(problem, k), x0, method="Nelder-Mead",
                         options={"initial_simplex": simplex, "maxfev": 200 * x0.size, "xatol": 1e-6 * scale, "fatol": 1e-9})
    if not best.fun < -problem.stability_margin:
        raise DesignError(
            "no stabilising output-feedback gain found: the spectral-abscissa search from "
            f"{x0.tolist()} got no closed-loop pole further left than {best.fun:.3g} "
            f"(needed < {-problem.stability_margin:.3g}); these outputs cannot damp every mode of this plant"
        )
    return best.x.reshape(shape)


def _first_evaluation(problem: Problem, K0) -> Evaluation:
    try:
        return evaluate(problem, stabilizing_gain(problem, K0))
    except NumericalError:
        raise
    except UnstableGain as err:  # stable by the eigenvalues but not by the Schur form: marginal
        raise DesignError(f"initial gain is only marginally stabilising: {err}") from None


def _accept(problem: Problem, ev: Evaluation, direction: np.ndarray, max_halvings: int = 40):
    """Backtrack along ``direction`` until Ac stays stable, the cost checks pass and J decreases (Armijo)."""
    slope = float(np.sum(ev.gradient * direction))
    if slope >= 0:
        return None, 0
    step, tries = 1.0, 0
    while tries < max_halvings:
        tries += 1
        try:
            trial = evaluate(problem, ev.K + step * direction)
            if trial.J <= ev.J + 1e-4 * step * slope:
                return trial, tries
        except DesignError:
            pass
        step *= 0.5
    return None, tries


def output_feedback_lqr(A, B, C, Q, R, X, K0=None, method: str = "moerder-calise",
                        rtol: float = 1e-10, gtol: float = 1e-7, max_iterations: int = 500) -> OutputFeedbackResult:
    """Optimal static output feedback u = -K y for J = 1/2 tr(P X) (eqs 30-40).

    method "moerder-calise": the paper's ILO, the update K + gamma (Kbar - K) with
    Kbar = R^-1 B^T P S C^T (C S C^T)^-1 (eq 40), gamma halved until the loop
    stays stable and J decreases. "bfgs": quasi-Newton on dJ/dK with the same
    safeguarded line search. Stops when the eq (40) residual is below ``gtol``
    or J improves by less than ``rtol`` relatively (the paper's criterion).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    problem = Problem.of(A, B, C, Q, R, X)
    ev = _first_evaluation(problem, K0)
    evaluations = 1
    size = ev.K.size
    inverse_hessian = None
    restarted = False
    converged = False
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        if stationarity_residual(problem, ev) < gtol:
            converged = True
            break
        if method == "moerder-calise":
            kbar = np.linalg.solve(problem.R, problem.B.T @ ev.P @ ev.S @ problem.C.T)
            kbar = np.linalg.solve((problem.C @ ev.S @ problem.C.T).T, kbar.T).T  # eq (40)
            direction = kbar - ev.K
        else:
            if inverse_hessian is None:
                inverse_hessian = np.eye(size) / max(np.linalg.norm(ev.gradient), 1e-300) * max(1.0, np.linalg.norm(ev.K))
            direction = -(inverse_hessian @ ev.gradient.reshape(-1)).reshape(ev.K.shape)
        trial, tries = _accept(problem, ev, direction)
        evaluations += tries
        if trial is None and method == "bfgs" and not restarted:
            inverse_hessian, restarted = None, True  # restart from steepest descent once
            continue
        if trial is None:
            # No step lowers J at working precision: a minimum if eq (40) nearly holds.
            converged = stationarity_residual(problem, ev) < STALLED_GTOL
            break
        restarted = False
        if method == "bfgs":
            s = (trial.K - ev.K).reshape(-1)
            yv = (trial.gradient - ev.gradient).reshape(-1)
            sy = float(s @ yv)
            if sy > 1e-12 * np.linalg.norm(s) * np.linalg.norm(yv):
                rho = 1.0 / sy
                eye = np.eye(size)
                inverse_hessian = (eye - rho * np.outer(s, yv)) @ inverse_hessian @ (eye - rho * np.outer(yv, s)) + rho * np.outer(s, s)
        improvement = (ev.J - trial.J) / ev.J
        ev = trial
        if improvement < rtol:
            converged = True
            break
    return OutputFeedbackResult(
        K=ev.K, J=ev.J, P=ev.P, S=ev.S, iterations=iterations, converged=converged,
        residual=stationarity_residual(problem, ev), evaluations=evaluations, method=method, abscissa=ev.abscissa,
    )
