"""Parameters files, launch files, entry points and the plant registry agree with the code."""
import ast
import math
import re
from pathlib import Path

import pytest

import importlib

from fdi_monitor import pipeline
from fdi_monitor.pipeline import simulation
from fdi_monitor.runtime.rosargs import flatten_parameters, load_params_file

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("plant", ["dfim", "satellite"])
def test_parameters_file_equals_the_presets(plant):
    entries = {k.strip("/"): v for k, v in load_params_file(ROOT / "config" / f"{plant}_nodes.yaml")}
    for node, mod in ((f"{plant}_simulator", simulation), (f"{plant}_observer", pipeline)):
        values = flatten_parameters(entries[node])
        assert set(values) <= set(mod.PARAMETERS), node
        preset = mod.preset_parameters(plant)
        for k, v in values.items():
            assert v == preset[k], (node, k)
    assert f"{plant}_recorder" in entries


@pytest.mark.parametrize("plant", ["dfim", "satellite"])
def test_launch_file_starts_the_nodes_with_the_parameters_file(plant):
    text = (ROOT / "launch" / f"{plant}_monitor.launch.py").read_text()
    tree = ast.parse(text)
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)
    assert f'PLANT = "{plant}"' in text and "plant_launch_description(PLANT)" in text
    from fdi_monitor.commands.launch import plant_topics
    from fdi_monitor.launch_helper import launch_arguments, launch_nodes

    nodes = {n["executable"]: n for n in launch_nodes(plant)}
    assert set(nodes) == {f"{plant}_observer", f"{plant}_simulator", "recorder"}
    assert nodes["recorder"]["condition"] == "record"
    # the recorder records exactly the topics `fdi-monitor launch --record` records
    assert nodes["recorder"]["parameters"]["topics"] == plant_topics(plant)
    args = {name: default for name, default, _ in launch_arguments(plant)}
    assert (ROOT / "config" / args["params_file"]).is_file()
    # the helper's ROS 2 imports are lazy: importing it needs no ROS 2
    head = (ROOT / "fdi_monitor" / "launch_helper.py").read_text().split("def plant_launch_description")[0]
    assert "from launch_ros" not in head and "import launch" not in head


def test_every_console_script_has_an_entry_function():
    setup = (ROOT / "setup.py").read_text()
    targets = re.findall(r'"(\w+)": "([\w.]+):(\w+)"', setup)
    assert {n for n, _, _ in targets} >= {"dfim_simulator", "dfim_observer", "satellite_simulator",
                                         "satellite_observer", "observer", "simulator", "recorder", "bag_player"}
    for name, module, fn in targets:
        assert callable(getattr(importlib.import_module(module), fn)), name


def test_parameter_errors_name_the_parameter():
    with pytest.raises(ValueError, match="unknown parameter"):
        pipeline.ObserverConfig.from_params({"monitr_file": "x"})
    with pytest.raises(ValueError, match="stale_timeout_s"):
        pipeline.ObserverConfig.from_params({"stale_timeout_s": 0.0})
    with pytest.raises(ValueError, match="measurement_units"):
        pipeline.ObserverConfig.from_params({"measurement_units": ["rad/s"]})
    with pytest.raises(ValueError, match="time_jump_s"):
        pipeline.ObserverConfig.from_params({"time_jump_s": -1.0})
    with pytest.raises(ValueError, match="faults"):
        simulation.parse_faults("[1, 2")
    with pytest.raises(ValueError, match="faults"):
        simulation.make_plant(dict(simulation.preset_parameters("dfim"), faults="{rotor: {type: step, amplitude: 1}}"))
    with pytest.raises(KeyError, match="known plants"):
        pipeline.preset_parameters("no_such_plant")


def test_simulator_plants_publish_si_units():
    from dfim_fdi.registration import DfimAdapter
    from satellite_fdi.registration import SatelliteAdapter

    d = DfimAdapter(0, "constant", {"speed": {"type": "step", "amplitude": 60.0, "start": 0.0}})
    b = d.next_block(10)
    # noise-free scenario: measured = true + fault, with the 60 rpm bias as 2π rad/s
    assert b["faults"][5, 0] == pytest.approx(2 * math.pi)
    assert b["y"][5, 0] - b["y_true"][5, 0] == pytest.approx(2 * math.pi)
    assert 90 < b["y_true"][0, 0] * 60 / (2 * math.pi) < 110   # ~100 rpm, in rad/s on topics
    s = SatelliteAdapter(1, {"x": {"type": "step", "amplitude": 0.5, "start": 0.0}})
    b = s.next_block(5)
    assert b["faults"][:, 0].tolist() == [0.5] * 5 and b["u"].shape == (5, 3)


def test_docs_table_lists_every_parameter():
    text = (ROOT / "docs" / "nodes.md").read_text()
    for mod in (simulation, pipeline):
        for name in mod.PARAMETERS:
            assert f"| `{name}` |" in text, name


def test_node_exits_2_naming_a_bad_parameter():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "fdi_monitor.nodes.entry", "satellite_observer", "--ros-args",
                        "-p", "stale_timeout_s:=0.0"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "stale_timeout_s" in r.stderr
    r = subprocess.run([sys.executable, "-m", "fdi_monitor.nodes.entry", "dfim_simulator", "--ros-args",
                        "-p", "faults:='{rotor: {type: step, amplitude: 1.0}}'"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "rotor" in r.stderr
