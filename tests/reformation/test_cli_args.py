"""Bad arguments are refused at parse time: exit 2, one line naming the option, no traceback, nothing started."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.harness import ROOT

SMALL = str(ROOT / "scenarios" / "small-crossing.toml")      # 6 robots, 5 targets

CASES = [
    (["run", SMALL, "--speed", "0"], "--speed"),
    (["run", SMALL, "--speed", "-1"], "--speed"),
    (["run", SMALL, "--state-hz", "0"], "--state-hz"),
    (["run", SMALL, "--timeout", "nan"], "--timeout"),
    (["run", SMALL, "--assign", "9:9"], "--assign"),
    (["run", SMALL, "--assign", "0:7"], "--assign"),
    (["run", SMALL, "--assign", "0:1,0:2"], "--assign"),
    (["run", SMALL, "--assign", "0:1,1:1"], "--assign"),
    (["run", SMALL, "--assign", "zero:1"], "--assign"),
    (["coordinator", "--run", "r", "--scenario", SMALL, "--speed", "0"], "--speed"),
    (["coordinator", "--run", "r", "--scenario", SMALL, "--max-speed", "-2"], "--max-speed"),
    (["coordinator", "--run", "r", "--scenario", SMALL, "--expect", "-1"], "--expect"),
    (["coordinator", "--run", "r", "--scenario", SMALL, "--assign", "6:0"], "--assign"),
    (["agent", "--id", "-1", "--run", "r", "--at", "1,1"], "--id"),
    (["agent", "--id", "0", "--run", "r", "--at", "1,1", "--state-hz", "0"], "--state-hz"),
    (["fleet", "--ids", "0-3", "--run", "r", "--state-hz", "inf", "--connect", "tcp/127.0.0.1:1"], "--state-hz"),
    (["plan", SMALL, "--method", "paper", "--objective", "makespan"], "--objective"),
    (["plan", SMALL, "--param", "smoth=false"], "--param"),
    (["plan", SMALL, "--method", "paper", "--param", "generations=3"], "--param"),
    (["plan", SMALL, "--method", "control", "--param", "ga.generations=many"], "--param"),
    (["agent", "--id", "0", "--run", "r", "--at", "1,1", "--coordinator-key", "abc"], "--coordinator-key"),
    (["fleet", "--ids", "0-3", "--run", "r", "--connect", "tcp/127.0.0.1:1", "--coordinator-key", "zz"],
     "--coordinator-key"),
    (["run", SMALL, "--method", "control", "--objective", "squares"], "--objective"),
    (["coordinator", "--run", "r", SMALL, "--method", "paper", "--objective", "makespan"], "--objective"),
    (["run", SMALL, "--execution", "anarchic"], "--execution"),
    (["run", SMALL, "--restarts", "-1"], "--restarts"),
    (["coordinator", "--run", "r", SMALL, "--execution", "both"], "--execution"),
    (["agent", "--id", "0", "--run", "r", "--at", "1,1", "--execution", "x"], "--execution"),
    (["bench", "runtime", "--execution", "central,negotiated"], "--execution"),
]


@pytest.mark.parametrize("argv, option", CASES, ids=[" ".join(a[:1] + a[-2:]) for a, _ in CASES])
@pytest.mark.processes
def test_bad_argument_exits_2_naming_the_option(argv, option):
    done = subprocess.run([sys.executable, "-m", "reformation", *argv], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2, (done.returncode, done.stdout[-500:], done.stderr[-1500:])
    assert "Traceback" not in done.stderr
    last = done.stderr.strip().splitlines()[-1]
    assert option in last and "error" in last, done.stderr


def test_good_assignment_is_accepted_and_passed_on():
    from reformation.commands.argtypes import assignment

    assert assignment("0:1, 1:0") == {0: 1, 1: 0}


def test_the_scenario_is_positional_everywhere_and_the_option_says_the_same():
    from reformation.cli import build_parser

    for cmd in (["coordinator", "--run", "r"], ["record", "--run", "r", "--out", "x.mcap"],
                ["fleet", "--ids", "0-1", "--run", "r", "--connect", "tcp/127.0.0.1:7447"]):
        name = cmd[0]
        assert build_parser([name]).parse_args([*cmd, "door-12"]).scenario == "door-12"
        assert build_parser([name]).parse_args([*cmd, "--scenario", "door-12"]).scenario == "door-12"
        assert build_parser([name]).parse_args(cmd).scenario is None


def test_foxglove_is_a_flag_that_never_takes_the_scenario_for_a_port():
    from reformation.cli import build_parser
    from reformation.commands.argtypes import FOXGLOVE_PORT as DEFAULT_PORT
    from reformation.commands.argtypes import foxglove_port

    args = build_parser(["run"]).parse_args(["run", "--foxglove", "paper-1"])
    assert (args.scenario, foxglove_port(args)) == ("paper-1", DEFAULT_PORT)
    args = build_parser(["run"]).parse_args(["run", "paper-1", "--foxglove-port", "9000"])
    assert foxglove_port(args) == 9000
    assert foxglove_port(build_parser(["run"]).parse_args(["run", "paper-1"])) is None


def test_execution_parses_on_every_process_and_reaches_the_children():
    """--execution on run, coordinator, agent, fleet and bench runtime: central by default where the mode is
    decided (run, coordinator, bench runtime), the coordinator's own where it is followed (agent, fleet); reform
    run hands it to the coordinator and every robot, and --restarts to the session."""
    from reformation.cli import build_parser
    from reformation.coordinator.core import Options
    from reformation.protocol.kinds import Execution
    from reformation.runtime.session import MAX_RESTARTS, RunConfig

    cases = {"run": ["run", SMALL], "coordinator": ["coordinator", "--run", "r", SMALL],
             "agent": ["agent", "--id", "0", "--run", "r", "--at", "1,1"],
             "fleet": ["fleet", "--ids", "0-1", "--run", "r", "--connect", "tcp/127.0.0.1:7447"],
             "bench": ["bench", "runtime"]}
    for name, argv in cases.items():
        parser = build_parser([name])
        default = parser.parse_args(argv).execution
        assert default == (None if name in ("agent", "fleet") else "central"), name
        for mode in ("negotiated", "central"):
            assert parser.parse_args([*argv, "--execution", mode]).execution == mode, name
    assert Options().execution == Execution.CENTRAL
    args = build_parser(["run"]).parse_args(["run", SMALL, "--restarts", "0"])
    assert args.restarts == 0 and build_parser(["run"]).parse_args(["run", SMALL]).restarts is None
    assert RunConfig(scenario=SMALL, run_id="r", robots=1).restarts == MAX_RESTARTS


def test_a_robot_s_own_arguments_name_its_own_files():
    """{id} in the robots' extra arguments is each robot's number (its own signing key), as in its bus arguments;
    a negotiated launcher forks from the fork server that holds the Negotiator's imports."""
    from reformation.runtime.session import RobotLauncher

    launcher = RobotLauncher("r", ["--zenoh-config", "d/robot-{id}.json5"], 10.0, positions=[(0.5, 0.5), (1.5, 0.5)],
                             agent_args=["--execution", "negotiated", "--signing-key", "d/robot-{id}-signing.pem"],
                             execution="negotiated")
    argv = launcher.argv(1)
    assert argv[argv.index("--zenoh-config") + 1] == "d/robot-1.json5"
    assert argv[argv.index("--signing-key") + 1] == "d/robot-1-signing.pem"
    assert argv[argv.index("--execution") + 1] == "negotiated"


