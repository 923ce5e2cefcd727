"""Remark 1 in ``reproduce``: the paper's design on the IWIP, the TORA and the Acrobot, with verdicts.

Each system runs the standalone closed loop of :mod:`sim_core.systems.closed_loop` (ideal
sensors, 1 ms control period, one RK4 substep, 30 s): nominal convergence from a state away
from the upright; 200 % parameter uncertainty (scenario 2's analogue, the plant's parameter 3x
the controller's model's); scenario 3's time- and state-dependent disturbance D(q1, t) added to
the actuator's torque; the ASTW against the STW under that disturbance (one claim per system,
these its four conditions). The TORA adds its
margin c Delta(m e) < alpha1 checked at 0.8x and 1.2x; the Acrobot its region of attraction
estimated from a sweep of initial angles (a figure). The analysis that explains each verdict is
the ideal sliding mode on the controller's sigma = 0 with the plant's linearisation
(:func:`sim_core.systems.linear.sliding_loop`). Independent of the reading: the same claims
are appended under every reading. Design constants not in the paper are assumptions, stated
in :data:`CASES` and docs/systems.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from iwip_lab.studies.claim_criteria import Claim, Condition, Verdict
from iwip_lab.studies.reproduce_report import FigureInfo
from sim_core import metrics as metrics_mod
from sim_core.systems import closed_loop as cl
from sim_core.systems import get_system, linear
from sim_core.systems.base import ClassISystem

DURATION = 30.0  # s
TAIL = 5.0  # s: converged = the band holds over the run's last TAIL s
BAND = 1e-3  # |q1| (q1's unit) over the tail; the issue's bar for the TORA, used for every system
Q2_BAND = 1e-2  # rad: |q2| over the tail for the TORA and the Acrobot (the IWIP's wheel angle is cyclic)
LAM = 7.0  # 1/s: the reaching pole of the linear sliding skeleton (only the zero dynamics' poles matter)
ROA_Q1 = np.linspace(-0.3, 0.3, 13)  # rad: the Acrobot's sweep of q1(0)
ROA_Q2 = np.linspace(-0.6, 0.6, 13)  # rad: and of q2(0)
ROA_DURATION = 20.0  # s
ROA_TAU_MAX = 20.0  # N m: assumption, about the peak the ASTW needs from q1(0) = 0.02 rad (15.6 N m)
SOURCE = "paper, Remark 1: the approach 'can easily be generalized' to the TORA and the Acrobot"


@dataclass(frozen=True)
class Case:
    """One system's Remark 1 runs: its initial state, the 200 % case and the disturbance's gain."""

    name: str
    x0: tuple[float, float, float, float]
    uncertain: str  # which parameter is off by 200 % and why
    d_gain: float  # N m: scenario 3's D times this, on the actuator's torque
    d_reason: str

    def uncertain_pair(self) -> tuple[ClassISystem, ClassISystem]:
        """(plant, model) with the 200 % uncertainty of :attr:`uncertain`."""
        nominal = get_system(self.name)
        p: Any = nominal.params
        if self.name == "iwip":
            return type(nominal)(replace(p, I=3 * p.I, m0=3 * p.m0)), nominal
        if self.name == "tora":
            return nominal, type(nominal)(replace(p, e=p.e / 3))
        return type(nominal)(replace(p, m1=3 * p.m1, I1=3 * p.I1)), nominal


CASES = (
    Case(
        "iwip",
        (0.1, 0.0, 0.0, 0.0),
        "the plant's I and m0 3x the model's (the paper's scenario 2: Delta_I = Delta_m0 = 200 %)",
        1.0,
        "the paper's D (gain 1 N m, the lab's scenario 3)",
    ),
    Case(
        "tora",
        (0.02, 0.0, 0.0, 0.0),
        "the plant's m e 3x the model's (model e = e/3): m e is the coupling through which the rotor acts "
        "on the cart and the parameter of the momentum in theta_d, the analogue of the IWIP's I and m0 "
        "(M + m and k stay exact so the margin c Delta(m e) < alpha1 applies)",
        0.1,
        "assumption: 0.1 N m, D's peak 0.2 N m about half the nominal run's peak torque (0.37 N m)",
    ),
    Case(
        "acrobot",
        (0.05, 0.0, 0.0, 0.0),
        "the plant's m1 and I1 3x the model's: the unactuated link's mass and inertia, the analogue of the "
        "IWIP's body (I, m0)",
        1.0,
        "assumption: 1 N m, D's peak 2 N m about a quarter of the elbow torque from 0.01 rad (7.7 N m)",
    ),
)


@dataclass(frozen=True)
class Run:
    """One closed-loop run's figures: converged, tail |q1| and |q2|, ISE/IAE (51)-(52) of q1,
    peak |tau| (N m), final and peak k1."""

    converged: bool
    tail_q1: float
    tail_q2: float
    ise: float
    iae: float
    peak_tau: float
    k1_final: float
    k1_peak: float

    def numbers(self, prefix: str) -> dict[str, Any]:
        """The run's figures under ``prefix``."""
        return {f"{prefix}_{k}": v for k, v in vars(self).items()}


