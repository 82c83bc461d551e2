"""Regimes decided by the Floquet multipliers: a cycle searched for at the end of each orbit labelled periodic, quasi-periodic or undetermined.

The per-point kernel a sweep calls on its finished lanes (:func:`floquet_outputs`).
The exponents' zero band cannot tell a torus from a cycle that attracts slowly
through a complex pair close to the unit circle: such an orbit beats for
hundreds of seconds, and the beat looks like a second base frequency (issue 22).
The multipliers of the cycle near the orbit decide it directly.

For each examined lane the period guess is the orbit's first return to the
section through its final state (:func:`helijax._bifurcation.shooting._first_return`,
RK4 steps of ``h_max``, at most ``return_time``); Newton shooting
(:func:`find_cycles`) then looks for the cycle, with at least ``steps`` RK4 steps
per period and at most ``h_max`` per step. A lane whose cycle is unstable
through a real multiplier below -1 is tried once more from twice its period
(the orbit may be on the doubled cycle, whose first return is close to the
shorter one's).

**The rule** (``mu``: the nontrivial multipliers; ``margin``: see below):

* **an attracting cycle** (status CONVERGED and every ``|mu| < 1 - margin``):
  ``periodic``, however slowly it attracts; its convergence time
  ``-T / ln max|mu|`` is stored;
* **a cycle unstable through a complex pair** (CONVERGED, a complex pair with
  ``|mu| > 1 + margin``): the orbit winds about a cycle it cannot settle on,
  as on a torus born at a Neimark-Sacker point: ``quasi_periodic`` where the
  evidence shows two base frequencies (``EvidenceFlag.TWO_BASE``) or the label
  is ``quasi_periodic`` already (the exponents put L1 and L2 in the zero band),
  else ``undetermined``;
* **anything else** (no cycle found: no return, Newton failed, the period ran
  off, a shorter cycle traversed twice, an inaccurate monodromy; a cycle
  unstable through real multipliers only, which the orbit is not on; a largest
  ``|mu|`` within the margin of 1): the label is kept.

**The margin.** The trivial multiplier's error ``e = |mu_trivial - 1|`` does not
measure the discretisation error: by backward error analysis the RK4 map is,
up to exponentially small terms, the exact flow of a modified field
``f + O(h^4)``, whose cycle has a trivial multiplier of exactly 1 whatever the
step. On the helicopter ``e`` is 1e-14..1e-8 (roundoff), while ``max|mu|`` moves
by up to 3.4e-8 between the kernel's steps (``h <= 2e-3``) and four times as
many (194 sampled cycles of the 200 x 200 Fig. 6c map, ``benchmarks/floquet_fig6c.py``).
So ``e`` only catches a monodromy spoilt otherwise (roundoff, a cycle not
converged: then INACCURATE), and the discretisation error is measured: every
cycle with ``| max|mu| - 1 | < REFINE_BAND`` is solved again with twice the
steps, from its converged state, and ``d``, the change of ``max|mu|``, is the
error estimate of the coarser value (RK4: the finer one's error is ~d/16; the
finer values are the ones returned). ``margin = max(2 d, MARGIN_FACTOR e,
MARGIN_FLOOR)`` with ``MARGIN_FACTOR = 10`` (a pair ten times worse conditioned
than the trivial multiplier) and ``MARGIN_FLOOR = 1e-9`` (Newton's tolerance
1e-10 on the state; the measured change under a 100x tighter tolerance is at most
3.8e-10). Cycles outside the band are at least ``REFINE_BAND = 1e-2`` from the
circle, 3e5 times the largest change measured.

**The backend.** On the CPU the Newton steps' flow is native code (:mod:`helijax._native.flow`,
``backend="auto"``): a steps level's lanes run in one call, each lane stopping on its own, 14x less
wall time than XLA's batches on the 200 x 200 map's examined points, with every status and verdict equal
and max|mu| within 3.4e-12 (``benchmarks/floquet_backends.py``).

Lanes not examined keep their label and get NaN (status -1). NumPy in, NumPy
out; a bad input gets a one-line :class:`CycleError`, a lane without a cycle
never raises.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float, Int, PyTree

from .._analysis.regimes import EvidenceFlag, Regime
from .._engine import bucket, resolve_backend
from .._lyapunov import traceable
from .continuation import _as_arrays
from .shooting import CycleError, CycleStatus, Shooting, _first_return, _lane_args, find_cycles

#: The labels whose lanes are examined.
EXAMINED = (Regime.PERIODIC, Regime.QUASI_PERIODIC, Regime.UNDETERMINED)
#: The statuses after which a period hint is tried (floquet_outputs' ``period_hint``).
RETRY = (CycleStatus.NO_RETURN, CycleStatus.NEWTON_FAILED, CycleStatus.PERIOD_RUNAWAY, CycleStatus.NONFINITE)
#: The stability margin's factor on the trivial multiplier's error, and its floor (see the module's docstring).
MARGIN_FACTOR = 10.0
MARGIN_FLOOR = 1e-9
#: Cycles whose largest |mu| is within this of 1 are solved again with twice the steps (the error estimate).
REFINE_BAND = 1e-2
#: Fewest RK4 steps per period (doubled until the step is at most h_max: 256 for the helicopter's T ~ 0.5 s at 2e-3).
STEPS = 128
#: The fewest lanes a batch of the search is padded to (few batch widths: few compiles).
MIN_LANES = 32
#: Newton iterations of the kernel's search (from a state near its cycle Newton converges in 1-5).
MAX_ITER = 12
#: A multiplier is one of a complex pair when |Im mu| exceeds this times max(1, |mu|).
COMPLEX_TOL = 1e-9
#: The outputs, their units and meanings (a sweep's variables later).
OUTPUTS = {
    "floquet_period": ("s", "period of the cycle found at the orbit's final state (NaN: none, or not examined)"),
    "floquet_max_abs": ("1", "largest modulus of the nontrivial Floquet multipliers"),
    "floquet_angle": ("rad", "|arg| of that multiplier, in [0, pi] (0: real positive, pi: real negative)"),
    "floquet_status": ("1", "CycleStatus of the search (-1: not examined)"),
    "floquet_trivial_error": ("1", "|mu_trivial - 1|: the monodromy's accuracy (roundoff, not the step)"),
    "floquet_error": ("1", "change of max|mu| with twice the steps (NaN: not within REFINE_BAND of 1)"),
    "cycle_convergence_time": ("s", "-T / ln max|mu| of an attracting cycle (inf: not attracting)"),
    "regime": ("1", "the regime re-decided by the multipliers (helijax._bifurcation.floquet)"),
}
#: ``floquet_verdict``'s codes (:func:`redecide`).
VERDICTS = {0: "no_cycle", 1: "attracting", 2: "complex_unstable", 3: "real_unstable", 4: "marginal"}


def _codes(name: str, v, L: int, enum) -> np.ndarray:
    a = np.asarray(v)
    if a.shape != (L,):
        raise CycleError(f"{name} must have one code per lane, shape ({L},), got {a.shape}")
    if a.dtype.kind == "f":
        if not np.all(np.isfinite(a) & (a == np.round(a))):
            raise CycleError(f"{name} must hold integer codes, got non-integers")
    elif a.dtype.kind not in "iu":
        raise CycleError(f"{name} must hold integer codes, got dtype {a.dtype}")
    a = a.astype(np.int64)
    if enum is not None:
        ok = np.isin(a, [int(m) for m in enum]) | (a < 0)  # negative: not computed
        if not ok.all():
            raise CycleError(f"{name} holds {int(a[~ok][0])}, not a {enum.__name__} code")
    return a


def redecide(regime: Int[ArrayLike, " L"], status: Int[ArrayLike, " L"], multipliers, trivial_error,
             evidence: Int[ArrayLike, " L"] | None = None, error: Float[ArrayLike, " L"] | None = None,
             ) -> tuple[np.ndarray, np.ndarray]:
    """The rule of the module's docstring on cycles already found: ``(regime int8, verdict)``.

    ``error``: the step-refinement estimate of ``max|mu|`` (``floquet_error``; NaN or None: 0).
    ``verdict`` per lane: 1 an attracting cycle, 2 unstable through a complex
    pair, 3 unstable through real multipliers only, 4 marginal (``max|mu|``
    within the margin of 1), 0 no cycle (or not examined).
    """
    reg = np.asarray(regime).astype(np.int8).copy()
    st = np.asarray(status)
    mu = np.asarray(multipliers)[:, 1:]
    err = np.asarray(trivial_error, float)
    ok = st == CycleStatus.CONVERGED
    d = np.zeros(err.shape) if error is None else np.where(np.isfinite(error), np.asarray(error, float), 0.0)
    margin = np.maximum.reduce([2 * d, MARGIN_FACTOR * np.where(np.isfinite(err), err, np.inf),
                                np.full(err.shape, MARGIN_FLOOR)])
    with np.errstate(invalid="ignore"):
        a = np.abs(mu)
        inside = ok & np.all(a < 1 - margin[:, None], axis=1)
        cplx = np.abs(mu.imag) > COMPLEX_TOL * np.maximum(1.0, a)
        out_c = ok & np.any(cplx & (a > 1 + margin[:, None]), axis=1)
        out_r = ok & ~out_c & np.any(a > 1 + margin[:, None], axis=1)
    marginal = ok & ~inside & ~out_c & ~out_r
    examined = np.isin(reg, [int(r) for r in EXAMINED])
    two = np.zeros(reg.shape, bool) if evidence is None else (np.asarray(evidence) & int(EvidenceFlag.TWO_BASE)) != 0
    torus_ok = two | (reg == Regime.QUASI_PERIODIC)
    new = reg.copy()
    new = np.where(examined & inside, Regime.PERIODIC, new)
    new = np.where(examined & out_c, np.where(torus_ok, Regime.QUASI_PERIODIC, Regime.UNDETERMINED), new)
    verdict = np.select([inside, out_c, out_r, marginal], [1, 2, 3, 4], 0) * examined
    return new.astype(np.int8), verdict.astype(np.int8)


def floquet_outputs(
    f: Callable,
    final_states: Float[ArrayLike, "L n"],
    args: PyTree,
    regime: Int[ArrayLike, " L"],
    *,
    in_axes: PyTree = None,
    evidence: Int[ArrayLike, " L"] | None = None,
    lanes: Int[ArrayLike, " m"] | None = None,
    period_hint: Float[ArrayLike, " L"] | None = None,
    t: float = 0.0,
    steps: int = STEPS,
    h_max: float = 2e-3,
    return_time: float = 10.0,
    chunk: int = 128,
    devices: Sequence[Any] | None = None,
    spec: Shooting | None = None,
    backend: str = "auto",
    **settings: Any,
) -> dict[str, np.ndarray]:
    """The Floquet outputs and the re-decided regime of a batch of lanes (the rule: the module's docstring).

    Arguments:
        f: the (autonomous) vector field ``f(t, y, args)``.
        final_states: (L, n) the states at the end of each lane's run (a sweep's ``final_state``).
        args: the field's parameters, with a lane axis on the leaves ``in_axes`` marks.
        regime: (L,) :class:`Regime` codes (negative: not computed).
        in_axes: which leaves of ``args`` carry the lane axis (0 or None per leaf, e.g. ``hj.batch_axes(args)``).
        evidence: (L,) ``regime_evidence`` bits (:class:`EvidenceFlag`), or None.
        lanes: which lanes to examine (default: every lane labelled periodic, quasi-periodic or undetermined).
        period_hint: (L,) a period to try where the first return gives none or Newton fails from it (NaN: none),
            e.g. ``1 / frequency[:, 0]``, the evidence's strongest line.
        t: the time at which the field is evaluated.
        steps: fewest RK4 steps per period, doubled until the step is at most ``h_max``.
        h_max: the largest RK4 step of the shooting and of the first-return search (the sweep's dt).
        return_time: how long the first-return search integrates: the longest period looked for.
        chunk: lanes per batch of the search; the batches run on ``devices`` side by side.
        devices: the JAX devices (default: every local one).
        backend: the Newton shooting's (:func:`helijax.find_cycles`): "auto" (native on the CPU where numba
            is installed), "native" or "xla". Native, a steps level's lanes run in one call, each lane
            stopping on its own, with no padding; XLA, in ``chunk``-lane batches padded to a power of two.
        spec: a :class:`Shooting` for the rest (``tol``, ``trivial_tol``, ``period_ratio``,
            ``return_tol``, ``max_iter``: 12 here, as a lane near its cycle converges in a few), or its
            fields as keyword ``settings``.

    Returns NumPy arrays of L lanes, keyed by :data:`OUTPUTS`.
    """
    sp = Shooting.make(spec, {"max_iter": MAX_ITER, **settings} if spec is None else settings)
    Y = np.asarray(final_states, dtype=float)
    if Y.ndim != 2 or Y.shape[0] == 0 or Y.shape[1] == 0:
        raise CycleError(f"final_states must be (lanes, n) with at least one lane, got shape {Y.shape}")
    L, n = Y.shape
    reg = _codes("regime", regime, L, Regime)
    ev = None if evidence is None else _codes("evidence", evidence, L, None)
    for name, v in (("h_max", h_max), ("return_time", return_time)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise CycleError(f"{name} must be a positive finite number, got {v!r}")
    for name, v in (("steps", steps), ("chunk", chunk)):
        if isinstance(v, bool) or not (isinstance(v, (int, np.integer)) and v >= 1):
            raise CycleError(f"{name} must be a positive integer, got {v!r}")
    if lanes is None:
        sel = np.isin(reg, [int(r) for r in EXAMINED])
    else:
        li = np.asarray(lanes)
        if li.ndim != 1 or li.dtype.kind not in "iu" or (li.size and (li.min() < 0 or li.max() >= L)):
            raise CycleError(f"lanes must be 1-D integer indices in [0, {L}), got {li!r:.80}")
        sel = np.zeros(L, bool)
        sel[li] = True
    sel &= np.all(np.isfinite(Y), axis=1)
    if period_hint is not None:
        hint = np.asarray(period_hint, dtype=float)
        if hint.shape != (L,):
            raise CycleError(f"period_hint must have one period per lane, shape ({L},), got {hint.shape}")
    take = _lane_args(_as_arrays(args), in_axes, L)
    devs = list(devices or jax.local_devices())
    # Native (the CPU, single shooting): one unpadded call per steps level; find_cycles falls back to XLA
    # for a field the transcription does not cover, as the engine does.
    native = resolve_backend(backend, devs) == "native" and sp.segments == 1
    run = _Runner(f, t, Y, take, sp, steps, h_max, chunk, devs, backend if native else "xla")

    out = {"floquet_period": np.full(L, np.nan), "floquet_max_abs": np.full(L, np.nan),
           "floquet_angle": np.full(L, np.nan), "floquet_status": np.full(L, -1, np.int8),
           "floquet_trivial_error": np.full(L, np.nan), "floquet_error": np.full(L, np.nan),
           "cycle_convergence_time": np.full(L, np.nan)}
    mus = np.full((L, n), np.nan + 0j)
    idx = np.flatnonzero(sel)
    with traceable(f):
        T0 = run.returns(idx, return_time)
        run.search(idx, T0, out, mus)
        # A cycle unstable through mu < -1: the orbit may be on the doubled cycle. Once more from 2 T.
        with np.errstate(invalid="ignore"):
            neg = (out["floquet_status"][idx] == CycleStatus.CONVERGED) & np.any(
                (mus[idx, 1:].real < -1 - MARGIN_FLOOR) & (np.abs(mus[idx, 1:].imag) <= COMPLEX_TOL), axis=1)
        if neg.any():
            j = idx[neg]
            run.retry(j, 2 * out["floquet_period"][j], out, mus, attracting_only=True)
        if period_hint is not None:
            # No return near the start (an orbit still winding about a slowly attracting cycle, far from it), or
            # Newton failed from the return's period: once more from the hinted period.
            with np.errstate(invalid="ignore"):
                again = idx[np.isin(out["floquet_status"][idx], RETRY) & np.isfinite(hint[idx]) & (hint[idx] > 0)]
            if len(again):
                run.retry(again, hint[again], out, mus)
        run.refine(idx, out, mus)
    new, verdict = redecide(np.where(sel, reg, -1), out["floquet_status"], mus, out["floquet_trivial_error"], ev,
                            out["floquet_error"])
    out["regime"] = np.where(sel, new, reg).astype(np.int8)
    out["floquet_verdict"] = verdict
    return out


@eqx.filter_jit
def _first_returns(f, t, args, in_axes, Y, dt, n_max, rtol):
    return jax.vmap(lambda y, a: _first_return(f, t, a, y, dt, n_max, rtol), in_axes=(0, in_axes))(Y, args)


class _Runner:
    """The kernel's batches: chunks of lanes, padded to a power of two (few shapes to compile), run on the
    devices side by side (one thread each: XLA releases the GIL while it runs)."""

    def __init__(self, f, t, Y, take, sp: Shooting, steps, h_max, chunk, devices, backend: str = "xla"):
        # The time as an array, so that it is traced: one compiled search serves every sweep's time.
        self.f, self.t, self.Y, self.take, self.sp = f, jnp.asarray(t, float), Y, take, sp
        self.steps, self.h_max, self.chunk, self.devices = steps, h_max, chunk, devices
        self.backend = backend
        self.states = np.full(Y.shape, np.nan)  # the cycles' states, once found
        self.coarse = np.full(len(Y), np.nan)  # max|mu| before the refinement

    def _map(self, fn, idx, native: bool = False):
        """``fn(positions, padded positions)`` over the chunks of ``idx``, on the devices in turn
        (``native``: one call on every lane, unpadded; the native kernel threads itself).

        On the native backend's CPU the XLA calls left (the first returns) take MIN_LANES lanes each, padded:
        there XLA's cost per lane and step does not fall with the batch's width (measured 1.2-1.5 us from 4 to
        512 lanes), so one width costs no more and compiles once, where each power of two compiled anew
        (2-3 s each: six widths in the full Fig. 6c map)."""
        if native:
            return [fn(np.arange(len(idx)), np.arange(len(idx)))] if len(idx) else []
        chunk = min(MIN_LANES, self.chunk) if self.backend == "native" else self.chunk
        parts = []
        for k in range(0, len(idx), chunk):
            pos = np.arange(k, min(k + chunk, len(idx)))
            pad = bucket(len(pos))
            # At least MIN_LANES lanes: each batch width is a compile of the search (seconds each), a map's
            # small groups (one per steps level) would otherwise compile 1, 2, 4, ... lanes in turn.
            pad = np.concatenate([pad, np.full(max(0, min(MIN_LANES, self.chunk) - len(pad)), pad[-1])])
            parts.append((pos, pos[pad]))
        if not parts:
            return []

        def one(i):
            with jax.default_device(self.devices[i % len(self.devices)]):
                return fn(*parts[i])
        if len(self.devices) == 1 or len(parts) == 1:
            return [one(i) for i in range(len(parts))]
        with ThreadPoolExecutor(max_workers=len(self.devices)) as ex:
            return list(ex.map(one, range(len(parts))))

    def returns(self, idx, return_time) -> np.ndarray:
        """The first return time of each lane ``idx`` to the section through its state (NaN: none), aligned."""
        T = np.full(len(idx), np.nan)
        n_max = int(round(return_time / self.h_max))

        def fn(pos, pad):
            a, ax = self.take(idx[pad])
            Tr, found = _first_returns(self.f, self.t, a, ax, jnp.asarray(self.Y[idx[pad]]), jnp.asarray(self.h_max),
                                       n_max, self.sp.return_tol)
            Tr, found = np.asarray(Tr)[:len(pos)], np.asarray(found)[:len(pos)]
            return pos, np.where(found & (Tr > 0), Tr, np.nan)
        for pos, v in self._map(fn, idx):
            T[pos] = v
        return T

    def retry(self, idx, Tg, out, mus, attracting_only: bool = False) -> None:
        """Search the lanes ``idx`` again from the periods ``Tg``; a lane keeps the new result where it converged
        (to an attracting cycle, with ``attracting_only``), else its old one, its cycle's state included."""
        o2 = {k: v.copy() for k, v in out.items()}
        mu2, states, coarse = mus.copy(), self.states.copy(), self.coarse.copy()
        self.search(idx, Tg, o2, mu2)
        ok = o2["floquet_status"][idx] == CycleStatus.CONVERGED
        if attracting_only:
            ok &= o2["floquet_max_abs"][idx] < 1
        better, worse = idx[ok], idx[~ok]
        for k in out:
            out[k][better] = o2[k][better]
        mus[better] = mu2[better]
        self.states[worse], self.coarse[worse] = states[worse], coarse[worse]

    def refine(self, idx, out, mus) -> None:
        """The cycles within REFINE_BAND of the circle again with twice the steps: floquet_error, finer values."""
        with np.errstate(invalid="ignore"):
            near = idx[(out["floquet_status"][idx] == CycleStatus.CONVERGED)
                       & (np.abs(out["floquet_max_abs"][idx] - 1) < REFINE_BAND)]
        if not len(near):
            return
        o2 = {k: v.copy() for k, v in out.items()}
        mu2 = mus.copy()
        coarse = self.coarse.copy()
        self.search(near, out["floquet_period"][near], o2, mu2, factor=2, states=self.states.copy())
        ok = near[o2["floquet_status"][near] == CycleStatus.CONVERGED]
        for k in out:
            if k != "floquet_error":
                out[k][ok] = o2[k][ok]
        out["floquet_error"][ok] = np.abs(o2["floquet_max_abs"][ok] - coarse[ok])
        mus[ok] = mu2[ok]

    def search(self, idx, Tg, out, mus, factor: int = 1, states=None) -> None:
        """Newton shooting on the lanes ``idx`` from the period guesses ``Tg`` (aligned), grouped by steps per period.

        ``states``: start from these states (L, n) rather than the final states; ``factor``: times the steps.
        """
        Y = self.Y if states is None else states
        Tg = np.asarray(Tg, float)
        found = np.isfinite(Tg) & (Tg > 0)
        out["floquet_status"][idx[~found]] = CycleStatus.NO_RETURN
        idx, Tg = idx[found], Tg[found]
        if not len(idx):
            return
        # Steps per period: `steps`, doubled until the step is at most h_max.
        level = np.maximum(0, np.ceil(np.log2(Tg / (self.steps * self.h_max)))).astype(int)
        fixed = {k: getattr(self.sp, k) for k in ("tol", "max_iter", "period_ratio", "trivial_tol", "return_dt",
                                                  "max_return_time", "return_tol", "segments")}
        for lv in np.unique(level):
            s = Shooting(**fixed, steps=self.steps * 2 ** int(lv) * self.sp.segments * factor)
            g = np.flatnonzero(level == lv)

            def fn(pos, pad, g=g, s=s):
                lanes = idx[g[pad]]
                a, ax = self.take(lanes)
                return pos, find_cycles(self.f, Y[lanes], a, in_axes=ax, period_guess=Tg[g[pad]], t=self.t, spec=s,
                                        backend=self.backend)
            for pos, c in self._map(fn, g, native=self.backend != "xla"):
                k, m = idx[g[pos]], len(pos)
                st = np.asarray(c.status)[:m]
                out["floquet_status"][k] = st
                out["floquet_period"][k] = np.asarray(c.period)[:m]
                out["floquet_max_abs"][k] = np.asarray(c.max_multiplier)[:m]
                out["floquet_angle"][k] = np.asarray(c.angle)[:m]
                out["floquet_trivial_error"][k] = np.asarray(c.trivial_error)[:m]
                out["cycle_convergence_time"][k] = np.where(st == CycleStatus.CONVERGED,
                                                            np.asarray(c.convergence_time)[:m], np.nan)
                mus[k] = np.asarray(c.multipliers)[:m]
                self.states[k] = np.asarray(c.state)[:m]
                self.coarse[k] = np.asarray(c.max_multiplier)[:m]
