"""DecoupledMultiModel: dimension checks with named errors, exact YAML round trip,
simulation against a hand-written recursion, validities."""
import numpy as np
import pytest
import yaml

from fdi_monitor.multimodel import (DecoupledMultiModel, GaussianValidity, LocalModel,
                                    ModelFileError)


def _model(validity=True):
    m1 = LocalModel(np.diag([0.9, 0.8]), [[0.1], [0.2]], np.eye(2), [0.5, -0.1], [])
    # heterogeneous: a second-order realisation for output 0 plus a first-order output 1
    A2 = np.array([[1.2, -0.35, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.7]])
    m2 = LocalModel(A2, [[0.3], [0.0], [0.1]], [[1, 0, 0], [0, 0, 1]], [0.0, 0.0, 0.2], [])
    val = GaussianValidity(centres=np.array([[0.2], [0.8]]), radius=0.5, z_min=np.array([0.0]),
                           z_max=np.array([10.0]), signals=("u0",)) if validity else None
    return DecoupledMultiModel([m1, m2], M=0.2 * np.eye(2), sample_time=1e-3, validity=val,
                               output_names=("a", "b"), output_units=("rpm", "A"),
                               provenance={"seed": np.int64(3), "note": "test"})


def test_yaml_round_trip_is_exact(tmp_path):
    mm = _model()
    path = tmp_path / "m.yaml"
    mm.save(path, header="made by a test")
    back = DecoupledMultiModel.load(path)
    assert path.read_text().startswith("# made by a test")
    for a, b in zip(mm.models, back.models):
        for name in "ABCDE":
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(back.validity.centres, mm.validity.centres)
    assert back.output_units == ("rpm", "A") and back.provenance == {"seed": 3, "note": "test"}
    assert back.state_dims == [2, 3]


def test_simulation_matches_hand_recursion():
    mm = _model()
    K = 50
    rng = np.random.default_rng(1)
    u = rng.uniform(0, 10, size=(K, 1))
    V = mm.validity.validities(u, np.zeros((K, 2)))
    np.testing.assert_allclose(V.sum(axis=1), 1.0)
    y, _ = mm.simulate(u, V)
    xs = [m.steady_state(u[0]) for m in mm.models]
    for k in range(K):
        yk = sum(V[k, i] * (mm.models[i].C @ xs[i]) for i in range(2))
        np.testing.assert_allclose(y[k], yk, rtol=0, atol=1e-12)
        xs = [m.A @ x + m.B @ u[k] + m.D for m, x in zip(mm.models, xs)]


def test_validities_far_from_centres_stay_finite():
    mm = _model()
    V = mm.validity.validities(np.array([[1e6]]), np.zeros((1, 2)))
    assert np.all(np.isfinite(V)) and V[0].tolist() == [0.0, 1.0]


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d["models"][1].update(C=[[1, 0], [0, 1]]), r"models\[1\]\.C`: shape \(2, 2\), expected \(2, 3\)"),
    (lambda d: d["models"][0].pop("B"), r"models\[0\]\.B` is missing"),
    (lambda d: d["models"][0].update(A=[[0.9, 0], [0, float("nan")]]), r"models\[0\]\.A`: contains NaN"),
    (lambda d: d.update(M=[[0.2, 0], [0, 0.2], [0, 0]]), r"models\[0\]\.C`: shape \(2, 2\), expected \(3, 2\)"),
    (lambda d: d.update(sample_time=-1), r"`sample_time` = -1"),
    (lambda d: d.update(output_units=["rpm"]), r"`output_units`: 1 entries, expected 2"),
    (lambda d: d["validity"].update(centres=[[0.1]]), r"validity.centres`: shape \(1, 1\), expected \(2, 1\)"),
    (lambda d: d.update(format="something/else"), r"`format` = 'something/else'"),
])
def test_malformed_files_name_the_bad_entry(tmp_path, mutate, message):
    d = _model().to_dict()
    d["models"][0]["E"] = []
    d["models"][1]["E"] = []
    mutate(d)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(d))
    with pytest.raises(ModelFileError, match=message):
        DecoupledMultiModel.load(path)


def test_stacked_vertex_matrices():
    st = _model().stacked()
    assert st["A"].shape == (5, 5) and st["Cv"].shape == (2, 2, 5)
    np.testing.assert_array_equal(st["Cv"][1][:, 2:], [[1, 0, 0], [0, 0, 1]])
    assert not st["Cv"][1][:, :2].any()
