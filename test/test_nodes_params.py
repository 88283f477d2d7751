"""Parameters files, launch files, entry points and the fast CDR codec agree with the code."""
import ast
import math
import re
from pathlib import Path

import pytest

from fdi_monitor.nodes import entry, fastcdr, observer_node, simulator
from fdi_monitor.runtime import dds_msgs
from fdi_monitor.runtime.rosargs import flatten_parameters, load_params_file

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("plant", ["dfim", "satellite"])
def test_parameters_file_equals_the_presets(plant):
    entries = {k.strip("/"): v for k, v in load_params_file(ROOT / "config" / f"{plant}_nodes.yaml")}
    for node, mod in ((f"{plant}_simulator", simulator), (f"{plant}_observer", observer_node)):
        values = flatten_parameters(entries[node])
        assert set(values) == set(mod.PARAMETERS), node
        preset = mod.preset_parameters(plant)
        for k, v in values.items():
            assert v == preset[k], (node, k)
    assert f"{plant}_recorder" in entries


@pytest.mark.parametrize("plant", ["dfim", "satellite"])
def test_launch_file_starts_the_nodes_with_the_parameters_file(plant):
    text = (ROOT / "launch" / f"{plant}_monitor.launch.py").read_text()
    tree = ast.parse(text)
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)
    assert 'executable=f"{PLANT}_observer"' in text and 'executable=f"{PLANT}_simulator"' in text
    assert 'executable="recorder"' in text and f'PLANT = "{plant}"' in text
    assert 'f"{PLANT}_nodes.yaml"' in text
    # the recorded topics are exactly the ones `fdi-monitor launch --record` records
    from fdi_monitor.commands.launch import plant_topics

    for topic in plant_topics(plant):
        tail = topic.split("/")[-1]
        assert tail in text, topic


def test_every_console_script_has_an_entry_function():
    setup = (ROOT / "setup.py").read_text()
    targets = re.findall(r'"(\w+)": "fdi_monitor\.nodes\.entry:(\w+)"', setup)
    assert {n for n, _ in targets} >= {"dfim_simulator", "dfim_observer", "satellite_simulator",
                                      "satellite_observer", "recorder", "bag_player"}
    for name, fn in targets:
        assert callable(getattr(entry, fn)), fn


def test_parameter_errors_name_the_parameter():
    with pytest.raises(ValueError, match="unknown parameter"):
        observer_node.ObserverConfig.from_params({"monitr_file": "x"})
    with pytest.raises(ValueError, match="stale_timeout_s"):
        observer_node.ObserverConfig.from_params({"stale_timeout_s": 0.0})
    with pytest.raises(ValueError, match="measurement_units"):
        observer_node.ObserverConfig.from_params({"measurement_units": ["rad/s"]})
    with pytest.raises(ValueError, match="faults"):
        simulator.parse_faults("[1, 2")
    with pytest.raises(ValueError, match="faults"):
        simulator.make_plant(dict(simulator.preset_parameters("dfim"), faults="{rotor: {type: step, amplitude: 1}}"))


def test_fastcdr_is_byte_identical_to_the_dds_serialiser():
    V = dds_msgs.get_message_class("geometry_msgs/msg/Vector3Stamped")
    for frame in ("", "a", "dfim", "satellite", "abcdefgh"):
        m = V()
        m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = 7, 123, frame
        m.vector.x, m.vector.y, m.vector.z = 1.5, -math.pi, 1e-300
        raw = m.serialize()
        assert fastcdr.encode_vector3_stamped(7, 123, frame, 1.5, -math.pi, 1e-300) == raw
        d = fastcdr.decode("geometry_msgs/msg/Vector3Stamped", raw)
        assert (d.header.stamp.sec, d.header.stamp.nanosec, d.header.frame_id) == (7, 123, frame)
        assert (d.vector.x, d.vector.y, d.vector.z) == (1.5, -math.pi, 1e-300)
    imu = dds_msgs.get_message_class("sensor_msgs/msg/Imu")()
    imu.header.frame_id = "sat"
    imu.angular_velocity.y = 0.25
    imu.orientation.w = 1.0
    imu.linear_acceleration_covariance[8] = 7.0
    d = fastcdr.decode("sensor_msgs/msg/Imu", imu.serialize())
    assert d.angular_velocity.y == 0.25 and d.orientation.w == 1.0 and d.linear_acceleration_covariance[8] == 7.0
    wr = dds_msgs.get_message_class("geometry_msgs/msg/WrenchStamped")()
    wr.wrench.torque.z, wr.wrench.force.x = 4.0, -1.0
    d = fastcdr.decode("geometry_msgs/msg/WrenchStamped", wr.serialize())
    assert d.wrench.torque.z == 4.0 and d.wrench.force.x == -1.0
    with pytest.raises(fastcdr.CdrDecodeError):
        fastcdr.decode("sensor_msgs/msg/Imu", imu.serialize()[:40])
    with pytest.raises(fastcdr.CdrDecodeError):
        fastcdr.decode("geometry_msgs/msg/Vector3Stamped", b"\x00\x01\x00\x00" + b"\xff" * 40)


def test_simulator_plants_publish_si_units():
    d = simulator.DfimPlant(0, "constant", {"speed": {"type": "step", "amplitude": 60.0, "start": 0.0}})
    b = d.next_block(10)
    # noise-free scenario: measured = true + fault, with the 60 rpm bias as 2π rad/s
    assert b["faults"][5, 0] == pytest.approx(2 * math.pi)
    assert b["y"][5, 0] - b["y_true"][5, 0] == pytest.approx(2 * math.pi)
    assert 90 < b["y_true"][0, 0] * 60 / (2 * math.pi) < 110   # ~100 rpm, in rad/s on topics
    s = simulator.SatellitePlant(1, {"x": {"type": "step", "amplitude": 0.5, "start": 0.0}})
    b = s.next_block(5)
    assert b["faults"][:, 0].tolist() == [0.5] * 5 and b["u"].shape == (5, 3)


def test_docs_table_lists_every_parameter():
    text = (ROOT / "docs" / "nodes.md").read_text()
    for mod in (simulator, observer_node):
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