def measure(system_name: str, log: np.ndarray, dt: float) -> Run:
    """The figures of a closed-loop log (:data:`sim_core.systems.closed_loop.COLUMNS`)."""
    tail = log[log[:, 0] >= log[-1, 0] - TAIL]
    finite = bool(np.isfinite(log).all())
    tq1 = float(np.abs(tail[:, 1]).max()) if finite else math.inf
    tq2 = float(np.abs(tail[:, 3]).max()) if finite else math.inf
    ok = finite and tq1 < BAND and (system_name == "iwip" or tq2 < Q2_BAND)
    ise, iae = metrics_mod.ise_iae(log[:, 1], dt)
    return Run(ok, tq1, tq2, ise, iae, float(np.abs(log[:, 5]).max()), float(log[-1, 7]), float(log[:, 7].max()))


def run(
    plant: ClassISystem,
    x0: tuple[float, float, float, float],
    *,
    model: ClassISystem | None = None,
    gains: cl.Gains | None = None,
    d_gain: float = 0.0,
    tau_max: float = math.inf,
    duration: float = DURATION,
) -> Run:
    """One run's figures (1 ms, one substep)."""
    log = cl.simulate(plant, x0, duration, model=model, gains=gains, d_gain=d_gain, tau_max=tau_max)
    return measure(plant.name, log, 1e-3)


def zero_dynamics(model: ClassISystem, plant: ClassISystem) -> tuple[bool, float]:
    """(stable, largest real part 1/s) of the plant's linearised zero dynamics on the model's sigma = 0."""
    poles = [z for z in linear.sliding_loop(model, LAM, plant=plant).poles if abs(z + LAM) > 1e-6]
    worst = max(z.real for z in poles)
    return worst <= 1e-9, worst


def verdict(conditions: list[bool]) -> Verdict:
    """reproduced (all hold), partly (some), not reproduced (none)."""
    return "reproduced" if all(conditions) else ("partly" if any(conditions) else "not reproduced")


def _claim(key: str, statement: str, criterion: str, holds: list[bool], evidence: str, **numbers: Any) -> Claim:
    return Claim(
        key=key,
        statement=statement,
        source=SOURCE,
        criterion=criterion,
        verdict=verdict(holds),
        evidence=evidence,
        numbers=numbers,
    )


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def _ranks(astw_run: Run, stw_run: Run) -> bool:
    """The ASTW beats the STW: it balances and has the lower ISE and IAE, or the STW does not balance."""
    return astw_run.converged and (not stw_run.converged or (astw_run.ise < stw_run.ise and astw_run.iae < stw_run.iae))


