"""``fdi-monitor launch PLANT``: the launch file's nodes as processes on the DDS backend.

What ``ros2 launch fdi_monitor <plant>_monitor.launch.py`` starts under ROS 2 — simulator,
observer and (optionally) recorder, each its own OS process, with the plant's shipped
parameters file (``config/<plant>_nodes.yaml``) — without ROS 2 installed: every node runs
``python -m fdi_monitor.nodes.entry <name> --ros-args --params-file …``, discovery on
loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless set otherwise).

Runs until the simulator finishes (``--duration``) or Ctrl-C; then stops the other nodes
with SIGINT (the recorder finalises its bag) and returns.
"""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["register", "Stack", "NodeProcess", "node_command", "plant_topics"]


def _param_text(value: Any) -> str:
    """A ``-p name:=value`` value that parses back to the same type (YAML rules)."""
    import json

    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return json.dumps(list(value))
    # strings: quote so that "1.0" or "true" stay strings and YAML text is not parsed
    return "'" + str(value).replace("'", "''") + "'"


def node_command(executable: str, params_file: str | Path | None = None,
                 params: dict | None = None, node_name: str | None = None) -> list[str]:
    """argv that runs one node in a fresh interpreter (no console script needed)."""
    argv = [sys.executable, "-m", "fdi_monitor.nodes.entry", executable, "--ros-args"]
    if node_name:
        argv += ["-r", f"__node:={node_name}"]
    if params_file is not None:
        argv += ["--params-file", str(params_file)]
    for k, v in (params or {}).items():
        argv += ["-p", f"{k}:={_param_text(v)}"]
    return argv


def plant_topics(plant: str) -> list[str]:
    """Every topic of a registered plant's simulator and observer, plus /diagnostics."""
    from fdi_monitor.pipeline import preset_parameters
    from fdi_monitor.pipeline.simulation import preset_parameters as simulator_parameters

    s = simulator_parameters(plant)
    o = preset_parameters(plant)
    topics = [s["measurement_topic"], s["input_topic"], s["truth_output_topic"], s["truth_fault_topic"],
              o["estimate_topic"], o["residual_topic"], o["fault_topic"], o["evaluation_topic"],
              o["diagnostics_topic"]]
    return list(dict.fromkeys(topics))


@dataclass
class NodeProcess:
    name: str
    argv: list[str]
    log_path: Path | None = None
    proc: subprocess.Popen | None = None
    _log: Any = None

    def start(self, env: dict) -> None:
        if self.log_path is not None:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            self._log = open(self.log_path, "w")
            out = self._log
        else:
            out = None
        self.proc = subprocess.Popen(self.argv, env=env, stdout=out, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout: float = 20.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL, waiting ``timeout`` s at each step."""
        if self.proc is None:
            return None
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.proc.poll() is not None:
                break
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                continue
        code = self.proc.wait()
        if self._log is not None:
            self._log.close()
            self._log = None
        return code

    def last_line(self) -> str:
        """The last non-empty line of the node's log (its error, when it failed)."""
        lines = [ln for ln in self.log_text().splitlines() if ln.strip()]
        return lines[-1].strip() if lines else ""

    def log_text(self) -> str:
        if self.log_path is None or not self.log_path.exists():
            return ""
        return self.log_path.read_text(errors="replace")


def loopback_env(domain_id: int | None = None) -> dict:
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    elif not env.get("ROS_DOMAIN_ID"):
        # a random domain keeps concurrent runs on one machine apart
        env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(100, 200))
    env["PYTHONUNBUFFERED"] = "1"
    return env


