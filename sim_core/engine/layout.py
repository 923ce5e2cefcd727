"""Slot layout of the packed arrays that the compiled kernel reads and writes.

The kernel works on flat float64 arrays; this module names every slot. It is the one
place where the meaning of an index is defined: ``config.pack`` fills the parameter
vector ``p`` by these names, the kernel reads it by these names, and ``logio`` names
the log's columns from ``COLUMNS``.
"""

from __future__ import annotations

# ---------------------------------------------------------------- parameter vector p
# Plant as simulated (after parametric uncertainty), SI units.
P_I = 0  # I: pendulum inertia about the pivot without the wheel's spin, kg m^2
P_I2 = 1  # i2: wheel inertia about its axis, kg m^2
P_M0 = 2  # m0 = m l + M L1, kg m
P_G = 3  # g, m/s^2
P_B_VISC = 4  # viscous wheel friction, N m s/rad
P_F_COUL = 5  # Coulomb wheel friction, N m
P_V_COUL = 6  # speed scale of the tanh that smooths Coulomb friction, rad/s
# Plant as the controller believes it (nominal model).
P_MI = 7
P_MI2 = 8
P_MM0 = 9
# Actuator.
P_TAU_MAX = 10  # torque limit, N m (inf: none)
P_MOTOR_ON = 11  # 1: DC-motor model driven by voltage
P_V_SUPPLY = 12  # supply voltage, V
P_KT = 13  # torque constant, N m/A
P_KE = 14  # back-EMF constant, V s/rad
P_R = 15  # winding resistance, ohm
# Sensors.
P_SENSOR_MODE = 16  # 0 ideal, 1 testbed
P_ENC_Q = 17  # encoder quantum on theta2, rad
P_INC_Q = 18  # inclinometer quantum on theta1, rad
P_INC_NOISE = 19  # inclinometer noise standard deviation, rad
P_VEL_TAU = 20  # time constant of the first-order filter on differentiated speeds, s
# Disturbances.
P_PUSH_T = 21  # start of the punctual push, s (inf: none)
P_PUSH_F = 22  # peak force, N
P_PUSH_DUR = 23  # duration, s
P_PUSH_SHAPE = 24  # 0 rectangle, 1 half-sine, 2 triangle
P_PUSH_H = 25  # impact height above the pivot, m
P_D_ON = 26  # scenario 3's D(z2, t) on (1) or off (0)
P_D_T0 = 27
P_D_T1 = 28
P_D_GAIN = 29  # scale of D, N m per unit of D
P_D_CHANNEL = 30  # 0: added to the wheel torque (matched), 1: on the pendulum joint
P_EXT_TORQUE = 31  # constant external torque on the pendulum joint, N m
# Simulation.
P_DT = 32  # control period, s
P_SUBSTEPS = 33  # RK4 substeps per control period
P_THETA1_LIMIT = 34  # |theta1| beyond this is divergence, rad
P_WHEEL_LIMIT = 35  # |theta2_dot| beyond this is divergence, rad/s
# Control.
P_CTRL = 36  # controller id (see controllers.CONTROLLER_IDS)
P_THETA = 37  # Theta of the change of control tau = Theta u + Upsilon, kg m^2
P_UPS = 38  # Upsilon = P_UPS sin(theta1), N m
P_ANTIWINDUP = 39  # 1: conditioned integration while the actuator saturates
P_CMD_VOLT = 40  # 1: the controller's output is the motor voltage (V), not a torque
P_M0G = 41  # m0 g of the simulated plant, N m (derived)
P_INV_I = 42  # 1 / I of the simulated plant (derived)
P_INV_I2 = 43  # 1 / i2 of the simulated plant (derived)
P_PERTURB_F = 44  # held horizontal force of a mouse perturbation (drag in 3D), N (0: none)
P_PERTURB_H = 45  # its point of application above the pivot along the body, m
P_C0 = 46  # first of the active controller's gains, in its schema's order
N_CTRL_SLOTS = 24
# The Class-I system (sim_core/systems/) the kernel simulates: 0 the IWIP (the slots above),
# else its index in sim_core.systems.SYSTEM_NAMES, read by sim_core/model/class_one.py.
P_SYSTEM = P_C0 + N_CTRL_SLOTS
N_SYS_SLOTS = 8  # room for a system module's pack() vector
P_SYS0 = P_SYSTEM + 1  # the simulated system's packed parameters
P_SYSM0 = P_SYS0 + N_SYS_SLOTS  # the controller's model's
P_SYSD0 = P_SYSM0 + N_SYS_SLOTS  # the design: sign(Phi), alpha1 (s), then the system's design constants
N_SYSD_SLOTS = 4
N_P = P_SYSD0 + N_SYSD_SLOTS

# ---------------------------------------------------------------- plant state x
X_TH1 = 0
X_TH1D = 1
X_TH2 = 2
X_TH2D = 3
N_X = 4

# ---------------------------------------------------------------- sensor state s
S_PREV_TH1 = 0  # previous measured theta1
S_PREV_TH2 = 1
S_VEL1 = 2  # filtered theta1 rate estimate
S_VEL2 = 3
S_STARTED = 4  # 0 until the first sample
N_S = 5

# ---------------------------------------------------------------- controller state c
N_C = 8

# ---------------------------------------------------------------- diagnostics d (per step)
D_SIGMA = 0
D_TH1D = 1  # theta1d of (26)
D_U = 2
D_K1 = 3
D_K2 = 4
D_W = 5
N_D = 6

# ---------------------------------------------------------------- log columns
COLUMNS: tuple[str, ...] = (
    "t",
    "theta1",
    "theta1_dot",
    "theta2",
    "theta2_dot",
    "tau",
    "u",
    "sigma",
    "k1",
    "k2",
    "w",
    "theta1d",
    "z1",
    "z2",
    "z3",
    "Theta",
    "Upsilon",
    "tau_cmd",
    "voltage",
    "saturated",
    "disturbance",
    "push_force",
    "d_matched",
    "theta1_meas",
    "theta1_dot_meas",
    "theta2_meas",
    "theta2_dot_meas",
    "z1_model",
    "u_cmd",
)
L = {name: i for i, name in enumerate(COLUMNS)}
L_T = 0
L_TH1 = 1
L_TH1D = 2
L_TH2 = 3
L_TH2D = 4
L_TAU = 5
L_U = 6
L_SIGMA = 7
L_K1 = 8
L_K2 = 9
L_W = 10
L_TH1REF = 11
L_Z1 = 12  # true momentum: the simulated plant's I and i2 on the true rates
L_Z2 = 13
L_Z3 = 14
L_THETA = 15
L_UPS = 16
L_TAU_CMD = 17  # commanded torque, N m, whatever the command type
L_VOLT = 18
L_SAT = 19
L_DIST = 20
L_PUSH = 21
L_DM = 22
L_M_TH1 = 23
L_M_TH1D = 24
L_M_TH2 = 25
L_M_TH2D = 26
L_Z1_MODEL = 27  # the controller's z1: the model's I and i2 on the measured rates
L_U_CMD = 28  # the controller's output in the command's unit (N m, or V under voltage command)
N_L = len(COLUMNS)

# ---------------------------------------------------------------- kernel status
STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_THETA1 = 2
STATUS_WHEEL = 3
