"""The ROS 2 user's path, with real ROS 2 Jazzy (rclpy, Fast DDS) and the real ``ros2`` command.

The package is built with ``colcon build`` in a temporary workspace (colcon-ros and
ament_package from PyPI: the ``colcon`` extra), the ``ros2`` command line (ros2cli, ros2pkg,
ros2run, ros2node, ros2topic: pure-Python Jazzy packages that are not on PyPI) is installed
from the ``shared/ros2-jazzy-cli`` directory next to the repository, and then:

* ``ros2 pkg executables`` lists every executable, ``ros2 run`` starts each of them;
* ``ros2 run`` simulator → observer end to end, on the rclpy backend and on the Cyclone DDS
  backend, while ``ros2 node list``, ``ros2 topic list -t`` and ``ros2 topic echo
  /diagnostics --once`` look at the running nodes.

Skipped where rclpy is not installed (the plain run of ``make test``); the ROS 2 run of
``make test`` makes a missing rclpy an error, and a missing colcon or ``shared`` directory
fails these tests.
"""
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from _processes import REPO, Proc, backend_env  # noqa: E402

CLI_DIR_ENV = "FDI_MONITOR_ROS2_CLI"      # overrides where the ros2 CLI sources are
BIN = Path(sys.executable).parent

# setup.py's executables (``ros2 run fdi_monitor <name>``)
EXECUTABLES = ["observer", "simulator", "dfim_simulator", "dfim_observer", "satellite_simulator", "satellite_observer",
               "recorder", "bag_player", "smoke_talker", "smoke_listener", "fdi-monitor"]


def _find_cli_dir() -> Path:
    """``shared/ros2-jazzy-cli`` in the repository's parent (a CI clone) or further up (a
    git worktree in this layout), or ``$FDI_MONITOR_ROS2_CLI``."""
    if os.environ.get(CLI_DIR_ENV):
        candidates = [Path(os.environ[CLI_DIR_ENV])]
    else:
        candidates = [parent / "shared" / "ros2-jazzy-cli" for parent in REPO.parents]
    for path in candidates:
        if (path / "install.sh").is_file():
            return path
    pytest.fail("the ros2 command line sources are missing: expected install.sh in one of "
                f"{[str(c) for c in candidates]} (the 'shared' directory next to the "
                f"repository), or set {CLI_DIR_ENV}")


def _ensure_ros2_command():
    if (BIN / "ros2").is_file():
        return
    cli = _find_cli_dir()
    done = subprocess.run(["bash", str(cli / "install.sh"), sys.executable], text=True,
                          capture_output=True, timeout=900)
    assert done.returncode == 0 and (BIN / "ros2").is_file(), done.stdout + done.stderr


def _copy_package(dest: Path):
    skip = shutil.ignore_patterns(".git", ".venv*", "build", "install", "log", "out",
                                  "__pycache__", "*.egg-info", ".pytest_cache")
    shutil.copytree(REPO, dest, ignore=skip)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """A colcon workspace with fdi_monitor built; yields (workspace dir, environment of
    ``source install/setup.bash``)."""
    if not (BIN / "colcon").is_file():
        pytest.fail(f"colcon is not installed in {BIN}: pip install -e '.[test,ros,colcon]'")
    _ensure_ros2_command()
    ws = tmp_path_factory.mktemp("colcon_ws")
    _copy_package(ws / "src" / "fdi_monitor")
    env = backend_env("rclpy", PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}")
    env.pop("PYTHONPATH", None)
    built = subprocess.run([str(BIN / "colcon"), "build", "--packages-select", "fdi_monitor"],
                           cwd=ws, env=env, text=True, capture_output=True, timeout=600)
    assert built.returncode == 0, built.stdout + built.stderr
    sourced = subprocess.run(["bash", "-c", "source install/setup.bash && env -0"], cwd=ws,
                             env=env, capture_output=True, timeout=60)
    assert sourced.returncode == 0, sourced.stderr
    ros_env = dict(item.split("=", 1) for item in sourced.stdout.decode().split("\0") if "=" in item)
    yield ws, ros_env


