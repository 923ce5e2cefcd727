"""A run's configuration: a flat mapping of dotted keys to validated values.

``REGISTRY`` holds the spec of every key (plant, actuator, sensors, disturbances,
simulation, initial state, metrics and every controller's gains). :func:`resolve` validates
a set of overrides on top of the defaults; :func:`pack` turns a resolved configuration into
the parameter vector the compiled kernel reads.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from sim_core.config import feasibility
from sim_core.config.schema import ConfigError, ParamSpec, Registry, coerce, fspec
from sim_core.config.systems import INIT_ALIASES, SYSTEM_SPECS, pack_system
from sim_core.controllers import CONTROLLER_NAMES, CONTROLLERS
from sim_core.engine import layout as Lo
from sim_core.metrics import METRIC_SPECS
from sim_core.model.actuator import ACTUATOR_SPECS
from sim_core.model.disturbances import D_CHANNELS, DISTURBANCE_SPECS, PUSH_SHAPES
from sim_core.model.plant import PLANT_SPECS
from sim_core.model.sensors import SENSOR_MODES, SENSOR_SPECS

MAX_PLANT_STEP = 1e-3  # s: default substeps keep the RK4 step at or below this

SIM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("controller.name", "choice", "astw", "the active controller", choices=CONTROLLER_NAMES),
    ParamSpec(
        "controller.backend",
        "choice",
        "kernel",
        "run the controller in the compiled kernel or from its exported C module (software in the loop)",
        choices=("kernel", "c"),
        live=False,
    ),
    fspec(
        "sim.dt",
        1e-3,
        "control period (paper: 6 ms on the testbed; 1 ms assumed in simulation)",
        "s",
        "T_s",
        1e-5,
        0.1,
        live=False,
    ),
    ParamSpec(
        "sim.substeps",
        "int",
        None,
        "RK4 substeps per control period (null: plant step <= 1 ms)",
        minimum=1,
        maximum=1000,
        nullable=True,
        live=False,
    ),
    fspec("sim.duration", 10.0, "length of a headless run", "s", "", 0.0, 1e6),
    fspec("sim.theta1_limit", 10.0, "|theta1| beyond this counts as divergence", "rad", "", 0.1, 1e6),
    fspec("sim.wheel_speed_limit", 1e4, "|theta2_dot| beyond this counts as divergence", "rad/s", "", 1.0, 1e9),
    fspec(
        "init.theta1",
        math.pi / 2,
        "initial pendulum angle (paper, simulations: pi/2)",
        "rad",
        "θ1(0)",
        -10.0,
        10.0,
        live=False,
    ),
    fspec("init.theta1_dot", 0.0, "initial pendulum rate", "rad/s", "dθ1/dt(0)", -1e3, 1e3, live=False),
    fspec("init.theta2", 0.0, "initial wheel angle", "rad", "θ2(0)", -1e6, 1e6, live=False),
    fspec("init.theta2_dot", 0.0, "initial wheel speed", "rad/s", "dθ2/dt(0)", -1e4, 1e4, live=False),
)

REGISTRY = Registry()
REGISTRY.add(*SYSTEM_SPECS, *PLANT_SPECS, *ACTUATOR_SPECS, *SENSOR_SPECS, *DISTURBANCE_SPECS, *SIM_SPECS, *METRIC_SPECS)
for _info in CONTROLLERS.values():
    REGISTRY.add(*_info.specs)


def canonical_key(key: str) -> str:
    """``key``, or the key it is another name of (``init.q1`` is ``init.theta1``: q1 for every system)."""
    return INIT_ALIASES.get(key, key)


def validate(key: str, value: Any) -> Any:
    """Validate one key's value; raises :class:`ConfigError` naming the key."""
    return coerce(REGISTRY.spec(canonical_key(key)), value)


def resolve(*layers: Mapping[str, Any]) -> dict[str, Any]:
    """Defaults overlaid by each mapping of ``layers`` in turn, every value validated."""
    cfg = REGISTRY.defaults()
    for layer in layers:
        for key, value in layer.items():
            cfg[canonical_key(key)] = validate(key, value)
    check_consistency(cfg)
    return cfg


def check_consistency(cfg: Mapping[str, Any]) -> None:
    """Cross-field checks that single-key bounds cannot express."""
    if cfg["plant.wheel_r_inner"] >= cfg["plant.wheel_r_outer"]:
        raise ConfigError("plant.wheel_r_inner", "must be smaller than plant.wheel_r_outer")
    if cfg["disturbance.d_t1"] < cfg["disturbance.d_t0"]:
        raise ConfigError("disturbance.d_t1", "must not be before disturbance.d_t0")


