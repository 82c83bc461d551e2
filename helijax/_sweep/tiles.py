"""One tile of a sweep: its points' inputs through the engine, then the per-point outputs (regimes, evidence, features).
"""

from __future__ import annotations


from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .._engine import EarlyExit, bucket, lyapunov_batch, resolve_backend
from .._lyapunov import LyapunovResult
from .._system import HELICOPTER_KEY
from .._model import batch_axes
from .._system import Model
from .._analysis.regimes import EQUILIBRIUM_RTOL, Regime, regime_outputs
from .._status import Exit, Status
from .spec import SweepSpec

#: An orbit whose field vanishes at its final state, ``max |f| <= STILL_TOL (1 + |y|)``, sits on an
#: equilibrium (TileRunner._on_equilibrium); far above the native sink exit's 1e-10, far below any orbit's speed.
STILL_TOL = 1e-8


def point_outputs(spec: SweepSpec, r: LyapunovResult) -> dict[str, Array]:
    """Everything a sweep stores for one point, from its Lyapunov run. Jittable, vmappable."""
    return {
        "lyapunov": r.exponents,
        "lyapunov_stderr": r.stderr,
        "kaplan_yorke": r.kaplan_yorke,
        **regime_outputs(r, spec.equilibria),
        "status": r.status.astype(jnp.int8),
        "final_state": r.final_state,
        "max_abs": r.max_abs,
        "exit": r.exit.astype(jnp.int8),
        "blocks_used": r.blocks_used,
    }


def member_features(r: LyapunovResult, params: Any, model: Model) -> dict[str, np.ndarray]:
    """Per-lane outputs of an ensemble sweep: ``regime`` with TRANSIENT / INTERMITTENT
    (:func:`helijax._analysis.transients.settle`), the settled regime and time, and the features the
    attractors are told apart by, averaged over the settled blocks (:func:`helijax._analysis.attractors.features`;
    a sink's averages are its Newton-polished equilibrium)."""
    from .._analysis.attractors import features
    from .._analysis.transients import settle

    s = settle(r)
    ft = features(r, s, f=model.field, args=params, in_axes=batch_axes(params))
    return {"regime": s["regime"].astype(np.int8), "settled_regime": s["settled_regime"].astype(np.int8),
            "settle_time": np.asarray(s["settle_time"], float),
            "state_mean": ft.state_mean, "state_mean_se": ft.state_mean_se,
            "abs_mean": ft.abs_mean, "abs_mean_se": ft.abs_mean_se,
            "lyapunov_settled": ft.exponents, "lyapunov_settled_stderr": ft.stderr,
            "t_settled": np.asarray(ft.t_measured, float)}


