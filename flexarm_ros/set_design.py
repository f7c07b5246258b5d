"""``flexarm design --payloads-kg ... [--robust mean|worst] [--gear]``: a design for a set of arms, as a record.

Ties ``robust`` (the set's objective), ``gear_ratio`` (the ratio as a design variable) and
``codesign.gradient_descent`` (the beam) together, checks the final static gain on every arm's
sampled loop (``robust_compensator.check_static_on_set``) and writes what ``design_record`` writes
for one arm, plus the set: its labels, each arm's J, the weights, and the gear ratio.
"""

from __future__ import annotations

import numpy as np

from . import arm_model, codesign, design_record, gear_ratio, robust, robust_compensator
from .parameters import ArmConfig

RATE_HZ = 200.0  # the controller's check rate


def design_set(config: ArmConfig, payloads_kg=None, mode: str = "mean", gear: bool = False, shape: str = "gradient",
               rate_hz: float = RATE_HZ, min_decay_rate_per_s: float = 0.05):
    """The static gain and beam for a set of payloads (or the config alone), optionally with the gear ratio.

    Parameters
    ----------
    config : ArmConfig
        The base arm; the record is for it (with the optimised gear ratio if ``gear``).
    payloads_kg : sequence of float, optional
        Tip masses of the set; None: the config's arm alone.
    mode : {"mean", "worst"}
        The set's cost (``robust``).
    gear : bool
        Optimise the gear ratio with the beam (``gear_ratio.codesign_with_gear``).
    shape : {"gradient", "uniform"}
        The beam: co-designed, or uniform.
    rate_hz, min_decay_rate_per_s : float
        The sampled-loop check every arm must pass.

    Returns
    -------
    (dict, robust.SetObjective, codesign.CodesignResult)
        The design record (``design_record.record`` with ``arm_set`` and ``gear_ratio`` added), the
        objective (its ``gear_ratio`` the design's) and the optimiser's result.

    Raises
    ------
    ValueError
        A shape other than gradient/uniform, bad payloads, or a config without physical data.
    design.DesignError
        No common stabilising gain.
    gain_check.GainError
        The final gain does not stabilise some arm's sampled loop with the margin.
    """
    if shape not in ("gradient", "uniform"):
        raise ValueError(f"a set or gear-ratio design takes --shape gradient or uniform, got {shape!r}")
    if gear and shape == "uniform":
        raise ValueError("--gear needs --shape gradient (the ratio is optimised with the beam)")
    if payloads_kg is not None:
        arm_set = robust.ArmSet.payloads(config, payloads_kg)
    else:
        arm_set = robust.ArmSet((config,), (f"{config.tip.mass_kg:g} kg",))
    objective = robust.SetObjective(arm_set, mode=mode)
    reference_ratio = config.motor.gear_ratio
    if gear and shape == "gradient":
        result, ratio = gear_ratio.codesign_with_gear(objective)
    elif shape == "gradient":
        result, ratio = codesign.gradient_descent(config, objective=objective), reference_ratio
    else:
        sol = objective.solve(np.ones(config.design.n_segments))
        result = codesign.CodesignResult("uniform", sol.widths, sol, sol, [(1, sol.J)], 1, objective.lyapunov_pairs)
        ratio = reference_ratio
    best = result.solution
    base = gear_ratio.with_gear_ratio(config, ratio)
    models = [arm.model for arm in best.arms]
    record_model = arm_model.build(base, widths=best.widths)
    gain_si = record_model.gain_to_si(best.arms[0].result.K.reshape(-1), tuple(config.design.feedback))
    robust_compensator.check_static_on_set(models, gain_si, rate_hz, min_decay_rate_per_s, arm_set.labels)
    rec = design_record.record(base, result)
    rec.update(constants=record_model.consts.as_dict(), frequencies_hz=record_model.frequencies_hz)
    rec["arm_set"] = {
        "labels": list(arm_set.labels),
        "payloads_kg": [c.tip.mass_kg for c in arm_set.configs],
        "mode": mode,
        "smooth_max_temperature": objective.temperature if mode == "worst" else None,
        "J": best.costs,
        "weights": best.weights,
        "J_uniform": result.uniform.costs,
        "checked_at_hz": rate_hz,
        "min_decay_rate_per_s": min_decay_rate_per_s,
    }
    rec["gear_ratio"] = {"optimised": bool(gear), "ratio": ratio, "reduction": 1.0 / ratio,
                         "start_ratio": reference_ratio, "start_reduction": 1.0 / reference_ratio}
    return rec, objective, result


def with_set_compensator(rec: dict, objective: robust.SetObjective, result: codesign.CodesignResult, order: int,
                         limits, rate_hz: float = RATE_HZ, min_decay_rate_per_s: float = 0.05) -> dict:
    """The set design's record with one order-k compensator for every arm of its beam (checked on each).

    Parameters
    ----------
    rec : dict
        ``design_set``'s record; its ``gain_si`` starts the design.
    objective : robust.SetObjective
        The set (at the design's gear ratio).
    result : codesign.CodesignResult
        ``design_set``'s result (its beam).
    order : int
        Compensator states.
    limits : weights.BrysonLimits
    rate_hz, min_decay_rate_per_s : float
        The control rate and the controller's margin, checked on every arm.

    Returns
    -------
    dict
        The record with the law (``design_record.with_law``) and in ``arm_set`` each arm's compensator J
        (with the camera's delay and without), the prescribed decay reached and whether it converged.
    """
    models = [arm.model for arm in result.solution.arms]
    designed = robust_compensator.design_for_set(models, objective.arm_set.configs, order, rec["gain_si"],
                                                      limits, rate_hz, objective.mode,
                                                      min_decay_rate_per_s=min_decay_rate_per_s,
                                                      labels=objective.arm_set.labels)
    out = design_record.with_law(rec, designed.law, rate_hz)
    out["arm_set"] = {**rec["arm_set"], "compensator_J": designed.costs[:, 0], "compensator_J_no_delay":
                      designed.costs[:, 1], "compensator_decay_per_s": designed.decay_rate_per_s,
                      "compensator_converged": designed.converged}
    return out
