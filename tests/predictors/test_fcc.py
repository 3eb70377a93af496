import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from toolbox.predictors import FCCPredictor, Predictor
from toolbox.training.config import DataConfig, ValidationConfig
from toolbox.training.data import generate_test
from toolbox.training.validate import evaluate

N_IN, N_HIDDEN, N_OUT = 6, 12, 4


@pytest.fixture(scope="module")
def pretrained():
    return FCCPredictor.pretrained()


def random_predictor(form="trapezoid", seed=0, n_hidden=N_HIDDEN, activation="linear"):
    rng = np.random.default_rng(seed)
    return FCCPredictor(
        hidden=[rng.normal(size=1 + N_IN + k) / 3 for k in range(n_hidden)],
        output=rng.normal(size=(N_OUT, 1 + N_IN + n_hidden)),
        input_offset=rng.normal(size=N_IN),
        input_scale=rng.uniform(0.5, 20, N_IN),
        output_offset=rng.normal(size=N_OUT) * 0.01,
        output_scale=rng.uniform(0.01, 0.1, N_OUT),
        dt=0.015,
        state_labels=("th1", "th2", "dth1", "dth2"),
        input_labels=("tau1", "tau2"),
        output_activation=activation,
        output_form=form,
    )


def random_inputs(n, seed=1):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 4)) * [1, 1, 3, 3]
    u = rng.normal(size=(n, 2)) * [40, 15]
    return x, u, rng.uniform(0.5, 1.0, 2)


