"""The ``flexarm`` command line is a contract other tools script against."""

import json
import subprocess
import sys

import numpy as np
import pytest


def flexarm(*args):
    return subprocess.run([sys.executable, "-m", "flexarm_ros.cli", *args], capture_output=True, text=True, timeout=120)


def test_given_the_rig_when_model_is_asked_for_json_then_it_prints_the_documented_object():
    run = flexarm("model", "--config", "config/rig.yaml", "--n", "6", "--discretization", "fe", "--json")
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out["n"] == 6 and out["discretization"] == "fe"
    assert {"eta", "kappa", "zeta", "mu", "k0", "k1"} <= set(out["constants"])
    freqs = np.array(out["frequencies"])
    assert np.all(np.diff(freqs) > 0) and freqs[0] > 0
    np.testing.assert_allclose(np.array(out["frequencies_hz"]), freqs / (2 * np.pi * out["constants"]["c_s"]))
    a, b, c = (np.array(out[k]) for k in "ABC")
    states = 2 * (2 * 6 + 1)
    assert a.shape == (states, states) and b.shape == (states, 1) and c.shape == (2, states)


def test_given_a_width_profile_when_model_is_built_then_a_wider_root_segment_raises_the_first_frequency():
    """The root carries the largest bending moment; widening it stiffens (w^3) far more than it adds mass (w)."""
    uniform = json.loads(flexarm("model", "--n", "4", "--json").stdout)
    wide_root = json.loads(flexarm("model", "--n", "4", "--widths", "1.5,1,1,1", "--json").stdout)
    assert wide_root["frequencies"][0] > uniform["frequencies"][0]


def test_given_the_rig_when_designing_then_json_has_gain_in_both_unit_systems_and_the_file_is_written(tmp_path):
    out_file = tmp_path / "design.json"
    run = flexarm("design", "--n", "6", "--feedback", "theta,tip", "--shape", "gradient", "--out", str(out_file),
                  "--json")
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    for key in ("J", "gain", "gain_si", "widths", "evaluations", "seconds", "residual", "A", "B", "C", "Q", "R", "X"):
        assert key in out, key
    assert len(out["gain"]) == 2 and len(out["gain_si"]) == 2
    assert out["J"] < out["J_uniform"]
    assert sum(out["widths"]) == pytest.approx(6.0)
    # the SI gain is the dimensionless one through the voltage and length scales of eq (27)
    model = json.loads(flexarm("model", "--n", "6", "--json").stdout)["constants"]
    np.testing.assert_allclose(out["gain_si"],
                               np.array(out["gain"]) / model["u_per_volt"] / np.array([1.0, model["length_m"]]))
    saved = json.loads(out_file.read_text())
    assert saved["gain_si"] == out["gain_si"]


@pytest.mark.parametrize(
    "args, words",
    [
        (("model", "--config", "does/not/exist.yaml"), "cannot read"),
        (("model", "--n", "2"), "n_segments"),
        (("design", "--feedback", "elbow"), "feedback"),
        (("model", "--widths", "1,x,1,1"), "widths"),
        (("model", "--n", "4", "--widths", "1,1,1"), "4 segment widths"),
        (("model", "--config", "paper", "--n", "30"), "spurious"),
        (("frobnicate",), "invalid choice"),
    ],
)
def test_given_bad_input_when_run_then_it_exits_nonzero_with_one_clear_line(args, words):
    run = flexarm(*args)
    assert run.returncode != 0
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], run.stderr


def test_given_a_malformed_config_when_run_then_the_error_names_the_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    text = open("config/rig.yaml").read().replace("resistance_ohm: 1.5", "resistance_ohm: -1.5")
    bad.write_text(text)
    run = flexarm("model", "--config", str(bad))
    assert run.returncode == 1 and "motor.resistance_ohm" in run.stderr
