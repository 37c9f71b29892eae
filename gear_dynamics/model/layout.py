"""The packed layouts the kernels read and write: parameters, clock, state, trace, stats.

One owner for every index: the parameter vector ``P_*`` (of :class:`PackedModel`), the clock
``C_*``, the state ``N_STATE`` / ``Y_*``, a trace's columns ``T_*``, the stats ``S_*`` and the
stepping work array ``W_*``.
"""

from __future__ import annotations

# Indices into the packed parameter vector p.
P_ZETA = 0      # 0..5: zeta_1x, zeta_1y, zeta_1z, zeta_2x, zeta_2y, zeta_2z
P_K = 6         # 6..11: k_1x ... k_2z
P_ZETA_1H = 12
P_ZETA_2H = 13
P_K_1H = 14
P_K_2H = 15
P_ZETA_H = 16
P_A1 = 17
P_A2 = 18
P_A3 = 19
P_B = 20
P_F_1M = 21
P_K_HM1 = 22
P_K_HM2 = 23
P_OMEGA_T = 24
N_PARAMS = 25

# Clock vector layout.
C_TAU = 0
C_PHASE = 1
C_OMEGA = 2
C_REGION = 3

# State vector y: the 7 coordinates (x1, y1, z1, x2, y2, z2, lambda), then their rates.
N_STATE = 14
Y_LAMBDA = 6
Y_LAMBDA_DOT = 13

# Columns of a recorded trace: tau, phase, the 14 states, the mesh load P = g(lambda) f(lambda),
# then the refined min and max of lambda since the previous recorded row.
T_TAU = 0
T_PHASE = 1
T_STATE = 2                       # first of the 14 state columns
T_LAMBDA = T_STATE + Y_LAMBDA
T_LAMBDA_DOT = T_STATE + Y_LAMBDA_DOT
T_LOAD = 16
T_MIN = 17
T_MAX = 18
TRACE_COLS = 19

# The packed model every kernel reads: the tuple (p, kh1, kh2, te, rip, flt) of
# PackedModel.arrays, the tooth faults flt last (tooth_kernels),
# scalars laid out as the P_* indices and (n, 2) harmonic rows (A cos psi, A sin psi) of the
# drive / coast flank stiffness, the static TE and the torque ripple.

# Stats vector: lambda min, max, sum, sample count, flank switches.
S_MIN = 0
S_MAX = 1
S_SUM = 2
S_COUNT = 3
S_SWITCHES = 4
N_STATS = 5


#: Rows of the stepping work array: stages, the stage state (4), the result (5), and row 9,
#: whose first entry keeps lambda'' at the step's start (the first stage's, for the quintic
#: extreme refinement).
W_ROWS = 10
W_START = 9
#: Row 9 from entry 1: the last RK4 step's inputs at its three stage times, (g, shift,
#: cos phi, sin phi) each, which the tangents' step of the same sub-step reads instead of
#: evaluating them again.
W_STAGE_INPUTS = 1
