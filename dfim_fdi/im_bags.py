"""Record the induction-motor bench into rosbag2 bags through the nodes, over DDS on loopback.

Each bag is one run of two OS processes: the generic ``simulator`` node streaming the
registered plant ``im`` (:class:`dfim_fdi.registration.ImAdapter`; parameters ``seed``,
``scenario`` = load profile and series stator resistor, ``faults``, ``duration_s``) and the
``recorder`` node writing what it receives, as a drive with an encoder and Hall sensors
and ``ros2 bag record`` would.  Topics (``geometry_msgs/msg/Vector3Stamped``, SI units,
stamps = simulation time ``k·T_s`` from 0)::

    /im/measurement     vector.x = Ω (rad/s, encoder), vector.y = |i_s| (A, Hall), z = 0
    /im/input           vector.x = f (Hz, applied inverter frequency), vector.y = V_s (V)
    /im/truth/output    fault- and noise-free Ω, |i_s|
    /im/truth/fault     injected sensor faults (rad/s, A)

The workflow (:mod:`fdi_monitor.workflow`) reads nothing but these bags.  The simulator
publishes as fast as the recorder takes the samples (reliable keep-all: a slow subscriber
slows the publisher down, nothing is lost); :func:`record_bag` checks that every sample
arrived.  ``python -m dfim_fdi.im_bags --out DIR --seeds 1 2 3`` writes a set of fault-free
bags (``ROS_DOMAIN_ID`` from the environment).
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Mapping, Sequence

from .registration import IM_TOPICS

__all__ = ["MEASUREMENT_TOPIC", "INPUT_TOPIC", "TRUTH_FAULT_TOPIC", "TRUTH_OUTPUT_TOPIC", "INPUTS", "OUTPUTS",
           "node_environment", "record_bag", "record_bags", "check_bag", "faults_parameter"]

MEASUREMENT_TOPIC = IM_TOPICS["measurement"]
INPUT_TOPIC = IM_TOPICS["input"]
TRUTH_OUTPUT_TOPIC = IM_TOPICS["truth_output"]
TRUTH_FAULT_TOPIC = IM_TOPICS["truth_fault"]
INPUTS = (f"{INPUT_TOPIC}.vector.x",)
OUTPUTS = (f"{MEASUREMENT_TOPIC}.vector.x", f"{MEASUREMENT_TOPIC}.vector.y")
SAMPLE_TIME = 2e-3
#: Simulated seconds per wall second asked of the simulator: far above what the nodes
#: reach, so it publishes as fast as reliable delivery to the recorder allows.
AS_FAST_AS_POSSIBLE = 1000.0


def node_environment(domain_id: int | None = None) -> dict:
    """This process's environment for the node processes: discovery on loopback only
    (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless set), ``ROS_DOMAIN_ID`` =
    ``domain_id`` if given, else the environment's, else a random one in 100–200."""
    from fdi_monitor.commands.launch import loopback_env

    return loopback_env(domain_id)


def faults_parameter(faults: Mapping | None) -> str:
    """The simulator's ``faults`` parameter (YAML flow text) of a mapping channel → spec."""
    import yaml

    return yaml.safe_dump(dict(faults or {}), default_flow_style=True, width=10_000).strip()


def _check_exit(node, code) -> None:
    if code != 0:
        raise RuntimeError(f"{node.name} exited with code {code}: {node.last_line() or 'no output'} "
                           f"(log {node.log_path})")


