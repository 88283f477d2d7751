"""A plant defined only under test/ (test/plants/tiny_linear.py), registered from the test,
runs the whole chain — simulator → observer → recorder → replay → evaluate — with the
generic executables and no change to fdi_monitor/; the registry itself and the absence of
plant knowledge in the generic package."""
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fdi_monitor.commands.launch import node_command
from fdi_monitor.plants import PlantSpec, get_plant, plant_names, register_plant

ROOT = Path(__file__).resolve().parent.parent
PLANTS = Path(__file__).resolve().parent / "plants"
sys.path.insert(0, str(PLANTS))
import tiny_linear  # noqa: E402  (registers the plant)


def test_registry_finds_declared_and_test_plants():
    assert {"dfim", "satellite", "tiny_linear"} <= set(plant_names())
    assert get_plant("tiny_linear") is tiny_linear.PLANT
    with pytest.raises(KeyError, match="known plants"):
        get_plant("no_such_plant")
    with pytest.raises(TypeError, match="PlantSpec"):
        register_plant({"name": "x"})
    assert isinstance(get_plant("dfim"), PlantSpec)


def test_generic_package_names_no_plant():
    """No plant name in the generic code of the observer chain, outside docstrings/comments."""
    files = [ROOT / "fdi_monitor" / "plants.py", ROOT / "fdi_monitor" / "replay.py", ROOT / "fdi_monitor" / "report.py",
             ROOT / "fdi_monitor" / "monitor.py", ROOT / "fdi_monitor" / "launch_helper.py"]
    files += sorted((ROOT / "fdi_monitor" / "pipeline").glob("*.py"))
    files += [ROOT / "fdi_monitor" / "nodes" / n for n in ("observer_node.py", "simulator.py", "entry.py")]
    files += [ROOT / "fdi_monitor" / "commands" / n for n in ("demo.py", "launch.py", "replay.py", "evaluate.py",
                                                              "report.py")]
    for f in files:
        code = re.sub(r'""".*?"""', "", f.read_text(), flags=re.S)
        code = "\n".join(line.split("#")[0] for line in code.splitlines())
        assert not re.search(r"dfim|satellite", code, re.I), f.name


def _start(executable, params, env, log):
    return subprocess.Popen(node_command(executable, params=params), env=env, stdout=log,
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


def test_tiny_plant_runs_the_whole_chain(tmp_path):
    from fdi_monitor.replay import compare_outputs, replay_bag
    from fdi_monitor.report import evaluate_bag

    monitor = tiny_linear.write_monitor(tmp_path / "cfg")
    spec = tiny_linear.PLANT
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(PLANTS), os.environ.get("PYTHONPATH", "")]))
    # live == replay needs every sample monitored: the input-lag guard is off (on rclpy the
    # observer falls behind a 2 kHz stream and would drop, as it is meant to in service)
    obs = dict(spec.observer_parameters, monitor_file=str(monitor), idle_exit_s=2.0, max_input_lag_s=0.0)
    sim = dict(spec.simulator_parameters, duration_s=6.0, wait_for_subscribers=2, wait_for_truth_subscribers=1,
               wait_timeout_s=90.0, start_delay_s=1.0, realtime_factor=2.0,
               faults="{level: {type: step, amplitude: 0.2, start: 3.0, end: 4.5}}")
    topics = [sim["measurement_topic"], sim["input_topic"], sim["truth_output_topic"], sim["truth_fault_topic"],
              obs["estimate_topic"], obs["residual_topic"], obs["fault_topic"], obs["evaluation_topic"],
              "/diagnostics"]
    bag = tmp_path / "bag"
    logs = {n: open(tmp_path / f"{n}.log", "w") for n in ("recorder", "observer", "simulator")}
    procs = {"recorder": _start("recorder", {"output": str(bag), "topics": topics}, env, logs["recorder"]),
             "observer": _start("observer", obs, env, logs["observer"])}
    procs["simulator"] = _start("simulator", sim, env, logs["simulator"])
    try:
        assert procs["simulator"].wait(timeout=240) == 0
        assert procs["observer"].wait(timeout=120) == 0      # idle_exit_s: drained, then exits
    finally:
        for name in ("simulator", "observer", "recorder"):
            p = procs[name]
            if p.poll() is None:
                time.sleep(1.0 if name == "recorder" else 0.0)
                p.send_signal(2)
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
        for f in logs.values():
            f.close()
    assert procs["recorder"].returncode == 0, (tmp_path / "recorder.log").read_text()[-2000:]
    res = replay_bag(bag, tmp_path / "replay", preset="tiny_linear", params={"monitor_file": str(monitor)},
                     node_name="observer")
    assert res.t_ns.size == 6000 and res.counts["rejected"] == 0
    cmp = compare_outputs(bag, tmp_path / "replay", preset="tiny_linear")
    assert cmp["identical"], (cmp, (tmp_path / "observer.log").read_text()[-1500:])
    summary = evaluate_bag(bag, "tiny_linear", tmp_path / "replay")
    m = summary["channels"]["level"]
    assert m["missed_detections"] == 0 and m["false_alarms"] == 0
    assert 0 <= m["detection_delay_s"] < 0.5
    assert np.isfinite(m["estimate_nrmse"])
