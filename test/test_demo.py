"""`fdi-monitor demo` end to end: simulator, observer and recorder as three processes over DDS
(loopback), clean stop, offline replay equal to the live run sample for sample, evaluation,
report; then replay determinism and the evaluate/report commands on the same bag."""
import json
import subprocess
import sys

import numpy as np
import pytest

from fdi_monitor.resources import share_dir

CHANNELS = {"dfim": ["speed", "i_rd", "i_rq"], "satellite": ["x", "y", "z"]}
RUNS = {"dfim": ["--duration", "8", "--realtime-factor", "1"],
        "satellite": ["--duration", "20", "--realtime-factor", "4"]}
SAMPLES = {"dfim": 8000, "satellite": 10000}
METRICS = {"detection_delay_s", "false_alarms", "missed_detections", "isolation_accuracy", "estimate_nrmse"}


def _demo(plant, out):
    assert (share_dir() / "config" / f"{plant}_monitor.yaml").is_file(), f"config/{plant}_monitor.yaml is not shipped"
    proc = subprocess.run([sys.executable, "-m", "fdi_monitor.cli", "demo", plant, "--out", str(out)]
                          + RUNS[plant], capture_output=True, text=True, timeout=300)
    return proc


@pytest.fixture(scope="module", params=["satellite", "dfim"])
def demo_run(request, tmp_path_factory):
    plant = request.param
    out = tmp_path_factory.mktemp(f"demo_{plant}")
    proc = _demo(plant, out)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    return plant, out, proc.stdout


def test_demo_outputs_and_summary(demo_run):
    plant, out, stdout = demo_run
    for name in ("summary.json", "report.md", "outputs.png", "faults.png", "residuals.png", "flags.png",
                 "recorded_bag/metadata.yaml", "replay_bag/metadata.yaml"):
        assert (out / name).is_file(), name
    s = json.loads((out / "summary.json").read_text())
    assert list(s["channels"]) == CHANNELS[plant]
    for ch, m in s["channels"].items():
        assert METRICS <= set(m), ch
    # every sample sent is in the bag, and the observer answered every one of them
    counts = s["recorded_message_counts"]
    topics = [t for t in counts if t != "/diagnostics"]
    assert len(topics) == 8
    assert all(counts[t] == SAMPLES[plant] for t in topics), counts
    # live == replay, sample for sample (numbers and /diagnostics)
    cmp = s["live_vs_replay"]
    assert cmp["identical"] and cmp["samples_compared"] == SAMPLES[plant]
    assert all(v == 0.0 for v in cmp["max_abs_diff"].values())
    assert s["demo"]["node_exit_codes"] == {"simulator": 0, "observer": 0, "recorder": 0}
    assert "live == replay: yes" in stdout
    # the summary table is printed and the report links the figures
    assert all(ch in stdout for ch in CHANNELS[plant])
    report = (out / "report.md").read_text()
    assert "![flags](flags.png)" in report and "| channel |" in report


def test_demo_detects_its_faults(demo_run):
    plant, out, _ = demo_run
    s = json.loads((out / "summary.json").read_text())["channels"]
    # the step fault of the first channel (DFIM speed bias 10 rpm / satellite x 0.6 N·m) is
    # detected within its window and the fault estimate tracks it
    first = s[CHANNELS[plant][0]]
    assert first["missed_detections"] == 0
    assert first["detection_delay_s"] is not None and first["detection_delay_s"] >= 0
    assert first["estimate_nrmse"] is not None and first["estimate_nrmse"] < 1.0


def test_replay_is_deterministic_and_commands_work(demo_run, tmp_path):
    from fdi_monitor.replay import read_observer_outputs

    plant, out, _ = demo_run
    bag = out / "recorded_bag"
    r = subprocess.run([sys.executable, "-m", "fdi_monitor.cli", "replay", str(bag), "--plant", plant,
                        "--out", str(tmp_path / "again")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    # a long replay is never silent: a line per stage on stderr
    assert "decoded " in r.stderr and "monitored " in r.stderr, r.stderr
    a = read_observer_outputs(out / "replay_bag", plant)
    b = read_observer_outputs(tmp_path / "again", plant)
    for key in ("estimate", "residual", "fault", "evaluation"):
        np.testing.assert_array_equal(a[key][0], b[key][0])
        np.testing.assert_array_equal(a[key][1], b[key][1])
    assert [(st, [(x.level, x.message, x.values) for x in rs]) for st, rs in a["diagnostics"]] == \
        [(st, [(x.level, x.message, x.values) for x in rs]) for st, rs in b["diagnostics"]]
    ev = subprocess.run([sys.executable, "-m", "fdi_monitor.cli", "evaluate", str(bag), "--plant", plant,
                         "--outputs", str(tmp_path / "again"), "--json", str(tmp_path / "s.json")],
                        capture_output=True, text=True, timeout=120)
    assert ev.returncode == 0, ev.stderr
    s_demo = json.loads((out / "summary.json").read_text())["channels"]
    s_cli = json.loads((tmp_path / "s.json").read_text())["channels"]
    assert s_cli == s_demo
    rep = subprocess.run([sys.executable, "-m", "fdi_monitor.cli", "report", str(bag), "--plant", plant,
                          "--out", str(tmp_path / "rep")], capture_output=True, text=True, timeout=120)
    assert rep.returncode == 0, rep.stderr
    assert (tmp_path / "rep" / "report.md").is_file() and (tmp_path / "rep" / "flags.png").is_file()
