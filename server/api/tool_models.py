"""Response models of the tools' routes: the tuning wizard, the automatic tuner, compare,
ghost pendulums and the stability analysis (``docs/api.md``; the conventions are those of
:mod:`server.api.models`: the handlers' dicts unchanged, keys not written are not added).

Values the wizard shows are ``jsonable`` (an infinity is ``"inf"``, NaN null), so they are
``Any``; open mappings keyed by configuration keys or quantity names are ``dict[str, Any]``.
Units are SI.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

from server.api.models import ConfigMap
from server.api.systems import SystemFrame


class WizardStep(BaseModel):
    """One of the paper's 8 tuning steps."""

    number: int
    instruction: str = Field(description="the paper's text")
    instruction_tex: str
    unlocks: list[str] = Field(description="keys the step sets")
    derived: list[str]
    met_means: str
    needs_run: bool
    applies: bool | None = Field(None, description="false for a step that does not apply on the system (else absent)")
    skipped: str | None = Field(None, description="why the step does not apply (with applies: false)")


class Readout(BaseModel):
    """The verdict of a step on a run."""

    step: int
    met: bool
    values: dict[str, Any] = Field(description="quantity name -> value (Theta, settling time in s, ISE...)")
    explanation: str
    units: dict[str, str] = Field(
        default_factory=dict,
        description='quantity name -> its unit ("s", "rad^2 s"; "1": a pure number), step 8\'s checks and trend '
        "columns included; a name without one (a flag, a text) is absent",
    )


class Try(BaseModel):
    """One recorded try at a step."""

    step: int
    label: str
    values: ConfigMap
    metrics: dict[str, Any] | None
    readout: Readout | None
    units: dict[str, str] = Field(
        default_factory=dict, description="value key or metric name -> its unit (absent: none)"
    )


class WizardRun(BaseModel):
    """The session's run as the wizard saw it."""

    t: float = Field(description="s")
    state: str


class WizardTrial(BaseModel):
    """The wizard's trial the session's run is: its label and the values it was run with."""

    label: str
    values: ConfigMap


class Wizard(BaseModel):
    """``.../wizard``: the walk (before one, only ``active: false``, ``session`` and ``steps``)."""

    active: bool
    session: str
    preset: str | None = None
    system: str | None = Field(None, description="system.name of the walk's scenario (iwip, tora, acrobot)")
    current: int | None = Field(None, description="the step, 1-8")
    step: WizardStep | None = None
    steps: list[WizardStep]
    skipped: dict[str, str] | None = Field(
        None, description="step number -> why it does not apply on the system (the walk passes over it)"
    )
    unlocked: list[str] | None = None
    derived: list[str] | None = None
    locked: list[str] | None = None
    values: ConfigMap | None = Field(None, description="tuned key -> its value in the session")
    prescribed: ConfigMap | None = Field(None, description="the values steps 1-3 prescribe")
    chosen: dict[str, ConfigMap] | None = Field(None, description="step number -> the values kept there")
    tries: list[Try] | None = Field(None, description="the current step's")
    history_length: int | None = None
    readout: Readout | None = None
    verdicts: dict[str, dict[str, Any]] | None = Field(None, description='step number -> {"met", "explanation"}')
    metrics: dict[str, Any] | None = None
    run: WizardRun | None = None
    trial: WizardTrial | None = Field(
        None, description="the try the session's run is (a trial the wizard ran), or null: the readout is live"
    )


class SavedPreset(BaseModel):
    """``POST .../wizard/save``: the preset file written."""

    name: str
    path: str
    toml: str


class TuneProgress(BaseModel):
    """How far the automatic tuner is."""

    step: int | None = None
    tries: int | None = None
    label: str | None = None
    fraction: float | None = Field(None, description="0-1")
    message: str | None = None


class TuneJob(BaseModel):
    """``.../tune``: the tuner job (``{"state": "idle", "progress", "result", "error"}`` before any)."""

    state: str = Field(description="idle, running, done, failed or cancelled")
    preset: str | None = None
    seed: int | None = None
    budget: str | None = None
    compare: bool | None = None
    progress: TuneProgress | None
    updates: int | None = Field(None, description="progress reports so far")
    result: dict[str, Any] | None = Field(description='once done: {"tuned", "preset_values", "steps", ...}')
    error: str | None
    started: float | None = Field(None, description="s since the epoch")
    finished: float | None = Field(None, description="s since the epoch")


class CompareRun(BaseModel):
    """One controller's headless run of a compare."""

    controller: str
    metrics: dict[str, Any] = Field(description="sim_core.metrics over the full-rate log")
    samples: int
    dt: float = Field(description="s")
    diverged: bool
    trace: dict[str, list[float | None]] = Field(description="t, theta1, ... min/max decimated to max_points")


class CompareResult(BaseModel):
    """``POST /api/compare``: every controller on the same scenario and push."""

    id: str
    preset: str
    system: SystemFrame = Field(description="the runs' system: the names and units of their traces and metrics")
    duration: float = Field(description="s")
    max_points: int
    push: dict[str, Any] | None = Field(description="t (s), force (N), duration (s)")
    runs: list[CompareRun]


class GhostSet(BaseModel):
    """One set of ghost pendulums (a page's compare or reference)."""

    page: str | None
    kind: str = Field(description="compare or reference")
    source: str = Field(description="the compare result's or the stored run's id")
    labels: list[str]
    duration: float = Field(description="s")
    frames: int
    t: float | None = Field(description="run time last drawn, s")


class Ghosts(BaseModel):
    """``.../ghosts``: the session's ghost sets."""

    ghosts: list[GhostSet]
    result: str | None = Field(description="the newest compare's id")
    controllers: list[str]
    duration: float | None = Field(description="s")
    frames: int = Field(description="frames drawn, all sets")


