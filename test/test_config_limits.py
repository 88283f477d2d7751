"""Every configuration file a user hands the package is read within bounds.

A "billion laughs" document (nine levels of nine aliases: 9⁹ ≈ 3.9·10⁸ nodes once
expanded, a few hundred bytes on disk) as a monitor file, as the gains or the model a
monitor file names, and a file larger than the size limit each fail at once with one
line naming the file, in process (the loaders' own error types) and from the
executables (``satellite_observer`` with ``monitor_file``, ``fdi-monitor launch``,
``fdi-monitor validate``), with exit code 2 and without the memory growth an
unbounded parse would cause.
"""
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fdi_monitor.gains import DescriptorGains, PIGains
from fdi_monitor.monitor import MonitorFileError, load_monitor
from fdi_monitor.multimodel import DecoupledMultiModel, ModelFileError
from fdi_monitor.observers.kalman_bias import ArxModel
from fdi_monitor.pipeline.simulation import parse_faults
from fdi_monitor.resources import config_path
from fdi_monitor.ts_model import TSDescriptorModel, TSModelError
from fdi_monitor.yamlsafe import ConfigFileError

BIN = Path(sys.executable).parent
#: A child that parsed the bomb would need gigabytes; the interpreter with numpy, numba and
#: the middleware loaded stays far below this.
CHILD_RSS_LIMIT_KB = 1024 * 1024


def _bomb(header: str = "") -> str:
    lines = [header.rstrip("\n")] if header else []
    lines.append('a0: &a0 "lol"')
    for i in range(1, 10):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    return "\n".join(lines) + "\n"


def _monitor_dir(tmp_path: Path, *, model=None, gains=None) -> Path:
    """A copy of the shipped satellite monitor whose model and gains are the shipped files
    unless replaced by the given text."""
    shipped = config_path("satellite_monitor.yaml").read_text()
    for name, text in (("satellite_model.yaml", model), ("satellite_pmid_q1.yaml", gains)):
        if text is None:
            shutil.copy(config_path(name), tmp_path / name)
        else:
            (tmp_path / name).write_text(text)
    path = tmp_path / "monitor.yaml"
    path.write_text(shipped)
    return path


def _big(path: Path) -> Path:
    with path.open("wb") as stream:        # sparse: 100 MB without disk use
        stream.truncate(100 * 1024 * 1024)
    return path


def _one_line(exc) -> str:
    text = str(exc.value)
    assert "\n" not in text, text
    return text


# ------------------------------------------------------------------ in process
def test_monitor_file_bomb_and_size_are_monitor_file_errors(tmp_path):
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(_bomb("format: fdi_monitor/monitor\nformat_version: 1"))
    with pytest.raises(MonitorFileError) as exc:
        load_monitor(bomb)
    assert "bomb.yaml" in _one_line(exc) and "alias" in str(exc.value)
    with pytest.raises(MonitorFileError) as exc:
        load_monitor(_big(tmp_path / "big.yaml"))
    assert "larger than the limit" in _one_line(exc)


def test_gains_and_model_bombs_named_by_their_loaders(tmp_path):
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(_bomb())
    for load, error in ((PIGains.load, ValueError), (DescriptorGains.load, ValueError),
                        (DecoupledMultiModel.load, ModelFileError),
                        (TSDescriptorModel.load, TSModelError), (ArxModel.load, ConfigFileError)):
        with pytest.raises(error) as exc:
            load(bomb)
        assert "bomb.yaml" in _one_line(exc) and "alias" in str(exc.value), load
    with pytest.raises(FileNotFoundError):
        PIGains.load(tmp_path / "missing.yaml")
    with pytest.raises(ValueError, match="faults.*alias"):
        parse_faults(_bomb())


def test_a_bomb_behind_a_monitor_file_is_reported_with_its_own_path(tmp_path):
    for what, kwargs, name in (("gains", {"gains": _bomb()}, "satellite_pmid_q1.yaml"),
                               ("model", {"model": _bomb()}, "satellite_model.yaml")):
        d = tmp_path / what
        d.mkdir()
        with pytest.raises(ValueError) as exc:      # the gains / model loader's own error
            load_monitor(_monitor_dir(d, **kwargs))
        text = _one_line(exc)
        assert str(d / name) in text and "alias" in text, text
    ok = tmp_path / "ok"
    ok.mkdir()
    assert list(load_monitor(_monitor_dir(ok)).channels) == ["x", "y", "z"]


