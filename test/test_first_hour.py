"""What a new user meets in the first hour: every executable answers --help, every mistake
is one line on stderr with exit code 2, user paths are relative to the working directory,
outputs are never overwritten silently, truncated and wrong-plant bags are named as such,
long work shows progress and the demo ends with a verdict."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest
import yaml

from fdi_monitor.bag import BagWriter
from fdi_monitor.commands import _checks
from fdi_monitor.commands.demo import describe_faults, heartbeat_line, verdict
from fdi_monitor.monitor import MonitorFileError, monitor_from_config
from fdi_monitor.nodes.help import help_requested, parameter_type
from fdi_monitor.resources import config_path, user_file
from fdi_monitor.runtime import dds_msgs

EXECUTABLES = ("observer", "simulator", "dfim_simulator", "dfim_observer", "satellite_simulator",
               "satellite_observer", "recorder", "bag_player", "smoke_talker", "smoke_listener")
HEAVY = ("numba", "cvxpy", "scipy", "cyclonedds", "rclpy", "matplotlib")
VEC = "geometry_msgs/msg/Vector3Stamped"


def _cli(*args, cwd=None, env=None, input=None):
    """``fdi-monitor ARGS`` in a fresh interpreter: (returncode, stdout, stderr)."""
    e = dict(os.environ, **(env or {}))
    e.pop("FDI_MONITOR_DEBUG", None) if not (env or {}).get("FDI_MONITOR_DEBUG") else None
    p = subprocess.run([sys.executable, "-m", "fdi_monitor.cli", *args], cwd=cwd, env=e,
                       capture_output=True, text=True, timeout=300, input=input)
    return p.returncode, p.stdout, p.stderr


def _one_error_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert "Traceback" not in stderr, stderr
    assert len(lines) == 1, stderr
    return lines[0]


def _vector_bag(path: Path, topics: list[str], n: int = 50, flush_every: int | None = None) -> Path:
    w = BagWriter(path, compression="none", max_chunk_age_s=None)
    ids = [w.add_topic(t, VEC) for t in topics]
    cls = dds_msgs.get_message_class(VEC)
    for k in range(n):
        m = cls()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
        m.vector.x = 0.1 * k
        for cid in ids:
            w.write(cid, 1000 + k * 1_000_000, m.serialize())
        if flush_every and (k + 1) % flush_every == 0:
            w.flush()
    w.close()
    return path


# ------------------------------------------------------------------------------ --help
def test_help_flags_count_only_before_ros_args():
    assert help_requested(["x", "--help"]) and help_requested(["x", "-h", "--ros-args", "-p", "a:=1"])
    assert not help_requested(["x", "--ros-args", "--help"])
    assert not help_requested(["x"])


def test_parameter_types_follow_the_defaults_like_declare_parameter():
    assert [parameter_type(v) for v in (True, 3, 1.0, "s", [1.0], ["a"], [])] == \
        ["bool", "integer", "double", "string", "double_array", "string_array", "string_array"]


def test_every_executable_prints_its_parameters_and_topics_without_starting_dds():
    scripts = {ep.name: ep.value for ep in entry_points(group="console_scripts")
               if ep.name in EXECUTABLES}
    assert set(scripts) == set(EXECUTABLES), f"missing console scripts: {set(EXECUTABLES) - set(scripts)}"
    code = f"""
import contextlib, importlib, io, json, sys
out = {{}}
for name, value in {scripts!r}.items():
    module, fn = value.split(":")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = getattr(importlib.import_module(module), fn)([name, "--help"])
    out[name] = [rc, buf.getvalue()]
print(json.dumps({{"help": out, "heavy": [m for m in {HEAVY!r} if m in sys.modules]}}))
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout.splitlines()[-1])
    assert res["heavy"] == [], f"--help loaded {res['heavy']}"
    from fdi_monitor.nodes.help import NODE_HELP, _table

    kind = {"dfim_simulator": "simulator", "satellite_simulator": "simulator",
            "dfim_observer": "observer", "satellite_observer": "observer"}
    for name, (rc, text) in res["help"].items():
        assert rc == 0, name
        assert text.startswith(f"usage: {name} "), text[:200]
        table = _table(kind.get(name, name))
        for pname, (default, _desc) in table.items():
            assert f"  {pname} (" in text, f"{name}: parameter {pname} missing"
        assert "topics it " in text, f"{name}: no topics"
    # the plant preset's values are the defaults shown
    assert "/dfim/measurement   (parameter measurement_topic)" in res["help"]["dfim_observer"][1]
    assert "'dfim_monitor.yaml'" in res["help"]["dfim_observer"][1]
    assert "/satellite/imu" in res["help"]["satellite_simulator"][1]
    assert set(NODE_HELP) == {"observer", "simulator", "recorder", "bag_player", "smoke_talker",
                              "smoke_listener"}


