import json

from toolbox.campaign.store import DONE, FAILED, TODO, RunStore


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
