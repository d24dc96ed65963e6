"""Index constants of the flat float64 vectors the numba physics kernel works on.

Why flat vectors: the RK4 step is a `numba.njit` function, and numba is fastest on plain
float64 arrays with compile-time integer indices. Four vectors exist:

- the state `x` (length `N_STATE`): what the integrator carries from step to step;
- the parameters `p` (length `N_PARAM`): built once from an `Airframe` plus environment and
  wind settings (`sim.physics.params.build_params`), read-only inside the kernel;
- the outputs `y` (length `N_OUT`): diagnostics written by one derivative evaluation
  (forces, currents, thrusts..., the first `N_DIAG` entries), used for the `VehicleState`
  snapshot, then the scratch of the four rotor lanes the derivative solves in lockstep;
- the view `v` (length `N_VIEW`): what sensors, HIL and the JSON face need after a step
  (state + outputs, `VehicleState`'s fields in its order), filled in place by the fast path
  (`VehicleModel.advance_fast(..., out=v)`, `VehicleModel.outputs_into(v)`).

A `VehicleModel` keeps x, its held command, p and the RK4 scratch as rows of one "model
memory" array (the `M_*` rows below), so a step is one numba call with few arguments.

All quantities SI; world NED, body FRD, quaternion (w, x, y, z) rotating FRD body -> NED world.
Numba freezes these integers into compiled (and cached) kernels: `sim.physics.kernel_cache`
hashes this file with the kernel sources and drops the cached kernels when it changes.
"""

from __future__ import annotations

# ---- state vector x ---------------------------------------------------------------------
X_POS = 0  # 0..2 position of the centre of mass, NED, m
X_VEL = 3  # 3..5 velocity, NED, m/s
X_QUAT = 6  # 6..9 attitude quaternion (w, x, y, z), FRD body -> NED world
X_OMEGA = 10  # 10..12 body rates p, q, r, FRD, rad/s
X_MOTOR_W = 13  # 13..16 rotor speeds (>= 0), rad/s, ArduCopter motor order
X_MOTOR_I = 17  # 17..20 motor winding currents, A (a state only when inductance > 0)
X_CHARGE = 21  # charge drawn from the battery since reset, A s (coulomb)
X_TIME = 22  # simulated time since reset, s
X_CONTACT = 23  # 1.0 while resting on / sliding along the ground, else 0.0 (set after a step)
X_TURB = 24  # 24..28 Dryden filter states: u, v (2 states), w (2 states), m/s
X_VRS = 29  # 29..32 per-rotor vortex-ring fluctuation (unit-variance AR(1) noise)
X_TURB_WIND = 33  # 33..35 Dryden turbulence velocity, NED m/s (held over each step)
N_STATE = 36
N_INTEGRATED = 22  # x[0:22] is integrated by RK4; the rest is updated once per step

# ---- noise vector (standard normal draws, one row per sub-step) --------------------------
NOISE_TURB = 0  # 0..2 white noise driving the Dryden u, v, w filters
NOISE_VRS = 3  # 3..6 white noise driving the per-rotor VRS fluctuation
N_NOISE = 7

# ---- output vector y ---------------------------------------------------------------------
Y_ACCEL_NED = 0  # 0..2 kinematic acceleration of the centre of mass, NED, m/s^2
Y_SPECIFIC_FORCE = 3  # 3..5 ideal accelerometer reading R^T (a - g), FRD, m/s^2
Y_THRUST = 6  # 6..9 rotor thrusts, N
Y_FORCE_FRD = 10  # 10..12 total external force without gravity, FRD, N
Y_MOMENT_FRD = 13  # 13..15 total moment about the centre of mass, FRD, N m
Y_BATT_V = 16  # battery terminal voltage, V
Y_BATT_I = 17  # battery current, A
Y_WIND_NED = 18  # 18..20 air velocity at the vehicle (steady + gust + turbulence), NED, m/s
Y_MOTOR_I = 21  # 21..24 motor winding currents, A
Y_INDUCED_V = 25  # 25..28 rotor induced velocities, m/s
Y_ROTOR_Q = 29  # 29..32 rotor aerodynamic torques, N m
Y_GROUND_N = 33  # normal force from the ground, N
N_DIAG = 34  # y[0:N_DIAG] are the diagnostics above; the rest is the rotor lanes' scratch
# rotor lanes (`sim.physics.rotor_lanes`): the four rotors are solved in lockstep, so each
# quantity below is 4 entries, rotor i at Y_L_* + i. Inputs written by the derivative:
Y_L_W = 34  # rotor speed, rad/s
Y_L_VX = 38  # hub velocity relative to the air, FRD, m/s
Y_L_VY = 42
Y_L_VZ = 46
Y_L_NOISE = 50  # VRS fluctuation (unit-variance state)
Y_L_GE_H = 54  # rotor disc height above the ground, m
# solver work (mode, iterate, bracket, per-rotor constants)
Y_L_MODE = 58
Y_L_IT = 62  # Newton iterate: v_i (climb) or V_h (descent), m/s
Y_L_INV = 66  # 1 / V_h iterate (descent), s/m
Y_L_LO = 70  # bracket, m/s
Y_L_HI = 74
Y_L_T0 = 78  # hover thrust at this speed, N
Y_L_VH0 = 82  # hover induced velocity at this speed, m/s
Y_L_VC = 86  # climb speed along the thrust axis, m/s
Y_L_VIP = 90  # in-plane air speed, m/s
Y_L_INV_W = 94  # 1 / rotor speed, s/rad
Y_L_VH = 98  # V_h of the solution when the solver knows it, else 0, m/s
# outputs (thrust, torque and v_i go to Y_THRUST, Y_ROTOR_Q, Y_INDUCED_V)
Y_L_HFX = 102  # hub force, FRD, N
Y_L_HFY = 106
Y_L_RMX = 110  # rolling moment magnitude k T v / w (sign: -spin, applied by the caller)
Y_L_RMY = 114
N_OUT = 118

