"""``iwip-lab runs list|show|export|delete|rename|tag|check``: the run library the lab records into.

Works on the lab's own database (``IWIP_DATA_DIR/runs.sqlite``, or ``--db``), also while a lab
is serving from it (SQLite WAL: readers never wait for the writer). A run is named by its id
or a unique prefix of it (at least 4 characters). A damaged file or run (``sim_core/runlib/damage.py``)
is one ``error:`` line and exit status 2 (``list`` prints the runs that read first); ``check``
lists every damage (exit 0 when there is none, 2 otherwise); ``delete`` deletes a damaged run.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from iwip_lab.cli.checks import CliError, writable, writing
from sim_core.io.logcsv import header, rows_to_csv, system_table
from sim_core.io.matio import save_log
from sim_core.model.actuator import command_unit
from sim_core.runlib import RunLibrary, RunLibraryError, UnknownRunError, default_path, mat_meta
from sim_core.runlib.damage import (
    SUSPECTS,
    DamagedLibraryError,
    DamagedRunError,
    check,
    delete_damaged,
    describe,
    is_damage,
    opened,
    readable_runs,
    reading,
    verify_rows,
)

FORMATS = ("csv", "replay", "mat")


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``runs`` and its sub-commands to ``sub`` (the ``iwip-lab`` sub-parsers)."""
    rp: argparse.ArgumentParser = sub.add_parser("runs", help="the run library: list, show, export, delete runs")
    rp.add_argument("--db", default=None, help="the library's SQLite file (default IWIP_DATA_DIR/runs.sqlite)")
    rs = rp.add_subparsers(dest="runs_command", required=True, parser_class=type(rp))
    ls = rs.add_parser("list", help="every run, newest first")
    ls.add_argument("--json", action="store_true")
    sh = rs.add_parser("show", help="one run: identity, configuration, metrics, events")
    sh.add_argument("run", help="run id or a unique prefix")
    sh.add_argument("--json", action="store_true")
    ex = rs.add_parser("export", help="write a run as CSV, replay JSON (simulate --replay) or .mat")
    ex.add_argument("run", help="run id or a unique prefix")
    ex.add_argument("--format", choices=FORMATS, default=None, help="default: from --out's suffix (.csv, .json, .mat)")
    ex.add_argument("--out", required=True, help="file to write")
    de = rs.add_parser("delete", help="delete a stored run")
    de.add_argument("run", help="run id or a unique prefix")
    rn = rs.add_parser("rename", help="give a run a new name")
    rn.add_argument("run", help="run id or a unique prefix")
    rn.add_argument("name")
    tg = rs.add_parser("tag", help="replace a run's tags")
    tg.add_argument("run", help="run id or a unique prefix")
    tg.add_argument("tags", nargs="*")
    rs.add_parser("check", help="list what is damaged: SQLite's integrity_check and every block's checksums")
    rp.set_defaults(func=cmd_runs)
    return rp


def _path(db: str | None) -> Path:
    path = Path(db) if db else default_path()
    if not path.is_file():
        raise CliError(f"--db {path}: no run library there (the lab creates it under IWIP_DATA_DIR)")
    return path


def _library(path: Path) -> RunLibrary:
    try:
        return opened(path, lambda: RunLibrary(path))
    except DamagedLibraryError as exc:
        raise CliError(f"--db {exc.message}") from None
    except RunLibraryError as exc:
        raise CliError(f"--db {path}: {exc.message}") from None


def resolve_id(lib: RunLibrary, text: str) -> str:
    """The id of the one run whose id is ``text`` or starts with it (4+ characters); CliError otherwise."""
    runs, damaged = readable_runs(lib)
    ids = [r["id"] for r in runs] + damaged
    if text in ids:
        return text
    matches = [i for i in ids if len(text) >= 4 and i.startswith(text)]
    if len(matches) == 1:
        return matches[0]
    if matches:
        raise CliError(f"run {text!r}: ambiguous, {len(matches)} runs start with it")
    raise CliError(f"run {text!r}: no such run (see `iwip-lab runs list`)")


def _when(ts: float | None) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(ts)) if ts else "-"


def cmd_runs(args: argparse.Namespace) -> int:
    """Dispatch ``iwip-lab runs ...``."""
    path = _path(args.db)
    if args.runs_command == "check":
        report = check(path)
        print("\n".join(report.lines()))
        return 0 if report.clean else 2
    lib = _library(path)
    try:
        return _dispatch(lib, args)
    except DamagedRunError as exc:
        raise CliError(f"{exc.message} (`iwip-lab runs delete {exc.run_id}`; see `iwip-lab runs check`)") from None
    except RunLibraryError as exc:
        raise CliError(f"{exc.field}: {exc.message}") from None
    except SUSPECTS as exc:  # a damage met where no run is named
        if isinstance(exc, RunLibraryError) or not is_damage(exc):
            raise
        raise CliError(f"--db {path}: damaged: {describe(exc)}; see `iwip-lab runs check`") from None
    except UnknownRunError as exc:
        raise CliError(f"run {exc.run_id!r}: no such run") from None
    finally:
        lib.close()


