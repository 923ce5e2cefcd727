"""The systemd units (deploy/systemd/): one lab process (iwip-lab.service) and the template unit of
several behind nginx (iwip-lab@.service) run a command this lab takes, restart a process only
after a failure, and give each instance the settings the nginx deployment routes by."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

from iwip_lab.cli.main import make_parser
from server.settings import Settings

UNITS = Path(__file__).resolve().parents[2] / "deploy" / "systemd"


def _service(name: str) -> dict[str, list[str]]:
    """The ``[Service]`` section of unit ``name``: every value of each key, in order (systemd
    allows a key several times, e.g. ``Environment``)."""
    section, out = "", dict[str, list[str]]()
    for raw in (UNITS / name).read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            section = line.strip("[]")
        elif section == "Service":
            key, _, value = line.partition("=")
            out.setdefault(key.strip(), []).append(value.strip())
    return out


def _started(service: dict[str, list[str]], values: dict[str, str]) -> list[str]:
    """The ExecStart command as systemd runs it, ``%i`` and ``${VAR}`` replaced by ``values``."""
    (command,) = service["ExecStart"]
    for key, value in values.items():
        command = command.replace(key, value)
    return shlex.split(command)


def _checks_common(service: dict[str, list[str]], argv: list[str]) -> None:
    assert argv[0].endswith("/iwip-lab")
    args = make_parser().parse_args(argv[1:])  # exits (SystemExit) on anything this CLI does not take
    assert args.command == "serve" and args.host == "127.0.0.1"  # loopback: nginx or a token in front
    assert service["Restart"] == ["on-failure"]  # SIGTERM (exit 0) stops it; a crash or kill -9 restarts it
    assert any(e.startswith("IWIP_DATA_DIR=") for e in service["Environment"])  # the sessions come back from it
    assert float(service["TimeoutStopSec"][0]) > 2 * Settings().shutdown_grace  # the orderly stop fits
    assert int(service["LimitNOFILE"][0]) > Settings().max_connections  # uvicorn's bound answers before the fd limit


def test_the_one_process_unit_starts_a_lab_this_cli_takes() -> None:
    service = _service("iwip-lab.service")
    argv = _started(service, {})
    _checks_common(service, argv)
    assert make_parser().parse_args(argv[1:]).port == 8000


def test_the_template_unit_starts_instance_w1_with_its_tag_and_port() -> None:
    service = _service("iwip-lab@.service")
    argv = _started(service, {"%i": "w1", "${IWIP_PORT}": "8102"})
    _checks_common(service, argv)
    assert make_parser().parse_args(argv[1:]).port == 8102
    assert "IWIP_WORKER_ID=%i" in service["Environment"]  # the instance name is the tag the session ids carry
    assert Settings(worker_id="w1").worker_id == "w1"  # (a valid tag)
    assert service["EnvironmentFile"] == ["/etc/iwip-lab/env", "/etc/iwip-lab/%i.env"]  # the token; its port, peers
    (proxies,) = [shlex.split(e)[0] for e in service["Environment"] if "IWIP_PROXY_ADDRESSES" in e]  # systemd's quoting
    name, _, value = proxies.partition("=")
    assert name == "IWIP_PROXY_ADDRESSES" and Settings(proxy_addresses=json.loads(value)).proxy_addresses == [
        "127.0.0.1"
    ]