class Complex(BaseModel):
    """A complex number (an eigenvalue in 1/s, or a pole z)."""

    re: float | None
    im: float | None


class ZeroDynamics(BaseModel):
    """The sliding-mode laws' zero dynamics ``a s^2 + b s + c``."""

    equation: str
    coefficients: list[float | None]
    eigenvalues: list[Complex]
    stable: bool


class Margin(BaseModel):
    """The inertia-uncertainty margin (kg m^2)."""

    dI_max: float | None = Field(description="stable iff dI < dI_max; null if none or unbounded")
    percent_of_I_model: float | None
    dI: float | None
    dI_percent: float | None
    stable: bool | None
    unbounded: bool | None
    method: str | None
    note: str | None
    key_limit: str | None


class Reaching(BaseModel):
    """The reaching condition at the initial condition, state frozen (``sim_core.analysis.gains``)."""

    sigma0: float | None = Field(description="rad")
    psi: float | None = Field(description="sigma_dot at u = 0, rad/s")
    b: float | None = Field(description="d(sigma_dot)/du at x0")
    u_needed: float | None
    u_now: float | None
    tau_needed: float | None = Field(description="N m, the equivalent torque at x0")
    tau_reach: float | None = Field(description="N m, the actuator's reach at x0; null: unlimited")
    t_reach: float | None = Field(description="s; null: never")
    t_fall: float | None = Field(description="s; null: no fall within 10 s")
    within_actuator: bool
    ok: bool
    reason: str
    assumes: str


class Chattering(BaseModel):
    """The STW/ASTW's sampled chattering band at dt (``sim_core.analysis.gains``)."""

    dt: float = Field(description="s")
    k1: float | None
    sigma_band: float | None = Field(description="rad")
    tau_swing: float | None = Field(description="N m")
    tau_reach: float | None = Field(description="N m; null: unlimited")
    k1_runaway: float | None = Field(description="ASTW's k1* = 2 sqrt(mu) / (b dt); null otherwise")
    ok: bool
    reason: str
    assumes: str


class Verification(BaseModel):
    """The short headless verification run from the initial condition (``sim_core.analysis.verify``)."""

    duration: float = Field(description="s")
    dt: float = Field(description="s")
    diverged: bool
    fallen: bool
    settled: bool
    band: float = Field(description="q1's unit (rad; the TORA's m), metrics.settling_band")
    final_theta1: float | None = Field(description="rad")
    max_abs_theta1: float | None = Field(description="rad")
    final_window_max_abs_theta1: float | None = Field(description="rad, over the run's last second")
    saturated_fraction: float
    final_saturated_fraction: float
    peak_k1: float | None
    final_k1: float | None
    ok: bool
    unstable: bool
    reason: str
    assumes: str


class Analysis(BaseModel):
    """``GET .../analysis``: the closed loop about the upright (``iwip-lab analyze --json``)."""

    session: str
    verdict: str = Field(description="verified, not verified or unstable")
    verdict_reasons: list[str]
    linearisation_assumes: str
    reaching: Reaching | None
    chattering: Chattering | None
    verification: Verification | None
    preset: str | None
    t: float = Field(description="s")
    controller: str
    plant: dict[str, float | None] = Field(description="I_model, I_true, i2 (kg m^2), m0_model, m0_true, g")
    alpha1: float | None
    sigma_input_gain: float | None = Field(description="s; sliding-mode laws")
    state: list[str]
    jacobian: list[list[float | None]] | None
    jacobian_method: str
    eigenvalues: list[Complex] = Field(description="1/s")
    stable: bool
    zero_dynamics: ZeroDynamics | None
    margin: Margin | None
    dt: float = Field(description="s")
    sampled_law: str
    linear_law_eigenvalues: list[Complex]
    discrete_poles: list[Complex]
    discrete_stable: bool
    notes: list[str]


class MeMargin(BaseModel):
    """The TORA's margin to model error: its zero dynamics are Hurwitz iff c Delta(m e) < alpha1."""

    me_delta: float = Field(description="kg m, (m e)_plant - (m e)_model")
    me_margin: float = Field(description="kg m, alpha1 / c: the largest Delta(m e) tolerated")
    c: float = Field(description="s/(kg m), tora.design.c")
    alpha1: float = Field(description="s")
    inside: bool = Field(description="Delta(m e) < alpha1 / c")


class SystemAnalysis(BaseModel):
    """``GET .../analysis`` of a TORA or Acrobot session: its linear analysis about the upright
    (``sim_core/analysis/class_one.py``, ``iwip-lab analyze --preset tora-rtac``)."""

    session: str
    preset: str | None
    t: float = Field(description="s")
    system: str = Field(description="tora or acrobot")
    controller: str
    how: str = Field(description="which closed loop: the ideal sliding mode, the sampled LQR or the open loop")
    alpha1: float | None = Field(description="s; sliding-mode laws")
    open_loop: list[Complex] = Field(description="1/s")
    closed_loop: list[Complex] = Field(description="1/s")
    reaching_pole: float | None = Field(description="1/s, -1/alpha1: sigma's own decay (sliding-mode laws)")
    zero_dynamics: list[Complex] | None = Field(description="1/s, the closed loop without the reaching pole")
    dt: float = Field(description="s")
    discrete_poles: list[Complex] = Field(description="z = exp(s dt) of the sampled LQR loop; empty otherwise")
    stable: bool = Field(description="every closed-loop pole strictly left of the imaginary axis")
    margin: MeMargin | None = Field(description="the TORA's; null on the Acrobot")
    local_only: bool = Field(description="the Acrobot: the result is local only (its core a saddle)")
    note: str
