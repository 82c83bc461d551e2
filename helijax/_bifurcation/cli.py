"""``helijax continue``: branches of equilibria or cycles in one parameter, their bifurcations, and curves in two."""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

CONTINUE_EPILOG = """\
examples:
  # E1 at I_x=0.29, I_y=0.55, I_z=0.5 continued in I_z over [0.01, 1] (both ways from 0.5)
  helijax continue --I_x 0.29 --I_y 0.55 --I_z 0.5 --parameter I_z --span 0.01 1 --stable-only
  # ... and each fold/Hopf point found continued in I_y: the curves of Fig. 6c's plane
  helijax continue --I_x 0.29 --I_y 0.55 --I_z 0.5 --parameter I_z --span 0.01 1 --stable-only \\
      --curve I_y 0.01 1 --curves curves.h5 --out branches.h5
  helijax plot fig6c.h5 --overlay curves.h5
  # the cycle through a state (e.g. a sweep's final_state) continued in I_z, and its NS / PD / fold of
  # cycles continued in I_y (the curves go to the same --curves file; --out gets the cycle branches)
  helijax continue --I_x 0.29 --I_y 0.1 --I_z 0.18 --parameter I_z --span 0.06 0.18 \
      --cycle-y0 WX WY WZ A B --curve I_y 0.01 0.35 --curves cycle_curves.h5

Without --y0, every equilibrium that find_equilibria finds at the start is continued, in one batched call.
Events: fold (a real eigenvalue crosses 0, the branch turns), hopf (a complex pair crosses the imaginary
axis; l1 < 0 supercritical, l1 > 0 subcritical), branch_point (det J changes sign without a turn).
With --cycle-y0: fold (of cycles: a multiplier through +1), period_doubling (through -1), neimark_sacker
(a complex pair through the unit circle, with its angle); a branch that comes back to its first cycle ends "closed".
"""


