"""What a sweep computes: its axes over parameters and initial states, its outputs, its Lyapunov settings.
"""

from __future__ import annotations


import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import jax
import numpy as np

from .ensemble import Ensemble
from .._engine import BACKENDS, DTYPES, resolve_backend
from .._lyapunov import Benettin, check_k
from .._model import did_you_mean, parse_state
from .._system import HELICOPTER_KEY, Model, resolve_model
from .._analysis.regimes import MIN_K
from .._errors import SweepError

#: Outputs a sweep can store per point.
OUTPUTS = ("lyapunov", "regime", "final_state", "max_abs", "omega_growth", "kaplan_yorke", "status", "equilibrium",
           "dt", "exit")
#: Outputs of the evidence window (``helijax._analysis.evidence``): asking for any of them
#: runs it, and ``regime`` is then decided with the evidence (``refine_regime``).
EVIDENCE_OUTPUTS = ("frequency", "regime_evidence", "converging", "t_measure_used")
#: The Floquet output (``helijax._bifurcation.floquet``): a cycle searched for at the end of every orbit the
#: exponents and evidence call periodic, quasi-periodic or undetermined, its period and multipliers stored,
#: and ``regime`` re-decided by them (the exponents' own label is kept in ``regime_exponents``). Needs the
#: evidence outputs: its rule keeps ``quasi_periodic`` only where the evidence shows two base frequencies.
#: Not in the default: per examined point it costs several map points (docs, regime rules), so a map full of
#: cycles would pay several times its own cost; ask for it with ``outputs=DEFAULT_OUTPUTS + ("floquet",)``.
FLOQUET_OUTPUTS = ("floquet",)
#: What a sweep stores unless told otherwise (``outputs=None`` or ``"all"``): the best answer, the
#: regimes decided with the evidence where the exponents say periodic, quasi-periodic or chaotic
#: (its cost: 8 % of the Fig. 6c map, README). ``outputs=OUTPUTS`` skips the evidence.
DEFAULT_OUTPUTS = OUTPUTS + EVIDENCE_OUTPUTS
#: Every output a spec may ask for.
ALL_OUTPUTS = OUTPUTS + EVIDENCE_OUTPUTS + FLOQUET_OUTPUTS
#: Points per device in one tile (XLA): 256-1024 lanes per device keep the working set in L2.
LANES_PER_DEVICE = 256
#: Lanes per core in one tile (native backend, whose working set is W lane slots whatever
#: the tile). Large, because a tile is run level by level: its refinement reruns (a few %
#: of its lanes, at 4x and 16x the steps) fill the W slots only in a large tile; in tiles
#: of 512 lanes the 200 x 200 Fig. 6c map's reruns cost 1.75x what they cost in one batch
#: (benchmarks/map_fig6c.py, README "Performance").
NATIVE_LANES_PER_CORE = 2048