@dataclass
class Stack:
    """Simulator + observer (+ recorder) of one plant as OS processes.

    Parameters
    ----------
    plant : str
        A registered plant (:func:`fdi_monitor.plants.get_plant`).
    params_file : path, optional
        ROS 2 parameters file for all nodes (default: the plant's shipped ``nodes`` file).
    sim_params, obs_params, rec_params : dict
        ``-p`` overrides per node.
    record : path, optional
        Start the recorder writing this bag directory (every plant topic).
    log_dir : path, optional
        Each node's output goes to ``<log_dir>/<node>.log`` (default: inherit the terminal).
    """

    plant: str
    params_file: Path | None = None
    sim_params: dict = field(default_factory=dict)
    obs_params: dict = field(default_factory=dict)
    rec_params: dict = field(default_factory=dict)
    record: Path | None = None
    log_dir: Path | None = None
    domain_id: int | None = None
    with_simulator: bool = True
    nodes: list[NodeProcess] = field(default_factory=list)

    def __post_init__(self):
        from fdi_monitor.plants import get_plant

        try:
            spec = get_plant(self.plant)
        except KeyError as exc:
            raise ValueError(str(exc).strip("'\"")) from None
        if self.params_file is None and "nodes" in spec.config_files:
            from fdi_monitor.resources import config_path

            self.params_file = config_path(spec.config_files["nodes"])
        self.check_files()
        self.env = loopback_env(self.domain_id)

    def check_files(self) -> None:
        """Before any child starts: the parameters file and the observer's monitor file
        exist and parse (one-line ``FileNotFoundError`` / ``ValueError`` otherwise)."""
        from fdi_monitor.resources import user_file
        from fdi_monitor.runtime.rosargs import PARAMS_FILE_MAX_BYTES
        from fdi_monitor.yamlsafe import safe_load_yaml

        if self.params_file is not None:
            self.params_file = user_file(self.params_file, "--params-file")
            # the same bounds the nodes' --params-file parser applies (ConfigFileError)
            data = safe_load_yaml(self.params_file, "--params-file", max_bytes=PARAMS_FILE_MAX_BYTES)
            if not isinstance(data, dict):
                raise ValueError(f"--params-file {self.params_file}: expected a mapping "
                                 f"node name → {{ros__parameters: ...}}")
        monitor = self.obs_params.get("monitor_file")
        if monitor:
            from fdi_monitor.pipeline.config import resolve_config_file

            resolved = resolve_config_file(monitor)
            safe_load_yaml(resolved, "monitor file")   # fail here, in one line, not in a child
            self.obs_params = dict(self.obs_params, monitor_file=str(resolved))

    def _log(self, name: str) -> Path | None:
        return None if self.log_dir is None else Path(self.log_dir) / f"{name}.log"

    def start(self) -> None:
        """Recorder first, then observer, then the simulator, which waits until its
        measurement topic has matched the observer (and the recorder)."""
        p = self.plant
        if self.record is not None:
            rp = {"output": str(self.record), "topics": plant_topics(p)}
            rp.update(self.rec_params)
            self.nodes.append(NodeProcess("recorder", node_command("recorder", self.params_file, rp,
                                                                   f"{p}_recorder"), self._log("recorder")))
        self.nodes.append(NodeProcess("observer", node_command(f"{p}_observer", self.params_file,
                                                               self.obs_params), self._log("observer")))
        if self.with_simulator:
            sp = {"wait_for_subscribers": 2 if self.record is not None else 1,
                  "wait_for_truth_subscribers": 1 if self.record is not None else 0}
            sp.update(self.sim_params)
            self.nodes.append(NodeProcess("simulator", node_command(f"{p}_simulator", self.params_file, sp),
                                          self._log("simulator")))
        for n in self.nodes:
            n.start(self.env)

    def node(self, name: str) -> NodeProcess:
        return next(n for n in self.nodes if n.name == name)

    def wait_simulator(self, timeout: float | None = None, on_tick=None) -> int | None:
        """Wait until the simulator exits (its exit code), ``timeout`` passes (None), or
        another node exits first (``RuntimeError`` naming it and its last log line).
        ``on_tick()`` is called ~10 times a second (progress display)."""
        sim = self.node("simulator")
        deadline = None if timeout is None else time.monotonic() + timeout
        while sim.alive():
            for n in self.nodes:
                if n is not sim and not n.alive():
                    raise RuntimeError(f"{n.name} exited early (code {n.proc.returncode}): "
                                       f"{n.last_line() or 'no output'}")
            if deadline is not None and time.monotonic() > deadline:
                return None
            if on_tick is not None:
                on_tick()
            time.sleep(0.1)
        return sim.proc.returncode

    def stop(self, settle_s: float = 1.0, drain_timeout_s: float = 0.0) -> dict[str, int | None]:
        """Stop in dependency order: simulator, observer, then recorder.

        With ``drain_timeout_s`` > 0 the observer is first given that long to exit by itself
        (``idle_exit_s``: it has processed every queued input and its outputs are
        acknowledged) before it is sent SIGINT."""
        codes = {}
        order = [n for n in self.nodes if n.name == "simulator"] + \
                [n for n in self.nodes if n.name == "observer"] + \
                [n for n in self.nodes if n.name == "recorder"]
        for n in order:
            if n.name == "observer" and drain_timeout_s > 0 and n.proc is not None:
                try:
                    n.proc.wait(timeout=drain_timeout_s)
                except subprocess.TimeoutExpired:
                    pass
            elif n.name != "simulator":
                time.sleep(settle_s)  # let reliable queues drain into the next stage
            codes[n.name] = n.stop()
        return codes


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "launch", help="run simulator + observer (+ recorder) as processes over DDS",
        description=__doc__)
    from fdi_monitor.plants import plant_names

    p.add_argument("plant", choices=plant_names())
    p.add_argument("--params-file", default=None,
                   help="ROS 2 parameters file (default: the plant's shipped config/<plant>_nodes.yaml)")
    p.add_argument("--duration", type=float, default=0.0,
                   help="simulated seconds (default 0: until Ctrl-C)")
    p.add_argument("--realtime-factor", type=float, default=None,
                   help="simulated seconds per wall second (default: parameters file)")
    p.add_argument("--record", default=None, help="also record every plant topic to this bag directory")
    p.add_argument("--no-simulator", action="store_true",
                   help="observer (and recorder) only, e.g. to feed it with `bag_player`")
    p.add_argument("--log-dir", default=None, help="write each node's output to DIR/<node>.log")
    p.add_argument("--monitor", default=None, help="monitor file for the observer (default: parameters file)")
    p.set_defaults(func=run)


