"""The jump kernel's interface without numba: the layout of its input, output and recording rows, its
status codes and the defaults of a point, so that a sweep can read a grid, call the compiled kernel and
write its results without importing numba.

The compiled code reads N_OUT, N_REC, TICK_S and the status codes as frozen globals. numba's cache
knows kernel.py only, so kernel.py records this file's SHA-256 (kernel.LAYOUT_SHA256, checked by
tests/test_sim_compiled.py): an edit here goes with an edit of kernel.py.
"""

from __future__ import annotations

DEFAULT_V0_M_PER_S = -1.0
DEFAULT_DT_S = 1e-6
DEFAULT_T_MAX_S = 0.9
# The controller's tick; a point's time step may not exceed it.
TICK_S = 0.001

# Status codes of a jump (see model.STATUS_NAMES).
OK = 0
SINGULAR_LEG = 1
NO_LIFTOFF = 2
NO_TOUCHDOWN = 3
INVALID_POINT = 4

# Layout of one input row and one output row of the batch kernels.
IN_FIELDS = ("foot_radius_m", "extension_stiffness_n_per_m", "ad_coefficient_kg_per_s",
             "kg_scale", "bg_scale", "v0_m_per_s", "dt_s", "t_max_s")
OUT_FIELDS = ("status", "joules", "heat_j", "mechanical_j", "ground_spring_j", "ground_dissipation_j",
              "apex_m", "max_depth_m", "stance_s", "n_samples", "flight_start_s")
N_OUT = len(OUT_FIELDS)

# Columns of a recorded trajectory row.
REC_FIELDS = ("t_s", "flight", "x_b_m", "x_f_m", "v_b_m_per_s", "v_f_m_per_s", "leg_force_n",
              "ground_force_n", "ground_power_w", "extension", "k_n_per_m", "d_kg_per_s")
N_REC = len(REC_FIELDS)
