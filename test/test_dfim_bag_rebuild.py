"""The DFIM monitor rebuilt from bags recorded through the nodes, end to end (short mode of
``python -m dfim_fdi.bag_rebuild``): the simulator node and the recorder node over DDS on
loopback, then identify bag → design pi → calibrate → validate, and the shipped monitor scored
the same way.  The 1.5× comparison itself is measured by the full command
(docs/dfim_from_bags.md), not asserted here."""
import json

import numpy as np
import pytest
import yaml

from dfim_fdi.bag_rebuild import (CHANNELS, SHIPPED_MDF_SI, _scaled_model, check_equivalence, main,
                                  shipped_monitor_in_topic_units)
from fdi_monitor.bag import BagReader
from fdi_monitor.monitor import load_monitor
from fdi_monitor.resources import config_path


@pytest.fixture(scope="module")
def rebuild(tmp_path_factory):
    from fdi_monitor import runtime

    if runtime.backend() == "rclpy":
        # minutes of node processes per run on rclpy: the suite must stay under 20 min; the
        # rclpy nodes are covered by test_plant_registry, test_nodes_live and test_demo
        pytest.skip("the bag workflow end to end through the nodes runs in the DDS-backend pass")
    out = tmp_path_factory.mktemp("dfim_bag_rebuild")
    assert main(["--out", str(out), "--quick"]) == 0
    return out, json.loads((out / "results.json").read_text())


def test_bags_recorded_through_the_nodes(rebuild):
    out, res = rebuild
    for role in ("identification", "calibration", "heldout"):
        for bag in res["bags"][role]:
            topics = BagReader(bag).topics
            # the recorder's bag: both topics, every sample of the simulator's run
            assert {"/dfim/measurement", "/dfim/input"} <= set(topics)
            assert topics["/dfim/measurement"].message_count == topics["/dfim/input"].message_count >= 20000
    # design and scoring seeds are disjoint
    seeds = {role: {int(b.rsplit("_", 1)[1]) for b in bags} for role, bags in res["bags"].items()}
    assert not (seeds["heldout"] & (seeds["identification"] | seeds["calibration"] | seeds["validation"]))


def test_bag_built_monitor_detects_isolates_and_stays_quiet(rebuild):
    out, res = rebuild
    monitor = load_monitor(out / "dfim_bag_monitor.yaml")
    assert list(monitor.channels) == list(CHANNELS)
    doc = yaml.safe_load((out / "dfim_bag_monitor.yaml").read_text())
    assert all(np.isfinite(doc["evaluation"]["thresholds"])) and min(doc["evaluation"]["thresholds"]) > 0
    # 0 false alarms on the held-out fault-free bag
    assert res["false_alarms"]["bag"]["alarms"] == 0 and res["false_alarms"]["bag"]["hours"] > 0
    # a large step (20x the shipped minimal detectable size) on each channel: detected on its own
    # channel inside its window, isolated, no other channel isolated for most of the window
    rep = json.loads((out / "validate_bag_20x.json").read_text())
    faults = rep["per_bag"][0]["faults"]
    assert [f["channel"] for f in faults] == list(CHANNELS)
    for f, size in zip(faults, SHIPPED_MDF_SI):
        assert f["amplitude"] == pytest.approx(20 * size, rel=1e-5)
        assert f["detected"] and f["isolated"], f
        assert 0 <= f["delay_s"] < f["end"] - f["start"]
        assert f["wrongly_isolated_fraction"] < 0.2, f
    assert rep["per_bag"][0]["false_alarms"] == 0
    # the shipped monitor was scored on the same bag with the same injections
    shipped = json.loads((out / "validate_shipped_20x.json").read_text())
    assert shipped["injections"] == rep["injections"]
    assert [p["bag"] for p in shipped["per_bag"]] == [p["bag"] for p in rep["per_bag"]]
    table = (out / "table.md").read_text()
    assert "ratio bag-built / shipped" in table and "false alarms" in table
    # the diagnostic monitors were scored the same way
    for who in ("bag_adaptive", "shipped_model"):
        diag = json.loads((out / f"validate_{who}_20x.json").read_text())
        assert diag["injections"] == rep["injections"]


def test_shipped_monitor_in_topic_units_is_the_same_monitor(rebuild, tmp_path):
    out, res = rebuild
    assert res["equivalence"]["detections_identical"]
    assert res["equivalence"]["max_relative_difference"] < 1e-9
    # the conversion scales what carries units and nothing else
    si = yaml.safe_load((out / "shipped_monitor_si.yaml").read_text())
    orig = yaml.safe_load(config_path("dfim_monitor.yaml").read_text())
    s = np.array([2 * np.pi / 60, 1.0, 1.0])
    np.testing.assert_allclose(si["evaluation"]["thresholds"], np.array(orig["evaluation"]["thresholds"]) * s)
    assert si["evaluation"]["tau"] == orig["evaluation"]["tau"]
    assert si["provenance"]["io"]["outputs"][0]["unit"] == "rad/s"
    # a speed step of a in rad/s is the same fault as a·60/2π rpm for the original: same verdict
    bag = res["bags"]["heldout"][0]
    again = check_equivalence(shipped_monitor_in_topic_units(tmp_path), bag, seconds=5.0)
    assert again["detections_identical"] and again["samples"] == 5000


def test_scaled_model_refuses_states_that_are_not_the_outputs():
    doc = yaml.safe_load(config_path("dfim_multimodel.yaml").read_text())
    doc["models"][0]["C"] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 1.0]]
    with pytest.raises(ValueError, match=r"models\[0\]\.C"):
        _scaled_model(doc, np.array([0.1, 1.0, 1.0]), ("rad/s", "A", "A"))


def test_help_and_bad_arguments(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "--minutes" in capsys.readouterr().out
    assert main(["--out", "/nonexistent-never-written", "--minutes", "0"]) == 2
    assert "--minutes" in capsys.readouterr().err
