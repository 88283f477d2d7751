"""``fdi-monitor bag-info`` / ``bag-recover`` as a user runs them: one line and exit 2 for a
file that is not MCAP, a directory that is not a bag and an existing output; times and
counts in bag-info; no BrokenPipeError under ``| head``; each command its own help."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from fdi_monitor.bag import BagError, BagExistsError, BagWriter, QosProfile, encode_columns

NS = 1_000_000_000
T0 = 1_700_000_000 * NS


def _cli(*args: str, **kw) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.pop("FDI_MONITOR_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "fdi_monitor.cli", *args], capture_output=True,
                          text=True, timeout=120, env=env, **kw)


def _bag(path, n=2001, topics=("/a", "/b")):
    stamp = T0 + np.arange(n, dtype=np.int64) * 1_000_000
    data = encode_columns("geometry_msgs/msg/Vector3Stamped", "f", stamp, np.zeros((n, 1)),
                          ["vector.x"])
    with BagWriter(path, chunk_size=4096, max_chunk_age_s=None) as w:
        ids = [w.add_topic(t, "geometry_msgs/msg/Vector3Stamped", [QosProfile()]) for t in topics]
        for k in range(n):
            for j, c in enumerate(ids):
                if k % (j + 1) == 0:
                    w.write(c, int(stamp[k]), data[k])
    return path


def _one_line_error(proc, *words):
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_not_mcap_not_a_bag_existing_output(tmp_path):
    (tmp_path / "notes.mcap").write_text("not a bag at all\n")
    _one_line_error(_cli("bag-info", str(tmp_path / "notes.mcap")), "notes.mcap",
                    "not an MCAP file")
    (tmp_path / "somedir").mkdir()
    (tmp_path / "somedir" / "readme.txt").write_text("x")
    _one_line_error(_cli("bag-info", str(tmp_path / "somedir")), "somedir", "not a bag")
    _one_line_error(_cli("bag-info", str(tmp_path / "missing")), "missing", "no such file")
    bag = _bag(tmp_path / "bag")
    (tmp_path / "taken").mkdir()
    _one_line_error(_cli("bag-recover", str(bag), "-o", str(tmp_path / "taken")), "taken",
                    "exists")
    # the same errors from Python: BagError (a ValueError), existing outputs also
    # FileExistsError
    with pytest.raises(BagExistsError) as err:
        BagWriter(bag)
    assert isinstance(err.value, BagError) and isinstance(err.value, FileExistsError)
    assert "\n" not in str(err.value) and str(bag) in str(err.value)


def test_bag_info_times_counts_and_truncation(tmp_path):
    bag = _bag(tmp_path / "bag")
    out = _cli("bag-info", str(bag))
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert "duration:     2.000 s" in text
    assert "start:        2023-11-14 22:13:20.000 UTC" in text
    assert "end:          2023-11-14 22:13:22.000 UTC" in text
    assert "complete:     yes" in text
    rows = {line.split()[0]: int(line.split()[1]) for line in text.splitlines()
            if line.startswith("  /")}
    assert rows == {"/a": 2001, "/b": 1001}
    # torn: says so, how much is readable, and what to run
    f = bag / "bag_0.mcap"
    data = f.read_bytes()
    f.write_bytes(data[:len(data) // 2])
    (bag / "metadata.yaml").unlink()
    out = _cli("bag-info", str(bag))
    assert out.returncode == 0, out.stderr
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("complete:"))
    assert "truncated" in line and "messages over" in line and "bag-recover" in line
    rec = _cli("bag-recover", str(bag))
    assert rec.returncode == 0, rec.stderr
    assert "complete:     yes" in _cli("bag-info", str(bag)).stdout


def test_bag_info_into_head_has_no_broken_pipe(tmp_path):
    # enough topics that the table is larger than a pipe's buffer
    bag = _bag(tmp_path / "wide", n=3, topics=tuple(f"/topic_number_{i:05d}" for i in range(1500)))
    proc = subprocess.run(
        f"set -o pipefail; '{sys.executable}' -m fdi_monitor.cli bag-info '{bag}' | head -3",
        shell=True, executable="/bin/bash", capture_output=True, text=True, timeout=120)
    assert proc.stdout.splitlines()[0].startswith("bag:")
    assert len(proc.stdout.splitlines()) == 3
    assert "BrokenPipe" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode == 0


def test_each_command_has_its_own_help():
    info = _cli("bag-info", "--help").stdout
    recover = _cli("bag-recover", "--help").stdout
    assert "duration" in info and "killed recording" in recover
    assert "--output" in recover and "SIGKILL" in recover
    assert "``" not in info + recover and "::" not in info + recover