def substeps(cfg: Mapping[str, Any]) -> int:
    """RK4 substeps per control period: ``sim.substeps`` or the fewest giving <= 1 ms."""
    n = cfg["sim.substeps"]
    if n is None:
        n = max(1, math.ceil(cfg["sim.dt"] / MAX_PLANT_STEP - 1e-9))
    return int(n)


def pack(cfg: Mapping[str, Any]) -> np.ndarray:
    """The kernel's parameter vector for a resolved configuration."""
    p = np.zeros(Lo.N_P)
    c = dict(cfg)
    plant, model = feasibility.plants(c)
    p[Lo.P_I] = plant.I
    p[Lo.P_I2] = plant.i2
    p[Lo.P_M0] = plant.m0
    p[Lo.P_G] = plant.g
    p[Lo.P_M0G] = plant.m0 * plant.g
    p[Lo.P_INV_I] = 1.0 / plant.I
    p[Lo.P_INV_I2] = 1.0 / plant.i2
    p[Lo.P_B_VISC] = c["plant.b_wheel"]
    p[Lo.P_F_COUL] = c["plant.fc_wheel"]
    p[Lo.P_V_COUL] = c["plant.fc_speed"]
    p[Lo.P_MI] = model.I
    p[Lo.P_MI2] = model.i2
    p[Lo.P_MM0] = model.m0
    p[Lo.P_TAU_MAX] = c["actuator.tau_max"]
    p[Lo.P_MOTOR_ON] = 1.0 if c["actuator.motor"] else 0.0
    p[Lo.P_V_SUPPLY] = c["actuator.v_supply"]
    p[Lo.P_CMD_VOLT] = 1.0 if c["actuator.command"] == "voltage" else 0.0
    p[Lo.P_KT] = c["actuator.kt"]
    p[Lo.P_KE] = c["actuator.ke"]
    p[Lo.P_R] = c["actuator.resistance"]
    p[Lo.P_SENSOR_MODE] = float(SENSOR_MODES.index(c["sensors.mode"]))
    p[Lo.P_ENC_Q] = 2.0 * math.pi / c["sensors.encoder_cpr"]
    p[Lo.P_INC_Q] = c["sensors.inclinometer_resolution"]
    p[Lo.P_INC_NOISE] = c["sensors.inclinometer_noise"]
    p[Lo.P_VEL_TAU] = c["sensors.velocity_tau"]
    p[Lo.P_PUSH_T] = c["push.t"]
    p[Lo.P_PUSH_F] = c["push.force"]
    p[Lo.P_PUSH_DUR] = c["push.duration"]
    p[Lo.P_PUSH_SHAPE] = float(PUSH_SHAPES.index(c["push.shape"]))
    p[Lo.P_PUSH_H] = c["push.height"]
    p[Lo.P_D_ON] = 1.0 if c["disturbance.d_on"] else 0.0
    p[Lo.P_D_T0] = c["disturbance.d_t0"]
    p[Lo.P_D_T1] = c["disturbance.d_t1"]
    p[Lo.P_D_GAIN] = c["disturbance.d_gain"]
    p[Lo.P_D_CHANNEL] = float(D_CHANNELS.index(c["disturbance.d_channel"]))
    p[Lo.P_EXT_TORQUE] = c["disturbance.ext_torque"]
    p[Lo.P_PERTURB_F] = c["perturb.force"]
    p[Lo.P_PERTURB_H] = c["perturb.height"]
    p[Lo.P_DT] = c["sim.dt"]
    p[Lo.P_SUBSTEPS] = float(substeps(c))
    p[Lo.P_THETA1_LIMIT] = c["sim.theta1_limit"]
    p[Lo.P_WHEEL_LIMIT] = c["sim.wheel_speed_limit"]
    info = CONTROLLERS[c["controller.name"]]
    p[Lo.P_CTRL] = float(info.id)
    gains, theta, ups = feasibility.controller_gains(info, c, model)
    if len(gains) > Lo.N_CTRL_SLOTS:
        raise RuntimeError(f"controller {info.name} packs {len(gains)} gains > {Lo.N_CTRL_SLOTS}")
    p[Lo.P_C0 : Lo.P_C0 + len(gains)] = gains
    p[Lo.P_THETA] = theta
    p[Lo.P_UPS] = ups
    if info.uses_pfl:
        p[Lo.P_ANTIWINDUP] = 1.0 if c[f"controller.{info.name}.antiwindup"] else 0.0
    pack_system(p, c, alpha1=float(p[Lo.P_C0]) if info.uses_pfl else math.nan)
    return p


def to_json_value(value: Any) -> Any:
    """A configuration value in JSON-safe form (infinities as the strings "inf"/"-inf")."""
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return value


def to_json(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """A resolved configuration as JSON-safe data; :func:`resolve` reads it back."""
    return {k: to_json_value(v) for k, v in cfg.items()}
