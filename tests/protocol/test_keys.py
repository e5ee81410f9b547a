import pytest

from reformation.protocol import keys
from reformation.protocol.errors import ProtocolError


def test_robot_key_round_trip():
    key = keys.robot_key("run-1", 7, keys.RobotLeaf.STATE)
    assert key == "reform/run-1/robot/7/state"
    parsed = keys.parse_key(key)
    assert (parsed.run, parsed.role, parsed.robot, parsed.leaf) == ("run-1", "robot", 7, "state")


def test_coordinator_key_round_trip():
    parsed = keys.parse_key(keys.coordinator_key("abc", keys.CoordinatorLeaf.STATUS))
    assert (parsed.role, parsed.robot, parsed.leaf) == ("coordinator", None, "status")


@pytest.mark.parametrize("bad", ["other/x/robot/1/state", "reform/x/robot/one/state", "reform/x/y"])
def test_parse_rejects_foreign_keys(bad):
    with pytest.raises(ProtocolError):
        keys.parse_key(bad)


def test_run_id_is_checked():
    with pytest.raises(ProtocolError):
        keys.run_prefix("bad/run")


def test_leaves_are_the_enums_and_nothing_else():
    assert keys.robot_key("r", 0, "state") == keys.robot_key("r", 0, keys.RobotLeaf.STATE)
    with pytest.raises(ProtocolError, match="'stat'"):
        keys.robot_key("r", 0, "stat")
    with pytest.raises(ProtocolError, match="not a coordinator leaf"):
        keys.coordinator_key("r", keys.RobotLeaf.PLAN)
    with pytest.raises(ProtocolError, match="not a robot leaf"):
        keys.robot_wild("r", keys.CoordinatorLeaf.SHUTDOWN)
    with pytest.raises(ProtocolError, match="robot id -1"):
        keys.robot_key("r", -1, "state")