def record_bag(path: str | Path, seed: int, duration: float, *, scenario: str | Mapping = "bench",
               faults: Mapping | None = None, env: dict | None = None, log_dir: str | Path | None = None,
               realtime_factor: float = AS_FAST_AS_POSSIBLE, timeout_s: float | None = None) -> Path:
    """Record one run of the bench at ``path`` (must not exist) through simulator and recorder
    nodes, each its own OS process.

    Parameters
    ----------
    path : path
        Bag directory to write.
    seed : int
        The simulator's ``seed`` (load, resistor and dither realisation, noise).
    duration : float
        Simulated seconds (``duration_s``).
    scenario : str or mapping
        The simulator's ``scenario`` (:meth:`dfim_fdi.induction_motor.ImScenario.from_parameter`).
    faults : mapping, optional
        Sensor faults channel → spec (none: a fault-free bag).
    env : dict, optional
        Environment of the nodes (default :func:`node_environment`).
    log_dir : path, optional
        Node logs ``<log_dir>/<bag name>.<node>.log`` (default: beside the bag).
    realtime_factor : float
        Simulated seconds per wall second.
    timeout_s : float, optional
        Longest wall time for the simulator (default 120 s + 5 ms per sample).

    Returns
    -------
    Path
        The bag directory.

    Raises
    ------
    FileExistsError
        ``path`` exists.
    RuntimeError
        A node failed or timed out, or the bag lacks samples (the message names the node
        and its last log line, or the counts).
    """
    from fdi_monitor.bag import BagReader
    from fdi_monitor.commands.launch import NodeProcess, node_command

    path = Path(path)
    if path.exists():
        raise FileExistsError(f"record_bag: {path} exists")
    if isinstance(scenario, Mapping):
        scenario = faults_parameter(scenario)
    logs = Path(log_dir) if log_dir is not None else path.parent
    env = node_environment() if env is None else env
    topics = [MEASUREMENT_TOPIC, INPUT_TOPIC, TRUTH_OUTPUT_TOPIC, TRUTH_FAULT_TOPIC]
    recorder = NodeProcess("recorder", node_command("recorder", params={"output": str(path), "topics": topics},
                                                    node_name=f"recorder_{path.name}"),
                           logs / f"{path.name}.recorder.log")
    simulator = NodeProcess("simulator", node_command("simulator", params={
        "plant": "im", "seed": int(seed), "scenario": str(scenario), "faults": faults_parameter(faults),
        "duration_s": float(duration), "realtime_factor": float(realtime_factor),
        # the recorder subscribes to all four topics before the first sample goes out
        "wait_for_subscribers": 1, "wait_for_truth_subscribers": 1, "wait_timeout_s": 90.0,
        "start_delay_s": 0.3, "linger_s": 0.2}), logs / f"{path.name}.simulator.log")
    recorder.start(env)
    simulator.start(env)
    expected = int(round(float(duration) / SAMPLE_TIME))
    limit = timeout_s if timeout_s is not None else 120.0 + 0.005 * expected   # 5 ms per sample: a loaded machine
    try:
        deadline = time.monotonic() + limit
        while simulator.alive():
            if not recorder.alive():
                raise RuntimeError(f"recorder exited early (code {recorder.proc.returncode}): "
                                   f"{recorder.last_line() or 'no output'}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"simulator for {path} still running after {limit:.0f} s "
                                   f"(log {simulator.log_path})")
            time.sleep(0.1)
        _check_exit(simulator, simulator.stop())
        _check_exit(recorder, recorder.stop())   # SIGINT: drains, closes the bag
    finally:
        for node in (simulator, recorder):
            if node.alive():
                node.stop(timeout=10.0)
    check_bag(path, expected)
    return path


