"""The exported module's companions: the stand-alone check, the Arduino sketch, the README."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sim_core.codegen.build import CFLAGS
from sim_core.codegen.cmodule import CModule
from sim_core.codegen.systems import measurement_names
from sim_core.systems import system_class


def check_program() -> str:
    """``check_vectors.c``: replay ``test_vectors.csv``, print the largest relative error and the
    time per step; exit 1 if the error exceeds the tolerance given as the second argument."""
    return CHECK_PROGRAM


CHECK_PROGRAM = r"""/* check_vectors.c: replays test_vectors.csv (measurements in, the lab kernel's commands
 * out) through iwip_controller_step and prints the largest relative difference and the
 * time per step. Usage: ./check_vectors test_vectors.csv [tolerance, default 1e-12] */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "iwip_controller.h"

#define COLS 6 /* t, the measurement (theta1 ... theta2_dot, or q1 ... q2_dot), command */

static double rel_error(double got, double want)
{
    double scale = fabs(got) > fabs(want) ? fabs(got) : fabs(want);
    if (got == want || (got != got && want != want)) return 0.0;
    if (got != got || want != want) return INFINITY;
    return fabs(got - want) / scale;
}

/* The rows of the open file f after its header (COLS numbers each) into *rows; their count, or -1. */
static long read_rows(FILE *f, double **rows)
{
    char line[4096];
    long n = 0, cap = 0;
    *rows = NULL;
    if (fgets(line, sizeof line, f) == NULL) return -1; /* header */
    while (fgets(line, sizeof line, f) != NULL) {
        char *p = line;
        int k;
        if (n == cap) {
            cap = cap ? 2 * cap : 4096;
            *rows = (double *)realloc(*rows, (size_t)cap * COLS * sizeof(double));
            if (*rows == NULL) return -1;
        }
        for (k = 0; k < COLS; k++) {
            (*rows)[n * COLS + k] = strtod(p, &p);
            if (*p == ',') p++;
        }
        n++;
    }
    return n;
}

static void measurement(const double *row, iwip_real meas[4])
{
    int k;
    for (k = 0; k < 4; k++) meas[k] = (iwip_real)row[1 + k];
}

/* The largest relative difference between the controller's commands and the file's. */
static double max_rel_error(const double *rows, long n)
{
    iwip_controller c;
    double max_rel = 0.0;
    long i;
    iwip_controller_init(&c);
    for (i = 0; i < n; i++) {
        iwip_real meas[4];
        double e;
        measurement(&rows[i * COLS], meas);
        e = rel_error((double)iwip_controller_step(&c, meas), rows[i * COLS + 5]);
        if (e > max_rel) max_rel = e;
    }
    return max_rel;
}

/* Processor time per controller step, ns, over replays of the rows for at least 0.2 s. */
static double ns_per_step(const double *rows, long n)
{
    iwip_controller c;
    volatile iwip_real sink = 0;
    double elapsed = 0.0;
    long i, reps = 0;
    clock_t t0 = clock();
    while (elapsed < 0.2 && n > 0) {
        iwip_controller_init(&c);
        for (i = 0; i < n; i++) {
            iwip_real meas[4];
            measurement(&rows[i * COLS], meas);
            sink = iwip_controller_step(&c, meas);
        }
        reps++;
        elapsed = (double)(clock() - t0) / CLOCKS_PER_SEC;
    }
    (void)sink;
    return reps ? 1e9 * elapsed / ((double)reps * (double)n) : 0.0;
}

int main(int argc, char **argv)
{
    FILE *f;
    double *rows;
    long n;
    double tol = argc > 2 ? strtod(argv[2], NULL) : 1e-12, max_rel;
    if (argc < 2 || (f = fopen(argv[1], "r")) == NULL) {
        fprintf(stderr, "usage: %s test_vectors.csv [tolerance]\n", argv[0]);
        return 2;
    }
    n = read_rows(f, &rows);
    fclose(f);
    if (n < 0) return 2;
    max_rel = max_rel_error(rows, n);
    printf("steps=%ld\nmax_rel_error=%.17g\nns_per_step=%.3f\n", n, max_rel, ns_per_step(rows, n));
    free(rows);
    return max_rel <= tol ? 0 : 1;
}
"""


def _sensor_notes(system: str, res: float, cpr: float) -> tuple[str, str]:
    """What the sketch's two position reads return, on ``system`` (the lab's sensor model's numbers)."""
    if system == "iwip":
        return (
            f"inclinometer, rad (resolution {res:g} rad in the model): e.g. degrees * PI / 180",
            f"wheel encoder relative to the body: counts * 2 PI / {cpr:g}",
        )
    c1, c2 = system_class(system).coordinates
    return (
        f"q1 = {c1.name}, {c1.unit}: {c1.meaning} (the lab's model: resolution {res:g})",
        f"q2 = {c2.name}, {c2.unit}: {c2.meaning} (the lab's model: encoder of {cpr:g} counts per turn)",
    )