def system_claim(case: Case) -> Claim:
    """One system's claim with four conditions: nominal, 200 %, disturbance, the ASTW beating the STW."""
    sys_ = get_system(case.name)
    unit = sys_.coordinates[0].unit
    nominal = run(sys_, case.x0)
    _, zd_worst = zero_dynamics(sys_, sys_)
    plant, model = case.uncertain_pair()
    unc = run(plant, case.x0, model=model)
    u_ok, u_worst = zero_dynamics(model, plant)
    dist = run(sys_, case.x0, d_gain=case.d_gain)
    stw = run(sys_, case.x0, gains=cl.STWGains(), d_gain=case.d_gain)
    ranks = _ranks(dist, stw)
    word = {True: "holds", False: "fails"}
    band = f"|q1| < {BAND:g} {unit}" + ("" if case.name == "iwip" else f" and |q2| < {Q2_BAND:g} rad")
    evidence = (
        f"nominal {word[nominal.converged]}: tail |q1| {_fmt(nominal.tail_q1)} {unit}, peak torque "
        f"{_fmt(nominal.peak_tau)} N m, final k1 {_fmt(nominal.k1_final)}, zero dynamics' largest real part "
        f"{_fmt(zd_worst)} 1/s. 200 % ({case.uncertain}) {word[unc.converged]}: tail |q1| {_fmt(unc.tail_q1)} "
        f"{unit}, peak k1 {_fmt(unc.k1_peak)}; the plant's zero dynamics on the model's sigma = 0 have their "
        f"largest real part at {_fmt(u_worst)} 1/s ({'stable' if u_ok else 'unstable'}, which no gain of the "
        f"law changes): the run {'agrees' if u_ok == unc.converged else 'disagrees'} with the analysis. "
        f"Disturbance D(q1, t) x {case.d_gain:g} N m ({case.d_reason}) {word[dist.converged]}: tail |q1| "
        f"{_fmt(dist.tail_q1)} {unit}, peak torque {_fmt(dist.peak_tau)} N m, final k1 {_fmt(dist.k1_final)}. "
        f"ASTW against STW under it {word[ranks]}: ISE ASTW {_fmt(dist.ise)} vs STW {_fmt(stw.ise)}, IAE "
        f"{_fmt(dist.iae)} vs {_fmt(stw.iae)}, peak torque {_fmt(dist.peak_tau)} vs {_fmt(stw.peak_tau)} N m, "
        f"final k1 {_fmt(dist.k1_final)} vs {_fmt(stw.k1_final)}; the STW "
        f"{'balances' if stw.converged else 'does not balance'} (tail |q1| {_fmt(stw.tail_q1)} {unit}, |q2| "
        f"{_fmt(stw.tail_q2)} rad)."
    )
    held = {"nominal": nominal.converged, "uncertainty": unc.converged, "disturbance": dist.converged}
    held["astw_beats_stw"] = ranks
    claim = _claim(
        f"r1-{case.name}",
        f"Remark 1, {case.name}: the ASTW balances it, nominal, with 200 % uncertainty and under D, better than the STW",
        f"each of four 30 s runs from q1(0) = {case.x0[0]:g} {unit} ends with {band} over its last {TAIL:g} s: "
        "nominal; 200 % parameter uncertainty (scenario 2's analogue); scenario 3's D on the actuator; and under "
        "D the ASTW's ISE and IAE (51)-(52) of q1 are below the STW's (k1 = 195, k2 = 2.43), a controller that "
        "does not balance never ranking",
        list(held.values()),
        evidence,
        **nominal.numbers("nominal"),
        **unc.numbers("uncertain"),
        **dist.numbers("disturbed"),
        **stw.numbers("stw_disturbed"),
        zero_dynamics_max_real=zd_worst,
        uncertain_zero_dynamics_max_real=u_worst,
        analysis_predicts_stable=u_ok,
    )
    return replace(claim, conditions={k: Condition(v) for k, v in held.items()})


def tora_margin_claim() -> Claim:
    """The TORA's margin c Delta(m e) < alpha1 checked by runs at 0.8x and 1.2x of it."""
    tora = get_system("tora")
    p: Any = tora.params
    margin = alpha1_over_c = tora.design.alpha1 / tora.design.c
    runs = {}
    for f in (0.8, 1.2):
        model = type(tora)(replace(p, e=(p.m * p.e - f * margin) / p.m))
        runs[f] = (run(tora, (0.02, 0.0, 0.0, 0.0), model=model), zero_dynamics(model, tora))
    inside, outside = runs[0.8], runs[1.2]
    return _claim(
        "r1-tora-margin",
        "Remark 1, tora: the margin c Delta(m e) < alpha1 (the analogue of dI < alpha1) holds on both sides",
        f"with the model's m e below the plant's by 0.8 and 1.2 of alpha1/c = {alpha1_over_c:g} kg m, the 0.8 run "
        f"converges ({BAND:g} m, {Q2_BAND:g} rad over the last {TAIL:g} s) and the 1.2 run does not",
        [inside[0].converged, not outside[0].converged],
        f"0.8x: tail |x| {_fmt(inside[0].tail_q1)} m, largest zero-dynamics real part {_fmt(inside[1][1])} 1/s; "
        f"1.2x: tail |x| {_fmt(outside[0].tail_q1)} m, |theta| {_fmt(outside[0].tail_q2)} rad, peak k1 "
        f"{_fmt(outside[0].k1_peak)}, zero-dynamics pole at {_fmt(outside[1][1])} 1/s.",
        margin_kg_m=margin,
        **inside[0].numbers("at_0_8"),
        **outside[0].numbers("at_1_2"),
        pole_0_8=inside[1][1],
        pole_1_2=outside[1][1],
    )


