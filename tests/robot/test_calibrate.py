"""The servo landing-error model and the calibration's landing measurement, against the
model's own definition and the simulator's ground truth."""

import numpy as np

from server.calibrate import landing_errors, learning_figures, table
from server.robot.config import RigSettings, ServoModel
from server.robot.sim.world import JERK_GAIN, RepeatableError


def test_the_repeatable_error_is_a_fixed_function_of_the_angle_with_the_set_std():
    err = RepeatableError(1.5, 20.0, unit=0)
    angles = np.linspace(-60, 60, 4001)
    values = np.array([err(np.full(4, a)) for a in angles])  # (angles, servos)
    np.testing.assert_array_equal(err(np.full(4, 10.0)), err(np.full(4, 10.0)))
    np.testing.assert_allclose(values.std(0) / JERK_GAIN, 1.5, rtol=0.35)
    assert np.abs(np.diff(values, axis=0)).max() < 0.1  # smooth: < 0.1 deg per 0.03 deg step
    other = RepeatableError(1.5, 20.0, unit=1)
    assert not np.allclose(other(np.full(4, 10.0)), err(np.full(4, 10.0)))
    np.testing.assert_array_equal(RepeatableError(0.0, 20.0, 0)(np.full(4, 3.0)), np.zeros(4))


def _servo(**kw):
    return RigSettings(servo=ServoModel(**kw))


def test_landing_errors_separate_the_repeatable_from_the_random_part():
    base = {"sway": 0.0, "backlash": 0.0}
    quiet = landing_errors(_servo(jerk=0.0, repeatable=0.0, **base), targets=4, visits=4)
    # what remains depends on the path alone: the deadband, and a soft arm still settling
    assert quiet["total_cm"] < 0.3
    rep = landing_errors(_servo(jerk=0.0, repeatable=1.5, **base), targets=4, visits=4)
    assert rep["repeatable_cm"] > 0.3 and rep["random_cm"] < quiet["total_cm"] + 0.02
    rnd = landing_errors(_servo(jerk=1.5, repeatable=0.0, **base), targets=4, visits=4)
    assert rnd["random_cm"] > 0.3 and rnd["repeatable_cm"] < rnd["random_cm"]
    assert rnd["vertical_over_horizontal"] > 1.0  # shoulder and elbow get twice the error


def test_the_table_compares_the_learning_figures_with_the_papers_ranges():
    runs = [
        {
            "seed": s,
            "trials": [
                {"model_noise_cm": None},
                {"model_noise_cm": [0.6, 0.8, 1.0], "model_snr": [3, 4, 5]},
            ],
            "test_distance_cm": [1.0, 1.2, 3.0],
        }
        for s in (0, 1)
    ]
    figures = learning_figures(runs)
    assert figures["final_cm"] == [1.2, 1.2]
    landing = {
        "targets": 4,
        "visits": 4,
        "repeatable_cm": 0.5,
        "random_cm": 0.4,
        "total_cm": 0.6,
        "vertical_over_horizontal": 2.0,
    }
    text = table(landing, figures, {"sim.servo.jerk": 0.6})
    noise = "| Sec. V: inferred system noise std | 0.5-2 | 0.80 (0.60-1.00) | 100% inside |"
    final = "| Table III: distance at T, about the noise level | 0.6-1.4 | 1.20 (1.20-1.20) |"
    assert noise in text and final + " 100% inside |" in text
    low = learning_figures([{**r, "test_distance_cm": [0.3, 0.4, 0.5]} for r in runs])
    assert final.replace("1.20", "0.40") + " 100% below |" in table(landing, low, {})
    assert "`sim.servo.jerk=0.6`" in text


def test_calibrate_refuses_more_than_one_value_before_running(tmp_path, capsys):
    import pytest

    from server.cli import main

    with pytest.raises(SystemExit) as e:
        main(["calibrate", "--set", "sim.servo.jerk=0.6,1.8", "--out", str(tmp_path)])
    assert e.value.code == 2
    assert "one value" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())