def add_parser(sub, add_model_options) -> None:
    p = sub.add_parser(
        "continue",
        help="continue equilibria in a parameter: fold and Hopf points, curves in two parameters",
        description="Pseudo-arclength continuation of the equilibria of Eq. 12/16 in one parameter, with fold "
        "and Hopf points (first Lyapunov coefficient) and their continuation in a second parameter.",
        epilog=CONTINUE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--parameter", required=True, help="the continued parameter (a Table 1 name, e.g. I_z)")
    p.add_argument("--span", type=float, nargs=2, required=True, metavar=("LO", "HI"),
                   help="the range; the branch runs from the parameter's value toward each end")
    p.add_argument("--y0", type=float, nargs=5, default=None, metavar=("WX", "WY", "WZ", "A", "B"),
                   help="one equilibrium to continue (default: every one find_equilibria finds)")
    p.add_argument("--stable-only", action="store_true", help="continue only the stable equilibria found")
    p.add_argument("--cycle-y0", type=float, nargs=5, default=None, metavar=("WX", "WY", "WZ", "A", "B"),
                   help="continue the cycle through (near) this state instead of equilibria (find_cycle, then "
                   "continue_cycle; with --curve its fold/PD/NS points are continued in the second parameter)")
    p.add_argument("--cycle-steps", type=int, default=256, help="RK4 steps per period of the cycles (default %(default)s)")
    p.add_argument("--n-starts", type=int, default=1024, help="Newton starts of the search (default %(default)s)")
    p.add_argument("--curve", nargs=3, default=None, metavar=("NAME", "LO", "HI"),
                   help="continue every refined fold/Hopf point in a second parameter NAME over [LO, HI]")
    p.add_argument("--curves", default=None, help="HDF5 file for the --curve results (helijax plot --overlay)")
    p.add_argument("--out", default=None, help="HDF5 'branches' file for the branches")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    s = p.add_argument_group("continuation settings")
    s.add_argument("--ds", type=float, default=0.01, help="first arclength step (default %(default)s)")
    s.add_argument("--ds-max", type=float, default=0.5, help="largest arclength step (default %(default)s)")
    s.add_argument("--max-steps", type=int, default=1500, help="steps per direction (default %(default)s)")
    s.add_argument("--max-norm", type=float, default=200.0,
                   help="stop where |y| passes this (default %(default)s)")
    add_model_options(p)
    p.set_defaults(func=cmd_continue)


def _value(params, name: str) -> float:
    from .continuation import _field_of, _get

    return float(np.asarray(_get(params, _field_of(params, name))))


def cmd_continue(args, params) -> int:
    from .continuation import (ContinuationError, _check_span, _field_of, continue_all, continue_curve,
                                continue_equilibrium, save_branches, save_curves)
    from .._equilibria import Stability, find_equilibria
    from .._model import parse_state, vector_field

    # Every input is checked before any computation starts.
    _field_of(params, args.parameter)
    lo, hi = sorted(_check_span(args.span))
    v0 = _value(params, args.parameter)
    if not lo <= v0 <= hi:
        raise ContinuationError(f"{args.parameter} = {v0:g} lies outside --span [{lo:g}, {hi:g}]: set --{args.parameter}")
    if args.curve is not None:
        if args.curves is None:
            raise ContinuationError("--curve needs --curves FILE.h5 for the curves")
        cname = args.curve[0]
        _field_of(params, cname)
        if cname == args.parameter:
            raise ContinuationError(f"--curve needs a second parameter, not {cname!r} again")
        try:
            clo, chi = sorted(_check_span((float(args.curve[1]), float(args.curve[2]))))
        except ValueError as exc:
            raise ContinuationError(f"--curve: {exc}") from None
        cv = _value(params, cname)
        if not clo <= cv <= chi:
            raise ContinuationError(f"{cname} = {cv:g} lies outside --curve [{clo:g}, {chi:g}]")
    if args.n_starts < 1:
        raise ContinuationError(f"--n-starts must be >= 1, got {args.n_starts}")
    # t = inf: a switched controller in its on state, as find_equilibria evaluates it (Eq. 16 with Eq. 19).
    kw = dict(t=float("inf"), ds=args.ds, ds_max=args.ds_max, max_steps=args.max_steps, max_norm=args.max_norm)
    ends = [e for e in (lo, hi) if e != v0]
    if args.cycle_y0 is not None:
        return _cycles(args, params, v0, (lo, hi), ends, (cname, clo, chi, cv) if args.curve is not None else None)

    t0 = time.perf_counter()
    if args.y0 is not None:
        starts, labels = parse_state(args.y0)[None], ["given"]
        branches = [[continue_equilibrium(vector_field, starts[0], params, args.parameter, (v0, e), **kw)
                     for e in ends]]
    else:
        eq = find_equilibria(params, n_starts=args.n_starts)
        keep = [i for i, lab in enumerate(eq.labels) if Stability(lab).is_sink or not args.stable_only]
        if not keep:
            raise ContinuationError(f"no {'stable ' if args.stable_only else ''}equilibrium found at "
                                    f"{args.parameter} = {v0:g}")
        starts, labels = np.asarray(eq.states)[keep], [eq.labels[i] for i in keep]
        per_end = [continue_all(vector_field, starts, params, args.parameter, (v0, e), **kw) for e in ends]
        branches = [[per_end[d][k] for d in range(len(ends))] for k in range(len(keep))]

    curves = []
    if args.curve is not None:
        for bs in branches:
            for b in bs:
                if isinstance(b, str):
                    continue
                for e in b.events:
                    if e.kind not in ("fold", "hopf") or not e.refined:
                        continue
                    pe = params.replace(**{args.parameter: e.parameter})
                    for end in [x for x in (clo, chi) if x != cv]:
                        c = continue_curve(vector_field, e, pe, (cname, args.parameter), (cv, end), free=0,
                                           box=((clo, chi), (lo, hi)), max_norm=1e3, t=float("inf"))
                        curves.append(c)
    wall = time.perf_counter() - t0

    out: dict[str, Any] = {"parameters": params.describe(), "parameter": args.parameter, "span": [lo, hi],
                           "start_value": v0, "wall_s": wall, "equilibria": []}
    for s, lab, bs in zip(starts, labels, branches):
        out["equilibria"].append({"state": np.asarray(s).tolist(), "label": lab,
                                  "branches": [b if isinstance(b, str) else b.describe() for b in bs]})
    if curves:
        out["curves"] = [{"kind": c.kind, "parameters": list(c.parameters), "end": c.end,
                          "n_points": int(len(c.points)), "first": np.asarray(c.points[0]).tolist(),
                          "last": np.asarray(c.points[-1]).tolist(),
                          "max_residual": float(np.max(np.asarray(c.residual)))} for c in curves]
    if args.out:
        save_branches(args.out, [b for bs in branches for b in bs if not isinstance(b, str)],
                      {"parameters": params.describe(), "span": [lo, hi]})
        out["branches_file"] = args.out
    if args.curve is not None:
        save_curves(args.curves, curves, {"parameters": params.describe()})
        out["curves_file"] = args.curves
    if args.json:
        for eqd in out["equilibria"]:
            for b in eqd["branches"]:
                if isinstance(b, dict):
                    b.pop("params", None), b.pop("stable", None)  # the arrays live in --out
        print(json.dumps(out, allow_nan=True))
    else:
        _print(out, branches)
    return 0


def _print(out: dict[str, Any], branches) -> None:
    name = out["parameter"]
    print(f"continuation in {name} over [{out['span'][0]:g}, {out['span'][1]:g}] from {name} = "
          f"{out['start_value']:g} ({out['wall_s']:.1f} s)")
    for k, (eqd, bs) in enumerate(zip(out["equilibria"], branches)):
        st = ", ".join(f"{v:.4f}" for v in eqd["state"])
        print(f"\n#{k} {eqd['label']} [{st}]")
        for b in bs:
            if isinstance(b, str):
                print(f"  {b}")
                continue
            p = np.asarray(b.params)
            iv = b.stability_interval()
            stab = f"stable on [{iv[0]:.6g}, {iv[1]:.6g}]" if iv else "unstable at the start"
            print(f"  toward {name} = {p[-1]:.6g}: {len(b)} points, ends: {b.end}; {stab}; "
                  f"max|f| {float(np.max(np.asarray(b.residual))):.1e}")
            for e in b.events:
                extra = (f" l1 = {e.coefficient:+.4g} ({e.criticality}), omega0 = {e.frequency:.4g}"
                         if e.kind == "hopf" else f" a = {e.coefficient:+.4g}" if e.kind == "fold" else "")
                print(f"    {e.kind:<12} {name} = {e.parameter:.8g}{extra}"
                      f"{'' if e.refined else '  (not refined: secant estimate)'}")
    for c in out.get("curves", []):
        print(f"  {c['kind']} curve in ({', '.join(c['parameters'])}): {c['n_points']} points from "
              f"({c['first'][0]:.4f}, {c['first'][1]:.4f}) to ({c['last'][0]:.4f}, {c['last'][1]:.4f}), "
              f"ends: {c['end']}")
    for key in ("branches_file", "curves_file"):
        if key in out:
            print(f"wrote {out[key]}")


def _cycles(args, params, v0: float, span, ends, curve) -> int:
    """``--cycle-y0``: the cycle's branch in ``--parameter``, and its bifurcations' curves in the ``--curve`` parameter."""
    from .continuation import save_curves
    from .cycle_branches import continue_cycle, save_cycle_branches
    from .cycle_curves import continue_cycle_curve
    from .shooting import CycleError, CycleStatus, Shooting, find_cycle
    from .._model import parse_state, vector_field

    if args.cycle_steps < 8:
        raise CycleError(f"--cycle-steps must be >= 8, got {args.cycle_steps}")
    spec = Shooting(steps=args.cycle_steps)
    y0 = parse_state(args.cycle_y0, "--cycle-y0")
    t0 = time.perf_counter()
    c = find_cycle(vector_field, y0, params, spec=spec)
    if not c.converged:
        raise CycleError(f"no cycle through --cycle-y0 at {args.parameter} = {v0:g} "
                         f"(find_cycle: {CycleStatus.describe(c.status)})")
    dp = abs(span[1] - span[0]) / 200
    branches = [continue_cycle(vector_field, c, params, args.parameter, (v0, e), spec=spec, dp_max=dp, ds_max=1.0,
                               max_steps=args.max_steps) for e in ends]
    curves = []
    if curve is not None:
        cname, clo, chi, cvv = curve
        for b in branches:
            for e in b.events:
                if e.kind not in ("fold", "period_doubling", "neimark_sacker") or not e.refined:
                    continue
                pe = params.replace(**{args.parameter: e.parameter})
                for end in [x for x in (clo, chi) if x != cvv]:
                    curves.append(continue_cycle_curve(vector_field, e, pe, (cname, args.parameter), (cvv, end),
                                                       spec=spec, box=((clo, chi), span), max_steps=args.max_steps))
    wall = time.perf_counter() - t0
    out: dict[str, Any] = {"parameters": params.describe(), "parameter": args.parameter, "span": list(span),
                           "start_value": v0, "wall_s": wall, "cycle": c.describe(),
                           "cycle_branches": [{k: v for k, v in b.describe().items() if k not in ("params", "periods",
                                                                                                   "stable")}
                                              for b in branches],
                           "curves": [cc.describe() for cc in curves]}
    if args.out:
        save_cycle_branches(args.out, branches, {"parameters": params.describe(), "span": list(span)})
        out["branches_file"] = args.out
    if curve is not None:
        save_curves(args.curves, curves, {"parameters": params.describe()})
        out["curves_file"] = args.curves
    if args.json:
        print(json.dumps(out, allow_nan=True))
        return 0
    name = args.parameter
    print(f"cycle at {name} = {v0:g}: period {float(c.period):.6f}, max nontrivial |mu| {float(c.max_multiplier):.6f} "
          f"({'stable' if bool(c.stable) else 'unstable'}); continued over [{span[0]:g}, {span[1]:g}] ({wall:.1f} s)")
    for b in branches:
        p = np.asarray(b.params)
        print(f"  toward {name} = {p[-1]:.6g}: {len(b)} cycles, ends: {b.end}")
        for e in b.events:
            extra = f", angle {e.angle:.4f}" if e.kind == "neimark_sacker" else ""
            print(f"    {e.kind:<16} {name} = {e.parameter:.8g}, T = {e.period:.6f}{extra}"
                  f"{'' if e.refined else '  (not refined)'}")
    for cc in out["curves"]:
        print(f"  {cc['kind']} curve in ({', '.join(cc['parameters'])}): {cc['n_points']} points from "
              f"({cc['first'][0]:.4f}, {cc['first'][1]:.4f}) to ({cc['last'][0]:.4f}, {cc['last'][1]:.4f}), "
              f"ends: {cc['end']}")
    for key in ("branches_file", "curves_file"):
        if key in out:
            print(f"wrote {out[key]}")
    return 0