def run(args) -> int:
    sim = {"duration_s": float(args.duration)}
    if args.realtime_factor is not None:
        sim["realtime_factor"] = float(args.realtime_factor)
    obs = {"monitor_file": args.monitor} if args.monitor else {}
    stack = Stack(args.plant, args.params_file, sim_params=sim,
                  obs_params=obs,
                  record=Path(args.record) if args.record else None,
                  log_dir=Path(args.log_dir) if args.log_dir else None,
                  with_simulator=not args.no_simulator)
    print(f"launch {args.plant}: ROS_DOMAIN_ID={stack.env['ROS_DOMAIN_ID']}, "
          f"params {stack.params_file}", flush=True)
    stack.start()
    try:
        if args.no_simulator or not args.duration:
            while all(n.alive() for n in stack.nodes):
                time.sleep(0.2)
        else:
            stack.wait_simulator()
    except KeyboardInterrupt:
        pass
    finally:
        codes = stack.stop()
    print("exit codes: " + ", ".join(f"{k} {v}" for k, v in codes.items()))
    for n in stack.nodes:
        if codes.get(n.name) not in (0, None, -signal.SIGINT) and n.log_path is not None:
            print(f"{n.name} failed: {n.last_line() or 'no output'}", file=sys.stderr)
    return 0 if all(c in (0, None, -signal.SIGINT) for c in codes.values()) else 1