def test_an_agent_given_its_keys_signs_with_its_own_and_checks_its_inbox_with_the_table(tmp_path):
    """--signing-key and --robot-keys: the robot's bus signs with its own key, and its inbox check takes a
    message signed by the robot it names and refuses one that robot 1 signed as robot 0."""
    from reformation.cli import build_parser
    from reformation.commands.agent import _negotiation_keys
    from reformation.protocol import codec
    from reformation.protocol.messages import CellRequest
    from reformation.protocol.signing import load_signer
    from reformation.runtime.security import robot_signing_file, write_robot_keys

    table = write_robot_keys(tmp_path, [0, 1, 2])
    argv = ["agent", "--id", "2", "--run", "r", "--at", "1,1", "--signing-key", str(tmp_path / robot_signing_file(2)),
            "--robot-keys", str(table)]
    signer, check = _negotiation_keys(build_parser(["agent"]).parse_args(argv))
    assert signer.public_hex == load_signer(tmp_path / robot_signing_file(2)).public_hex
    key = "reform/r/robot/2/mx"
    payload = codec.encode(CellRequest(run="r", robot=0, to=2, cell=(1, 1), origin=0, ask=1, seq=0))
    assert check.check(key, payload, load_signer(tmp_path / robot_signing_file(0)).sign(key, payload))
    assert not check.check(key, payload, load_signer(tmp_path / robot_signing_file(1)).sign(key, payload))
    none, nothing = _negotiation_keys(build_parser(["agent"]).parse_args(argv[:7]))
    assert none is None and nothing is None