# ------------------------------------------------------------------ executables
def _run(argv, cwd) -> tuple[int, str, str]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    proc = subprocess.run([str(a) for a in argv], cwd=cwd, env=env, text=True, capture_output=True,
                          timeout=120)
    return proc.returncode, proc.stdout, proc.stderr


def _error_lines(stderr: str) -> list[str]:
    # rclpy may print its own "[INFO] ..." lines; the error is the one line that says so
    return [line for line in stderr.splitlines() if "error" in line.lower()]


def test_observer_node_exits_2_with_one_line_for_each_bad_file(tmp_path):
    cases = {}   # what → (monitor file, the file the error names)
    for what, kwargs, name in (("gains", {"gains": _bomb()}, "satellite_pmid_q1.yaml"),
                               ("model", {"model": _bomb()}, "satellite_model.yaml")):
        d = tmp_path / what
        d.mkdir()
        cases[what] = (_monitor_dir(d, **kwargs), d / name)
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(_bomb("format: fdi_monitor/monitor\nformat_version: 1"))
    cases["monitor"] = (bomb, bomb)
    big = _big(tmp_path / "big.yaml")
    cases["too_large"] = (big, big)
    for what, (path, named) in cases.items():
        rc, out, err = _run([BIN / "satellite_observer", "--ros-args", "-p",
                             f"monitor_file:={path}"], tmp_path)
        lines = _error_lines(err)
        assert rc == 2, (what, rc, out, err)
        assert len(lines) == 1 and str(named) in lines[0], (what, err)
        assert ("larger than the limit" if what == "too_large" else "alias") in lines[0], (what, err)
        assert "Traceback" not in err
    assert resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss < CHILD_RSS_LIMIT_KB


def test_fdi_monitor_commands_exit_2_with_one_line(tmp_path):
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(_bomb("format: fdi_monitor/monitor\nformat_version: 1"))
    rc, out, err = _run([BIN / "fdi-monitor", "launch", "satellite", "--monitor", bomb,
                         "--duration", "1"], tmp_path)
    assert rc == 2 and len(err.strip().splitlines()) == 1, (rc, out, err)
    assert "bomb.yaml" in err and "alias" in err
    rc, out, err = _run([BIN / "fdi-monitor", "validate", "--monitor", _big(tmp_path / "big.yaml"),
                         "--bags", tmp_path, "--inject", "x:step:0.1"], tmp_path)
    assert rc == 2 and len(err.strip().splitlines()) == 1, (rc, out, err)
    assert "big.yaml" in err and "larger than the limit" in err
    params = tmp_path / "params.yaml"
    params.write_text("satellite_observer:\n  ros__parameters:\n    monitor_file: x.yaml\n"
                      + "".join(f"    {line}\n" for line in _bomb().splitlines()))
    rc, out, err = _run([BIN / "fdi-monitor", "launch", "satellite", "--params-file", params,
                         "--duration", "1"], tmp_path)
    assert rc == 2 and len(err.strip().splitlines()) == 1, (rc, out, err)
    assert "params.yaml" in err and "alias" in err
    assert resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss < CHILD_RSS_LIMIT_KB


def test_bag_metadata_and_qos_strings_are_bounded(tmp_path):
    """A bag comes from anywhere: its metadata.yaml and the QoS strings inside it are
    parsed within the same alias bounds (a BagError / ValueError naming the problem)."""
    from fdi_monitor.bag.errors import BagError
    from fdi_monitor.bag.metadata import load_metadata
    from fdi_monitor.bag.qos import parse_qos_profiles

    meta = tmp_path / "metadata.yaml"
    meta.write_text(_bomb("rosbag2_bagfile_information: {version: 5}"))
    with pytest.raises(BagError, match="aliases"):
        load_metadata(meta)
    with pytest.raises(ConfigFileError, match="aliases"):
        parse_qos_profiles(_bomb())
    with pytest.raises(FileNotFoundError):
        load_metadata(tmp_path / "missing" / "metadata.yaml")