# ---- parameter vector p ------------------------------------------------------------------
P_MASS = 0  # kg
P_IXX = 1  # kg m^2 (principal axes = body FRD axes)
P_IYY = 2
P_IZZ = 3
P_GRAVITY = 4  # m/s^2
P_RHO_REF = 5  # density at which b and d are quoted, kg/m^3
P_RHO = 6  # air density used when P_ISA == 0, kg/m^3
P_ISA = 7  # 1.0: ISA density from altitude (home AMSL - z), else constant P_RHO
P_HOME_ALT = 8  # home altitude above mean sea level, m
P_CDA = 9  # body drag coefficient x reference area C_d A, m^2
P_ROTOR_X = 10  # 10..13 rotor hub x (forward) from the CG, m
P_ROTOR_Y = 14  # 14..17 rotor hub y (right) from the CG, m
P_ROTOR_H = 18  # hub height above the CG (hub z = -h in FRD), m
P_SPIN = 19  # 19..22 +1 CCW seen from above (reaction yaws the body right), -1 CW
P_B = 23  # thrust coefficient b, N s^2 (T = b w^2 in hover, still air)
P_D = 24  # torque coefficient d, N m s^2 (Q = d w^2 in hover, still air)
P_RADIUS = 25  # rotor radius, m
P_AREA = 26  # rotor disc area, m^2
P_JR = 27  # rotor + motor bell inertia about the spin axis, kg m^2
P_THETA = 28  # blade-element collective parameter theta_eff (rad): T ~ (theta - lambda)
P_HUB_DRAG = 29  # hub force H = -k T v_inplane, s/m
P_ROLL_MOM = 30  # rotor rolling moment R_m = -s k T v_inplane / w, dimensionless k
P_VRS_LOSS = 31  # mean thrust loss at the centre of the vortex-ring state, fraction
P_VRS_NOISE = 32  # thrust fluctuation std at the centre of the vortex-ring state, fraction
P_VRS_TAU = 33  # correlation time of the VRS fluctuation, s
P_INFLOW = 34  # 1.0: momentum/blade-element inflow model; 0.0: T = b w^2, Q = d w^2
P_MOTOR_MODEL = 35  # 0.0 DC motor (eq. 10-11), 1.0 first-order lag
P_KE = 36  # back-EMF = torque constant K_e = K_q, V s/rad
P_RM = 37  # winding resistance, ohm
P_LM = 38  # winding inductance, H (0: current algebraic)
P_FRICTION = 39  # viscous friction, N m s/rad
P_TAU_UP = 40  # first-order model time constant when speeding up, s
P_TAU_DOWN = 41  # first-order model time constant when slowing down, s
P_WMAX = 42  # first-order model rotor speed at command 1, rad/s
P_CELLS = 43  # series cell count
P_CAPACITY = 44  # capacity, A s (inf: never discharges)
P_RINT = 45  # pack internal resistance, ohm
P_I_AVIONICS = 46  # constant avionics current, A
P_OCV_N = 47  # number of points of the open-circuit-voltage curve (<= OCV_MAX)
P_OCV_SOC = 48  # 48..63 state of charge of each point, ascending
P_OCV_V = 64  # 64..79 open-circuit voltage per cell at each point, V
OCV_MAX = 16
P_GROUND = 80  # 1.0: ground plane at NED z = 0 exists
P_GROUND_MU = 81  # Coulomb friction coefficient on the ground
P_GEAR_H = 82  # rotor disc height above the ground when landed, m
P_GE = 83  # 1.0: Cheeseman-Bennett ground effect on
P_GE_MAX = 84  # cap on the ground-effect thrust gain
P_WIND = 85  # 85..87 steady wind, NED, m/s (air velocity, "blowing towards")
P_TURB_ON = 88  # 1.0: Dryden turbulence on
P_TURB_W20 = 89  # MIL-F-8785C wind speed at 20 ft (6.1 m), m/s
P_TURB_SIGMA = 90  # override of sigma_u = sigma_v (m/s) when > 0
P_TURB_SIGMA_W = 91  # override of sigma_w (m/s) when > 0
P_TURB_L = 92  # override of L_u = L_v (m) when > 0
P_TURB_L_W = 93  # override of L_w (m) when > 0
P_DIST_F = 94  # 94..96 disturbance force W, FRD, N
P_DIST_M = 97  # 97..99 disturbance torque W, FRD, N m
P_RIG_AXIS = 100  # -1 free flight; 0 roll, 1 pitch, 2 yaw test rig
P_RIG_POS = 101  # 101..103 pinned CG position on the rig, NED, m
P_V_EPS = 104  # regularisation speed of Coulomb ground friction, m/s
P_R_EPS = 105  # regularisation yaw rate of Coulomb ground friction, rad/s
P_GUST_N = 106  # number of 1-cosine gusts (<= GUST_MAX)
P_GUST = 107  # GUST_MAX blocks of 5: start_s, duration_s, peak north, east, down (m/s)
GUST_MAX = 8
GUST_STRIDE = 5
# reciprocals of the constants the derivative divides by (filled by `build_params`), so each
# evaluation multiplies instead of dividing
P_INV_MASS = P_GUST + GUST_MAX * GUST_STRIDE  # 1 / mass, 1/kg
P_INV_IXX = P_INV_MASS + 1  # 1 / Ixx, 1/(kg m^2)
P_INV_IYY = P_INV_MASS + 2
P_INV_IZZ = P_INV_MASS + 3
P_INV_JR = P_INV_MASS + 4  # 1 / J_r (rotor + bell inertia), 1/(kg m^2)
P_INV_RM = P_INV_MASS + 5  # 1 / winding resistance, 1/ohm
N_PARAM = P_INV_MASS + 6  # 153