def _ros2(ws_env, *args, timeout=120, backend="rclpy"):
    ws, env = ws_env
    done = subprocess.run([str(BIN / "ros2"), *args], cwd=ws, text=True, capture_output=True,
                          env=dict(env, FDI_MONITOR_BACKEND=backend), timeout=timeout)
    return done


def _ros2_until(predicate, ws_env, *args, deadline_s=90.0):
    """Run ``ros2 ARGS`` until its output satisfies ``predicate``; the last output."""
    end = time.monotonic() + deadline_s
    while True:
        done = _ros2(ws_env, *args)
        assert done.returncode == 0, done.stdout + done.stderr
        if predicate(done.stdout):
            return done.stdout
        assert time.monotonic() < end, f"ros2 {' '.join(args)} never showed it:\n{done.stdout}"
        time.sleep(1.0)


def test_colcon_install_layout(workspace):
    ws, env = workspace
    prefix = ws / "install" / "fdi_monitor"
    for name in EXECUTABLES:
        assert os.access(prefix / "lib" / "fdi_monitor" / name, os.X_OK), name
    share = prefix / "share" / "fdi_monitor"
    assert (share / "package.xml").is_file()
    assert (share / "config" / "dfim_nodes.yaml").is_file()
    assert (share / "launch" / "dfim_monitor.launch.py").is_file()
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "fdi_monitor").is_file()
    listed = _ros2(workspace, "pkg", "executables", "fdi_monitor")
    assert listed.returncode == 0, listed.stderr
    assert sorted(listed.stdout.split()) == sorted(["fdi_monitor"] * len(EXECUTABLES) + EXECUTABLES)
    # ros2 run uses the built package, not the source tree the tests run from
    where = subprocess.run([sys.executable, "-c", "import fdi_monitor; print(fdi_monitor.__file__)"],
                           cwd=ws, env=env, text=True, capture_output=True, timeout=60)
    assert where.stdout.strip().startswith(str(ws / "install")), where.stdout + where.stderr


def _params_file(ws, exe):
    plant = exe.split("_")[0]
    name = {"dfim": "dfim_nodes.yaml", "satellite": "satellite_nodes.yaml"}.get(plant)
    if name is None:
        return []
    return ["--ros-args", "--params-file",
            str(ws / "install" / "fdi_monitor" / "share" / "fdi_monitor" / "config" / name)]


# extra ROS arguments so that a node started without --help keeps running until stopped
_RUN_UNTIL_STOPPED = {
    # the talker waits for the listener: the listener checks values from the first message on
    "smoke_talker": ["-p", "wait_for_subscribers:=1", "-p", "start_timeout:=300.0",
                     "-p", "count:=0", "-p", "topic:=cli_test/smoke"],
    "smoke_listener": ["-p", "expected:=0", "-p", "timeout:=0.0", "-p", "topic:=cli_test/smoke"],
    "recorder": ["-p", "topic_regex:=/cli_test/recorded/.*"],   # nothing the others publish
}


def test_ros2_run_every_executable(workspace, tmp_path):
    """``ros2 run fdi_monitor <exe> --help`` for every executable (started together): one
    that implements ``--help`` prints a usage text and exits 0; one that does not yet runs as
    a node (nodes ignore non-ROS arguments), must still be running after a few seconds and
    exit 0 without a traceback on Ctrl-C."""
    ws, env = workspace
    procs = {}
    for exe in EXECUTABLES:
        (tmp_path / exe).mkdir()
        ros_args = _params_file(ws, exe) or (["--ros-args"] if exe in _RUN_UNTIL_STOPPED else [])
        procs[exe] = Proc([BIN / "ros2", "run", "fdi_monitor", exe, "--help", *ros_args,
                           *_RUN_UNTIL_STOPPED.get(exe, [])],
                          env=dict(env, FDI_MONITOR_BACKEND="rclpy"), cwd=tmp_path / exe)
    problems = []
    try:
        for exe, proc in procs.items():           # started: a first line, or exited
            proc.wait_for(lambda line: line.strip() != "", 300)
        time.sleep(3.0)
        for exe, proc in procs.items():
            if proc.running():
                rc, kind = proc.interrupt(120), "node"
            else:
                rc, kind = proc.wait(10), "help"
                if not re.search(r"usage|--ros-args", proc.output, re.IGNORECASE):
                    problems.append(f"{exe}: exited {rc} without a usage text:\n{proc.output}")
            if rc != 0 or "Traceback" in proc.output:
                problems.append(f"{exe} ({kind}): exit code {rc}\n{proc.output}")
    finally:
        for proc in procs.values():
            proc.kill()
    assert not problems, "\n\n".join(problems)


