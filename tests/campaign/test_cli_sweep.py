"""``toolbox sweep`` from the command line: quiet, interruptible, and its results opened
with ``sweep show`` and ``sweep rerun``."""

import csv
import json
import subprocess
import sys

import pytest

from tests.conftest import interrupt_after_first_outcome, write_sweep
from toolbox.campaign import RunStore
from toolbox.campaign.engine import check_scheduler
from toolbox.cli import main

SWEEP = {"grid": {"faults.0.gain": [0.3, 0.9]}, "variants": {"nominal": {}}}


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A tiny sweep (2 runs, 0.3 s, one worker) run by the real command in a fresh process."""
    folder = tmp_path_factory.mktemp("sweep")
    path = write_sweep(folder, SWEEP)
    out = folder / "out"
    args = [sys.executable, "-m", "toolbox", "sweep", str(path), "--out", str(out)]
    proc = subprocess.run([*args, "--workers", "1"], capture_output=True, text=True, timeout=300)
    return proc, out


def test_a_sweep_into_a_log_prints_no_line_from_distributed_and_no_progress_bar(finished):
    """stderr is a pipe here, as when a sweep's output goes to a log: no bar (and so no
    dashboard link beside it), only the outcome."""
    proc, out = finished
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout + proc.stderr
    assert "distributed" not in text and "INFO" not in text
    assert "run/s" not in text and "sweep:" not in text and "dask dashboard" not in text
    assert "2 runs: 2 done, 0 failed" in proc.stdout


def test_runs_csv_lists_every_run_with_its_swept_keys_and_chi(finished):
    _, out = finished
    index = json.loads((out / "sweep.json").read_text())
    with open(out / "runs.csv") as f:
        table = list(csv.DictReader(f))
    assert [r["run_id"] for r in table] == [r["run_id"] for r in index["runs"]]
    assert sorted(float(r["faults.0.gain"]) for r in table) == [0.3, 0.9]
    store = RunStore(out)
    for row in table:
        assert row["variant"] == "nominal" and row["state"] == "done"
        chi = store.metrics(row["run_id"])["chi"]
        total = sum(v for values in chi.values() for v in values if v == v)
        assert float(row["chi_sum"]) == pytest.approx(total)
        for key in ("ftc.false_alarms", "solver_failures", "ftc.recovery_time_s.0"):
            assert key in row


def test_a_campaigns_run_folders_are_those_its_index_lists(finished, tmp_path):
    """A folder left from an earlier version of the sweep (its run id changed) is not
    one of the campaign's runs; without an index every folder is."""
    import shutil

    from toolbox.campaign.table import run_folders

    _, out = finished
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    index = json.loads((copy / "sweep.json").read_text())
    listed = [copy / "runs" / r["run_id"] for r in index["runs"]]
    shutil.copytree(listed[0], copy / "runs" / "0000stale0000000")
    assert run_folders(copy) == listed
    (copy / "sweep.json").unlink()
    assert run_folders(copy) == sorted([*listed, copy / "runs" / "0000stale0000000"])


def test_sweep_show_prints_the_worst_first_and_filters(finished, capsys):
    _, out = finished
    assert main(["sweep", "show", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:5] == ["run_id", "variant", "state", "faults.0.gain", "chi_sum"]
    chis = [float(line.split()[4]) for line in lines[1:]]
    assert len(chis) == 2 and chis == sorted(chis, reverse=True)
    assert main(["sweep", "show", str(out), "--worst", "1", "--variant", "nominal"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 2
    assert main(["sweep", "show", str(out), "--variant", "robust"]) == 2
    assert capsys.readouterr().err.startswith("toolbox: --variant 'robust'")


def test_sweep_rerun_replays_a_run_with_full_results(finished, tmp_path, capsys):
    _, out = finished
    run_id = json.loads((out / "sweep.json").read_text())["runs"][1]["run_id"]
    target = tmp_path / "again"
    assert main(["sweep", "rerun", str(out), run_id, "--out", str(target), "-q"]) == 0
    for name in ("result.npz", "result.json", "metrics.json", "trajectories.png"):
        assert (target / name).is_file()
    again = json.loads((target / "metrics.json").read_text())
    assert again["chi"] == RunStore(out).metrics(run_id)["chi"]
    assert main(["sweep", "rerun", str(out), "0123456789abcdef"]) == 2
    assert "no run '0123456789abcdef'" in capsys.readouterr().err


def test_a_file_named_show_is_still_a_sweep_file(tmp_path, monkeypatch, capsys):
    path = write_sweep(tmp_path, SWEEP)
    monkeypatch.chdir(path.parent)
    (path.parent / "show").write_text(path.read_text())
    # a sweep file named show: loaded (and dry-run), not read as the subcommand
    assert main(["sweep", "show", "--dry-run", "--out", str(tmp_path / "o")]) == 0
    assert "2 runs: 0 done, 0 failed, 2 to do" in capsys.readouterr().out


def test_an_interrupt_prints_one_line_and_leaves_a_current_summary(tmp_path, monkeypatch, capsys):
    """Ctrl-C (a KeyboardInterrupt in the client loop after the first run) gives exit 130,
    one ``toolbox:`` line and no traceback, and summary.md counts what the store holds."""
    interrupt_after_first_outcome(monkeypatch)
    path = write_sweep(tmp_path, {**SWEEP, "grid": {"faults.0.gain": [0.3, 0.6, 0.9]}})
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "1"]) == 130
    err = capsys.readouterr().err
    assert [line for line in err.splitlines() if "toolbox" in line] == ["toolbox: interrupted"]
    assert "Traceback" not in err and "distributed" not in err
    index = json.loads((out / "sweep.json").read_text())
    done = sum(RunStore(out).state(r["run_id"]) == "done" for r in index["runs"])
    assert done >= 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"]["done"] == done
    assert f"{done} done" in (out / "summary.md").read_text()
    assert (out / "runs.csv").read_text().count("\n") == 4  # header and three runs


@pytest.mark.parametrize(
    "address, refused",
    [
        ("tcp://10.0.0.5:8786", True),
        ("cluster.example.org:8786", True),
        ("tcp://127.0.0.1:8786", False),
        ("tcp://localhost:8786", False),
        ("tcp://[::1]:8786", False),
        ("tls://10.0.0.5:8786", False),
    ],
)
def test_a_plain_tcp_scheduler_beyond_loopback_is_refused(address, refused):
    if refused:
        with pytest.raises(ValueError, match="tls://") as refusal:
            check_scheduler(address)
        message = str(refusal.value)
        assert message.startswith(f"--scheduler {address}: a plain tcp:// scheduler")
        assert "pickled tasks" in message and "(see docs/security.md)" in message
        assert message.endswith("or pass --insecure on a network you trust")
        check_scheduler(address, insecure=True)
    else:
        check_scheduler(address)


def test_the_command_refuses_before_connecting(tmp_path, capsys):
    path = write_sweep(tmp_path, SWEEP)
    assert main(["sweep", str(path), "--scheduler", "tcp://192.0.2.1:8786"]) == 2
    assert capsys.readouterr().err.startswith("toolbox: --scheduler tcp://192.0.2.1:8786")