# ---- view vector v (the fast path's accessor; mirrors VehicleState field by field) ------
V_TIME = 0  # simulated time since reset, s
V_POS = 1  # 1..3 position, NED, m
V_VEL = 4  # 4..6 velocity, NED, m/s
V_QUAT = 7  # 7..10 attitude quaternion (w, x, y, z), FRD body -> NED world
V_OMEGA = 11  # 11..13 body rates, FRD, rad/s
V_ACCEL_NED = 14  # 14..16 kinematic acceleration of the centre of mass, NED, m/s^2
V_SPECIFIC_FORCE = 17  # 17..19 ideal accelerometer reading R^T (a - g), FRD, m/s^2
V_MOTOR_W = 20  # 20..23 rotor speeds, rad/s, ArduCopter motor order
V_MOTOR_I = 24  # 24..27 motor winding currents, A
V_THRUST = 28  # 28..31 rotor thrusts, N
V_FORCE_FRD = 32  # 32..34 total external force without gravity, FRD, N
V_MOMENT_FRD = 35  # 35..37 total moment about the centre of mass, FRD, N m
V_BATT_V = 38  # battery terminal voltage, V
V_BATT_I = 39  # battery current, A
V_BATT_SOC = 40  # battery state of charge, 0..1
V_WIND_NED = 41  # 41..43 air velocity at the vehicle, NED, m/s
V_ON_GROUND = 44  # 1.0 while resting on / sliding along the ground, else 0.0
N_VIEW = 45

# ---- model memory: one C-contiguous (M_ROWS, M_COLS) float64 array per VehicleModel ---------
# Why: the lockstep kernel is called 400 times a second per vehicle, and numba's dispatch costs
# ~70 ns per array argument; one array holding the state, command, parameters and scratch
# (rows are C-contiguous vectors inside the kernel) plus the noise block and the view is the
# whole call. Row M_HDR holds the call settings written when the step duration changes.
M_HDR = 0  # header row: M_N_STEPS, M_DT, M_ROW, M_FRESH
M_N_STEPS = 0  # RK4 sub-steps per call
M_DT = 1  # sub-step length, s
M_ROW = 2  # next unused row of the shared noise block
M_FRESH = 3  # 1.0: the noise argument is a fresh (n_steps, N_NOISE) array, used from row 0
M_X = 1  # row: state vector x (first N_STATE entries)
M_U = 2  # row: the held, clipped ESC commands (first 4 entries)
M_P = 3  # row: parameter vector p (first N_PARAM entries)
M_WORK = 4  # rows 4..9: RK4 scratch k1, k2, k3, k4, stage state, outputs y
M_ROWS = M_WORK + 6
M_COLS = max(N_STATE, N_OUT, N_PARAM)
