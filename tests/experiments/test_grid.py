"""``--set`` paths and values, checked against the typed settings before anything runs."""

import json
import subprocess
import sys

import pytest

from server.sweep import SettingError, make_plan, parse_set
from server.sweep.grid import apply, split_values


def test_values_take_the_settings_types():
    assert parse_set("sim.servo.jerk=0,0.9,1.8") == ("sim.servo.jerk", [0.0, 0.9, 1.8])
    assert parse_set("learner.restarts=0,2") == ("learner.restarts", [0, 2])
    assert parse_set("sim.tower.position=[0.15,0.03],[0.2,0]") == (
        "sim.tower.position",
        [[0.15, 0.03], [0.2, 0.0]],
    )
    assert parse_set("learner.noise_floor=null,0.005")[1] == [None, 0.005]


def test_commas_inside_brackets_stay_in_their_value():
    assert split_values("0, [1,2], (3,4)") == ["0", "[1,2]", "(3,4)"]


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("sim.servo.jerkk=1", "sim.servo has centre, us_per_degree"),
        ("rig.servo.jerk=1", "paths start with sim, episode, learner"),
        ("sim.servo=1", "is a group: name one of centre"),
        ("sim.servo.jerk.x=1", "sim.servo.jerk is a value, not a group"),
        ("learner.restart=1", "learner has horizon, policy_maxiter, restarts"),
        ("learner.horizon=5", "follows episode.horizon"),
        ("learner.seed=1", "the run's seed"),
        ("sim.servo.jerk=fast", "sim.servo.jerk: Input should be a valid number"),
        ("sim.servo.jerk=-1", "sim.servo.jerk: Input should be greater than or equal to 0"),
        ("episode.horizon=0", "episode.horizon: Input should be greater than or equal to 1"),
        ("learner.restarts=1.5", "learner.restarts: Input should be a valid integer"),
        ("sim.servo.jerk", "write PATH=VALUE"),
        ("sim.servo.jerk=1,,2", "an empty value"),
        ("sim.servo.jerk=1,1.0", "a value is given twice"),
        ("sim.limits.u_min=[1]", "sim.limits.u_min: Input should be a valid number"),
        ("sim.camera.width=1.5", "sim.camera.width: Input should be a valid integer"),
    ],
)
def test_wrong_paths_and_values_are_refused_with_a_reason(text, says):
    with pytest.raises(SettingError) as e:
        parse_set(text)
    assert says in str(e.value), str(e.value)


def test_combinations_are_checked_too():
    with pytest.raises(SettingError, match="twice"):
        make_plan([2], [1], [0], 2, 1, ["learner.restarts=0", "learner.restarts=1"])
    plan = make_plan([2, 3], [1], [0, 1], 2, 1, ["sim.servo.jerk=0,1.8", "learner.restarts=0,2"])
    assert len(list(plan.runs())) == 2 * 2 * 2 * 2
    assert plan.settings()[0] == (("sim.servo.jerk", 0.0), ("learner.restarts", 0))


def test_applied_changes_reach_the_settings():
    rig, episode, learner = apply(
        {"sim.servo.jerk": 0.9, "episode.horizon": 8, "learner.restarts": 2}
    )
    assert rig.servo.jerk == 0.9 and rig.servo.speed == 200.0
    assert episode.horizon == 8 and learner == {"restarts": 2}


def test_run_names_are_unique_and_safe():
    plan = make_plan([2], [1, 2], [0, 1], 1, 0, ["sim.tower.position=[0.15,0.03],[0.15,0.04]"])
    names = [r.name for r in plan.runs()]
    assert len(set(names)) == len(names)
    assert all("/" not in n and " " not in n for n in names)


def test_the_command_refuses_before_anything_runs(tmp_path):
    out = tmp_path / "sweep"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "server.cli",
            "sweep",
            "--seeds",
            "0-3",
            "--set",
            "sim.servo.jerkk=0,1",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2, p.stderr
    assert "unknown setting 'sim.servo.jerkk'" in p.stderr
    assert not out.exists()


def test_seed_ranges_and_block_names(tmp_path):
    from server.cli import parse_seeds

    assert parse_seeds(["0-3", "7"]) == [0, 1, 2, 3, 7]
    with pytest.raises(ValueError):
        parse_seeds(["3-1"])
    json.dumps(parse_seeds(["0"]))
