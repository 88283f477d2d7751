"""Bounded configuration parsing: file size, alias count and expanded size are limited, and
each failure is one line naming the file (``fdi_monitor.yamlsafe`` and ``--params-file``)."""
import pytest

from fdi_monitor import runtime
from fdi_monitor.runtime import rosargs
from fdi_monitor.yamlsafe import ConfigFileError, safe_load_yaml, safe_load_yaml_text


def _billion_laughs(levels=9, width=9) -> str:
    lines = ['a0: &a0 "lol"']
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    return "\n".join(lines) + "\n"


def test_plain_documents_and_a_few_aliases_load():
    assert safe_load_yaml_text("a: &x [1, 2]\nb: *x", "t") == {"a": [1, 2], "b": [1, 2]}
    assert safe_load_yaml_text("", "t") is None
    assert safe_load_yaml_text("[1, [2, [3]]]", "t") == [1, [2, [3]]]


def test_alias_bomb_rejected_fast_in_one_line(tmp_path):
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("node:\n  ros__parameters:\n    x: 1\n" + _billion_laughs())
    with pytest.raises(ConfigFileError) as info:
        safe_load_yaml(bomb, "gains file")
    message = str(info.value)
    assert "gains file" in message and "bomb.yaml" in message and "\n" not in message
    assert "aliases" in message
    # few aliases but an exponential expansion: the node bound catches it
    with pytest.raises(ConfigFileError, match="expanded"):
        safe_load_yaml_text(_billion_laughs(levels=7, width=8), "t", max_aliases=1000)
    with pytest.raises(ConfigFileError, match="recursive"):
        safe_load_yaml_text("a: &a [*a]", "t")


def test_size_limit_checked_before_reading(tmp_path):
    big = tmp_path / "big.yaml"
    with big.open("wb") as stream:          # 100 MB of comments, sparse: no disk needed
        stream.truncate(100 * 1024 * 1024)
    with pytest.raises(ConfigFileError, match="larger than the limit"):
        safe_load_yaml(big, "monitor file")
    small = tmp_path / "small.yaml"
    small.write_text("k: [1, 2, 3]\n")
    assert safe_load_yaml(small, "x", max_bytes=100) == {"k": [1, 2, 3]}
    with pytest.raises(ConfigFileError, match="larger than the limit of 5 bytes"):
        safe_load_yaml(small, "x", max_bytes=5)
    with pytest.raises(ConfigFileError, match="no such file"):
        safe_load_yaml(tmp_path / "missing.yaml", "x")
    (tmp_path / "bin.yaml").write_bytes(b"a: \xff\xfe")
    with pytest.raises(ConfigFileError, match="not UTF-8"):
        safe_load_yaml(tmp_path / "bin.yaml", "x")
    with pytest.raises(ConfigFileError, match="not valid YAML"):
        safe_load_yaml_text("a: [1, 2", "x")


def test_params_file_limits_are_ros_args_errors(tmp_path):
    bomb = tmp_path / "params.yaml"
    bomb.write_text("talker:\n  ros__parameters:\n" +
                    "".join(f"    {line}\n" for line in _billion_laughs().splitlines()))
    with pytest.raises(runtime.RosArgsError, match="--params-file .*aliases"):
        rosargs.parse_ros_args(["x", "--ros-args", "--params-file", str(bomb)])
    big = tmp_path / "big.yaml"
    with big.open("wb") as stream:
        stream.truncate(100 * 1024 * 1024)
    with pytest.raises(runtime.RosArgsError, match="larger than the limit"):
        rosargs.parse_ros_args(["x", "--ros-args", "--params-file", str(big)])
    with pytest.raises(runtime.RosArgsError, match="aliases"):
        rosargs.parse_ros_args(["x", "--ros-args", "-p",
                                "v:=[" + ", ".join(["&a 1"] + ["*a"] * 200) + "]"])