def example_sketch(cfg: Mapping[str, Any], module: CModule) -> str:
    """``iwip_example.ino``: the control loop at the configuration's period with the testbed
    model's sensor conversions as comments to adapt."""
    dt_us = round(cfg["sim.dt"] * 1e6)
    cpr = cfg["sensors.encoder_cpr"]
    res = cfg["sensors.inclinometer_resolution"]
    tau_f = cfg["sensors.velocity_tau"]
    vs = cfg["actuator.v_supply"]
    drive = (
        f"motor voltage in V: duty = cmd / {vs:g} (the lab's supply), sign -> H-bridge direction"
        if module.command == "voltage"
        else "torque in N m: current = cmd / Kt for a current-controlled drive"
    )
    q1, _, q2, _ = measurement_names(module.system)
    q1_note, q2_note = _sensor_notes(module.system, res, cpr)
    return f"""// iwip_example.ino: the exported controller in a {dt_us} us loop (Arduino-style).
// Copy iwip_controller.h and iwip_controller.c next to this sketch. Everything marked
// ADAPT is the lab's testbed model, not your rig: replace it with your sensors and drive.
#ifdef __cplusplus
extern "C" {{
#endif
#include "iwip_controller.h"
#ifdef __cplusplus
}}
#endif

static iwip_controller ctl;              // the whole controller: {{gains, state, diagnostics}}
static const unsigned long PERIOD_US = {dt_us}UL;  // the exported dt (gains.dt)
static unsigned long next_us;
static iwip_real prev_{q1}, prev_{q2}, prev_v1, prev_v2;
static const iwip_real VEL_TAU = {tau_f!r};  // ADAPT: sensors.velocity_tau of the export, s
static int started = 0;  /* the sketch is valid C99 and C++ */

// ADAPT: the lab's testbed sensors (sensors.mode = "{cfg["sensors.mode"]}").
static iwip_real read_{q1}(void) {{
  // {q1_note}
  return 0;
}}
static iwip_real read_{q2}(void) {{
  // {q2_note}
  return 0;
}}
static void drive(iwip_real cmd) {{
  // ADAPT: {drive}
  (void)cmd;
}}

void setup(void) {{
  iwip_controller_init(&ctl);
  next_us = micros();
}}

void loop(void) {{
  if ((long)(micros() - next_us) < 0) return;
  next_us += PERIOD_US;
  iwip_real meas[4];
  meas[0] = read_{q1}();
  meas[2] = read_{q2}();
  // Rates by backward difference over dt, then the lab's first-order filter
  // (time constant VEL_TAU s; 0: none), as the lab's sensor model does.
  if (!started) {{ meas[1] = 0; meas[3] = 0; started = 1; }}
  else {{
    iwip_real v1 = (meas[0] - prev_{q1}) / ctl.gains.dt;
    iwip_real v2 = (meas[2] - prev_{q2}) / ctl.gains.dt;
    if (VEL_TAU > 0) {{
      iwip_real a = ctl.gains.dt / (VEL_TAU + ctl.gains.dt);
      v1 = prev_v1 + a * (v1 - prev_v1);
      v2 = prev_v2 + a * (v2 - prev_v2);
    }}
    meas[1] = v1;
    meas[3] = v2;
  }}
  prev_{q1} = meas[0];
  prev_{q2} = meas[2];
  prev_v1 = meas[1];
  prev_v2 = meas[3];
  drive(iwip_controller_step(&ctl, meas));
}}
"""


