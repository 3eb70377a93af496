import json
from pathlib import Path

from toolbox.campaign.store import DONE, FAILED, TODO, RunStore, write_bytes, write_text


def test_states_follow_the_files(tmp_path):
    store = RunStore(tmp_path)
    assert store.state("abc") == TODO
    store.begin("abc", {"name": "x"}, {"variant": "v", "scenario": {"k": 1}})
    assert store.state("abc") == TODO  # config.yaml and run.json alone are not done
    assert json.loads((store.path("abc") / "run.json").read_text())["scenario"] == {"k": 1}
    store.fail("abc", "ValueError: boom", "Traceback ...")
    assert store.state("abc") == FAILED
    assert store.error("abc") == {"error": "ValueError: boom", "traceback": "Traceback ..."}
    store.finish("abc", {"chi": {"th1": [1.0]}})
    assert store.state("abc") == DONE
    assert not (store.path("abc") / "error.json").exists()
    assert store.metrics("abc") == {"chi": {"th1": [1.0]}}


def test_a_half_written_file_never_counts_as_done(tmp_path):
    store = RunStore(tmp_path)
    folder = store.path("abc")
    folder.mkdir(parents=True)
    (folder / ".metrics.json.x1.tmp").write_text('{"chi": {')  # a writer killed mid-write
    assert store.state("abc") == TODO
    assert store.clean() == 1
    assert list(folder.iterdir()) == []


def test_metrics_are_written_after_the_result(tmp_path, monkeypatch):
    store = RunStore(tmp_path)
    order = []

    class FakeResult:
        def save(self, path):
            order.append(("result", store.state("abc")))

    store.finish("abc", {"chi": {}}, FakeResult())
    assert order == [("result", TODO)] and store.state("abc") == DONE


def test_the_figure_is_drawn_before_the_metrics_and_reset_makes_a_run_todo(tmp_path):
    store = RunStore(tmp_path)
    order = []

    class FakeResult:
        def save(self, path):
            Path(path).write_bytes(b"npz")
            Path(path).with_suffix(".json").write_text("{}")

        def draw(self, folder, title):
            order.append((title, store.state("abc")))
            (Path(folder) / "trajectories.png").write_bytes(b"png")

    store.begin("abc", {"name": "x"}, {"variant": None, "scenario": None})
    store.finish("abc", {"chi": {}}, FakeResult(), figure="x: NMPC")
    assert order == [("x: NMPC", TODO)] and store.state("abc") == DONE
    (store.path("abc") / "notes.txt").write_text("mine")
    store.reset("abc")
    assert store.state("abc") == TODO
    left = sorted(p.name for p in store.path("abc").iterdir())
    assert left == ["config.yaml", "notes.txt", "run.json"]  # the outcome's files are gone
    store.fail("abc", "ValueError: x")
    store.reset("abc")
    assert store.state("abc") == TODO


def test_the_layout_is_runs_then_the_run_id(tmp_path):
    store = RunStore(tmp_path)
    assert store.path("abc") == tmp_path / "runs" / "abc"
    store.begin("abc", {"name": "x"}, {"variant": "v", "scenario": {}})
    info = json.loads((tmp_path / "runs" / "abc" / "run.json").read_text())
    assert info == {"run_id": "abc", "variant": "v", "scenario": {}}


def test_config_yaml_names_the_base_folder(tmp_path):
    store = RunStore(tmp_path)
    store.begin("abc", {"name": "x"}, {"variant": "v", "scenario": {}}, base_dir="/some/configs")
    text = (store.path("abc") / "config.yaml").read_text()
    assert "relative_to: /some/configs" in text
    store.begin("def", {"name": "x"}, {"variant": "v", "scenario": {}})
    assert "relative_to" not in (store.path("def") / "config.yaml").read_text()


def test_a_failure_without_traceback_and_the_answers_for_a_run_never_started(tmp_path):
    store = RunStore(tmp_path)
    assert store.error("abc") is None and store.metrics("abc") is None
    store.fail("abc", "ValueError: boom")
    assert store.error("abc") == {"error": "ValueError: boom", "traceback": ""}
    assert store.metrics("abc") is None


def test_the_full_result_is_saved_as_result_npz_in_the_run_folder(tmp_path):
    store = RunStore(tmp_path)
    saved = []

    class FakeResult:
        def save(self, path):
            saved.append(path)

    store.finish("abc", {"chi": {}}, FakeResult())
    assert saved == [store.path("abc") / "result.npz"]


def test_clean_counts_every_leftover_and_an_empty_campaign_has_none(tmp_path):
    store = RunStore(tmp_path)
    assert store.clean() == 0  # no runs folder yet
    for run_id in ("a", "b"):
        store.path(run_id).mkdir(parents=True)
        (store.path(run_id) / ".metrics.json.x.tmp").write_text("{")
    (store.path("a") / ".config.yaml.y.tmp").write_text("")
    assert store.clean() == 3
    assert store.clean() == 0


def test_write_text_and_write_bytes_write_whole_files(tmp_path):
    write_text(tmp_path / "a.md", "# title\n")
    write_bytes(tmp_path / "b.bin", lambda f: f.write(b"\x00\x01"))
    assert (tmp_path / "a.md").read_text() == "# title\n"
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.md", "b.bin"]  # no temporaries
