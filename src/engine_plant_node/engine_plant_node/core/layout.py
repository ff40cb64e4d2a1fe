"""Index layout of the packed state, input and output vectors (shared by the numba kernels and the wrappers)."""
from .packing import PIDX

# packed parameters (module-level ints are compile-time constants for numba)
globals().update({"P_" + k.upper(): v for k, v in PIDX.items()})

# state vector (one engine)
S_OMEGA = 0        # crank speed [rad/s]
S_PMAN = 1         # manifold pressure [Pa]
S_FILM = 2         # wall-film fuel mass [kg]
S_LAMLAG = 3       # lambda sensor first-order lag state (unsaturated) [-]
S_TIME = 4         # simulated time [s]
S_GOV = 5          # idle governor integrator (IAC opening) [-]
S_PROTECT = 6      # engine-protection overspeed cut latch (0/1)
S_STALL = 7        # stalled latch (0/1)
S_INT_TH = 8       # integral of throttle+bypass air flow [kg]
S_INT_PORT = 9     # integral of port air flow [kg]
S_INT_INJ = 10     # integral of injected fuel [kg]
S_INT_CYL = 11     # integral of cylinder fuel [kg]
S_WORK = 12        # integral of brake power at the flywheel [J]
S_STEPS = 13       # physics steps taken
N_STATE = 14

# delay-buffer channels
B_TIDEAL = 0       # ideal indicated torque, Eq 3.33 [N m]
B_ISA = 1          # spark influence, Eq 3.34 [-]
B_IAF = 2          # air/fuel influence, Eq 3.39 [-]
B_LAMBDA = 3       # in-cylinder lambda [-]
B_TFP = 4          # friction + pumping torque, Eq 3.40 [N m]
N_CHAN = 5

# input vector
U_THROTTLE = 0     # [deg]
U_FUEL = 1         # injected fuel command [kg/s]
U_MODE = 2         # 0 torque, 1 speed, 2 vehicle
U_LOAD = 3         # load torque [N m]
U_SPEED_SP = 4     # speed set point (speed mode) [rad/s]
U_JEXTRA = 5       # reflected inertia (vehicle mode) [kg m^2]
U_CLUTCH = 6       # 1 closed, 0 open (vehicle mode)
U_SPARK = 7        # spark advance [deg BTDC] (used when U_SPARK_MBT == 0)
U_SPARK_MBT = 8    # 1: spark at MBT
# fault injection (faults.py), appended so that no index above moves; 0 = no fault (bit-exact without)
U_INJ_CLOG = 9     # injector clog: delivered fuel = (1 - clog) x command [-]
U_AIR_LEAK = 10    # unmetered air leak into the manifold: effective orifice area C_d A [m^2]
N_INPUT = 11

# output vector
O_OMEGA = 0
O_PMAN = 1
O_MDOT_TH = 2
O_MDOT_PORT = 3
O_MDOT_INJ = 4     # fuel actually injected (after the protection cut / stall) [kg/s]
O_MDOT_CYL = 5
O_FILM = 6
O_MAC = 7          # air charge per cylinder per cycle [kg]
O_TBRAKE = 8
O_TIND = 9
O_TFRIC = 10
O_TLOAD = 11
O_SPARK = 12       # applied spark advance [deg BTDC]
O_LAMCYL = 13
O_AFRCYL = 14
O_LAMSENS = 15
O_FLAGS = 16
O_THROTTLE = 17    # applied (clamped) throttle [deg]
O_FUEL_CMD = 18    # fuel command after clamping, before the protection cut / stall [kg/s]
O_TIME = 19
O_MDOT_MISFIRE = 20   # fuel entering the cylinders that does not burn (misfire, stall) -> exhaust as HC [kg/s]
N_OUTPUT = 21

FLAG_IDLE_FLOOR = 1
FLAG_FUEL_CUT = 2       # observed: the engine ran (not stalled) on a zero fuel command (the ECU cut the fuel)
FLAG_REV_LIMIT = 4      # the plant's engine-protection overspeed cut is active (far above the ECU's limiter)
FLAG_STALL = 8
FLAG_WATCHDOG = 16      # set by the node, never by the core
FLAG_CHOKED = 32
FLAG_INPUT_CLAMPED = 64
FLAG_SENSOR_SATURATED = 128
FLAG_MISFIRE = 256      # cylinder fuel beyond the flammability limits (or stalled): no torque, fuel to exhaust
