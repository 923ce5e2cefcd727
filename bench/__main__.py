"""``./lab bench NAME [options]``: run one benchmark of the lab (``python -m bench NAME``).

    sim [--quick]                      the simulation core's speed, simulated s per wall s
    sweep [--repeats N] [--runs N] [--rss-runs N]
                                       bare loop, one run, the batch path, the 10,000-run Monte Carlo
    server [--duration S] [--clients N] [--speed X] [--stalled N] [--format binary] ...
                                       the lab server under WebSocket load
    classroom N [--preset P] [--duration S] [--search] [--profile]
                                       N private sessions with a client each: RTF, re-syncs, rows lost, CPU
    loop                               the server's loop during long requests (~4 min)
    heavy [--rows N]                   a 1 kHz session's stream during 16 heavy reads (rows, exports)
    restore [--sessions N] [--seconds S]   sessions given back at a restart
    fork [--seconds S] [--repeats N]   "resume from here" S s into a 1 ms run
    encode [--batches N]               a stream flush's encoding and a client's frame, tight loop (us)
    wakeup [--preset P]                a loop tick's CPU after a sleep and kept busy, and the floor (us)
    codec                              the run library's compression of a checkpoint (ms)
    rss [--sim-time S] [--speed X] [--window S]   the served lab's memory over a long fast run
    web [--quick] [--duration S]       the page in Chromium: plot fps, typed gain -> plots, first load
    fuzz [--requests N] [--time-limit S]   schemathesis against the served lab: answers by status
    revoke [--trials N]                a member's stream closing once its share key is revoked (s)
    systems [--steps N]                ns per RK4 step of each system (sim_core/systems/) against today's plant

Bad input exits with status 2 and a one-line message naming the option.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from iwip_lab.cli import checks  # (imports nothing compiled: numba's cache folder is set in main)
from iwip_lab.cli.checks import CliError, OneLineParser
from iwip_lab.entry import prepare


def _preset(name: str) -> None:
    from sim_core.config.presets import PresetError, load_preset

    try:
        load_preset(name)
    except PresetError as exc:
        raise CliError(f"--preset: {exc.message}") from exc


def run_sim(args: argparse.Namespace) -> int:
    from bench import sim

    return sim.main(quick=args.quick)


def run_sweep(args: argparse.Namespace) -> int:
    from bench import sweep

    checks.positive(args.repeats, "--repeats", maximum=100)
    checks.positive(args.runs, "--runs", maximum=10_000_000)
    checks.positive(args.rss_runs, "--rss-runs", allow_zero=True, maximum=10_000_000)
    checks.positive(args.duration, "--duration", maximum=86_400)
    return sweep.main(repeats=args.repeats, duration=args.duration, runs=args.runs, rss_runs=args.rss_runs)


def run_server(args: argparse.Namespace) -> int:
    from bench import server

    checks.positive(args.duration, "--duration", maximum=86_400)
    checks.positive(args.speed, "--speed", maximum=10)
    checks.positive(args.clients, "--clients", maximum=10_000)
    checks.positive(args.stalled, "--stalled", allow_zero=True, maximum=10_000)
    return server.cli_main(args)


def run_classroom(args: argparse.Namespace) -> int:
    from bench import classroom

    checks.positive(args.duration, "--duration", maximum=86_400)
    return classroom.cli_main(args)


def run_loop(args: argparse.Namespace) -> int:
    from bench import loop

    return loop.main()


def run_heavy(args: argparse.Namespace) -> int:
    from bench import heavy

    checks.positive(args.heavy_rows, "--rows", maximum=10_000_000)
    return heavy.main(args.heavy_rows)


def run_restore(args: argparse.Namespace) -> int:
    from bench import restore

    checks.positive(args.restore_sessions, "--sessions", maximum=1000)
    checks.positive(args.restore_seconds, "--seconds", maximum=86_400)
    return restore.main(args.restore_sessions, args.restore_seconds)


def run_fork(args: argparse.Namespace) -> int:
    from bench import fork

    checks.positive(args.fork_seconds, "--seconds", maximum=86_400)
    checks.positive(args.fork_repeats, "--repeats", maximum=100)
    if args.fork_seconds < 0.3 * args.fork_repeats:
        raise CliError("--seconds: at least 0.3 s per --repeats (each fork is 0.3 s before the last)")
    return fork.main(args.fork_seconds, args.fork_repeats)


def run_encode(args: argparse.Namespace) -> int:
    from bench import encode

    checks.positive(args.encode_batches, "--batches", maximum=10_000_000)
    return encode.main(args.encode_batches)


def run_wakeup(args: argparse.Namespace) -> int:
    from bench import wakeup

    _preset(args.preset)
    return wakeup.main(args.preset)


def run_codec(args: argparse.Namespace) -> int:
    from bench import codec

    return codec.main()


def run_rss(args: argparse.Namespace) -> int:
    from bench import rss

    checks.positive(args.sim_time, "--sim-time", maximum=86_400 * 7)
    checks.positive(args.rss_speed, "--speed", maximum=10)
    checks.positive(args.window, "--window", maximum=86_400)
    return rss.main(args)


def run_web(args: argparse.Namespace) -> int:
    from bench import web

    checks.positive(args.duration, "--duration", maximum=86_400)
    return web.main(["--quick"] if args.quick else ["--minutes", str(args.duration / 60.0)])


def run_fuzz(args: argparse.Namespace) -> int:
    from bench import fuzz

    checks.positive(args.requests, "--requests", maximum=10_000_000)
    checks.positive(args.time_limit, "--time-limit", maximum=86_400)
    return fuzz.main(requests=args.requests, time_limit=args.time_limit)


def run_revoke(args: argparse.Namespace) -> int:
    from bench import revoke

    checks.positive(args.trials, "--trials", maximum=1000)
    return revoke.main(args.trials)


def run_systems(args: argparse.Namespace) -> int:
    from bench import systems

    checks.positive(args.systems_steps, "--steps", maximum=1_000_000_000)
    return systems.main(args.systems_steps)


def make_parser() -> argparse.ArgumentParser:
    """The ``bench`` parser: one sub-command per benchmark, each with only its own options."""
    parser = OneLineParser(
        prog="./lab bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="name", required=True, parser_class=OneLineParser, metavar="NAME")

    def add(name: str, run: Callable[[argparse.Namespace], int], text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=text)
        p.set_defaults(func=run)
        return p

    add("sim", run_sim, "the simulation core's speed").add_argument("--quick", action="store_true")

    p = add("sweep", run_sweep, "bare loop, one run, the batch path and the Monte Carlo, side by side")
    p.add_argument("--repeats", type=int, default=3, help="repeats of each figure (median; default 3)")
    p.add_argument("--duration", type=float, default=60.0, help="simulated s of the bare loop and one run (60)")
    p.add_argument("--runs", type=int, default=10_000, help="runs of the Monte Carlo (10000)")
    p.add_argument(
        "--rss-runs", type=int, default=100_000, dest="rss_runs", help="runs of the 1 s memory study (0: none)"
    )

    p = add("server", run_server, "the lab server under WebSocket load")
    p.add_argument("--duration", type=float, default=60.0, help="measured seconds (default 60)")
    p.add_argument("--clients", type=int, default=20, help="WebSocket clients that read every frame (default 20)")
    p.add_argument("--speed", type=float, default=1.0, help="speed factor of the session (default 1)")
    p.add_argument("--stalled", type=int, default=1, help="extra clients that never read (default 1)")
    p.add_argument("--format", choices=("json", "binary"), default="json", help="stream frames")
    p.add_argument("--dtype", choices=("float64", "float32"), default=None, help="binary values")
    p.add_argument("--columns", default=None, help="comma-separated stream columns (default all)")
    p.add_argument("--max-rate", type=float, default=None, help="decimate to this many rows per simulated s")
    p.add_argument("--procs", type=int, default=2, help="client processes (default 2)")

    p = add("classroom", run_classroom, "N private sessions with a page client each")
    p.add_argument("classroom", type=int, metavar="N", help="sessions")
    p.add_argument("--duration", type=float, default=60.0, help="measured seconds (default 60)")
    p.add_argument("--preset", default="sim-s1-case1", help="the sessions' preset")
    p.add_argument("--procs", type=int, default=2, help="client processes (default 2)")
    p.add_argument("--search", action="store_true", help="also search the largest N that holds")
    p.add_argument("--search-duration", type=float, default=30.0, help="--search: s per trial")
    p.add_argument("--search-max", type=int, default=128, help="--search: largest N tried")
    p.add_argument("--profile", action="store_true", help="in-process profile of the loop's ticks")
    p.add_argument("--spin", action="store_true", help="--profile: spin between ticks instead of sleeping")

    add("loop", run_loop, "the server's loop during long requests (~4 min)")

    _add_lab_benches(add)
    return parser


Adder = Callable[[str, Callable[[argparse.Namespace], int], str], argparse.ArgumentParser]


def _add_lab_benches(add: Adder) -> None:
    """The benchmarks of a served lab's work (reads, restore, fork, encoding, memory), the page and the systems."""
    p = add("heavy", run_heavy, "a 1 kHz session's stream during 16 heavy reads (rows, exports)")
    p.add_argument("--rows", type=int, default=300_000, dest="heavy_rows", help="rows of each read (300000)")

    p = add("restore", run_restore, "sessions given back by a lab process that starts")
    p.add_argument("--sessions", type=int, default=4, dest="restore_sessions", help="sessions (default 4)")
    p.add_argument("--seconds", type=float, default=60.0, dest="restore_seconds", help="simulated s of each run (60)")

    p = add("fork", run_fork, '"resume from here" far into a 1 ms run')
    p.add_argument("--seconds", type=float, default=599.0, dest="fork_seconds", help="simulated s of the fork (599)")
    p.add_argument("--repeats", type=int, default=5, dest="fork_repeats", help="forks, each 0.3 s earlier (5)")

    p = add("encode", run_encode, "a stream flush's encoding in a tight loop (us)")
    p.add_argument("--batches", type=int, default=20_000, dest="encode_batches", help="batches per run (20000)")

    p = add("wakeup", run_wakeup, "a loop tick's CPU after a sleep and kept busy, and the floor (us)")
    p.add_argument("--preset", default="sim-s1-case1", help="the sessions' preset")

    add("codec", run_codec, "the run library's compression of a checkpoint (ms)")

    p = add("rss", run_rss, "the served lab's memory over a long fast run (~6 min)")
    p.add_argument("--sim-time", type=float, default=3600.0, dest="sim_time", help="simulated s (3600)")
    p.add_argument("--speed", type=float, default=10.0, dest="rss_speed", help="speed factor (10)")
    p.add_argument("--window", type=float, default=None, help="IWIP_LOG_WINDOW, s (default the lab's 600)")

    p = add("web", run_web, "the page in headless Chromium: plot fps, typed gain -> plots, first load")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--duration", type=float, default=60.0, help="memory run, s (default 60)")

    p = add("fuzz", run_fuzz, "schemathesis against the served lab's /openapi.json")
    p.add_argument("--requests", type=int, default=10_000, help="requests to send (default 10000)")
    p.add_argument("--time-limit", type=float, default=1800.0, dest="time_limit", help="stop after this many s (1800)")
    p = add("revoke", run_revoke, "a member's stream closing once its share key is revoked")
    p.add_argument("--trials", type=int, default=10, help="revocations (default 10)")

    p = add("systems", run_systems, "ns per RK4 step of each system against today's plant")
    p.add_argument("--steps", type=int, default=20_000, dest="systems_steps", help="steps per timing (20000)")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    prepare()  # numba's cache folder, before a benchmark imports anything compiled
    args = make_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
