"""The paper's printed quantitative claims, verbatim, in one place.

These are results to check, never inputs: nothing in helijax computes with
them except the comparisons of the report and the tests. The model's
constants (Table 1) live in ``_model.py``.
"""

from __future__ import annotations

#: Sect. 3.2, Table 1 parameters, T_t = 4 N.
E1 = (-0.9401, 1.1036, -29.5451, -0.0892, 0.0584)
E1_DECIMALS = (4, 4, 4, 4, 4)
E1_EIGENVALUES = (-7.4085 + 11.8610j, -7.4085 - 11.8610j, -2.5928, -1.2951 + 0.7055j, -1.2951 - 0.7055j)
E2 = (-54.23505, -0.73977, 4.12451, 2.3882, 6.37712)
E2_DECIMALS = (5, 5, 5, 4, 5)
E2_EIGENVALUES = (0.5462 + 20.7413j, 0.5462 - 20.7413j, 12.0954, -4.4984 + 12.4373j, -4.4984 - 12.4373j)
L1_SINK = -1.2304  # from the origin (Sect. 3.2)
L1_CHAOS = 1.10866  # from [-54, -0.7, 4, 2, 6] (Sect. 3.2, Fig. 3f)
CHAOS_Y0 = (-54.0, -0.7, 4.0, 2.0, 6.0)

#: Fig. 4b: starts (omega_x, omega_y) with omega_z, a, b at E1, and the claimed outcome.
FIG4B = {(35.0, 35.0): "sink", (-20.0, 0.0): "sink", (60.0, 0.0): "chaotic"}

#: Sect. 3.4: I_x = 0.29, I_y = 0.233, I_z = 0.236 from the origin.
SEC34 = {"I_x": 0.29, "I_y": 0.233, "I_z": 0.236}
ONSET_TIME = 165.0  # "stay at zeros for about 165 s"
ONSET_TIME_FIG7 = 166.0  # Sect. 5: "when t = 166 s, chaos emerges"
L1_SEC34 = 3.992
FLAP_A_RANGE = (-14.0, 14.0)  # rad
FLAP_B_RANGE = (-8.0, 2.4)  # rad

#: Sect. 4 (1): I_x = 0.29, I_y = 0.233, varying I_z.
IZ_CHAOS = (0.231, 0.245)
IZ_ZERO_L1 = (0.0014, 0.018)  # "L1 = 0: pseudo-periodic or periodic"
#: Sect. 4 (2): I_x = 0.29, I_z = 0.236, varying I_y.
IY_CHAOS = (0.01, 0.22)
IY_PERIODIC = (0.22, 0.236)  # "(0.22, 0.236]: pseudo-periodic or periodic"

#: Fig. 6d: (I_y, I_z) -> (regime, L1, L2) at I_x = 0.29.
FIG6D = {
    "d1": ((0.239, 0.238), "chaotic", 0.19, 0.0),
    "d2": ((0.053, 0.1), "quasi_periodic", 0.0, 0.0),
    "d3": ((0.233, 0.254), "periodic", 0.0, -0.18),
    "d4": ((0.55, 0.5), "sink", -0.41, -0.59),
}

#: Sect. 5: control u_lon = -k tanh(beta a), beta = 10, on at 200 s.
CONTROL_BETA = 10.0
CONTROL_T_ON = 200.0
CONTROL_K7 = "periodic"
CONTROL_K18 = "E3"
E3 = (-62.8409, -0.0513, -0.3039, -0.0308, 6.2964)
E3_DECIMALS = (4, 4, 4, 4, 4)
