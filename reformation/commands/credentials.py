"""``reform credentials DIR --robots A-B``: a credential set for a multi-host run, as ``reform run`` makes per run.

Writes DIR (0700) with the hub router's config (password dictionary, access
rules, admin space closed) and one client config per identity (coordinator,
recorder, observer, launcher, robot-N), each file 0600, and the coordinator's
command-signing key (its public half in ``coordinator-key.txt``, for the robots). Generate it on the hub,
start ``reform router --zenoh-config DIR/router.json5`` there, and give each
host only the files of the processes it runs (``reform fleet --zenoh-config
DIR/robot-{id}.json5``). ``--router-config`` and ``--client-config`` lay the
credentials over a TLS config (``configs/zenoh/``).
"""

from __future__ import annotations

import argparse


def configure(parser: argparse.ArgumentParser) -> None:
    from reformation.commands.argtypes import parse_ids

    parser.add_argument("directory", metavar="DIR",
                        help="where to write the files (created 0700; must be new or empty)")
    parser.add_argument("--robots", type=parse_ids, required=True, metavar="A-B[,C-D...]",
                        help="the run's robot numbers, e.g. 0-28 (one identity each)")
    parser.add_argument("--run", default="*", help="the run id the rules name (default *: any run on this router)")
    parser.add_argument("-e", "--connect", action="append", default=[], metavar="ENDPOINT",
                        help="the hub's router as every host reaches it, e.g. tls/hub.example:7447 (repeatable; "
                             "required unless --client-config gives it)")
    parser.add_argument("-l", "--listen", action="append", default=[], metavar="ENDPOINT",
                        help="where the hub's router listens, e.g. tls/0.0.0.0:7447 (repeatable)")
    parser.add_argument("--router-config", metavar="FILE", default=None,
                        help="the router's base Zenoh config, e.g. configs/zenoh/router-tls.json5")
    parser.add_argument("--client-config", metavar="FILE", default=None,
                        help="every client's base Zenoh config, e.g. configs/zenoh/client-tls.json5")


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from reformation.protocol.bus import BusConfig, config_document, listen_endpoints, plaintext_warning
    from reformation.protocol.errors import BusError, ProtocolError, ScenarioError
    from reformation.protocol.keys import check_run
    from reformation.protocol.signing import new_signing_key
    from reformation.runtime.security import ANY_RUN, write_run_security
    from reformation.runtime.session import SIGNING_KEY_FILE

    name = "reform credentials"
    if args.run != ANY_RUN:
        try:
            check_run(args.run)
        except ProtocolError as exc:
            raise ScenarioError(name, "--run", str(exc)) from None
    where = Path(args.directory)
    if where.exists() and (not where.is_dir() or any(where.iterdir())):
        raise ScenarioError(name, "DIR", f"{where} exists and is not an empty folder (credentials are never "
                                         "overwritten)")
    try:
        router_cfg = BusConfig(mode="router", listen=tuple(args.listen), config_file=args.router_config)
        router = config_document(router_cfg)
        listening = listen_endpoints(router_cfg)
    except BusError as exc:
        raise ScenarioError(name, "--router-config" if args.router_config else "--listen", str(exc)) from None
    try:
        client = config_document(BusConfig(mode="client", connect=tuple(args.connect),
                                           config_file=args.client_config))
    except BusError as exc:
        raise ScenarioError(name, "--client-config" if args.client_config else "--connect", str(exc)) from None
    if not (client.get("connect") or {}).get("endpoints"):
        raise ScenarioError(name, "--connect", "give the hub's endpoint, e.g. --connect tls/hub.example:7447")
    warning = plaintext_warning(name, listening)
    if warning:
        print(warning, file=sys.stderr)
    sec = write_run_security(where, args.run, args.robots, router_base=router, client_base=client)
    signer = new_signing_key(sec.directory / SIGNING_KEY_FILE)
    (sec.directory / "coordinator-key.txt").write_text(signer.public_hex + "\n")   # public: robots check with it
    print(f"{name}: wrote {len(sec.clients)} identities and the coordinator's signing key to {sec.directory} "
          f"(0700, files 0600)\n"
          f"  hub:          reform router --zenoh-config {sec.router}\n"
          f"  robot hosts:  reform fleet --zenoh-config {sec.robot_template()} "
          f"--coordinator-key {signer.public_hex} ..."
          f" (copy only their robot-N.json5)\n"
          f"  coordinator:  reform coordinator --zenoh-config {sec.config('coordinator')} "
          f"--signing-key {sec.directory / SIGNING_KEY_FILE} ...\n"
          f"  recorder:     reform record --zenoh-config {sec.config('recorder')} ...\n"
          f"  dashboard:    reform tui --zenoh-config {sec.config('observer')} --run R")
    return 0