def _node(*args):
    p = subprocess.run([sys.executable, "-m", "fdi_monitor.nodes.entry", *args],
                       capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
    return p.returncode, p.stdout, p.stderr


def test_simulator_rejects_an_unknown_parameter_and_a_typo_in_a_params_file(tmp_path):
    rc, _, err = _node("dfim_simulator", "--ros-args", "-p", "bogus_param:=3")
    assert rc == 2 and "bogus_param" in _one_error_line(err)
    params = tmp_path / "p.yaml"
    params.write_text("dfim_simulator:\n  ros__parameters:\n    realtme_factor: 2.0\n")
    rc, _, err = _node("dfim_simulator", "--ros-args", "--params-file", str(params))
    assert rc == 2 and "realtme_factor" in _one_error_line(err)


def test_a_parameter_without_value_is_one_line_for_every_node():
    for exe in ("dfim_simulator", "dfim_observer"):
        rc, _, err = _node(exe, "--ros-args", "-p", "duration_s")
        assert rc == 2, (exe, err)
        assert "duration_s" in _one_error_line(err)


# ------------------------------------------------------------------------ monitor files
def _shipped_monitor() -> dict:
    return yaml.safe_load(config_path("dfim_monitor.yaml").read_text())


@pytest.mark.parametrize("section, key", [("isolation", "mdoe"), (None, "evalution"),
                                          ("evaluation", "thresholdz")])
def test_unknown_monitor_file_keys_are_named_with_the_known_ones(section, key):
    cfg = _shipped_monitor()
    (cfg[section] if section else cfg)[key] = "strong"
    with pytest.raises(MonitorFileError) as exc:
        monitor_from_config(cfg, config_path("dfim_monitor.yaml").parent)
    msg = str(exc.value)
    assert repr(key) in msg and "\n" not in msg
    assert ("mode" if section == "isolation" else "evaluation" if section is None else "thresholds") in msg


# --------------------------------------------------------------------------- CLI errors
def test_not_mcap_and_not_a_bag_are_one_line_with_exit_2(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_text("hello")
    rc, _, err = _cli("bag-info", str(junk))
    assert rc == 2 and "MCAP" in _one_error_line(err)
    (tmp_path / "emptydir").mkdir()
    rc, _, err = _cli("replay", str(tmp_path / "emptydir"), "--plant", "dfim", "--out", str(tmp_path / "o"))
    assert rc == 2 and "emptydir" in _one_error_line(err)
    rc, _, err = _cli("--debug", "bag-info", str(junk))
    assert rc != 0 and "Traceback" in err
    rc, _, err = _cli("bag-info", str(junk), env={"FDI_MONITOR_DEBUG": "1"})
    assert rc != 0 and "Traceback" in err


def test_bag_info_into_a_closed_pipe_ends_quietly(tmp_path):
    bag = _vector_bag(tmp_path / "b", [f"/t{i}" for i in range(40)], n=2)
    p = subprocess.Popen([sys.executable, "-m", "fdi_monitor.cli", "bag-info", str(bag)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.readline()
    p.stdout.close()       # what `| head -1` does
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 0
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    p.stderr.close()


def test_wrong_plant_bag_names_the_plant_it_looks_like(tmp_path):
    bag = _vector_bag(tmp_path / "sat", ["/satellite/imu", "/satellite/torque_command"], n=3)
    rc, _, err = _cli("replay", str(bag), "--plant", "dfim", "--out", str(tmp_path / "o"))
    line = _one_error_line(err)
    assert rc == 2 and "this looks like a satellite bag: use --plant satellite" in line
    rc, _, err = _cli("evaluate", str(bag), "--plant", "dfim")
    assert rc == 2 and "use --plant satellite" in _one_error_line(err)


def test_a_truncated_bag_is_said_to_be_truncated(tmp_path, capsys):
    bag = _vector_bag(tmp_path / "t", ["/satellite/imu", "/satellite/torque_command"], n=400,
                      flush_every=50)
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:int(len(data) * 0.6)])
    (bag / "metadata.yaml").unlink()
    reader = _checks.warn_if_truncated(bag)
    err = capsys.readouterr().err
    assert reader.truncated and "truncated" in err and "bag-recover" in err
    assert f"{reader.message_count} messages" in err and 0 < reader.message_count < 800
    # the command says it too, before its own one-line error (no truth topics in this bag)
    rc, _, err = _cli("evaluate", str(bag), "--plant", "satellite")
    assert rc == 2 and "truncated" in err and "bag-recover" in err and "Traceback" not in err


def test_an_existing_out_is_refused_by_demo_and_replay_alike(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    rc, _, err = _cli("demo", "dfim", "--out", str(out), "--duration", "1")
    assert rc == 2 and "--force" in _one_error_line(err)
    bag = _vector_bag(tmp_path / "in", ["/dfim/measurement", "/dfim/input"], n=3)
    existing = _vector_bag(tmp_path / "old", ["/x"], n=1)
    rc, _, err = _cli("replay", str(bag), "--plant", "dfim", "--out", str(existing))
    assert rc == 2 and "--force" in _one_error_line(err)
    assert (out / "mine.txt").read_text() == "keep"


def test_force_replaces_only_the_commands_own_outputs(tmp_path):
    out = tmp_path / "out"
    (out / "recorded_bag").mkdir(parents=True)
    (out / "report.md").write_text("old")
    (out / "notes.txt").write_text("mine")
    _checks.claim_output(out, True, ours=("recorded_bag", "report.md"))
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "a.txt").write_text("x")
    with pytest.raises(_checks.OutputExistsError, match="not a bag"):
        _checks.claim_output(plain, True)


def test_launch_checks_its_files_before_starting_any_node(tmp_path):
    rc, out, err = _cli("launch", "dfim", "--params-file", "nope.yaml", "--duration", "1", cwd=tmp_path)
    line = _one_error_line(err)
    assert rc == 2 and "nope.yaml" in line and "exit codes" not in out
    rc, out, err = _cli("launch", "dfim", "--monitor", "./nope.yaml", "--duration", "1", cwd=tmp_path)
    assert rc == 2 and str(tmp_path / "nope.yaml") in _one_error_line(err)


# -------------------------------------------------------------------------------- paths
def test_user_paths_are_relative_to_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "dfim_monitor.yaml").write_text("local")
    assert user_file("./dfim_monitor.yaml") == tmp_path / "dfim_monitor.yaml"
    assert user_file("dfim_monitor.yaml") == tmp_path / "dfim_monitor.yaml"   # cwd first
    (tmp_path / "dfim_monitor.yaml").unlink()
    assert user_file("dfim_monitor.yaml") == config_path("dfim_monitor.yaml")  # bare: shipped
    with pytest.raises(FileNotFoundError) as exc:
        user_file("./dfim_monitor.yaml", "--config")
    msg = str(exc.value)
    assert str(tmp_path / "dfim_monitor.yaml") in msg and "not looked up in the shipped" in msg
    with pytest.raises(FileNotFoundError) as exc:
        user_file("nope.yaml", "--config")
    assert str(tmp_path / "nope.yaml") in str(exc.value) and "shipped" in str(exc.value)


def test_the_observer_resolves_monitor_file_like_the_cli(tmp_path, monkeypatch):
    from fdi_monitor.pipeline.config import resolve_config_file

    monkeypatch.chdir(tmp_path)
    with pytest.raises(FileNotFoundError, match="monitor_file.*" + str(tmp_path / "x.yaml")):
        resolve_config_file("./x.yaml")
    assert resolve_config_file("dfim_monitor.yaml") == config_path("dfim_monitor.yaml")


# -------------------------------------------------------------------- progress, verdict
def test_heartbeat_reads_the_simulators_progress_line(tmp_path):
    log = tmp_path / "simulator.log"
    assert "starting" in heartbeat_line(log, 60.0, 3.0)
    log.write_text("[INFO] [1.0] [dfim_simulator]: progress: 12000 samples, t = 12.0 s simulated, 950 samples/s\n")
    line = heartbeat_line(log, 60.0, 25.0)
    assert "12000 samples" in line and "12.0 of 60 s" in line and "(20 %)" in line and "950 samples/s" in line


def test_the_demo_faults_are_stated_in_both_units():
    from fdi_monitor.commands.demo import fault_spec

    text = describe_faults("dfim", fault_spec("dfim", 60.0))
    assert "speed step 10 rpm (1.05 rad/s on the topics), 15–25 s" in text
    assert "i_rd step 3 A" in text
    sat = describe_faults("satellite", fault_spec("satellite", 8.0))
    assert "y ramp slope 0.1875 N·m/s, 2–5.334 s" in sat


def test_verdict_names_what_passed_and_what_did_not():
    ch = {"speed": {"missed_detections": 0, "false_alarms": 0, "fault_windows": 1},
          "i_rd": {"missed_detections": 1, "false_alarms": 2, "fault_windows": 1}}
    ok, line = verdict({"channels": ch}, {"identical": True})
    assert not ok and line.count("\n") == 0
    assert "live == replay" in line and "missed faults on i_rd" in line and "i_rd 2" in line
    ch["i_rd"].update(missed_detections=0, false_alarms=0)
    ok, line = verdict({"channels": ch}, {"identical": True})
    assert ok and "PASS" in line and "all 2 fault windows detected" in line


def _all_parsers(parser, name="fdi-monitor"):
    yield name, parser
    for action in parser._actions:
        if isinstance(getattr(action, "choices", None), dict):
            for sub_name, sub in action.choices.items():
                yield from _all_parsers(sub, f"{name} {sub_name}")


def test_command_help_has_no_raw_rest_markup_and_every_option_a_help_text():
    from fdi_monitor.cli import build_parser

    seen = 0
    for name, p in _all_parsers(build_parser()):
        seen += 1
        text = p.format_help()
        assert "``" not in text and ":func:" not in text and ":mod:" not in text, name
        for action in p._actions:
            if action.option_strings and action.dest not in ("help", "version"):
                assert action.help, f"{name} {action.option_strings}: no help text"
    assert seen > 15


def test_report_counters_are_numbers():
    from fdi_monitor.report import _number

    assert _number("59915") == 59915 and isinstance(_number("59915"), int)
    assert _number("0.25") == 0.25 and _number("n/a") == "n/a"


def test_seed001_figures_say_when_the_y_axis_clips_a_transient():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from satellite_fdi.reproduce import _note_clipping

    t = np.linspace(0.0, 90.0, 9001)
    err = 0.01 * np.sin(t) + 1.85 * np.exp(-t / 0.1)
    fig, ax = plt.subplots()
    ax.plot(t, err)
    ax.set_ylim(-0.1, 0.1)
    _note_clipping(ax, [err], t)
    texts = [x.get_text() for x in ax.texts]
    assert len(texts) == 1 and "start-up transient" in texts[0] and "up to 1.85 N·m" in texts[0]
    ax.set_ylim(-2.0, 2.0)
    for x in list(ax.texts):
        x.remove()
    _note_clipping(ax, [err], t)
    assert ax.texts == [] or len(ax.texts) == 0
    plt.close(fig)


def test_an_inaccurate_solver_status_is_explained_by_the_certificate(monkeypatch):
    import warnings

    from fdi_monitor.synthesis.certificate import Certificate
    from satellite_fdi import reproduce

    def fake_design_all(model, **kw):
        warnings.warn("Solution may be inaccurate. Try another solver, ...")
        return {"pd": (None, Certificate("descriptor_hinf_disk", "CLARABEL", "optimal_inaccurate",
                                         True, vertex_max_eig=[-1e-3]))}

    monkeypatch.setattr(reproduce, "design_all", fake_design_all)
    lines = []
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        reproduce._design_all_explained(None, lines.append)
    assert not [w for w in seen if "inaccurate" in str(w.message)]   # said once, in words
    assert len(lines) == 1 and "certificate holds (margin 0.001)" in lines[0]
    assert "pd optimal_inaccurate" in lines[0]


def test_only_user_mistakes_become_one_line():
    from fdi_monitor.cli import user_error_message

    assert user_error_message(FileNotFoundError(2, "No such file or directory", "x.yaml")) == \
        "x.yaml: No such file or directory"
    assert user_error_message(ValueError("bag b: not an MCAP file\n(detail)")) == "bag b: not an MCAP file (detail)"
    assert user_error_message(KeyError("unknown plant 'dfm'; known: dfim, satellite")).startswith("unknown plant")
    assert user_error_message(KeyError("speed")) is None          # a bug: keep the traceback
    assert user_error_message(TypeError("unsupported operand")) is None


def test_reproduce_ends_with_one_line_saying_which_claims_hold():
    from fdi_monitor.commands.reproduce import result_line

    line = result_line("seed001", "/tmp/r", {"claims": {"a": True, "b": False}, "runtime_s": 25.4})
    assert line == "reproduce seed001: results in /tmp/r; claims checked: 1 of 2 hold (not: b); 25 s"


def test_report_says_when_the_counters_were_taken_and_gives_the_final_ones(tmp_path):
    from fdi_monitor.report import write_report

    summary = {"samples": 60000, "duration_s": 60.0, "samples_with_output": 60000, "grace_s": 5.0,
               "observer_counters": {"accepted": 59915, "rejected": 0, "gaps": 0},
               "observer_counters_at_s": 59.915, "replay_counters": {"accepted": 60000, "rejected": 0, "gap": 0},
               "units": {"speed": "rad/s", "i_rd": "A"},
               "channels": {"speed": {"detection_delay_s": 0.05, "false_alarms": 0, "missed_detections": 0,
                                      "isolation_accuracy": 1.0, "estimate_nrmse": 0.1}}}
    text = write_report("bag", tmp_path / "r", "dfim", summary=summary, run=object(), figures=[]).read_text()
    assert "as of its last /diagnostics message (t = 59.915 s" in text and "accepted 59915" in text
    assert "counters over every sample" in text and "accepted 60000, rejected 0, gaps 0" in text
    assert "units (topics, residuals, fault estimates, thresholds): speed rad/s, i_rd A" in text
    assert "Isolation\naccuracy* is" in text or "*Isolation" in text
