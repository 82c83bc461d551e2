"""The paper, in one place, in two kinds kept apart: its setups and its claims.

* **Setups** (:data:`SETUPS`) are what the paper says it computed from:
  initial states, inertias, the control's settings, the points it marks.
  They are inputs: the sweep scripts import them from here, so each is
  written once.
* **Claims** (:data:`CLAIMS`) are what it printed as results: states,
  eigenvalues, exponents, intervals, regimes. They are results to check,
  never inputs: nothing in helijax computes with them except the
  comparisons of the report and the tests.

The model's constants (Table 1) live in ``_model.py``.
"""

from __future__ import annotations

# --- setups: what the paper computed from ------------------------------------------

#: Sect. 3.2 (Fig. 3f): the start of the chaotic mode of Table 1, near E2.
CHAOS_Y0 = (-54.0, -0.7, 4.0, 2.0, 6.0)
#: Sect. 3.4: I_x = 0.29, I_y = 0.233, I_z = 0.236 from the origin (also Sect. 5's setting).
SEC34 = {"I_x": 0.29, "I_y": 0.233, "I_z": 0.236}
#: Sect. 4 (1): I_x = 0.29, I_y = 0.233, varying I_z.
SEC4_IZ_SWEEP = {"I_x": 0.29, "I_y": 0.233}
#: Sect. 4 (2): I_x = 0.29, I_z = 0.236, varying I_y.
SEC4_IY_SWEEP = {"I_x": 0.29, "I_z": 0.236}
#: Fig. 4b: the three starts (omega_x, omega_y), with omega_z, a, b at E1.
FIG4B_STARTS = ((35.0, 35.0), (-20.0, 0.0), (60.0, 0.0))
#: Fig. 6c/6d: the (I_y, I_z) map at I_x = 0.29.
FIG6_IX = 0.29
#: Fig. 6d: the four marked points (I_y, I_z).
FIG6D_POINTS = {"d1": (0.239, 0.238), "d2": (0.053, 0.1), "d3": (0.233, 0.254), "d4": (0.55, 0.5)}
#: Sect. 5: control u_lon = -k tanh(beta a) (Eq. 19), beta = 10, on at 200 s, k = 7 and 18.
CONTROL_BETA = 10.0
CONTROL_T_ON = 200.0
CONTROL_GAINS = (7.0, 18.0)

# --- claims: what the paper printed as results -------------------------------------

#: Sect. 3.2, Table 1 parameters, T_t = 4 N.
E1 = (-0.9401, 1.1036, -29.5451, -0.0892, 0.0584)
E1_DECIMALS = (4, 4, 4, 4, 4)
E1_EIGENVALUES = (-7.4085 + 11.8610j, -7.4085 - 11.8610j, -2.5928, -1.2951 + 0.7055j, -1.2951 - 0.7055j)
E2 = (-54.23505, -0.73977, 4.12451, 2.3882, 6.37712)
E2_DECIMALS = (5, 5, 5, 4, 5)
E2_EIGENVALUES = (0.5462 + 20.7413j, 0.5462 - 20.7413j, 12.0954, -4.4984 + 12.4373j, -4.4984 - 12.4373j)
L1_SINK = -1.2304  # from the origin (Sect. 3.2)
L1_CHAOS = 1.10866  # from CHAOS_Y0 (Sect. 3.2, Fig. 3f)

#: Fig. 4b: starts (omega_x, omega_y) with omega_z, a, b at E1, and the claimed outcome.
FIG4B = dict(zip(FIG4B_STARTS, ("sink", "sink", "chaotic")))

#: Sect. 3.4, from the origin at SEC34.
ONSET_TIME = 165.0  # "stay at zeros for about 165 s"
ONSET_TIME_FIG7 = 166.0  # Sect. 5: "when t = 166 s, chaos emerges"
L1_SEC34 = 3.992
FLAP_A_RANGE = (-14.0, 14.0)  # rad
FLAP_B_RANGE = (-8.0, 2.4)  # rad

#: Sect. 4 (1), SEC4_IZ_SWEEP.
IZ_CHAOS = (0.231, 0.245)
IZ_ZERO_L1 = (0.0014, 0.018)  # "L1 = 0: pseudo-periodic or periodic"
#: Sect. 4 (2), SEC4_IY_SWEEP.
IY_CHAOS = (0.01, 0.22)
IY_PERIODIC = (0.22, 0.236)  # "(0.22, 0.236]: pseudo-periodic or periodic"

#: Fig. 6d: (I_y, I_z) -> (regime, L1, L2) at I_x = FIG6_IX, for the points of FIG6D_POINTS.
FIG6D = {name: (point, *claim) for (name, point), claim in zip(FIG6D_POINTS.items(), (
    ("chaotic", 0.19, 0.0),
    ("quasi_periodic", 0.0, 0.0),
    ("periodic", 0.0, -0.18),
    ("sink", -0.41, -0.59),
))}

#: Sect. 5, Fig. 7.
CONTROL_K7 = "periodic"
CONTROL_K18 = "E3"
E3 = (-62.8409, -0.0513, -0.3039, -0.0308, 6.2964)
E3_DECIMALS = (4, 4, 4, 4, 4)

#: The setups by name: inputs of the sweep scripts.
SETUPS = {name: globals()[name] for name in (
    "CHAOS_Y0", "SEC34", "FIG4B_STARTS", "SEC4_IZ_SWEEP", "SEC4_IY_SWEEP", "FIG6_IX", "FIG6D_POINTS", "CONTROL_BETA",
    "CONTROL_T_ON", "CONTROL_GAINS")}
#: The claims by name: what the report checks, never an input.
CLAIMS = {name: value for name, value in dict(globals()).items()
          if name.isupper() and name not in SETUPS and name not in ("SETUPS", "CLAIMS")}