class TileRunner:
    """Computes tiles of one spec: the batch engine on the tile's lanes, then the per-point outputs."""

    def __init__(self, spec: SweepSpec, devices: Sequence[Any] | None = None, pads: Sequence[int] | None = None):
        """``pads``: the batch width to pad the per-point outputs to at each refinement level (default: the
        call's own, a power of two). XLA's reductions over lanes round by the batch's width, so one lane
        recomputed alone (``helijax explore``) is padded as its tile was, to get the tile's bits."""
        self.spec = spec
        self.pads = tuple(pads) if pads is not None else None
        self.devices = list(devices or jax.local_devices())
        self.backend = resolve_backend(spec.backend, self.devices)
        self.tile_size = spec.resolved_tile_size(len(self.devices), self.backend)
        self._post = jax.jit(jax.vmap(lambda r: point_outputs(spec, r)))
        self._speed = None  # max |f| at the final states (_on_equilibrium), jitted on first use
        self._tdep = None  # whether the field depends on time there (_floquet), jitted on first use

    def _run(self, flat: np.ndarray, level: int = 0) -> dict[str, np.ndarray]:
        y0, pvals = self.spec.point_inputs(flat)
        params = self.spec.make_params(**pvals)
        r = lyapunov_batch(self.spec.model.field, y0, params, in_axes=batch_axes(params), k=self.spec.k,
                           spec=self.spec.benettin(level), backend=self.backend, dtype=self.spec.dtype,
                           early_exit=EarlyExit() if self.spec.early_exit else None, devices=self.devices)
        # Padded to a power of two (refinement reruns have any size): few compiles.
        idx = bucket(len(flat))
        if self.pads is not None:
            width = self.pads[min(level, len(self.pads) - 1)]
            idx = np.concatenate([idx, np.full(max(0, width - len(idx)), len(flat) - 1)])
        out = self._post(jax.tree_util.tree_map(
            lambda x: np.asarray(x, np.float64)[idx] if np.issubdtype(np.asarray(x).dtype, np.floating)
            else np.asarray(x)[idx], r))
        out = {k: np.asarray(v)[:len(flat)].copy() for k, v in out.items()}
        if self.spec.ensemble is not None:
            # Padded to a power of two too: an adaptive ensemble's rounds have any size, and each new
            # size would compile the transient and attractor analyses anew (seconds each).
            pad = lambda x: np.asarray(x)[idx] if np.ndim(x) > 0 else x  # noqa: E731
            feats = member_features(jax.tree_util.tree_map(pad, r), jax.tree_util.tree_map(pad, params),
                                    self.spec.model)
            out.update({k: np.asarray(v)[:len(flat)].copy() for k, v in feats.items()})
        self._on_equilibrium(out, params)
        return out

    def _on_equilibrium(self, out: dict[str, np.ndarray], params: Any) -> None:
        """An orbit that sits still on an unstable equilibrium is not chaotic, periodic or a torus.

        A start exactly on a saddle (Lorenz's origin, the double-well Duffing's hilltop) or on its
        stable manifold stays there: its exponents are the saddle's eigenvalues, L1 > 0, which the
        exponent rules would call chaos. Where the field vanishes at the final state
        (``max |f| <= STILL_TOL (1 + |y|)``; a chaotic or periodic orbit's speed never comes near)
        and the orbit is no sink, the regime is UNDETERMINED: the start lies in no attractor's basin.
        """
        spec, y = self.spec, np.asarray(out["final_state"])
        if self._speed is None:
            f = spec.model.field
            self._speed = jax.jit(jax.vmap(lambda t, u, p: jnp.max(jnp.abs(f(t, u, p))),
                                           in_axes=(None, 0, batch_axes(params))))
        # Padded to a power of two, as the outputs are: few compiles.
        idx = bucket(len(y))
        padded = jax.tree_util.tree_map(lambda x: np.asarray(x)[idx] if np.ndim(x) > 0 else x, params)
        speed = np.asarray(self._speed(spec.t_transient + spec.t_measure, y[idx], padded))[:len(y)]
        still = speed <= STILL_TOL * (1.0 + np.max(np.abs(y), axis=-1))
        moved = [int(r) for r in (Regime.CHAOTIC, Regime.PERIODIC, Regime.QUASI_PERIODIC)]
        hit = still & np.isin(out["regime"], moved) & (out["status"] == Status.OK)
        out["regime"] = np.where(hit, np.int8(Regime.UNDETERMINED), out["regime"]).astype(out["regime"].dtype)

    def __call__(self, flat: np.ndarray) -> dict[str, np.ndarray]:
        flat = np.asarray(flat)
        out = self._run(flat)
        out["dt"] = np.full(len(flat), self.spec.dt)
        for level in range(1, self.spec.refine + 1):
            bad = np.flatnonzero(out["status"] != Status.OK)
            if bad.size == 0:
                break
            res = self._run(flat[bad], level)
            for k, v in res.items():
                out[k][bad] = v
            out["dt"][bad] = self.spec.benettin(level).dt
        if self.spec.uses_floquet:
            out["regime_exponents"] = out["regime"].copy()
        if self.spec.uses_evidence:
            self._evidence(flat, out)
        if self.spec.uses_floquet:
            self._floquet(flat, out)
        if self.spec.ensemble is not None:
            out["initial_state"] = self.spec.point_inputs(flat)[0]
        return out

    def _evidence(self, flat: np.ndarray, out: dict[str, np.ndarray]) -> None:
        """The evidence window of the points that need one; ``regime`` then uses it (``refine_regime``)."""
        from .._analysis.evidence import evidence_batch
        from .._analysis.regimes import NEEDS_EVIDENCE, refine_regime

        spec, ev_spec = self.spec, self.spec.evidence_spec()
        n, P = len(flat), ev_spec.n_peaks
        res = {"frequency": np.full((n, P), np.nan), "flags": np.zeros(n, np.int16), "converging": np.zeros(n, bool),
               "t_evidence": np.zeros(n), "state_end": out["final_state"].copy()}
        need = np.isin(out["regime"], [int(r) for r in NEEDS_EVIDENCE]) & (out["status"] == Status.OK)
        # the exponents' label, before the evidence refines it (its windows depend on it: evidence_batch)
        chaotic = self.exponent_chaotic = out["regime"] == int(Regime.CHAOTIC)
        y0, pvals = spec.point_inputs(flat)
        params = spec.make_params(**pvals)
        for dt in np.unique(out["dt"][need]):
            lanes = np.flatnonzero(need & (out["dt"] == dt))
            ev = evidence_batch(spec.model.field, out["final_state"], params, np.full(n, spec.t_transient + spec.t_measure),
                                float(dt), spec.t_measure, ev_spec, in_axes=batch_axes(params), lanes=lanes,
                                backend=spec.backend, chaotic=chaotic)
            for k in res:
                res[k][lanes] = ev[k][lanes]
        out["regime"], out["regime_evidence"] = refine_regime(out["regime"], res["flags"])
        out["frequency"] = res["frequency"]  # Hz: the model's time unit is the second
        out["converging"] = res["converging"].astype(np.int8)
        if spec.uses_floquet:  # where the evidence left each orbit (not stored): the Floquet search starts there
            out["_evidence_end"] = np.where(np.all(np.isfinite(res["state_end"]), axis=1)[:, None], res["state_end"],
                                            out["final_state"])
        # Early exits: a run-away measured its blocks_used blocks; a lane that
        # reached an equilibrium stopped there (exact exponents), NaN.
        used = np.where(out["exit"] == Exit.FULL_RUN, spec.t_measure,
                        np.where(out["exit"] == Exit.UNBOUNDED_EARLY, out["blocks_used"] * spec.benettin().t_block,
                                 np.nan))
        out["t_measure_used"] = used + res["t_evidence"]

    def _floquet(self, flat: np.ndarray, out: dict[str, np.ndarray]) -> None:
        """A cycle searched for at the end of every periodic, quasi-periodic or undetermined orbit; ``regime``
        then follows its multipliers (the rule: :mod:`helijax._bifurcation.floquet`). XLA, for any field;
        lanes refined to a smaller step are searched with that step."""
        from .._bifurcation.floquet import EXAMINED, OUTPUTS as FQ, floquet_outputs

        spec, n = self.spec, len(flat)
        res = {k: np.full(n, np.nan) for k in FQ if k != "regime"}
        res["floquet_status"] = np.full(n, -1, np.int8)
        res["floquet_verdict"] = np.zeros(n, np.int8)
        res["regime"] = out["regime"].copy()
        need = np.isin(out["regime"], [int(r) for r in EXAMINED]) & (out["status"] == Status.OK)
        _, pvals = spec.point_inputs(flat)
        params = spec.make_params(**pvals)
        start = out.pop("_evidence_end", out["final_state"])
        need &= self._autonomous(start, params)
        # From where the evidence left the orbit (up to max_windows windows later where it was still
        # converging: closer to a slowly attracting cycle), with the evidence's strongest line as the
        # period to try where the orbit does not return near its start (helijax._bifurcation.floquet).
        with np.errstate(divide="ignore", invalid="ignore"):
            hint = 1.0 / out["frequency"][:, 0]
        for dt in np.unique(out["dt"][need]):
            lanes = np.flatnonzero(need & (out["dt"] == dt))
            o = floquet_outputs(spec.model.field, start, params, out["regime"],
                                in_axes=batch_axes(params), evidence=np.maximum(out["regime_evidence"], 0),
                                lanes=lanes, t=spec.t_transient + spec.t_measure, h_max=float(dt),
                                period_hint=hint, devices=self.devices, backend=spec.backend)
            for k in res:
                res[k][lanes] = o[k][lanes]
        out.update(res)

    def _autonomous(self, y: np.ndarray, params: Any) -> np.ndarray:
        """Per lane: the field does not depend on time at ``y`` (a cycle of a forced field is no fixed point
        of the autonomous flow the shooting integrates: such lanes are not examined, status -1)."""
        spec, f = self.spec, self.spec.model.field
        t1 = spec.t_transient + spec.t_measure
        if self._tdep is None:
            self._tdep = jax.jit(jax.vmap(lambda u, p: jnp.max(jnp.abs(f(t1, u, p) - f(t1 + 0.377, u, p)))
                                          <= STILL_TOL * (1.0 + jnp.max(jnp.abs(f(t1, u, p)))),
                                          in_axes=(0, batch_axes(params))))
        idx = bucket(len(y))
        padded = jax.tree_util.tree_map(lambda x: np.asarray(x)[idx] if np.ndim(x) > 0 else x, params)
        ok = np.asarray(self._tdep(np.where(np.isfinite(y), y, 0.0)[idx], padded))[:len(y)]
        return ok