@dataclasses.dataclass(frozen=True)
class Axis:
    """One swept coordinate: a model parameter (e.g. ``I_y``) or a state component (e.g. ``omega_x``).

    Arguments:
        name: a parameter or a state component of the sweep's model (checked by the :class:`SweepSpec`).
        values: the values, strictly monotonic (see :meth:`linspace`, :meth:`zoomed`, :meth:`of`).
    """

    name: str
    values: tuple[float, ...]

    @classmethod
    def linspace(cls, name: str, start: float, stop: float, num: int) -> Axis:
        if not isinstance(num, (int, np.integer)) or num < 1:
            raise SweepError(f"axis {name!r}: num must be a positive integer, got {num!r}")
        for label, v in (("start", start), ("stop", stop)):
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise SweepError(f"axis {name!r}: {label} must be a finite number, got {v!r}")
        if num > 1 and start == stop:
            raise SweepError(f"axis {name!r}: empty range, start == stop == {start}")
        return cls(name, tuple(float(x) for x in np.linspace(start, stop, int(num))))

    @classmethod
    def zoomed(cls, name: str, start: float, stop: float, num: int, zoom: tuple[float, float],
               zoom_num: int) -> Axis:
        """A linspace plus a denser linspace over ``zoom``, merged: a coarse axis that resolves a narrow window."""
        coarse = cls.linspace(name, start, stop, num).values
        fine = cls.linspace(name, zoom[0], zoom[1], zoom_num).values
        return cls(name, tuple(float(x) for x in np.unique(np.round(np.concatenate([coarse, fine]), 12))))

    @classmethod
    def of(cls, name: str, values: Sequence[float]) -> Axis:
        return cls(name, tuple(float(x) for x in np.asarray(values, dtype=float).ravel()))

    def validate(self, model: Model) -> str:
        """Its kind in ``model`` ("param" or "state"), every value checked: one-line errors."""
        kind = model.axis_kind(self.name)
        v = np.asarray(self.values, dtype=float)
        if v.size == 0:
            raise SweepError(f"axis {self.name!r}: empty range")
        if not np.all(np.isfinite(v)):
            raise SweepError(f"axis {self.name!r}: values must be finite, got {v[~np.isfinite(v)][:3].tolist()}")
        d = np.diff(v)
        if v.size > 1 and not (np.all(d > 0) or np.all(d < 0)):
            raise SweepError(f"axis {self.name!r}: values must be strictly monotonic")
        return kind


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A declarative sweep of a model: 1-3 axes over parameters/state, fixed overrides, settings, outputs.

    ``model`` is the vector field with its named states and parameters (a
    :class:`helijax.Model` or its import path; default: the helicopter of
    Eq. 12, ``helijax.models:helicopter``). ``params`` are fixed overrides of
    the model's parameters (for the helicopter, :class:`HeliParams` by their
    paper names); ``y0`` is the base initial state, whose swept components each
    axis over a state component replaces. Integration settings are those of
    :class:`Benettin`; ``k`` exponents per point (>= 2 for regimes).

    Arguments:
        name: the sweep's name (file attribute, progress bar).
        axes: 1 to 3 :class:`Axis`.
        params: fixed overrides of the model's parameters.
        y0: the base initial state (default: the origin).
        k: exponents per point (2..n; default: all n).
        dt, t_transient, t_measure, t_renorm, n_blocks: the Lyapunov settings (:class:`Benettin`).
        outputs: which outputs to store (default ``DEFAULT_OUTPUTS``: ``OUTPUTS`` and ``EVIDENCE_OUTPUTS``).
        tile_size: lanes (points x members) per tile (default: balanced, 256 lanes per device
            with XLA, 2048 per core native).
        description: stored in the file.
        equilibria: known equilibria, label -> state; the ``equilibrium`` output says which one each orbit
            converged to (-1: none), e.g. ``{"E1": E1}`` for a basin map.
        refine: diverged points (RK4 unstable at dt) are recomputed at dt/4, dt/16, ... up to this many
            times; the ``dt`` output records the step used.
        backend: ``"auto"`` (native on a CPU where numba is installed, else XLA), ``"native"`` or ``"xla"``.
        dtype: ``"float64"`` or ``"float32"``.
        early_exit: stop points that converged to a sink or run away early (native backend; the ``exit``
            output says which did); False: every point runs the full time.
        round_times: round dt-incommensurate times to whole steps and blocks; None (default): where needed,
            False: refuse such times. ``time_note`` then says what was rounded.
        evidence_observable: the evidence window's observable, a state component's name (default: the
            model's).
        evidence_budget: the evidence window's length in windows of ``t_measure`` (>= 1).
        ensemble: M initial states per grid point (:class:`~helijax.Ensemble`); None: one orbit per point.
        model: the vector field (:class:`helijax.Model`, or ``"module:attribute"``); None: the helicopter.
        adaptive: a :class:`~helijax.Refinement` or :class:`~helijax.Sequential`; None: every lane computed.
        time_note: set by the spec itself: what the rounding of the times changed (stored in the config).
    """

    name: str
    axes: tuple[Axis, ...]
    params: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    y0: tuple[float, ...] | None = None
    k: int | None = None
    dt: float = Benettin.dt
    t_transient: float = Benettin.t_transient
    t_measure: float = Benettin.t_measure
    t_renorm: float = Benettin.t_renorm
    n_blocks: int = Benettin.n_blocks
    outputs: tuple[str, ...] | str | None = None
    tile_size: int | None = None
    description: str = ""
    #: Known equilibria, label -> state: the ``equilibrium`` output says which one
    #: each orbit converged to (-1: none), e.g. ``{"E1": E1}`` for a basin map.
    equilibria: Mapping[str, tuple[float, ...]] = dataclasses.field(default_factory=dict)
    #: Diverged points (RK4 unstable at dt, e.g. at small inertias) are
    #: recomputed at dt/4, dt/16, ... up to ``refine`` times; ``dt`` records the step used.
    refine: int = 2
    #: "auto" (native on CPU where numba is installed, else XLA), "native" or "xla"; see ``helijax._engine``.
    backend: str = "auto"
    #: "float64" or "float32" (faster on GPUs; see the README for where it differs).
    dtype: str = "float64"
    #: Stop points that converged to a sink or run away early (native backend);
    #: the ``exit`` output says which did. Off: every point runs the full time.
    early_exit: bool = True
    #: Round dt-incommensurate times to whole steps / blocks (``Benettin.from_times``); the
    #: spec then holds the rounded times, and ``time_note`` (stored in the file's config) says
    #: what was rounded. None (default): round where needed; False: refuse such times.
    round_times: bool | None = None
    #: The evidence window's observable (a state component's name) and budget
    #: (windows of t_measure, >= 1); used where an EVIDENCE_OUTPUTS output is asked for.
    evidence_observable: str | None = None
    evidence_budget: float = 4.0
    #: M initial states per grid point (:class:`~helijax.Ensemble`): every
    #: per-point output gains a ``member`` dimension after the grid axes, and the
    #: file gets per-point regime fractions with Wilson bounds. None: one orbit per point.
    ensemble: Ensemble | None = None
    #: The vector field and its names (:class:`helijax.Model`, or ``"module:attribute"``);
    #: None: the helicopter. Stored in the file's config by its import path, so that Dask
    #: workers, resumed runs and the explorer rebuild it (no pickles).
    model: Model | str | None = None
    #: How the sweep saves work (issue 27): a :class:`~helijax.Refinement` (a 1-D or 2-D map refined
    #: only where neighbouring points differ) or a :class:`~helijax.Sequential` (an ensemble's members
    #: in rounds until each cell's verdict is known). None (the default): every lane is computed, and
    #: the file and its config are exactly as without the option.
    adaptive: Any = None
    #: What the rounding of the times changed (set by the spec itself; kept by ``dataclasses.replace``).
    time_note: str = dataclasses.field(default="", compare=False)

    @property
    def uses_evidence(self) -> bool:
        return any(o in EVIDENCE_OUTPUTS for o in self.outputs)

    @property
    def uses_floquet(self) -> bool:
        return "floquet" in self.outputs

    def evidence_spec(self):
        """The :class:`~helijax._analysis.evidence.EvidenceSpec` of this sweep."""
        from .._analysis.evidence import EvidenceSpec, observable_index

        return EvidenceSpec(observable=observable_index(self.evidence_observable, self.model.state_names),
                            budget=self.evidence_budget)

    def __post_init__(self):
        object.__setattr__(self, "model", resolve_model(self.model))
        model = self.model
        if self.y0 is None:
            object.__setattr__(self, "y0", (0.0,) * model.n)
        if self.k is None:
            object.__setattr__(self, "k", min(5, model.n) if model.n >= 2 else model.n)
        if self.evidence_observable is None:
            object.__setattr__(self, "evidence_observable", model.default_observable)
        if isinstance(self.ensemble, Mapping):  # from plain data (Dask workers)
            object.__setattr__(self, "ensemble", Ensemble.from_dict(dict(self.ensemble)))
        if self.ensemble is not None and not isinstance(self.ensemble, Ensemble):
            raise SweepError(f"ensemble must be a helijax.Ensemble or None, got {type(self.ensemble).__name__}")
        if self.ensemble is not None:
            object.__setattr__(self, "ensemble", self.ensemble.bound(model.state_names))
        if self.round_times is True or self.round_times is None:
            try:
                b = Benettin.from_times(self.dt, self.t_transient, self.t_measure, self.t_renorm, self.n_blocks,
                                        round_times=True)
            except ValueError as exc:
                raise SweepError(str(exc)) from None
            for name in ("t_transient", "t_measure", "t_renorm"):
                object.__setattr__(self, name, getattr(b, name))
            if b.note:  # a rebuilt spec (dataclasses.replace, a Dask worker) holds whole times: keep the first note
                object.__setattr__(self, "time_note", b.note)
                object.__setattr__(self, "round_times", True)
        elif self.round_times is not False:
            raise SweepError(f"round_times must be True, False or None, got {self.round_times!r}")
        object.__setattr__(self, "axes", tuple(self.axes))
        # None / "all": the default set; a file written before the default carried the evidence resumes as it was.
        object.__setattr__(self, "_default_outputs", self.outputs is None or self.outputs == "all"
                           or (not isinstance(self.outputs, str) and tuple(self.outputs) == DEFAULT_OUTPUTS))
        if self._default_outputs:
            object.__setattr__(self, "outputs", DEFAULT_OUTPUTS)
        elif isinstance(self.outputs, str):
            raise SweepError(f"outputs must be a sequence of output names or 'all', got {self.outputs!r}")
        object.__setattr__(self, "outputs", tuple(self.outputs))
        object.__setattr__(self, "params", dict(self.params))
        try:
            object.__setattr__(self, "equilibria", {str(k): tuple(parse_state(v, f"equilibrium {k!r}", model.n).tolist())
                                                    for k, v in dict(self.equilibria).items()})
        except ValueError as exc:
            raise SweepError(str(exc)) from None
        if len(self.equilibria) > 100:
            raise SweepError("at most 100 known equilibria")
        if not 1 <= len(self.axes) <= 3:
            raise SweepError(f"a sweep has 1 to 3 axes, got {len(self.axes)}")
        names = [a.name for a in self.axes]
        if len(set(names)) != len(names):
            raise SweepError(f"duplicate axis names: {names}")
        kinds = {a.name: a.validate(model) for a in self.axes}
        object.__setattr__(self, "_kinds", kinds)
        for a in self.axes:
            if a.name in self.params:
                raise SweepError(f"axis {a.name!r} is also a fixed parameter; drop one")
        if "member" in names:
            raise SweepError("'member' is the ensemble's dimension, not an axis name")
        if self.ensemble is not None:
            self.ensemble.resolved_components(names, model.state_names)  # an ensemble on a swept component: refused here
        every = ALL_OUTPUTS
        bad = [o for o in self.outputs if o not in every]
        if bad:
            raise SweepError(f"unknown output {bad[0]!r}{did_you_mean(bad[0], every)}; choose from {every}")
        if self.uses_floquet and not self.uses_evidence:
            raise SweepError("output 'floquet' needs the evidence outputs (its rule keeps quasi_periodic only where "
                             f"the evidence shows two base frequencies): add {EVIDENCE_OUTPUTS}")
        if self.uses_evidence:
            try:
                self.evidence_spec()
            except ValueError as exc:
                raise SweepError(str(exc)) from None
        try:
            object.__setattr__(self, "y0", tuple(parse_state(self.y0, "y0", model.n).tolist()))
            if not (isinstance(self.refine, int) and 0 <= self.refine <= 4):
                raise SweepError(f"refine must be an integer in 0..4, got {self.refine!r}")
            for level in range(self.refine + 1):
                self.benettin(level)  # validates dt (and each refined dt), times, blocks
            swept = {a.name: np.asarray(a.values) for a in self.axes if kinds[a.name] == "param"}
            model.check_params(self.params, swept)
            # Every swept parameter value must be valid too: check the whole axis now.
            model.make(**self.params, **swept)
        except ValueError as exc:
            raise SweepError(str(exc)) from None
        try:
            check_k(self.k, model.n, least=MIN_K, why="regimes need L1 and L2")
        except ValueError as exc:
            raise SweepError(str(exc)) from None
        if self.tile_size is not None and not (isinstance(self.tile_size, int) and self.tile_size >= 1):
            raise SweepError(f"tile_size must be a positive integer, got {self.tile_size!r}")
        if self.backend not in BACKENDS:
            raise SweepError(f"backend must be one of {BACKENDS}, got {self.backend!r}"
                             f"{did_you_mean(str(self.backend), BACKENDS)}")
        if self.dtype not in DTYPES:
            raise SweepError(f"dtype must be one of {DTYPES}, got {self.dtype!r}{did_you_mean(str(self.dtype), DTYPES)}")
        if not isinstance(self.early_exit, bool):
            raise SweepError(f"early_exit must be True or False, got {self.early_exit!r}")
        try:
            resolve_backend(self.backend)
        except ValueError as exc:
            raise SweepError(str(exc)) from None
        if self.adaptive is not None:
            from .refinement import Refinement, refinement_from
            from .rounds import Sequential

            object.__setattr__(self, "adaptive", refinement_from(self.adaptive))
            if not isinstance(self.adaptive, (Refinement, Sequential)):
                raise SweepError(f"adaptive must be a helijax.Refinement, a helijax.Sequential or None, "
                                 f"got {type(self.adaptive).__name__}")
            self.adaptive.check(self)

    # Grid geometry.
    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a.values) for a in self.axes)

    @property
    def n_points(self) -> int:
        """Grid points (each runs ``n_members`` orbits)."""
        return int(np.prod(self.shape))

    @property
    def n_members(self) -> int:
        return self.ensemble.n if self.ensemble is not None else 1

    @property
    def lane_shape(self) -> tuple[int, ...]:
        """The stored layout: the grid axes, then ``member`` with an ensemble."""
        return self.shape + ((self.ensemble.n,) if self.ensemble is not None else ())

    @property
    def n_lanes(self) -> int:
        """Orbits: grid points x members; tiles and flat indices count these."""
        return self.n_points * self.n_members

    def member_states(self) -> np.ndarray | None:
        """(M, n) the members' initial states before the swept state components are set (None: no ensemble)."""
        if self.ensemble is None:
            return None
        return self.ensemble.states(np.asarray(self.y0, float), [a.name for a in self.axes], self.model.state_names)

    def resolved_tile_size(self, n_devices: int | None = None, backend: str = "xla") -> int:
        """Points per tile: the spec's, or balanced tiles of at most 256 lanes per device (XLA)
        or 2048 per core (native).

        Balanced, because the last tile is padded to full width: 576 points in
        tiles of 512 would compute 1024 lanes, in two tiles of 288 only 576.
        """
        n = self.n_lanes
        if self.tile_size:
            return int(min(self.tile_size, n))
        n_dev = n_devices or jax.local_device_count()
        per = NATIVE_LANES_PER_CORE if backend == "native" else LANES_PER_DEVICE
        n_tiles = math.ceil(n / (per * n_dev))
        ts = math.ceil(math.ceil(n / n_tiles) / n_dev) * n_dev
        return int(min(ts, n))

    def benettin(self, level: int = 0) -> Benettin:
        """The Lyapunov settings, at refinement ``level`` (step dt / 4**level)."""
        # The block norms are the model's run-away norm (|omega| for the helicopter), for the run-away test.
        return Benettin(self.dt, self.t_transient, self.t_measure, self.t_renorm, self.n_blocks,
                        norm_dims=self.model.runaway_dims).refined(level)

    def config(self) -> dict[str, Any]:
        """Everything that determines the results: compared on resume, stored as JSON."""
        return {
            "name": self.name,
            "model": self.model.key,
            "axes": {a.name: list(a.values) for a in self.axes},
            "axis_order": [a.name for a in self.axes],
            "params": self._params_config(),
            "y0": list(self.y0),
            "k": self.k,
            "dt": self.dt,
            "t_transient": self.t_transient,
            "t_measure": self.t_measure,
            "t_renorm": self.t_renorm,
            "n_blocks": self.n_blocks,
            "outputs": list(self.outputs),
            "tile_size": self.tile_size,
            "equilibria": {k: list(v) for k, v in self.equilibria.items()},
            "refine": self.refine,
            # The backend that runs it here ("auto" resolved): the two round
            # differently, so a file is never continued on the other one.
            "backend": resolve_backend(self.backend),
            "dtype": self.dtype,
            "early_exit": self.early_exit,
            # Only where asked for, so that files written before can still be resumed.
            # Only where something was rounded (or rounding was asked for), so that files written before resume.
            **({"round_times": True, "time_note": self.time_note} if self.round_times else {}),
            **({"evidence_observable": self.evidence_observable, "evidence_budget": self.evidence_budget}
               if self.uses_evidence else {}),
            **({"ensemble": self.ensemble.to_dict()} if self.ensemble is not None else {}),
            **({"adaptive": self.adaptive.to_dict()} if self.adaptive is not None else {}),
            # Readers that cannot import the model (plot, status) still know its state's names.
            **({"state_names": list(self.model.state_names)} if self.model.config_name != HELICOPTER_KEY else {}),
        }

    def _params_config(self) -> dict[str, Any]:
        if self.model.config_name == HELICOPTER_KEY:  # exactly as files have always stored it
            return {k: v for k, v in self.model.make(**self.params).to_dict().items()
                    if not isinstance(v, (np.ndarray, jax.Array))}
        return self.model.params_config(self.params)

    def axis_kind(self, name: str) -> str:
        """``"param"`` or ``"state"``: what the axis ``name`` sweeps in this spec's model."""
        return self._kinds[name]

    def make_params(self, **swept: Any) -> Any:
        """The model's parameters: the fixed overrides, then the swept values (arrays over lanes)."""
        return self.model.make(**self.params, **swept)

    def point_inputs(self, flat: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Initial states (lanes, n) and swept parameter arrays {name: (n,)} for flat lane indices
        (C order over :attr:`lane_shape`: with an ensemble, lane = point * M + member)."""
        flat = np.asarray(flat)
        if self.ensemble is not None:
            flat, member = np.divmod(flat, self.ensemble.n)
            y0 = self.member_states()[member]
        else:
            y0 = np.tile(np.asarray(self.y0, float), (len(flat), 1))
        idx = np.unravel_index(flat, self.shape)
        pvals: dict[str, np.ndarray] = {}
        for a, i in zip(self.axes, idx):
            vals = np.asarray(a.values, float)[i]
            if self._kinds[a.name] == "state":
                y0[:, self.model.state_names.index(a.name)] = vals
            else:
                pvals[a.name] = vals
        return y0, pvals

    def point(self, index: Sequence[int]) -> tuple[Any, np.ndarray]:
        """(params, y0) of one stored point (grid indices, then the member with an ensemble),
        for checking it with the core engine."""
        flat = np.ravel_multi_index(tuple(int(i) for i in index), self.lane_shape)
        y0, pv = self.point_inputs(np.array([flat]))
        return self.make_params(**{k: float(v[0]) for k, v in pv.items()}), y0[0]
