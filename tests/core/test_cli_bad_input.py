"""Every bad input to ``iwip-lab`` ends with one line on stderr and exit status 2, never a traceback,
and before any work is done (no output file appears)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from iwip_lab.cli.main import main

ROOT = Path(__file__).resolve().parents[2]


def _files(tmp: Path) -> dict[str, str]:
    """Input files the cases name (written once per test)."""
    (tmp / "binary.json").write_bytes(bytes(range(256)) * 4)
    (tmp / "broken.json").write_text('{"config": ')
    (tmp / "list.json").write_text("[1, 2]")
    (tmp / "nan.json").write_text('{"config": {"plant.m": NaN}}')
    (tmp / "neg.json").write_text(json.dumps({"config": {"plant.m": -1}}))
    (tmp / "inf.json").write_text('{"config": {"plant.m": 1e999}}')
    (tmp / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    (tmp / "afile").write_text("x")
    (tmp / "adir").mkdir()
    base = {"version": 1, "preset": "sim-s1-case1", "config": {}, "events": [], "steps": 10}
    replays = {
        "r_neg": {**base, "steps": -5},
        "r_text": {**base, "steps": "many"},
        "r_float": {**base, "steps": 1.5},
        "r_version": {**base, "version": 2},
        "r_events": {**base, "events": {"a": 1}},
        "r_evneg": {**base, "events": [{"step": -3, "t": 0.0, "kind": "set", "changes": {"plant.m": 2.0}}]},
        "r_evkind": {**base, "events": [{"step": 3, "t": 0.0, "kind": "explode", "changes": {}}]},
        "r_evbad": {**base, "events": [{"step": 3}]},
        "r_huge": {**base, "steps": 10**12},
        "r_noconfig": {"version": 1, "steps": 3},
        "r_badkey": {**base, "config": {"no.such.key": 1}},
        "r_zero": {**base, "config": {"plant.i1": 0.0, "plant.l": 0.0, "plant.L1": 0.0}},
        "r_nopreset": {**base, "preset": "no-such-preset"},
        "r_basepreset": {**base, "preset": "_testbed"},
        "r_numpreset": {**base, "preset": 7},
    }
    for name, doc in replays.items():
        (tmp / f"{name}.json").write_text(json.dumps(doc))
    return {"tmp": str(tmp)}


S = ["simulate"]
SW = ["sweep", "--preset", "exp2-astw"]
# (argv with {tmp} for the test's folder, a word the one-line message must contain)
CASES: list[tuple[list[str], str]] = [
    ([], "required"),
    (["fly"], "invalid choice"),
    (["--bogus"], "required"),
    (["presets", "--bogus"], "unrecognized"),
    (["params", "extra"], "unrecognized"),
    ([*S, "--preset", "nope"], "nope"),
    ([*S, "--preset", "../presets/sim-s2"], "invalid preset name"),
    ([*S, "--preset", "/etc/passwd"], "invalid preset name"),
    ([*S, "--preset", "sim-s2/../sim-s2"], "invalid preset name"),
    ([*S, "--preset", ".hidden"], "invalid preset name"),
    ([*S, "--preset", ""], "invalid preset name"),
    ([*S, "--preset", "_testbed"], "_testbed"),  # a base include of other presets
    ([*S, "--preset", "_sim-plant"], "a base"),
    ([*S, "--controller", "pid"], "invalid choice"),
    ([*S, "--duration", "abc"], "invalid float"),
    ([*S, "--duration", "nan"], "NaN"),
    ([*S, "--duration", "-1"], "minimum"),
    ([*S, "--duration", "inf"], "maximum"),
    ([*S, "--duration", "1e7"], "maximum"),
    ([*S, "--duration", "1e6"], "GiB (1,000,000,000 rows x"),
    ([*S, "--set", "sim.dt=1e-5", "--duration", "1000"], "IWIP_CLI_LOG_BUDGET"),
    ([*S, "--set", "plant.m"], "KEY=VALUE"),
    ([*S, "--set", "=1"], "unknown configuration key"),
    ([*S, "--set", "no.such=1"], "unknown configuration key"),
    ([*S, "--set", "plant.m=abc"], "plant.m"),
    ([*S, "--set", "plant.m=-1"], "minimum"),
    ([*S, "--set", "plant.m=nan"], "NaN"),
    ([*S, "--set", "plant.m=1" + "0" * 400], "plant.m"),
    ([*S, "--set", "plant.i1=0", "--set", "plant.l=0", "--set", "plant.L1=0"], "inertia"),
    ([*S, "--controller", "lqr", "--set", "controller.lqr.q_wheel=0"], "Riccati"),
    ([*S, "--set", "sim.substeps=0"], "sim.substeps"),
    ([*S, "--set", "sim.substeps=1.5"], "sim.substeps"),
    ([*S, "--set", "sensors.mode=perfect"], "sensors.mode"),
    ([*S, "--set", "actuator.motor=maybe"], "actuator.motor"),
    ([*S, "--set", "controller.astw.antiwindup=1"], "controller.astw.antiwindup"),  # the API refuses 0/1 too
    ([*S, "--set", "actuator.motor=0"], "true or false"),
    ([*S, "--set", "actuator.motor=yes"], "actuator.motor"),
    ([*S, "--set", "plant.wheel_r_inner=0.5"], "wheel_r_inner"),
    ([*S, "--variant", "99"], "variants"),
    ([*S, "--variant", "-1"], "variants"),
    ([*S, "--variant", "x"], "invalid int"),
    ([*S, "--config", "{tmp}/missing.json"], "No such file"),
    ([*S, "--config", "{tmp}/binary.json"], "UTF-8"),
    ([*S, "--config", "{tmp}/broken.json"], "not valid JSON"),
    ([*S, "--config", "{tmp}/adir"], "directory"),
    ([*S, "--config", "{tmp}/list.json"], "expected an object"),
    ([*S, "--config", "{tmp}/nan.json"], "NaN"),
    ([*S, "--config", "{tmp}/neg.json"], "minimum"),
    ([*S, "--config", "{tmp}/inf.json"], "maximum"),
    ([*S, "--config", "{tmp}/deep.json"], "--config"),
    ([*S, "--replay", "{tmp}/missing.json"], "No such file"),
    ([*S, "--replay", "{tmp}/list.json"], "expected a JSON object"),
    ([*S, "--replay", "{tmp}/r_neg.json"], "steps"),
    ([*S, "--replay", "{tmp}/r_text.json"], "steps"),
    ([*S, "--replay", "{tmp}/r_float.json"], "steps"),
    ([*S, "--replay", "{tmp}/r_version.json"], "version"),
    ([*S, "--replay", "{tmp}/r_events.json"], "events"),
    ([*S, "--replay", "{tmp}/r_evneg.json"], "events[0]"),
    ([*S, "--replay", "{tmp}/r_evkind.json"], "events[0]"),
    ([*S, "--replay", "{tmp}/r_evbad.json"], "events[0]"),
    ([*S, "--replay", "{tmp}/r_huge.json"], "IWIP_CLI_LOG_BUDGET"),
    ([*S, "--replay", "{tmp}/r_noconfig.json"], "config"),
    ([*S, "--replay", "{tmp}/r_badkey.json"], "no.such.key"),
    ([*S, "--replay", "{tmp}/r_zero.json"], "inertia"),
    ([*S, "--replay", "{tmp}/r_nopreset.json"], "no-such-preset"),
    ([*S, "--replay", "{tmp}/r_basepreset.json"], "_testbed"),
    ([*S, "--replay", "{tmp}/r_numpreset.json"], "preset"),
    ([*S, "--out", "{tmp}/nowhere/run.csv"], "does not exist"),
    ([*S, "--out", "{tmp}/adir"], "directory"),
    ([*S, "--out", "{tmp}/afile/run.csv"], "does not exist"),
    ([*S, "--out", ""], "empty"),
    ([*S, "--duration", "0.1", "--out", "/dev/full"], "No space left"),
    ([*S, "--mat", "{tmp}/nowhere/run.mat"], "does not exist"),
    (["tune"], "required"),
    (["tune", "--preset", "nope"], "nope"),
    (["tune", "--preset", "../presets/exp2-astw"], "invalid preset name"),
    (["tune", "--preset", "_testbed"], "_testbed"),
    (["tune", "--preset", "exp2-astw", "--budget", "huge"], "invalid choice"),
    (["tune", "--preset", "exp2-astw", "--out", "{tmp}/nowhere/t.toml"], "does not exist"),
    (["tune", "--preset", "exp2-astw", "--report", "{tmp}/adir"], "directory"),
    (["reproduce"], "required"),
    (["reproduce", "--out", "{tmp}/afile"], "not a folder"),
    (["reproduce", "--out", "{tmp}/r", "--workers", "0"], "--workers"),
    (["reproduce", "--out", "{tmp}/r", "--workers", "-2"], "--workers"),
    ([*SW, "--grid", "push.force=", "--out", "{tmp}/s"], "push.force"),
    ([*SW, "--grid", "nokey=1", "--out", "{tmp}/s"], "nokey"),
    ([*SW, "--grid", "push.force=1,abc", "--out", "{tmp}/s"], "push.force"),
    ([*SW, "--monte-carlo", "0", "--uniform", "uncertainty.dI=0,1", "--out", "{tmp}/s"], "--monte-carlo"),
    ([*SW, "--monte-carlo", "3", "--uniform", "uncertainty.dI=5,1", "--out", "{tmp}/s"], "uncertainty.dI"),
    ([*SW, "--grid", "push.force=1", "--workers", "0", "--out", "{tmp}/s"], "--workers"),
    ([*SW, "--grid", "push.force=1", "--out", "{tmp}/afile"], "not a folder"),
    ([*SW, "--grid", "sim.duration=1,1e6", "--out", "{tmp}/s"], "IWIP_CLI_LOG_BUDGET"),
    ([*SW, "--grid", "controller.astw.antiwindup=0,1", "--out", "{tmp}/s"], "true or false"),
    ([*SW, "--grid", "push.force=1", "--set", "actuator.motor=1", "--out", "{tmp}/s"], "actuator.motor"),
    (["sweep", "--preset", "../x", "--grid", "push.force=1", "--out", "{tmp}/s"], "invalid preset name"),
    (["sweep", "--preset", "_testbed", "--grid", "push.force=1", "--out", "{tmp}/s"], "_testbed"),
    (["analyze", "--preset", "_sim-astw"], "_sim-astw"),
    (["export-c", "--preset", "_testbed", "--out", "{tmp}/c"], "_testbed"),
    (["analyze", "--preset", "exp2-astw", "--set", "controller.astw.antiwindup=0"], "true or false"),
    (["serve", "--port", "70000"], "--port"),
    (["serve", "--port", "-1"], "--port"),
    (["serve", "--port", "abc"], "invalid int"),
    (["serve", "--host", " "], "--host"),
]


@pytest.mark.parametrize(("argv", "word"), CASES, ids=[" ".join(a)[:60] or "no-args" for a, _ in CASES])
def test_bad_input_is_one_line_and_exit_2(
    argv: list[str], word: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    names = _files(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    args = [a.format(**names) for a in argv]
    status: str | int | None
    try:
        status = main(args)
    except SystemExit as exc:  # argparse
        status = exc.code
    err = capsys.readouterr().err
    assert status == 2, (args, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert word in lines[0], (word, lines[0])
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing was written


BENCH_CASES: list[tuple[list[str], str]] = [
    ([], "NAME"),
    (["nope"], "invalid choice"),
    (["server", "--duration", "-1"], "--duration"),
    (["server", "--duration", "nan"], "--duration"),
    (["server", "--speed", "0"], "--speed"),
    (["server", "--speed", "100"], "--speed"),
    (["server", "--clients", "0"], "--clients"),
    (["server", "--stalled", "-1"], "--stalled"),
    (["classroom", "0"], "--classroom"),
    (["classroom", "4", "--preset", "nope"], "--preset"),
    (["fuzz", "--requests", "0"], "--requests"),
    (["fuzz", "--requests", "many"], "invalid int"),
    (["fuzz", "--time-limit", "-5"], "--time-limit"),
    (["encode", "--batches", "0"], "--batches"),
    (["encode", "--batches", "lots"], "invalid int"),
    (["restore", "--sessions", "0"], "--sessions"),
    (["restore", "--seconds", "inf"], "--seconds"),
    (["restore", "--seconds", "-60"], "--seconds"),
    (["wakeup", "--preset", "nope"], "--preset"),
    (["wakeup", "--preset", "../presets/exp2-astw"], "--preset"),
    (["rss", "--window", "0"], "--window"),
]


@pytest.mark.parametrize(("argv", "word"), BENCH_CASES, ids=[" ".join(a)[:60] or "no-args" for a, _ in BENCH_CASES])
def test_bench_bad_input_is_one_line_and_exit_2(argv: list[str], word: str, capsys: pytest.CaptureFixture[str]) -> None:
    from bench.__main__ import main as bench_main

    status: str | int | None
    try:
        status = bench_main(argv)
    except SystemExit as exc:  # argparse
        status = exc.code
    err = capsys.readouterr().err
    assert status == 2, (argv, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert word in lines[0], (word, lines[0])


def test_the_table_has_at_least_60_cases() -> None:
    assert len(CASES) >= 60


@pytest.mark.parametrize(
    ("env", "word"),
    [
        ({"IWIP_MAX_SESSIONS": "lots"}, "IWIP_MAX_SESSIONS"),
        ({"IWIP_SESSION_LOG_BUDGET": str(2**40)}, "server_log_budget"),
        ({"IWIP_MAX_CONNECTIONS": "5"}, "IWIP_MAX_CONNECTIONS"),
        ({"IWIP_KEEP_ALIVE_TIMEOUT": "0"}, "IWIP_KEEP_ALIVE_TIMEOUT"),
    ],
)
def test_a_bad_server_setting_is_one_line(
    env: dict[str, str], word: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    assert main(["serve", "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0], err


@pytest.mark.integration  # the CLI in subprocesses
def test_as_a_process_no_traceback_and_exit_2(tmp_path: Path) -> None:
    env = {**os.environ, "IWIP_CLI_LOG_BUDGET": "1MiB"}
    for argv, word in (
        (["simulate", "--duration", "10"], "1 MiB"),  # 10,000 rows x 232 B > 1 MiB
        (["simulate", "--preset", "../presets/sim-s2"], "invalid preset name"),
        (["simulate", "--duration", "1e6x"], "invalid float"),
    ):
        r = subprocess.run(
            [sys.executable, "-m", "iwip_lab.cli.main", *argv],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and word in r.stderr, r.stderr
    assert list(tmp_path.iterdir()) == []
    assert ROOT.is_dir()


def test_tune_puts_its_report_next_to_out_not_in_the_cwd(tmp_path: Path) -> None:
    from iwip_lab.cli.main import make_parser
    from iwip_lab.cli.tune import report_path

    args = make_parser().parse_args(["tune", "--preset", "exp2-astw", "--out", str(tmp_path / "t" / "tuned.toml")])
    assert args.report is None
    assert report_path(args.out) == tmp_path / "t" / "tune-report.md"