def _count(pattern, text):
    match = re.search(pattern, text)
    return None if match is None else int(match.group(1))


@pytest.mark.parametrize("backend", ["rclpy", "dds"])
def test_ros2_run_simulator_to_observer_and_introspection(workspace, backend, tmp_path):
    """``ros2 run`` the DFIM simulator and observer on one backend; ``ros2 node list``,
    ``ros2 topic list -t`` and ``ros2 topic echo /diagnostics --once`` (rclpy, Fast DDS) see
    them; every published sample is accepted by the observer."""
    ws, env = workspace
    run_env = dict(env, FDI_MONITOR_BACKEND=backend)
    duration_s = 6.0
    # "every sample accepted": the input-lag guard is off (on rclpy the observer, still warming
    # up when the 1 kHz stream starts, falls more than 1 s behind and would drop, as in service)
    observer = Proc([BIN / "ros2", "run", "fdi_monitor", "dfim_observer",
                     *_params_file(ws, "dfim_observer"), "-p", "max_input_lag_s:=0.0"], env=run_env, cwd=tmp_path)
    simulator = None
    try:
        # the observer's first line comes after its subscriptions exist (its start-up, numba
        # compilation included, takes a while on a busy machine)
        assert observer.wait_for(lambda line: "inputs /dfim/measurement" in line, 300), \
            observer.output
        simulator = Proc([BIN / "ros2", "run", "fdi_monitor", "dfim_simulator",
                          *_params_file(ws, "dfim_simulator"), "-p", f"duration_s:={duration_s}",
                          "-p", "wait_for_subscribers:=1", "-p", "wait_timeout_s:=60.0"],
                         env=run_env, cwd=tmp_path)
        # the ROS graph is eventually consistent: ask again until it shows everything
        nodes = _ros2_until(lambda out: {"/dfim_simulator", "/dfim_observer"} <= set(out.split()),
                            workspace, "node", "list", "--no-daemon", "--spin-time", "3")
        expected_topics = {"/diagnostics [diagnostic_msgs/msg/DiagnosticArray]",
                           "/dfim/measurement [geometry_msgs/msg/Vector3Stamped]",
                           "/dfim/input [geometry_msgs/msg/Vector3Stamped]"}
        _ros2_until(lambda out: expected_topics <= set(out.splitlines()),
                    workspace, "topic", "list", "-t", "--no-daemon", "--spin-time", "3")
        echo = _ros2(workspace, "topic", "echo", "/diagnostics", "--once", "--no-daemon",
                     "--spin-time", "5", timeout=90)
        assert echo.returncode == 0, echo.stderr
        assert "status:" in echo.stdout and "hardware_id: dfim" in echo.stdout, echo.stdout
        assert nodes
        assert simulator.wait(120) == 0, simulator.output
        # STALE after the last sample: the observer has taken everything it was sent
        assert observer.wait_for(lambda line: "STALE: no input for" in line, 180), \
            observer.output
        assert observer.interrupt(60) == 0, observer.output
    finally:
        if simulator is not None:
            simulator.kill()
        observer.kill()
    published = _count(r"published (\d+) samples", simulator.output)
    assert published == round(duration_s * 1000), simulator.output
    summary = re.search(r"(\d+) samples received, (\d+) accepted, (\d+) rejected",
                        observer.output)
    assert summary, observer.output
    assert [int(g) for g in summary.groups()] == [published, published, 0], observer.output
    assert "Traceback" not in observer.output + simulator.output
