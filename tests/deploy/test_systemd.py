"""The systemd unit (deploy/systemd/iwip-lab.service) runs a command this lab takes, restarts the
front only after a failure, and waits longer than an orphaned worker needs to stop."""

from __future__ import annotations

import configparser
import shlex
from pathlib import Path

from iwip_lab.cli.main import make_parser
from server.front.supervise import PARENT_POLL
from server.settings import Settings

UNIT = Path(__file__).resolve().parents[2] / "deploy" / "systemd" / "iwip-lab.service"


def test_the_unit_starts_a_lab_this_cli_takes_and_restarts_it_only_after_a_failure() -> None:
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.read(UNIT)
    service = unit["Service"]
    argv = shlex.split(service["ExecStart"])
    assert argv[0].endswith("/iwip-lab")
    args = make_parser().parse_args(argv[1:])  # exits (SystemExit) on anything this CLI does not take
    assert args.command == "serve" and args.host == "127.0.0.1"  # loopback: nginx or a token in front
    assert service["Restart"] == "on-failure"  # SIGTERM (exit 0) stops it; a crash or exit 1 restarts
    assert service["KillMode"] == "mixed"  # the front stops its workers itself
    assert "IWIP_DATA_DIR=" in service["Environment"]  # the run library the sessions come back from
    # an orphaned worker notices within follow_parent's period and then stops within the grace
    assert float(service["RestartSec"]) > PARENT_POLL + Settings().shutdown_grace
    assert float(service["TimeoutStopSec"]) > 2 * Settings().shutdown_grace