def check_bag(path: str | Path, samples: int) -> dict[str, int]:
    """Check that every topic of a recorded bench bag holds each stamp ``k·T_s``,
    ``k < samples``; return the number of duplicate deliveries per topic (a message
    received twice, same stamp and payload: the workflow keeps the first, see
    :func:`fdi_monitor.workflow.records.align`).

    Raises
    ------
    RuntimeError
        A topic is missing, or lacks stamps (the message gives the counts).
    """
    import numpy as np

    from fdi_monitor.bag import BagReader, read_columns

    have = BagReader(path).topics
    duplicates = {}
    for topic in (MEASUREMENT_TOPIC, INPUT_TOPIC, TRUTH_OUTPUT_TOPIC, TRUTH_FAULT_TOPIC):
        if topic not in have:
            raise RuntimeError(f"bag {path}: no topic {topic} (topics: {sorted(have)})")
        stamps = np.unique(read_columns(path, topic, ["vector.x"]).stamp_ns)
        ts_ns = int(round(SAMPLE_TIME * 1e9))
        if stamps.size != samples or not np.array_equal(stamps, np.arange(samples, dtype=np.int64) * ts_ns):
            raise RuntimeError(f"bag {path}: topic {topic} has {stamps.size} distinct stamps, expected the "
                               f"{samples} stamps k·{SAMPLE_TIME:g} s")
        duplicates[topic] = int(have[topic].message_count) - samples
    return duplicates


def record_bags(out_dir: str | Path, seeds: Sequence[int], duration: float, prefix: str = "im", *,
                scenario: str | Mapping = "bench", faults: Mapping | None = None, env: dict | None = None,
                progress=None, reuse: bool = False, retries: int = 1) -> list[Path]:
    """One bag ``out_dir/<prefix>_<seed>`` per seed, recorded one after the other by
    :func:`record_bag` (node logs in ``out_dir/logs``) and checked by :func:`check_bag`;
    returns the bag paths.  ``reuse``: a complete bag already there is kept (an interrupted
    run resumes), an incomplete one is an error.  A recording that lost samples is renamed
    ``<name>.incompleteN``, reported through ``progress`` and recorded again, up to
    ``retries`` times."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    env = node_environment() if env is None else env
    paths = []
    samples = int(round(float(duration) / SAMPLE_TIME))
    for seed in seeds:
        t = time.perf_counter()
        path = out_dir / f"{prefix}_{int(seed)}"
        if reuse and path.exists():
            try:
                dup = check_bag(path, samples)
            except Exception as exc:  # noqa: BLE001 - an incomplete bag is recorded again
                raise RuntimeError(f"{path} exists but is not a complete bag of {duration:g} s ({exc}); "
                                   "remove it") from None
            what = "kept"
        else:
            what = "recorded"
            for attempt in range(1 + retries):
                try:
                    record_bag(path, int(seed), duration, scenario=scenario, faults=faults, env=env,
                               log_dir=out_dir / "logs")
                    dup = check_bag(path, samples)
                    break
                except RuntimeError as exc:
                    if attempt == retries:
                        raise
                    # said, kept aside and recorded again: a lost sample is a fact about the
                    # transport under load, not something the workflow should paper over
                    failed = path.with_name(f"{path.name}.incomplete{attempt + 1}")
                    if path.exists():
                        path.rename(failed)
                    if progress is not None:
                        progress(f"{path}: {exc}; kept as {failed.name}, recording again")
                    what = "recorded again"
        paths.append(path)
        if progress is not None:
            extra = sum(dup.values())
            progress(f"{what} {path} ({duration:g} s simulated) in {time.perf_counter() - t:.1f} s"
                     + (f"; {extra} duplicate deliveries (same stamp and payload, dropped when read)" if extra else ""))
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dfim_fdi.im_bags", description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="directory for the bags")
    ap.add_argument("--seeds", type=int, nargs="+", required=True, help="one bag per seed")
    ap.add_argument("--duration", type=float, default=120.0, help="simulated seconds per bag (120)")
    ap.add_argument("--prefix", default="im")
    ap.add_argument("--scenario", default="bench", help="the simulator's `scenario` parameter (load profile, "
                    "series stator resistor): 'bench' or a YAML mapping")
    a = ap.parse_args(argv)
    env = node_environment()
    print(f"nodes on ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}"
          f"{'' if os.environ.get('ROS_DOMAIN_ID') else ' (random: set ROS_DOMAIN_ID to choose)'}, loopback")
    record_bags(a.out, a.seeds, a.duration, prefix=a.prefix, scenario=a.scenario, env=env, progress=print)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
