"""``pilco-lab compare``: sweeps paired run for run, on hand-made run files whose numbers are
known."""

import json

import pytest

from server.cli import main
from server.sweep.compare import load, markdown, metrics


def _run(block, seed, finals, deposits, displaced, changes=None):
    tests = [
        {"distance_cm": d, "deposit": dep, "tower_displaced": dis, "collisions": 0}
        for d, dep, dis in zip(finals, deposits, displaced)
    ]
    return {
        "block": block,
        "setup": 1,
        "seed": seed,
        "changes": changes or {},
        "distance_cm": [10.0, finals[-1]],
        "tests": tests,
        "test_distance_cm": finals,
        "deposits": deposits,
        "test_tower_displaced": displaced,
    }


def _sweep(folder, runs):
    (folder / "runs").mkdir(parents=True)
    for r in runs:
        name = f"B{r['block']}-setup1-seed{r['seed']}-{len(r['changes'])}"
        (folder / "runs" / f"{name}.json").write_text(json.dumps(r))
    return folder


def test_a_shift_of_every_run_is_its_own_interval_and_only_common_runs_count(tmp_path):
    base = _sweep(
        tmp_path / "base",
        [_run(2, s, [0.5 + s, 0.6 + s, 0.7 + s], [True, False, True], [True] * 3) for s in range(4)]
        + [_run(3, 0, [9.0] * 3, [False] * 3, [False] * 3)],  # not in the other: left out
    )
    other = _sweep(
        tmp_path / "other",
        [
            _run(2, s, [1.5 + s, 1.6 + s, 1.7 + s], [True] * 3, [False] * 3, {"episode.x": 1})
            for s in range(4)
        ],
    )
    variants = load(base) + load(other)
    assert [v.name for v in variants] == ["base", "other (episode.x=1)"]
    m = metrics([variants[0].runs[(2, 1, s)] for s in range(4)])
    # finals 0.6, 1.6, 2.6, 3.6: median 2.1; two at most 2 cm; none above 4 cm
    assert m["median_cm"] == pytest.approx(2.1) and m["robust"] == 2 and not m["not_converged"]
    assert m["deposits"] == pytest.approx(2 / 3) and m["near"] == 3  # 0.5, 0.6, 0.7
    assert m["near_deposits"] == pytest.approx(2 / 3) and m["displaced"] == 1.0

    text = markdown(variants)
    assert "4 runs in common" in text and "B3" not in text.split("## All runs")[0]
    assert "| other (episode.x=1) | final median (cm) | +1.00 | [+1.00, +1.00] | yes |" in text
    # finals 0.6, 1.6, 2.6, 3.6 -> 1.6, 2.6, 3.6, 4.6: the run of seed 1 leaves the 2 cm
    assert "| other (episode.x=1) | runs <= 2 cm | -0.25 | [-0.75, +0.00] | no |" in text
    assert "| other (episode.x=1) | deposit share | +0.33 | [+0.33, +0.33] | yes |" in text
    assert "| other (episode.x=1) | displaced share | -1.00 | [-1.00, -1.00] | yes |" in text


def test_the_command_writes_the_table_and_refuses_a_single_variant(tmp_path, capsys):
    a = _sweep(tmp_path / "a", [_run(2, s, [1.0], [True], [False]) for s in range(2)])
    b = _sweep(tmp_path / "b", [_run(2, s, [9.0], [False], [True]) for s in range(2)])
    assert main(["compare", str(a), str(b), "--out", str(tmp_path / "c.md")]) == 0
    assert "did not converge" in capsys.readouterr().out
    assert "B2 s0 (9.00), B2 s1 (9.00)" in (tmp_path / "c.md").read_text()
    with pytest.raises(SystemExit):
        main(["compare", str(a)])