@pytest.mark.parametrize("form", ["trapezoid", "increment", "state"])
@pytest.mark.parametrize("activation", ["linear", "tanh"])
def test_torch_and_casadi_agree(form, activation):
    torch = pytest.importorskip("torch")
    from toolbox.training.fcc_torch import FCCNet

    predictor = random_predictor(form, activation=activation)
    net = FCCNet.from_predictor(predictor)
    x, u, p = random_inputs(40)
    expected = net(torch.as_tensor(x), torch.as_tensor(u * p)).detach().numpy()
    casadi = np.array([np.asarray(predictor.function(xi, ui, p)).ravel() for xi, ui in zip(x, u)])
    np.testing.assert_allclose(casadi, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(predictor.step_many(x, u, p), expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(predictor.step(x[0], u[0], p), expected[0], rtol=0, atol=1e-9)
    # and back: exporting the torch copy gives the same numbers
    again = net.to_predictor(predictor.dt, predictor.state_labels, predictor.input_labels)
    np.testing.assert_allclose(again.step_many(x, u, p), expected, rtol=0, atol=1e-12)


def test_gain_parameter_scales_the_torque(pretrained):
    x, u, p = random_inputs(5)
    np.testing.assert_allclose(
        pretrained.step(x[0], u[0], p), pretrained.step(x[0], u[0] * p), atol=1e-14
    )
    assert not np.allclose(pretrained.step(x[0], u[0], p), pretrained.step(x[0], u[0]))


def test_json_round_trip(tmp_path, pretrained):
    path = pretrained.save(tmp_path / "model.json")
    data = json.loads(path.read_text())
    assert data["format"] == "ftnmpc-fcc" and data["version"] == 1
    loaded = FCCPredictor.load(path)
    assert loaded.to_dict() == pretrained.to_dict()
    x, u, p = random_inputs(20)
    np.testing.assert_array_equal(loaded.step_many(x, u, p), pretrained.step_many(x, u, p))
    again = FCCPredictor.from_dict(loaded.to_dict())
    assert again.to_dict() == data


def test_fcc_connectivity(pretrained):
    assert isinstance(pretrained, Predictor)
    assert (pretrained.n_inputs, pretrained.n_hidden, pretrained.n_outputs) == (6, 12, 4)
    # hidden neuron k: bias + 6 inputs + k earlier hidden neurons
    assert [w.size for w in pretrained.hidden] == [1 + N_IN + k for k in range(N_HIDDEN)]
    # each output: bias + 6 inputs + 12 hidden neurons
    assert pretrained.output.shape == (N_OUT, 1 + N_IN + N_HIDDEN)
    assert pretrained.n_weights == 12 * 7 + 66 + 4 * 19 == 226
    topo = pretrained.to_dict()["topology"]
    assert topo == {
        "n_inputs": 6,
        "n_hidden": 12,
        "n_outputs": 4,
        "hidden_activation": "tanh",
        "output_activation": "linear",
    }


def test_cascade_links_are_used():
    """The last hidden neuron's weight on the first one changes the output: it is a cascade."""
    base = random_predictor(seed=3)
    x, u, p = random_inputs(10)
    d = base.to_dict()
    d["weights"]["hidden"][-1][-N_HIDDEN + 1] += 1.0  # weight of hidden 11 on hidden 0
    changed = FCCPredictor.from_dict(d)
    assert np.max(np.abs(changed.step_many(x, u, p) - base.step_many(x, u, p))) > 1e-6
    d = base.to_dict()
    d["weights"]["hidden"][-1][-N_HIDDEN + 1] += 1e-3
    d["weights"]["output"][0][1 + N_IN] = 0.0  # output 0 on hidden 0
    assert FCCPredictor.from_dict(d).n_weights == base.n_weights


def _write(tmp_path, data, name="bad.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.pop("weights"), r"missing key 'weights'"),
        (lambda d: d["scaling"].pop("input_scale"), r"missing key 'scaling.input_scale'"),
        (lambda d: d.__setitem__("version", 2), r"unsupported format version 2"),
        (lambda d: d.__setitem__("format", "other"), r"format must be 'ftnmpc-fcc'"),
        (
            lambda d: d["weights"]["hidden"][3].pop(),
            r"weights.hidden\[3\] has shape \(9,\), "
            r"expected \(10,\)",
        ),
        (
            lambda d: d["weights"]["output"].pop(),
            r"weights.output has shape \(3, 19\), "
            r"expected \(4, 19\)",
        ),
        (lambda d: d["weights"]["hidden"].pop(), r"weights.hidden must list 12 neurons"),
        (lambda d: d["topology"].__setitem__("n_inputs", 5), r"topology.n_inputs is 5"),
        (lambda d: d["scaling"]["output_scale"].__setitem__(0, 0.0), r"must be > 0"),
        (lambda d: d["weights"]["output"][0].__setitem__(0, "x"), r"weights.output must be"),
        (lambda d: d.__setitem__("dt", -1), r"dt must be a number > 0"),
    ],
)
def test_bad_files_are_rejected_with_clear_messages(tmp_path, pretrained, edit, message):
    data = pretrained.to_dict()
    edit(data)
    path = _write(tmp_path, data)
    with pytest.raises(ValueError, match=message) as err:
        FCCPredictor.load(path)
    assert str(path) in str(err.value)


def test_unreadable_and_mismatched_files(tmp_path, pretrained):
    missing = tmp_path / "nope.json"
    with pytest.raises(ValueError, match=r"nope.json: cannot read FCC model file"):
        FCCPredictor.load(missing)
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(ValueError, match=r"broken.json: not valid JSON"):
        FCCPredictor.load(broken)
    good = pretrained.save(tmp_path / "good.json")
    assert FCCPredictor.load(good, dt=0.015).dt == 0.015
    with pytest.raises(ValueError, match=r"good.json: dt mismatch: .* 0.015 s, required 0.01 s"):
        FCCPredictor.load(good, dt=0.01)
    with pytest.raises(ValueError, match=r"<dict>: expected a JSON object"):
        FCCPredictor.from_dict([1, 2])


def test_runtime_path_does_not_need_torch():
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "from toolbox.predictors import FCCPredictor\n"
        "import toolbox.training.validate, toolbox.training.data, toolbox.training.cli\n"
        "p = FCCPredictor.pretrained()\n"
        "print(p.step([0.1, 0.2, 0.0, 0.0], [10.0, 2.0]).shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(4,)"


@pytest.fixture(scope="module")
def fresh_report(pretrained):
    """Fresh test trajectories from a seed never used in training."""
    fresh = generate_test(DataConfig(seed=20240607, n_test=4, n_train=1, n_val=1))
    return evaluate(pretrained, fresh, ValidationConfig(horizon=15, long_horizon=1.0, stride=5))


def test_pretrained_meets_the_15_step_bar_on_fresh_data(fresh_report):
    assert fresh_report["free_run_steps"] == 15 and fresh_report["long_free_run_steps"] == 67
    for name in ("th1", "th2"):
        m = fresh_report["angles"][name]
        assert m["free_run_rmse_deg"] <= 0.2, (name, m)
        assert m["one_step_rmse_deg"] < m["free_run_rmse_deg"]


def test_pretrained_meets_the_1s_bar_on_fresh_data(fresh_report):
    for name in ("th1", "th2"):
        m = fresh_report["angles"][name]
        assert m["long_free_run_max_deg"] <= 2.0, (name, m)


def test_metrics_detect_a_bad_model(pretrained):
    """The accuracy test can fail: a perturbed network misses the bars."""
    d = pretrained.to_dict()
    d["weights"]["output"][2][0] += 0.5  # bias on the dth1 increment
    bad = FCCPredictor.from_dict(d)
    fresh = generate_test(DataConfig(seed=7, n_test=2, n_train=1, n_val=1, duration=5.0))
    report = evaluate(bad, fresh)
    assert report["angles"]["th1"]["long_free_run_max_deg"] > 2.0


def three_joint_predictor(seed=0, n_hidden=5):
    """A random FCC for a 3-joint arm: 9 inputs, 6 outputs."""
    rng = np.random.default_rng(seed)
    n_in, n_out = 9, 6
    joints = ("base_yaw", "shoulder", "elbow")
    return FCCPredictor(
        hidden=[rng.normal(size=1 + n_in + k) / 3 for k in range(n_hidden)],
        output=rng.normal(size=(n_out, 1 + n_in + n_hidden)),
        input_offset=rng.normal(size=n_in),
        input_scale=rng.uniform(0.5, 20, n_in),
        output_offset=rng.normal(size=n_out) * 0.01,
        output_scale=rng.uniform(0.01, 0.1, n_out),
        dt=0.015,
        state_labels=joints + tuple(f"d{j}" for j in joints),
        input_labels=tuple(f"tau_{j}" for j in joints),
        output_form="trapezoid",
    )


def test_a_three_joint_network_works_as_a_predictor(tmp_path):
    net = three_joint_predictor()
    assert (net.n_x, net.n_u, net.n_p) == (6, 3, 3)
    rng = np.random.default_rng(3)
    x, u, p = rng.normal(size=(7, 6)), rng.normal(size=(7, 3)) * 10, rng.uniform(0.5, 1, 3)
    casadi = np.array([np.asarray(net.function(xi, ui, p)).ravel() for xi, ui in zip(x, u)])
    np.testing.assert_allclose(net.step_many(x, u, p), casadi, rtol=0, atol=1e-12)
    # trapezoid form over [q, dq] with 3 angles: q' = q + dt/2 (dq + dq') + out
    y = net.step_many(x, u, p)
    residual = y[:, :3] - x[:, :3] - 0.015 / 2 * (x[:, 3:] + y[:, 3:])
    assert np.abs(residual).max() < 1.0  # the network's small angle correction only
    back = FCCPredictor.load(net.save(tmp_path / "net3.json"))
    np.testing.assert_array_equal(back.step_many(x, u, p), y)


def test_fcc_option_picks_the_shipped_network_by_plant(tmp_path):
    from toolbox.config_loader import ConfigError
    from toolbox.models import RobotArm2DOF
    from toolbox.predictors.pretrained import FCCSettings, load_fcc, select_pretrained

    arm = RobotArm2DOF()
    assert load_fcc(FCCSettings(), arm, None).to_dict() == FCCPredictor.pretrained().to_dict()
    assert load_fcc(FCCSettings("pretrained:arm"), arm, None).state_labels == arm.state_labels
    with pytest.raises(ConfigError, match=r"^model: unknown shipped network 'pretrained:nope'"):
        load_fcc(FCCSettings("pretrained:nope"), arm, None)
    joints = ("a", "b")
    with pytest.raises(ConfigError, match=r"^model: no shipped FCC network for a plant with"):
        select_pretrained("pretrained", joints + ("da", "db"), ("tau_a", "tau_b"))
    with pytest.raises(ValueError, match="no shipped FCC model 'nope'"):
        FCCPredictor.pretrained("nope")


ROBOTS = Path(__file__).resolve().parents[2] / "examples" / "robots"


def urdf_experiment(urdf, model):
    from toolbox.config import ExperimentConfig

    return ExperimentConfig.from_dict(
        {
            "plant": {"type": "urdf", "params": {"urdf": str(ROBOTS / urdf)}},
            "reference": {"times": [0.0], "angles_deg": [[0.0] * (3 if "3" in urdf else 2)]},
            "controller": {"predictor": "fcc", "fcc": {"model": model}},
        }
    )


def test_fcc_mismatch_names_controller_fcc_model():
    from toolbox.config_loader import ConfigError
    from toolbox.experiment import build_plant, build_stack

    config = urdf_experiment("arm2dof.urdf", "pretrained:arm")
    plant = build_plant(config.plant, config.faults, config.base_dir)
    with pytest.raises(ConfigError, match=r"^controller.fcc.model: the network's states"):
        build_stack(config, plant)
    config = urdf_experiment("arm2dof.urdf", "pretrained")
    with pytest.raises(ConfigError, match=r"^controller.fcc.model: no shipped FCC network"):
        build_stack(config, plant)


def test_shipped_3dof_network_is_picked_for_the_3dof_arm():
    from toolbox.experiment import build_plant, build_stack

    config = urdf_experiment("arm3dof.urdf", "pretrained")
    plant = build_plant(config.plant, config.faults, config.base_dir)
    net = build_stack(config, plant).predictor
    assert net.to_dict() == FCCPredictor.pretrained("arm3dof").to_dict()
    assert (net.state_labels, net.input_labels) == (plant.state_labels, plant.input_labels)
    assert (net.n_inputs, net.n_outputs, net.dt) == (9, 6, plant.dt)
    # one step from held poses near upright: close to the plant's own step
    rng = np.random.default_rng(5)
    q = np.deg2rad(rng.uniform(-30, 30, (20, 3)))
    x = np.hstack([q, rng.normal(size=(20, 3)) * 0.5])
    u = np.array([plant.holding_torque(qi) for qi in q]) + rng.normal(size=(20, 3))
    true = np.array(
        [np.asarray(plant.step_function(a, b, np.ones(3))).ravel() for a, b in zip(x, u)]
    )
    err = np.rad2deg(np.abs(net.step_many(x, u) - true)[:, :3]).max()
    # deg, one step; p99 of the one-step error on its test split: 0.17 / 0.05 / 0.10 deg
    assert err < 0.2, err


# -- the shipped network of a real arm: the UR5 of example-robot-data (the robots extra) --

#: What docs/fcc.md ("Real arms") claims on fresh data of each arm's data design, deg, the
#: largest over the joints: one-step RMSE and 15-step free-run RMSE. It misses the 2-DOF
#: network's 15-step bar; the 1 s free run of this open-loop unstable arm diverges (not
#: tested).
REAL_ARM_CLAIMS = {"ur5": (0.015, 1.5)}


@pytest.fixture(scope="module", params=sorted(REAL_ARM_CLAIMS))
def real_arm(request):
    """(name, shipped network, plant, centre of its data (rad), fresh test trajectories of
    its data design)."""
    from importlib import metadata

    from toolbox.config_loader import from_dict, to_dict
    from toolbox.plant_config import build_plant
    from toolbox.training.config import TrainConfig

    try:
        metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (the robots extra)")
    net = FCCPredictor.pretrained(request.param)
    config = TrainConfig.from_dict(net.metadata["config"])
    plant = build_plant(config.plant, n_substeps=config.data.n_substeps)
    fresh = from_dict(
        DataConfig, {**to_dict(config.data), "seed": 20240607, "n_test": 2, "duration": 5.0}
    )
    center = np.deg2rad(config.data.center(plant.n_u))
    return request.param, net, plant, center, generate_test(fresh, plant)


def test_shipped_real_arm_networks_fit_their_robots(real_arm):
    from toolbox.models import UrdfArm
    from toolbox.predictors.pretrained import FCCSettings, load_fcc

    name, net, plant, center, _ = real_arm
    arm = UrdfArm.from_robot(name, n_substeps=1)
    n = arm.n_joints
    assert load_fcc(FCCSettings("pretrained"), arm, None).to_dict() == net.to_dict()
    assert (net.n_x, net.n_u, net.n_inputs, net.n_outputs) == (2 * n, n, 3 * n, 2 * n)
    assert (net.state_labels, net.input_labels) == (arm.state_labels, arm.input_labels)
    assert net.dt == arm.dt == plant.dt
    x = np.tile(np.concatenate([center, np.zeros(n)]), (5, 1))
    u = np.tile(arm.holding_torque(center), (5, 1))
    p = np.ones(n)
    assert net.step(x[0], u[0], p).shape == (2 * n,)
    y = net.step_many(x, u, p)
    assert y.shape == (5, 2 * n)
    np.testing.assert_allclose(np.asarray(net.function(x[0], u[0], p)).ravel(), y[0], atol=1e-12)
    # held at the centre of its data by the holding torque, the arm stays within 0.01 deg
    assert np.abs(np.rad2deg(y[0, :n] - center)).max() < 0.01


def test_shipped_real_arm_networks_meet_their_claims_on_fresh_data(real_arm):
    name, net, _, _, fresh = real_arm
    report = evaluate(net, fresh, ValidationConfig(horizon=15, long_horizon=1.0, stride=5))
    one_step_claim, rmse_claim = REAL_ARM_CLAIMS[name]
    angles = report["angles"]
    assert set(angles) == set(net.state_labels[: net.n_u])
    assert max(m["one_step_rmse_deg"] for m in angles.values()) <= one_step_claim, angles
    assert max(m["free_run_rmse_deg"] for m in angles.values()) <= rmse_claim, angles