def readme(module: CModule, report: Mapping[str, Any]) -> str:
    """The export's README: what it is, how to build and check it, the verification report."""
    flags = " ".join(CFLAGS)
    rows = "".join(f"| `{g.name}` | {g.value!r} | {g.comment} |\n" for g in module.gains)
    state = ", ".join(f"`{s.name}` = {s.value!r}" for s in module.state) or "none"
    lines = [
        f"# {module.controller} controller, exported from IWIP Lab ({module.real})",
        "",
        *[f"{s}  " for s in report.get("source", [])],
        f"IWIP Lab commit `{report['commit']}`.",
        "",
        "Files: `iwip_controller.h`/`.c` (the controller: no heap, no globals, only `<math.h>`),",
        "`test_vectors.csv` (measurements in, the lab kernel's commands out, one row per step),",
        "`check_vectors.c` (replays them), `iwip_example.ino` (an Arduino-style loop to adapt),",
        "`export_report.json` (the verification below).",
        "",
        "## Build and check",
        "",
        f"    cc {flags} -c iwip_controller.c",
        f"    cc {flags} iwip_controller.c check_vectors.c -o check_vectors -lm",
        (
            "    ./check_vectors test_vectors.csv        # exit status 0: every command within 1e-12"
            if module.real == "double"
            else "    ./check_vectors test_vectors.csv 1e-4   # float: prints the error; exit 0 if within 1e-4"
        ),
        "",
        "## Interface",
        "",
        "    iwip_controller c;",
        "    iwip_controller_init(&c);                  /* exported gains, state at t = 0 */",
        f"    iwip_real u = iwip_controller_step(&c, meas); /* meas: {', '.join(measurement_names(module.system))} */",
        "    iwip_controller_set_<gain>(&c, value);     /* live gains, between two steps */",
        "    iwip_controller_reset(&c);                 /* state back to t = 0 */",
        "",
        f"The command is the {'motor voltage (V)' if module.command == 'voltage' else 'torque (N m)'},",
        "saturated as the lab's actuator does (voltage to the supply, torque to tau_max). Call",
        "`step` once per period `gains.dt`; the command is held until the next call.",
        "",
        f"State at t = 0: {state}.",
        "",
        "| gain | value | meaning |",
        "| --- | --- | --- |",
        rows,
        "## Verification on the exporting machine",
        "",
        f"- {report['steps']} steps replayed; largest relative difference from the kernel "
        f"{report['max_rel_error']:.3g} (largest absolute {report['max_abs_error']:.3g})",
        f"- state {report['state_bytes']} bytes, whole struct {report['struct_bytes']} bytes, "
        f"object code {report['object_code_bytes']} bytes, {report['ns_per_step']} ns per step",
    ]
    if "float_run" in report:
        f, k = report["float_run"], report["kernel_run"]
        lines.append(
            f"- closed loop with this float build: {f['status']}, {tail_text(f, k)}; "
            f"criteria ({f['criterion']}) {'met' if f['meets_criteria'] else 'NOT met'}; metrics {f['metrics']} "
            f"(kernel: {k['metrics']})"
        )
        lines.append(f"- {float_seeds_text(report['float_seeds'])}")
    return "\n".join(lines) + "\n"


def tail_text(run: Mapping[str, Any], kernel: Mapping[str, Any]) -> str:
    """The tail of a closed loop (:func:`.export.closed_loop_summary`) beside the double kernel's."""
    if "tail_max_abs_theta1" in run:
        return (
            f"max |theta1| over the last 2 s {run['tail_max_abs_theta1']:.3g} rad "
            f"(double kernel: {kernel['tail_max_abs_theta1']:.3g})"
        )
    return (
        f"max |q1| {run['tail_max_abs_q1']:.3g}, |q2| {run['tail_max_abs_q2']:.3g} rad over the last 5 s "
        f"(double kernel: {kernel['tail_max_abs_q1']:.3g}, {kernel['tail_max_abs_q2']:.3g})"
    )


def float_seeds_text(seeds: dict[str, Any]) -> str:
    """The float build against the double kernel over the noise seeds (``float_seed_runs``), one line."""
    n = len(seeds["seeds"])
    first, last = seeds["seeds"][0]["seed"], seeds["seeds"][-1]["seed"]
    text = f"over noise seeds {first}-{last}: criteria met on {seeds['float_meet']}/{n} (double kernel {seeds['kernel_meet']}/{n})"
    r = seeds["ise_ratio"]
    if r is not None:
        text += (
            f"; ISE float / double median {r['median']:.3g} [{r['min']:.3g}, {r['max']:.3g}]: one seed cannot rank them"
        )
    return text