# --- the file layout -------------------------------------------------------------


def _variables(spec: SweepSpec):
    from .._store import Variable

    k, model = spec.k, spec.model
    ex, st = (("exponent", k),), (("state", model.n),)
    nanf = float("nan")
    units = list(dict.fromkeys(model.unit(c) for c in model.state_names))
    su = " or ".join(units)  # "rad/s or rad" for the helicopter
    helicopter = model.config_name == HELICOPTER_KEY
    growth = ("growth rate of block-mean |omega| (LSQ slope)" if helicopter else
              f"growth rate of the block-mean norm of ({', '.join(model.state_names[:model.runaway_dims or model.n])}) "
              "(LSQ slope)")
    gu = "rad/s^2" if helicopter else f"{model.unit(model.state_names[0])}/s"
    allv = {
        "lyapunov": [
            Variable("lyapunov", "float64", ex, "1/s", "Lyapunov exponents, descending (Benettin QR)", {}, nanf),
            Variable("lyapunov_stderr", "float64", ex, "1/s",
                     f"standard error of the exponents from {spec.n_blocks} block means", {}, nanf),
        ],
        "kaplan_yorke": [Variable("kaplan_yorke", "float64", (), "1", "Kaplan-Yorke dimension", {}, nanf)],
        "regime": [Variable("regime", "int8", (), "1", "dynamical regime", {
            **Regime.flag_attrs(), "description": "see helijax._analysis.regimes for the tolerances"}, -1)],
        "status": [Variable("status", "int8", (), "1", "integration outcome", Status.flag_attrs(), -1)],
        "final_state": [Variable("final_state", "float64", st, su, "state at the end of the run", {}, nanf)],
        "max_abs": [Variable("max_abs", "float64", (), su, "max |y|_inf over the measured run", {}, nanf)],
        "equilibrium": [Variable("equilibrium", "int8", (), "1", "known equilibrium the orbit converged to", {
            "flag_values": [-1] + list(range(len(spec.equilibria))),
            "flag_meanings": " ".join(["none", *spec.equilibria]),
            "description": f"final state within {EQUILIBRIUM_RTOL:g} relative of the equilibrium, on a sink"}, -1)],
        "dt": [Variable("dt", "float64", (), "s", "RK4 step used (dt/4, dt/16 where the spec's step diverged)",
                        {}, nanf)],
        "exit": [Variable("exit", "int8", (), "1", "how the point's run ended", {
            **Exit.flag_attrs(),
            "description": "equilibrium: converged, exponents are the Jacobian's eigenvalues there; "
                           "unbounded_early: run-away detected after part of t_measure (see helijax._engine.EarlyExit)"},
            -1)],
        "omega_growth": [
            Variable("omega_growth", "float64", (), gu, growth, {}, nanf),
            Variable("omega_growth_stderr", "float64", (), gu, "standard error of omega_growth", {}, nanf),
        ],
    }
    from .._analysis.evidence import EvidenceFlag

    allv.update({
        "frequency": [Variable("frequency", "float64", (("peak", spec.evidence_spec().n_peaks),), "Hz",
                               f"strongest frequencies of {spec.evidence_observable} over the evidence window "
                               "(refined NAFF-style; NaN: not significant or not examined)", {}, nanf)],
        "regime_evidence": [Variable("regime_evidence", "int16", (), "1", "evidence behind the regime", {
            **EvidenceFlag.flag_attrs(), "description": "see helijax._analysis.evidence and helijax._analysis.regimes.refine_regime"},
            -1)],
        "converging": [Variable("converging", "int8", (), "1",
                                "amplitude still changing at the end of the evidence budget", {
                                    "flag_values": [0, 1], "flag_meanings": "settled converging"}, -1)],
        "t_measure_used": [Variable("t_measure_used", "float64", (), "s",
                                    "time measured: the Lyapunov run's plus the evidence windows run", {}, nanf)],
    })
    from .._bifurcation.floquet import OUTPUTS as FQ, VERDICTS
    from .._bifurcation.shooting import CycleStatus

    fq = [Variable(k, "float64", (), u, d, {}, nanf) for k, (u, d) in FQ.items()
          if k not in ("regime", "floquet_status")]
    allv["floquet"] = [
        Variable("regime_exponents", "int8", (), "1", "dynamical regime by the Lyapunov exponents alone", {
            **Regime.flag_attrs(), "description": "before the evidence and the Floquet multipliers re-decided it "
                                                  "(regime); helijax._analysis.regimes.classify"}, -1),
        Variable("floquet_status", "int8", (), "1", FQ["floquet_status"][1], {
            **CycleStatus.flag_attrs(), "description": "-1: not examined"}, -1),
        Variable("floquet_verdict", "int8", (), "1", "what the Floquet multipliers say", {
            "flag_values": list(VERDICTS), "flag_meanings": " ".join(VERDICTS.values()),
            "description": "the rule: helijax._bifurcation.floquet (regime follows it)"}, -1),
        *fq,
    ]
    outs = [o for o in spec.outputs if o != "equilibrium" or spec.equilibria]
    ens = []
    if spec.ensemble is not None:
        from .._analysis.transients import settle_time_attrs

        cu = {"component_units": ";".join(model.unit(c) for c in model.state_names)}
        over = "over the settled blocks at the QR times (helijax._analysis.attractors.features)"
        ens = [
            Variable("initial_state", "float64", st, su, "the member's initial state", {
                "description": spec.ensemble.describe(), **cu}, nanf),
            Variable("settled_regime", "int8", (), "1", "regime of the blocks after the settle time", {
                **Regime.flag_attrs(), "description": "helijax._analysis.transients.settle; intermittent: never settled"}, -1),
            Variable("settle_time", "float64", (), "s", settle_time_attrs()["long_name"], {}, nanf),
            Variable("state_mean", "float64", st, su, f"time average of the state {over}", cu, nanf),
            Variable("state_mean_se", "float64", st, su, "standard error of state_mean (block scatter)",
                     cu, nanf),
            Variable("abs_mean", "float64", st, su, f"time average of |state| {over}", cu, nanf),
            Variable("abs_mean_se", "float64", st, su, "standard error of abs_mean (block scatter)",
                     cu, nanf),
            Variable("lyapunov_settled", "float64", ex, "1/s", "Lyapunov exponents over the settled blocks", {},
                     nanf),
            Variable("lyapunov_settled_stderr", "float64", ex, "1/s", "standard error of lyapunov_settled", {}, nanf),
            Variable("t_settled", "float64", (), "s", "length of the settled segment the averages are over", {}, nanf),
        ]
    return [v for o in outs for v in allv[o]] + ens
