"""Figures: Figure objects without pyplot or a forced backend; one gain panel per actuator."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from toolbox.models import ActuatorFault
from toolbox.plotting import plot_overlay, plot_result, plot_tool, save_figure
from toolbox.result import Result, RunFacts


def facts(n_u=2, faults=()):
    labels = {"outputs": ["th1", "th2"], "inputs": [f"tau{i + 1}" for i in range(n_u)]}
    return RunFacts("made", 0.01, labels, (0, 1), (0,), 0, faults=tuple(faults))


def synthetic(n=50, n_u=2, gain_hat=None):
    """A Result of a made-up run: 2 outputs, ``n_u`` inputs, a fault on every input at 0.3 s."""
    t = np.arange(n + 1) * 0.01
    true_gains = np.ones((n, n_u))
    true_gains[t[:-1] >= 0.3] = 0.5
    stats = {"step_time": np.full(n, 1e-3)}
    if gain_hat is not None:
        stats["gain_hat"] = gain_hat
    return Result(
        time=t,
        states=np.column_stack([np.sin(t), np.cos(t), np.zeros((n + 1, 2))]),
        inputs=np.ones((n, n_u)),
        references=np.zeros((n + 1, 2)),
        actuator_gains=true_gains,
        stats=stats,
        facts=facts(n_u, [ActuatorFault(actuator=0, gain=0.5, start_time=0.3)]),
    )


def gain_panels(fig):
    return [ax.get_ylabel() for ax in fig.axes if ax.get_ylabel().endswith("gain")]


def test_plot_result_returns_a_figure_and_saves(tmp_path):
    fig = plot_result(synthetic(), path=tmp_path / "r.png", title="run")
    assert isinstance(fig, Figure)
    assert [ax.get_ylabel() for ax in fig.axes] == [
        "th1 (deg)",
        "th2 (deg)",
        "tau1 (N m)",
        "tau2 (N m)",
        "step time (ms)",
    ]
    assert (tmp_path / "r.png").stat().st_size > 0


def test_importing_and_plotting_leaves_the_backend_and_pyplot_alone(tmp_path):
    code = f"""
import sys, matplotlib
matplotlib.use("svg")
import numpy as np
import toolbox.plotting
assert matplotlib.get_backend() == "svg", matplotlib.get_backend()
from toolbox.result import Result, RunFacts
n = 5
r = Result(time=np.arange(n + 1) * 0.1, states=np.zeros((n + 1, 4)), inputs=np.zeros((n, 2)),
           references=np.zeros((n + 1, 2)), actuator_gains=np.ones((n, 2)),
           stats={{"step_time": np.full(n, 1e-3)}},
           facts=RunFacts("x", 0.1, {{"outputs": ["a", "b"], "inputs": ["u", "v"]}}, (0, 1),
                          (0,), 0))
toolbox.plotting.plot_result(r, path={str(tmp_path / "x.png")!r})
assert matplotlib.get_backend() == "svg", matplotlib.get_backend()
assert "matplotlib.pyplot" not in sys.modules
"""
    root = Path(__file__).parent.parent  # this checkout's toolbox, as in the tests
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "x.png").is_file()


def test_gain_panels_from_a_per_actuator_vector_with_nans():
    n = 50
    gain_hat = np.column_stack([np.full(n, np.nan), np.linspace(1.0, 0.5, n)])
    fig = plot_overlay({"adaptive": synthetic(n, gain_hat=gain_hat)}, panels=("gain",))
    assert gain_panels(fig) == ["tau2 gain"]
    (ax,) = fig.axes
    lines = {line.get_label(): line for line in ax.get_lines()}
    identified, true = lines["adaptive identified"], lines["true tau2 gain"]
    np.testing.assert_allclose(identified.get_ydata(), gain_hat[:, 1])
    assert np.min(true.get_ydata()) == 0.5


def test_gain_hat_needs_one_column_per_input():
    n = 50
    result = synthetic(n, n_u=4, gain_hat=np.column_stack([np.linspace(1, 0.5, n)] * 3))
    with pytest.raises(ValueError, match="one column per input"):
        plot_overlay({"a": result}, panels=("gain",))


def test_no_panel_to_draw_is_an_error():
    with pytest.raises(ValueError, match="nothing to draw"):
        plot_overlay({"a": synthetic()}, panels=("gain",))


def test_limits_are_drawn_as_bands_on_the_angle_and_velocity_panels():
    from matplotlib.patches import Rectangle

    result = synthetic()
    result.facts.output_limits = {
        "lower_deg": [None, -20.0],
        "upper_deg": [30.0, 20.0],
        "speed_deg_s": [None, 45.0],
    }
    fig = plot_overlay({"run": result}, panels=("angles", "velocities"))
    bands = [sum(isinstance(p, Rectangle) for p in ax.patches) for ax in fig.axes]
    assert bands == [1, 2, 0, 2]  # th1: above 30 deg; th2: both sides; dth1: none; dth2: both
    top = fig.axes[0].get_ylim()[1]
    assert top > 30.0  # the limit line is in view
    assert [ax.get_ylabel() for ax in fig.axes][2:] == ["dth1 (deg/s)", "dth2 (deg/s)"]
    assert not plot_overlay({"run": synthetic()}).axes[0].patches  # no limits, no bands


def test_the_tool_figure_draws_the_path_in_its_widest_plane_and_the_error(tmp_path):
    result = synthetic()
    t = result.time
    # a circle in the y/z plane (x nearly constant), the actual path 3 mm off along z
    circle = np.column_stack([0.5 + 1e-4 * t, 0.1 * np.cos(t), 0.4 + 0.1 * np.sin(t)])
    result.tool_references, result.tool_positions = circle, circle + [0.0, 0.0, 0.003]
    fig = plot_tool(result, tmp_path / "tool.png")
    assert (tmp_path / "tool.png").stat().st_size > 0
    path_ax, error_ax = fig.axes
    assert (path_ax.get_xlabel(), path_ax.get_ylabel()) == ("y (mm)", "z (mm)")
    reference, actual = path_ax.lines[:2]
    np.testing.assert_allclose(reference.get_ydata(), 1e3 * circle[:, 2])
    np.testing.assert_allclose(actual.get_ydata(), 1e3 * circle[:, 2] + 3.0)
    np.testing.assert_allclose(error_ax.lines[0].get_ydata(), 3.0)
    # the onset at 0.3 s, and the error back in the band at once (it never leaves it)
    assert [line.get_xdata()[0] for line in error_ax.lines[2:]] == [0.3, 0.3]
    result.tool_positions = None
    with pytest.raises(ValueError, match="no tool signals"):
        plot_tool(result)


def test_save_figure_writes_the_suffix_format_whole(tmp_path):
    fig = Figure()
    fig.add_subplot().plot([0, 1], [1, 0])
    png = save_figure(fig, tmp_path / "new" / "a.png")
    svg = save_figure(fig, tmp_path / "new" / "a.svg")
    assert png.read_bytes().startswith(b"\x89PNG") and b"<svg" in svg.read_bytes()
    assert sorted(p.name for p in (tmp_path / "new").iterdir()) == ["a.png", "a.svg"]  # no .tmp