def _dispatch(lib: RunLibrary, args: argparse.Namespace) -> int:
    cmd = args.runs_command
    if cmd == "list":
        return _list(lib, args)
    run = resolve_id(lib, args.run)
    if cmd == "delete":
        _delete(lib, run)
        print(f"deleted run {run}")
        return 0
    with reading(run):
        return _on_run(lib, run, args)


def _list(lib: RunLibrary, args: argparse.Namespace) -> int:
    runs, damaged = readable_runs(lib)
    if args.json:
        print(json.dumps([{k: v for k, v in r.items() if k != "owner"} for r in runs], indent=1))
    else:
        print(f"{'id':12}  {'created':19}  {'state':9}  {'reason':11}  {'duration':>10}  {'controller':10}  name")
        for r in runs:
            print(
                f"{r['id']:12}  {_when(r['created']):19}  {r['state']:9}  {r['reason'] or '-':11}  "
                f"{r['duration']:9.3f}s  {r['controller'] or '-':10}  {r['name']}"
                + (f"  [{', '.join(r['tags'])}]" if r["tags"] else "")
            )
    if damaged:
        raise CliError(
            f"{len(damaged)} runs are damaged and not listed: {', '.join(damaged)}; see `iwip-lab runs check`"
        )
    return 0


def _delete(lib: RunLibrary, run: str) -> None:
    """Delete ``run``; one whose cascading delete meets damage piece by piece (``delete_damaged``)."""
    try:
        lib.delete(run)
    except SUSPECTS as exc:
        if isinstance(exc, RunLibraryError) or not is_damage(exc):
            raise
        delete_damaged(lib.path, run)


def _on_run(lib: RunLibrary, run: str, args: argparse.Namespace) -> int:
    cmd = args.runs_command
    if cmd == "show":
        info = {k: v for k, v in lib.get_run(run).items() if k != "owner"}
        info["event_list"] = lib.events(run)
        if args.json:
            print(json.dumps(info, indent=1))
            verify_rows(lib, run)
            return 0
        for key in ("id", "name", "tags", "session", "state", "reason", "preset", "reading", "controller", "dt"):
            print(f"{key:11} {info[key]}")
        print(
            f"{'rows':11} steps {info['first_step']}..{info['steps'] - 1} ({info['t_start']:g}-{info['duration']:g} s)"
        )
        print(f"{'stored':11} {info['bytes']:,} B compressed; {info['lost_rows']} rows lost")
        for a, b in info["lost_ranges"]:
            print(f"  lost steps {a}..{b - 1} ({a * info['dt']:g}-{(b - 1) * info['dt']:g} s)")
        print(f"{'created':11} {_when(info['created'])}; finished {_when(info['finished'])}")
        for key, value in (info["metrics"] or {}).items():
            print(f"  {key:22} {value}")
        print(f"{'events':11} {len(info['event_list'])}")
        for e in info["event_list"]:
            print(f"  step {e['step']:>9}  {e.get('kind', '?'):8} {json.dumps(e.get('changes', {}))}")
        verify_rows(lib, run)  # its rows too: a damaged block is an error after the description
        return 0
    if cmd == "export":
        return _export(lib, run, args)
    if cmd == "rename":
        lib.rename(run, args.name)
        return 0
    if cmd == "tag":
        lib.tag(run, args.tags)
        return 0
    raise CliError(f"unknown runs command {cmd!r}")


def _export(lib: RunLibrary, run: str, args: argparse.Namespace) -> int:
    fmt = args.format
    if fmt is None:
        fmt = {".csv": "csv", ".json": "replay", ".mat": "mat"}.get(Path(args.out).suffix.lower())
        if fmt is None:
            raise CliError(f"--out {args.out}: say --format ({', '.join(FORMATS)}) or use .csv, .json or .mat")
    if fmt in ("csv", "mat"):
        verify_rows(lib, run)  # a damaged run: an error, no part of a file
    writable(args.out, "--out")
    with writing(args.out, "--out"):
        if fmt == "csv":
            cfg = lib.get_run(run).get("config") or {}
            system = str(cfg.get("system.name", "iwip"))  # the columns of `iwip-lab simulate --out`
            with open(args.out, "w", newline="") as fh:
                fh.write(header(command_unit=command_unit(cfg), system=system))
                for _step, rows in lib.iter_rows(run):
                    fh.write(rows_to_csv(rows, system))
        elif fmt == "replay":
            Path(args.out).write_text(json.dumps(lib.replay_document(run), indent=1) + "\n")
        else:
            info = lib.get_run(run)
            meta = mat_meta(run, info)
            names, table = system_table(lib.rows(run), str((info.get("config") or {}).get("system.name", "iwip")))
            save_log(args.out, table, names, meta)
    return 0
