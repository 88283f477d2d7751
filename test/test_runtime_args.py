"""ROS command-line conventions: parameters (precedence, types, errors), remapping, names."""

import pytest

from fdi_monitor import runtime
from fdi_monitor.runtime import rosargs

# These tests exercise the DDS backend itself, whatever backend the host would pick.
pytestmark = pytest.mark.usefixtures("dds_backend")



@pytest.fixture
def rt():
    """Initialise the runtime with a given argv; always shut down afterwards."""
    def start(*ros_args):
        runtime.init(["prog", "--ros-args", *ros_args] if ros_args else ["prog"])
        return runtime
    yield start
    runtime.shutdown()


def _params_file(tmp_path, text, name="params.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


# ------------------------------------------------------------------ parsing
def test_yaml_typed_values():
    args = rosargs.parse_ros_args(["p", "--ros-args", "-p", "i:=2", "-p", "f:=2.0", "-p", "b:=true",
                                   "-p", "s:=hello", "-p", "q:='2'", "-p", "l:=[1, 2]",
                                   "-p", "d:=[1.0, 2.5]", "-p", "talker:x:=1", "--", "tail"])
    values = {name: value for _node, name, value in args.cli_params}
    assert values["i"] == 2 and type(values["i"]) is int
    assert values["f"] == 2.0 and type(values["f"]) is float
    assert values["b"] is True and values["s"] == "hello" and values["q"] == "2"
    assert values["l"] == [1, 2] and values["d"] == [1.0, 2.5]
    assert args.cli_params[-1] == ("talker", "x", 1)    # node-prefixed override
    assert all(node is None for node, *_ in args.cli_params[:-1])
    assert args.unparsed == ["p", "tail"]


@pytest.mark.parametrize("argv,match", [
    (["--ros-args", "-p", "novalue"], "expected 'name:=value'"),
    (["--ros-args", "-p"], "missing value"),
    (["--ros-args", "--bogus"], "unknown ROS argument '--bogus'"),
    (["--ros-args", "--params-file", "/nonexistent/x.yaml"], "no such file"),
    (["--ros-args", "-p", "x:=[1, a]"], "same type"),
    (["--ros-args", "-r", "__node:=9bad"], "node name '9bad'"),
])
def test_malformed_arguments_name_the_problem(argv, match):
    with pytest.raises(ValueError, match=match):
        rosargs.parse_ros_args(["prog", *argv])


def test_name_expansion():
    ex = rosargs.expand_topic_name
    assert ex("chatter", "talker", "/") == "/chatter"
    assert ex("chatter", "talker", "/ns") == "/ns/chatter"
    assert ex("/abs/x", "talker", "/ns") == "/abs/x"
    assert ex("~/priv", "talker", "/ns") == "/ns/talker/priv"
    assert ex("{node}/out", "talker", "/ns") == "/ns/talker/out"
    for bad in ("", "a//b", "a/", "9x", "a b", "~x"):
        with pytest.raises(ValueError):
            ex(bad, "talker", "/")


def test_params_file_node_patterns():
    m = rosargs.node_pattern_matches
    assert m("/**", "/talker") and m("/**", "/a/b/talker")
    assert m("/**/talker", "/talker") and m("/**/talker", "/a/talker")
    assert not m("/**/talker", "/a/listener")
    assert m("talker", "/talker") and not m("talker", "/ns/talker")
    assert m("/ns/*", "/ns/talker") and not m("/ns/*", "/ns/a/talker")


# ------------------------------------------------------------------ parameters on a node
def test_precedence_command_line_over_file_over_default(rt, tmp_path):
    path = _params_file(tmp_path, """
/**:
  ros__parameters:
    from_wildcard: 1.5
    both: 10
talker:
  ros__parameters:
    both: 20
    file_only: "file"
    cli_wins: "file"
    group:
      nested: [1, 2, 3]
""")
    rt("--params-file", path, "-p", "cli_wins:=cli", "-p", "talker:only_here:=true")
    node = runtime.create_node("talker")
    assert node.declare_parameter("default_only", 7).value == 7
    assert node.declare_parameter("from_wildcard", 0.0).value == 1.5
    assert node.declare_parameter("both", 0).value == 20          # exact node key beats /**
    assert node.declare_parameter("file_only", "default").value == "file"
    assert node.declare_parameter("cli_wins", "default").value == "cli"
    assert node.declare_parameter("group.nested", [0]).value == [1, 2, 3]
    assert node.declare_parameter("only_here", False).value is True
    assert node.get_parameter("cli_wins").value == "cli"
    node.check_parameter_overrides()                              # everything declared


def test_later_file_and_later_cli_win(rt, tmp_path):
    a = _params_file(tmp_path, "/**:\n  ros__parameters:\n    x: 1\n", "a.yaml")
    b = _params_file(tmp_path, "/**:\n  ros__parameters:\n    x: 2\n", "b.yaml")
    rt("--params-file", a, "--params-file", b, "-p", "y:=1", "-p", "y:=3")
    node = runtime.create_node("n")
    assert node.declare_parameter("x", 0).value == 2
    assert node.declare_parameter("y", 0).value == 3


def test_wrong_type_is_an_error_naming_parameter(rt):
    rt("-p", "rate:=5")
    node = runtime.create_node("talker")
    with pytest.raises(runtime.ParameterError, match=r"'rate'.*'/talker'.*INTEGER, expected DOUBLE.*5.0"):
        node.declare_parameter("rate", 1.0)


def test_undeclared_override_is_an_error_at_start(rt):
    rt("-p", "talker:raet:=5.0")
    node = runtime.create_node("talker")
    node.declare_parameter("rate", 1.0)
    with pytest.raises(runtime.ParameterError, match="unknown parameter 'raet' for node '/talker'"):
        runtime.spin_once(node, timeout_sec=0.0)


def test_global_override_may_be_declared_by_another_node(rt):
    rt("-p", "shared:=3")
    a, b = runtime.create_node("a"), runtime.create_node("b")
    a.declare_parameter("shared", 0)
    runtime.spin_until(lambda: True, [a, b], 0.1)   # no error: declared by one node of the process


def test_get_undeclared_parameter_names_it(rt):
    rt()
    node = runtime.create_node("n")
    with pytest.raises(runtime.ParameterError, match="'missing'"):
        node.get_parameter("missing")
    assert node.get_parameter("use_sim_time").value is False   # declared on every node, as rclpy


# ------------------------------------------------------------------ remapping and names
def test_remapping_node_name_and_namespace(rt):
    rt("-r", "chatter:=/remapped/chatter", "-r", "__ns:=/robot", "-r", "talker:__node:=speaker",
       "-r", "listener:in:=moved")
    talker = runtime.create_node("talker")
    listener = runtime.create_node("listener")
    assert talker.get_name() == "speaker" and talker.get_namespace() == "/robot"
    assert talker.get_fully_qualified_name() == "/robot/speaker"
    assert talker.resolve_topic_name("chatter") == "/remapped/chatter"
    assert talker.resolve_topic_name("other") == "/robot/other"
    assert talker.resolve_topic_name("~/x") == "/robot/speaker/x"
    assert talker.resolve_topic_name("in") == "/robot/in"          # rule is for listener only
    assert listener.resolve_topic_name("in") == "/robot/moved"
    Vector3 = runtime.messages().geometry_msgs.Vector3
    pub = talker.create_publisher(Vector3, "chatter", 10)
    assert pub.topic_name == "/remapped/chatter"
    # the DDS topic is rt/<fully qualified name>, visible through discovery
    assert runtime.spin_until(
        lambda: ("/remapped/chatter", ["geometry_msgs/msg/Vector3"]) in listener.get_topic_names_and_types(),
        [talker, listener], 5.0)
    assert "rt/remapped/chatter" in {t for t, *_ in talker.context.graph.endpoints("pub")}


def test_remap_is_used_for_messages(rt):
    rt("-r", "listener:in:=/data")
    talker, listener = runtime.create_node("talker"), runtime.create_node("listener")
    Vector3 = runtime.messages().geometry_msgs.Vector3
    got = []
    listener.create_subscription(Vector3, "in", got.append, 10)
    pub = talker.create_publisher(Vector3, "/data", 10)
    assert runtime.spin_until(lambda: pub.get_subscription_count() == 1, [talker, listener], 5.0)
    pub.publish(Vector3(x=4.0))
    assert runtime.spin_until(lambda: got, [talker, listener], 5.0)
    assert got[0].x == 4.0


def test_invalid_node_name_and_namespace(rt):
    rt()
    with pytest.raises(runtime.RosNameError, match="node name"):
        runtime.create_node("bad-name")
    with pytest.raises(runtime.RosNameError, match="namespace"):
        runtime.create_node("ok", namespace="/a//b")
