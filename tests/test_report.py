"""Chi and metric tables for any number of outputs and intervals."""

import math

from toolbox.report import (
    chi_table,
    entry,
    format_failures,
    format_metrics,
    interval_letters,
    one_line,
    side_by_side_table,
)


def metrics(chi, median=1.5, failures=0):
    return {
        "chi": chi,
        "step_time_ms": {"median": median, "p90": 2.0, "max": 3.0},
        "solver_failures": failures,
    }


def test_interval_letters():
    assert interval_letters(0) == []
    assert interval_letters(3) == ["a", "b", "c"]
    assert interval_letters(28)[25:] == ["z", "aa", "ab"]


def test_chi_table_one_output_three_intervals():
    table = chi_table({"pend": metrics({"q": [1.0, 2.5, 0.125]}, failures=2)})
    header, rule, row = table.strip().splitlines()
    assert header == "| run | q (a) | q (b) | q (c) | step ms (median) | failures |"
    assert rule == "|---|---|---|---|---|---|"
    assert row == "| pend | 1.00 | 2.50 | 0.12 | 1.500 | 2 |"


def test_chi_table_with_reference_and_uneven_entries():
    entries = {
        "nominal": metrics({"th1": [1.0, 2.0], "th2": [3.0, 4.0]}),
        "short": metrics({"th1": [5.0], "th2": [math.nan]}),
    }
    table = chi_table(entries, reference={"nominal": {"th1": [9.9, 8.8]}})
    lines = table.strip().splitlines()
    assert lines[0].startswith("| run | th1 (a) | th2 (a) | th1 (b) | th2 (b) |")
    assert lines[2] == "| nominal | 1.00 [9.9] | 3.00 | 2.00 [8.8] | 4.00 | 1.500 | 0 |"
    assert lines[3] == "| short | 5.00 | nan | - | - | 1.500 | 0 |"


def test_format_metrics_any_intervals_and_labels():
    text = format_metrics("run", metrics({"elbow_angle": [0.5, 1.0, 1.5]}))
    lines = text.splitlines()
    assert lines[1].split() == ["chi", "(rad^2)", "a", "b", "c"]
    assert lines[2].split() == ["elbow_angle", "0.500", "1.000", "1.500"]
    assert lines[4].strip() == "solves not converged: 0"
    text = format_metrics("run", {**metrics({"q": [1.0]}), "solver_failures": 328}, steps=2667)
    assert text.splitlines()[-1].strip().startswith("solves not converged: 328 of 2667 (the best")


def test_side_by_side_table_sums_chi_per_output():
    tables = {
        "bobyqa": {"x": metrics({"q": [1.0, 2.0, 3.0]})},
        "sqp": {"x": metrics({"q": [0.5, 0.5, 0.5]}, failures=1)},
    }
    lines = side_by_side_table(tables).strip().splitlines()
    assert lines[0] == (
        "| run | bobyqa chi q | bobyqa step ms | bobyqa failures "
        "| sqp chi q | sqp step ms | sqp failures |"
    )
    assert lines[2] == "| x | 6.000 | 1.500 / 2.000 | 0 | 1.500 | 1.500 / 2.000 | 1 |"


def test_entry_and_failures():
    e = entry({**metrics({"q": [1.0]}), "step_info": {"q": []}}, "NMPC")
    assert e["controller"] == "NMPC" and e["chi"] == {"q": [1.0]} and e["step_info"] == {"q": []}
    assert format_failures({"a": "ValueError: x", "b": "KeyError"}).splitlines() == [
        "toolbox: run a failed: ValueError: x",
        "toolbox: run b failed: KeyError",
    ]


def test_one_line_keeps_the_type_and_the_whole_message_on_one_line():
    assert one_line(ValueError("bad\n  more detail")) == "ValueError: bad more detail"
    assert one_line(KeyError()) == "KeyError"
    assert one_line(ValueError("a\nb"), with_type=False) == "a b"
    assert one_line("No space left\non device") == "No space left on device"
