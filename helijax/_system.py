"""A model: what the sweep layer needs to know about a vector field beyond ``f(t, y, args)`` itself.

A :class:`Model` names the field's state components and its parameters, says
which components the run-away test watches and which one the evidence window
records, and carries the import path by which a Dask worker, a resumed run or
the explorer rebuild it from a file's config (text, never a pickle). The
helicopter of Eq. 12 is one model (:data:`helijax.models.helicopter`); a
user's is another::

    @dataclasses.dataclass(frozen=True)
    class LorenzParams:
        sigma: float = 10.0
        rho: float = 28.0
        beta: float = 8.0 / 3.0

    jax.tree_util.register_dataclass(LorenzParams, ["sigma", "rho", "beta"], [])  # or an eqx.Module
    lorenz = hj.Model("lorenz", lorenz_field, LorenzParams(), ("x", "y", "z"), path="mypkg.models:lorenz")

The parameters are a PyTree with named float fields (a frozen dataclass
registered as a PyTree, or an ``eqx.Module``): the axes of a sweep may sweep
any of them, and the sweep builds each tile's parameters with every swept
field an array over the tile's points (``in_axes`` 0 there, None elsewhere).
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from collections.abc import Callable, Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._errors import SweepError

#: The helicopter's name in a file's config, as files have carried it since before models were pluggable.
HELICOPTER_KEY = "helicopter-eq12"


def _did_you_mean(name: str, choices) -> str:
    # difflib's default cutoff (0.6), stricter than _model.did_you_mean's 0.5: a model's short names
    # ("x", "y") would otherwise be offered for any short misspelling.
    import difflib

    close = difflib.get_close_matches(name, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _is_float(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


@dataclasses.dataclass(frozen=True, eq=False)
class Model:
    """A vector field with named states and parameters, for sweeps, ensembles, evidence and files.

    Arguments:
        name: a short name (file attributes, messages).
        field: the vector field ``f(t, y, args) -> dy/dt``, pure and jittable; ``y`` has
            ``len(state_names)`` components.
        params: the default parameters, a PyTree with named float fields (a registered frozen
            dataclass or an ``eqx.Module``).
        state_names: the state components, in the order of ``y`` (axes, ensembles, the
            evidence observable and the file's ``state`` coordinate use these names).
        state_units, param_units: units per name (default ``"1"``).
        long_names: a longer name per state or parameter (the file's ``long_name``).
        runaway_dims: the run-away test watches the norm of the first ``runaway_dims`` state
            components (None: all); order the state so that the watched ones come first.
        observable: the evidence window's default component (None: the first).
        path: ``"module:attribute"`` by which this model is imported again (Dask workers,
            resumed runs, ``helijax explore``); None: only this process can run it.
        make_params: ``(**overrides) -> params`` (default: ``dataclasses.replace`` of ``params``).
        param_names: the parameters axes may sweep (default: the float fields of ``params``).
        config_name: the model's name in a file's config (default: ``path``, else ``name``).
        description: one line for files.
    """

    name: str
    field: Callable
    params: Any
    state_names: tuple[str, ...]
    state_units: Mapping[str, str] = dataclasses.field(default_factory=dict)
    param_units: Mapping[str, str] = dataclasses.field(default_factory=dict)
    long_names: Mapping[str, str] = dataclasses.field(default_factory=dict)
    runaway_dims: int | None = None
    observable: str | None = None
    path: str | None = None
    make_params: Callable[..., Any] | None = None
    param_names: tuple[str, ...] | None = None
    config_name: str | None = None
    description: str = ""

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise SweepError(f"a model's name must be a non-empty string, got {self.name!r}")
        if not callable(self.field):
            raise SweepError(f"model {self.name!r}: field must be callable f(t, y, args), got {type(self.field).__name__}")
        names = tuple(self.state_names) if not isinstance(self.state_names, str) else (self.state_names,)
        if not names or not all(isinstance(s, str) and s.isidentifier() for s in names):
            raise SweepError(f"model {self.name!r}: state_names must be identifiers, got {self.state_names!r}")
        if len(set(names)) != len(names):
            raise SweepError(f"model {self.name!r}: a state name is given twice in {names}")
        object.__setattr__(self, "state_names", names)
        for attr in ("state_units", "param_units", "long_names"):
            object.__setattr__(self, attr, dict(getattr(self, attr)))
        if self.param_names is None:
            object.__setattr__(self, "param_names", self._float_fields())
        else:
            object.__setattr__(self, "param_names", tuple(self.param_names))
        clash = sorted(set(self.param_names) & set(names))
        if clash:
            raise SweepError(f"model {self.name!r}: {clash[0]!r} is both a parameter and a state component")
        if self.runaway_dims is not None and not (isinstance(self.runaway_dims, int)
                                                  and 1 <= self.runaway_dims <= len(names)):
            raise SweepError(f"model {self.name!r}: runaway_dims must be an integer in 1..{len(names)}, "
                             f"got {self.runaway_dims!r}")
        if self.observable is not None and self.observable not in names:
            raise SweepError(f"model {self.name!r}: observable {self.observable!r} is not a state component"
                             f"{_did_you_mean(str(self.observable), names)}; choose from {names}")
        self._check_field()

    # --- what the sweep layer asks of a model ---------------------------------------------------

    @property
    def n(self) -> int:
        """State components."""
        return len(self.state_names)

    @property
    def key(self) -> str:
        """The model's name in a file's config: what a resume compares and what rebuilds it."""
        return self.config_name or self.path or self.name

    @property
    def default_observable(self) -> str:
        return self.observable or self.state_names[0]

    def axis_kind(self, name: str) -> str:
        """``"state"`` or ``"param"``; a one-line error naming the model's choices for anything else."""
        if name in self.state_names:
            return "state"
        if name in self.param_names:
            return "param"
        every = self.param_names + self.state_names
        raise SweepError(f"unknown axis {name!r}{_did_you_mean(name, every)}: not a parameter or state component of "
                         f"model {self.name!r} (parameters {list(self.param_names)}, states {list(self.state_names)})")

    def make(self, **overrides: Any) -> Any:
        """The parameters with ``overrides`` (floats, or arrays over lanes for swept fields)."""
        if self.make_params is not None:
            return self.make_params(**overrides)
        unknown = [k for k in overrides if k not in self._fields()]
        if unknown:
            raise SweepError(f"model {self.name!r} has no parameter {unknown[0]!r}"
                             f"{_did_you_mean(unknown[0], self.param_names)}; choose from {list(self.param_names)}")
        return dataclasses.replace(self.params, **overrides) if overrides else self.params

    def check_params(self, fixed: Mapping[str, Any], swept: Mapping[str, Any]) -> None:
        """One-line errors for overrides and swept values the parameters cannot take (before any run)."""
        for k, v in {**fixed, **swept}.items():
            if k not in self.param_names and self.make_params is None:
                if k in self._fields():
                    raise SweepError(f"parameter {k!r} of model {self.name!r} is not a float "
                                     f"(its default is {type(self._fields()[k]).__name__}); it cannot be swept or set")
                self.make(**{k: v})  # raises the unknown-name error
            vals = np.asarray(v, dtype=object).ravel()
            if k in swept or self.make_params is None:
                bad = [x for x in vals if not (_is_float(x) and math.isfinite(float(x)))]
                if bad:
                    raise SweepError(f"parameter {k!r} of model {self.name!r} must be a finite float, got {bad[0]!r}")

    def params_config(self, overrides: Mapping[str, Any]) -> dict[str, Any]:
        """The parameters as plain data for a file's config: every float field, overrides applied."""
        p = self.make(**overrides)
        out = {}
        for name in self.param_names:
            v = getattr(p, name, None)
            if _is_float(v):
                out[name] = float(v) if not isinstance(v, (int, np.integer)) else int(v)
        return out

    def unit(self, name: str) -> str:
        return self.param_units.get(name) or self.state_units.get(name) or "1"

    def long_name(self, name: str) -> str:
        if name in self.long_names:
            return self.long_names[name]
        return f"initial {name}" if name in self.state_names else name

    # --- internals --------------------------------------------------------------------------------

    def _fields(self) -> dict[str, Any]:
        if dataclasses.is_dataclass(self.params):
            return {f.name: getattr(self.params, f.name) for f in dataclasses.fields(self.params)}
        return {}

    def _float_fields(self) -> tuple[str, ...]:
        if not dataclasses.is_dataclass(self.params) or isinstance(self.params, type):
            raise SweepError(f"model {self.name!r}: params must be an instance of a dataclass or eqx.Module with "
                             f"named float fields, got {type(self.params).__name__}")
        return tuple(k for k, v in self._fields().items() if _is_float(v))

    def _check_field(self) -> None:
        """The field's output must have the state's shape: checked by tracing once (no computation)."""
        y = jax.ShapeDtypeStruct((self.n,), jnp.float64 if jax.config.jax_enable_x64 else jnp.float32)
        try:
            out = jax.eval_shape(lambda y_: self.field(0.0, y_, self.params), y)
        except Exception as exc:  # noqa: BLE001 - any failure to trace is the user's field's
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise SweepError(f"model {self.name!r}: field cannot be evaluated at a state of "
                             f"{self.n} components ({type(exc).__name__}: {msg})") from None
        shape = getattr(out, "shape", None)
        if shape != (self.n,):
            raise SweepError(f"model {self.name!r}: field returns shape {shape}, but the model names {self.n} "
                             f"state components {self.state_names}")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Model) and (self is other or (self.path is not None and self.path == other.path))

    def __hash__(self) -> int:
        return hash(self.path) if self.path is not None else id(self)

    def __repr__(self) -> str:
        return f"Model({self.name!r}, states={self.state_names}, path={self.path!r})"


#: Names of the built-in models in a file's config, for files written before models had paths.
_ALIASES = {HELICOPTER_KEY: "helijax.models:helicopter", "helicopter": "helijax.models:helicopter"}


def resolve_model(ref: Model | str | None) -> Model:
    """A :class:`Model` from itself, from ``"module:attribute"``, or from a config name; None: the helicopter."""
    if isinstance(ref, Model):
        return ref
    if ref is None:
        ref = HELICOPTER_KEY
    if not isinstance(ref, str):
        raise SweepError(f"model must be a helijax.Model or 'module:attribute', got {type(ref).__name__}")
    path = _ALIASES.get(ref, ref)
    mod, sep, attr = path.partition(":")
    if not sep or not mod or not attr:
        raise SweepError(f"model {ref!r}: give a helijax.Model or its import path 'module:attribute'")
    try:
        obj = importlib.import_module(mod)
    except Exception as exc:  # noqa: BLE001 - whatever the import raised, say so in one line
        raise SweepError(f"model {ref!r} cannot be imported: {type(exc).__name__}: {exc}".splitlines()[0]) from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise SweepError(f"model {ref!r} cannot be imported: module {mod!r} has no attribute {attr!r}") from None
    if not isinstance(obj, Model):
        raise SweepError(f"model {ref!r} is a {type(obj).__name__}, not a helijax.Model")
    return obj
