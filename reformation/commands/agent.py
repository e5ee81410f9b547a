"""``reform agent --id N``: one robot process (``reform run`` starts one per robot).

The robot starts at ``--at X,Y`` or at its place in ``--scenario``, announces
itself, follows the plans the coordinator sends and gives way by number. It
learns the map (for stepping aside) from ``--scenario`` or the coordinator's
RunSetup. Loading a scenario pulls in scipy, so that happens in a short-lived
child process: the robot itself stays at numpy + zenoh + msgspec.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

from reformation.commands.argtypes import add_execution_argument, non_negative_int, positive, public_key
from reformation.protocol.errors import ScenarioError
from reformation.protocol.messages import MAX_SPEED_MPS

_PROBE = """
import json, sys
from reformation.coordinator.scenario import load_scenario
s = load_scenario(sys.argv[1]); n = int(sys.argv[2])
if not 0 <= n < len(s.robots):
    print(json.dumps({"error": f"robot {n}: the scenario has robots 0..{len(s.robots) - 1}"})); sys.exit(0)
g = s.grid()
print(json.dumps({"at": [float(v) for v in s.robots[n]], "size": [float(v) for v in s.size],
                  "resolution": float(g.resolution), "blocked": g.blocked.astype(int).tolist()}))
"""


def configure(parser: argparse.ArgumentParser) -> None:
    from reformation.protocol.bus import add_bus_arguments

    parser.add_argument("--id", type=non_negative_int, required=True,
                        help="robot number (0-based; lower numbers pass first)")
    parser.add_argument("--run", required=True, help="run id (letters, digits, _ and -)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--scenario", default=None, help="scenario to take this robot's start position and map from")
    where.add_argument("--at", default=None, metavar="X,Y", help="start position in metres")
    parser.add_argument("--state-hz", type=positive, default=10.0, help="state messages per wall second")
    parser.add_argument("--idle-exit", type=positive, default=120.0, metavar="S",
                        help="exit after S wall seconds with nothing to do and no coordinator heard")
    parser.add_argument("--max-speed", type=positive, default=MAX_SPEED_MPS, metavar="M_PER_S",
                        help=f"speed limit, metres per simulated second: a faster plan is refused "
                             f"(default {MAX_SPEED_MPS:g}, the coordinator's default)")
    parser.add_argument("--coordinator-key", type=public_key, default=None, metavar="HEX",
                        help="the run's coordinator public key (Ed25519, hex; `reform run` passes it): commands "
                             "without its signature are refused (default: not checked)")
    add_execution_argument(parser, follow=True)
    parser.add_argument("--signing-key", default=None, metavar="FILE",
                        help="this robot's own Ed25519 private key (PEM): what it puts into other robots' "
                             "negotiation inboxes is signed with it (`reform run` makes one per robot)")
    parser.add_argument("--robot-keys", default=None, metavar="FILE",
                        help="every robot's public key (JSON, robot number -> hex): its negotiation inbox takes "
                             "only messages signed by the robot they name, and each once (default: not checked)")
    parser.add_argument("--log-level", default="INFO", help="logging level (default INFO)")
    add_bus_arguments(parser)


def parse_at(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise ScenarioError(text, "--at", "expected X,Y in metres, e.g. 3.5,10") from None
    return x, y


def probe_scenario(spec: str, robot: int) -> dict:
    """Start position and expanded grid of ``robot`` in ``spec``, computed in a child process."""
    done = subprocess.run([sys.executable, "-c", _PROBE, spec, str(robot)], capture_output=True, text=True,
                          timeout=120)
    if done.returncode != 0:
        lines = [ln for ln in done.stderr.strip().splitlines() if ln.strip()]
        raise ScenarioError(spec, "scenario", lines[-1] if lines else f"loader exited {done.returncode}")
    out = json.loads(done.stdout.strip().splitlines()[-1])
    if "error" in out:
        raise ScenarioError(spec, "robots", out["error"])
    return out


def run(args: argparse.Namespace) -> int:
    import logging
    import signal

    import numpy as np

    from reformation.agents.robot import RobotNode
    from reformation.agents.vetting import MapInfo
    from reformation.protocol.bus import Bus, bus_config_from_args
    from reformation.protocol.kinds import Execution

    logging.basicConfig(level=getattr(logging, str(args.log_level).upper(), logging.INFO),
                        format=f"%(asctime)s robot-{args.id} %(levelname)s %(message)s")
    map_info = None
    if args.scenario is not None:
        info = probe_scenario(args.scenario, args.id)
        at = tuple(info["at"])
        map_info = MapInfo(info["size"][0], info["size"][1], np.array(info["blocked"], dtype=bool),
                           info["resolution"])
    elif args.at is not None:
        at = parse_at(args.at)
    else:
        raise ScenarioError("reform agent", "--at", "give --at X,Y or --scenario SPEC")
    verifier = None
    if args.coordinator_key is not None:
        from reformation.protocol.signing import Verifier

        verifier = Verifier(args.coordinator_key)
    else:
        logging.getLogger("agent").info("robot %d: commands are not checked for the coordinator's signature "
                                        "(no --coordinator-key)", args.id)
    signer, peers = _negotiation_keys(args)
    with Bus(bus_config_from_args(args), args.run, f"robot-{args.id}", signer=signer) as bus:
        node = RobotNode(bus, args.id, at, state_hz=args.state_hz, map_info=map_info, idle_exit_s=args.idle_exit,
                         speed_limit=args.max_speed, verifier=verifier,
                         execution=None if args.execution is None else Execution(args.execution), mx_verifier=peers)

        def on_signal(signum, _frame):
            node.reason = signal.Signals(signum).name
            node.stop.set()
            node.wake.set()

        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, on_signal)
        return node.run_loop()


def _negotiation_keys(args):
    """(this robot's signer, the check on its inbox) from ``--signing-key`` and ``--robot-keys`` (each None
    when not given); SigningError names a key file that does not load."""

    signer = peers = None
    if args.signing_key is not None:
        from reformation.protocol.signing import load_signer

        signer = load_signer(args.signing_key)
    if args.robot_keys is not None:
        from reformation.protocol.signing import PeerVerifier

        peers = PeerVerifier.from_file(args.robot_keys)
    return signer, peers