@dataclass(frozen=True)
class Region:
    """The Acrobot's estimated region of attraction: ``by_limit[label][i, j]`` converged from
    (q1[i], q2[j]) at rest, rad."""

    q1: np.ndarray
    q2: np.ndarray
    by_limit: dict[str, np.ndarray]  # "no limit", "20 N m" -> bool grid

    def fraction(self, label: str) -> float:
        """The share of the grid that converged."""
        return float(self.by_limit[label].mean())

    def radius(self, label: str) -> float:
        """The largest r (rad) on the grid such that every point with |z1| = |q1 + gamma(q2)| <= r
        converged (z1 of (4): the region is a band along z1 = 0, see the figure); 0 if none."""
        acro = get_system("acrobot")
        g = self.by_limit[label]
        z1 = np.array([[a + acro.gamma(float(b)) for b in self.q2] for a in self.q1])
        failed = np.abs(z1[~g])
        ok = np.abs(z1[g])
        below = ok[ok < failed.min()] if failed.size else ok
        return float(below.max()) if below.size else 0.0


def acrobot_region(n: int = ROA_Q1.size) -> Region:
    """The sweep of (q1(0), q2(0)) at rest on an n x n grid, without and with the torque limit."""
    acro = get_system("acrobot")
    q1s = np.linspace(ROA_Q1[0], ROA_Q1[-1], n)
    q2s = np.linspace(ROA_Q2[0], ROA_Q2[-1], n)
    out = {}
    for label, limit in (("no limit", math.inf), (f"{ROA_TAU_MAX:g} N m", ROA_TAU_MAX)):
        grid = np.zeros((n, n), dtype=bool)
        for i, a in enumerate(q1s):
            for j, b in enumerate(q2s):
                grid[i, j] = run(acro, (float(a), 0.0, float(b), 0.0), tau_max=limit, duration=ROA_DURATION).converged
        out[label] = grid
    return Region(q1s, q2s, out)


def acrobot_region_claim(region: Region) -> Claim:
    """The Acrobot's result is local: the share of the sweep that converges."""
    labels = list(region.by_limit)
    fr = {lab: region.fraction(lab) for lab in labels}
    claim = _claim(
        "r1-acrobot-region",
        "Remark 1, acrobot: the ASTW balances it from every swept initial angle",
        f"every (q1(0), q2(0)) at rest on a {region.q1.size}x{region.q2.size} grid of |q1| <= {ROA_Q1.max():g} rad, "
        f"|q2| <= {ROA_Q2.max():g} rad converges in {ROA_DURATION:g} s, without and with a {ROA_TAU_MAX:g} N m "
        "torque limit (the analysis gives only a local result: the normal form is not triangular, the core a saddle)",
        [fr[lab] == 1.0 for lab in labels],
        "; ".join(
            f"{lab}: {100 * fr[lab]:.0f} % of the grid converges, every point with |z1| = |q1 + gamma(q2)| <= "
            f"{_fmt(region.radius(lab))} rad does"
            for lab in labels
        )
        + " (figure: remark1_acrobot_region.png).",
        **{f"fraction_{lab.replace(' ', '_')}": fr[lab] for lab in labels},
        **{f"radius_{lab.replace(' ', '_')}": region.radius(lab) for lab in labels},
    )
    return replace(claim, figures=("remark1_acrobot_region",))


def claims(region: Region | None = None) -> list[Claim]:
    """Every Remark 1 claim, system by system."""
    out: list[Claim] = []
    for case in CASES:
        out.append(system_claim(case))
        if case.name == "tora":
            out.append(tora_margin_claim())
    out.append(acrobot_region_claim(region or acrobot_region()))
    return out


def region_figure(region: Region, out: Path) -> FigureInfo:
    """Draw the Acrobot's estimated region of attraction into ``out``/figures (one panel per torque limit)."""
    from iwip_lab.studies import figures as F

    key = "remark1_acrobot_region"
    F.region_figure(
        region.q1,
        region.q2,
        region.by_limit,
        "Acrobot, ASTW: converged initial angles (at rest)",
        out / f"figures/{key}.png",
    )
    caption = "Remark 1: the Acrobot's estimated region of attraction under the ASTW (initial angles at rest)"
    return FigureInfo(key, f"figures/{key}.png", caption)
