"""The ``helijax`` command line. Nothing imports this module."""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

POINT_EPILOG = """\
examples:
  # Sect. 3.2: equilibria of Table 1 (T_t = 4 N) and the spectrum from the origin
  helijax point
  # the chaotic orbit near E2, spectrum only, machine-readable
  helijax point --y0 -54 -0.7 4 2 6 --lyapunov --json
  # Sect. 5: the controlled system of Eq. 16/19 with k = 18
  helijax point --I_x 0.29 --I_y 0.233 --I_z 0.236 --k 18 --beta 10 --equilibria
  # tail thrust trimmed by Eq. 13 instead of 4 N
  helijax point --T_t trim --equilibria

Every model parameter is an option named as in the paper (Table 1): --m, --I_x,
--K_beta, --tau, ...; also --T_m, --T_t (a number or 'trim'), --u_m, --u_t
(Eq. 10), --k, --beta, --t_on, --channel {u_lon,u_lat}, --sensor {a,b}.
Exponents are printed with their standard error (from block means) and the
exact check that the full spectrum sums to the divergence -2/tau (k = 0).
"""


class _Parser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line, without the usage block."""

    def error(self, message: str):  # noqa: D401
        if message.startswith("unrecognized arguments:"):
            from ._model import did_you_mean

            options = [s for a in self._actions for s in a.option_strings]
            for sub in self._subparsers._group_actions if self._subparsers else ():
                for p in getattr(sub, "choices", {}).values():
                    options += [s for a in p._actions for s in a.option_strings]
            bad = message.split(":", 1)[1].split()[0]
            message += did_you_mean(bad.split("=")[0], options)
        self.exit(2, f"{self.prog}: error: {message}\n")


def _add_point(sub) -> None:
    from ._lyapunov import Benettin

    p = sub.add_parser(
        "point",
        help="equilibria and/or Lyapunov spectrum for one parameter set",
        description="Equilibria (with eigenvalues and stability) and/or the Lyapunov "
        "spectrum (with standard errors) of Eq. 12/16 for one parameter set and state.",
        epilog=POINT_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--equilibria", action="store_true", help="only the equilibria")
    p.add_argument("--lyapunov", action="store_true", help="only the Lyapunov spectrum")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--y0", type=float, nargs=5, metavar=("WX", "WY", "WZ", "A", "B"),
                   default=[0.0] * 5, help="initial state (default: the origin)")
    g = p.add_argument_group("Lyapunov settings (Benettin/QR with RK4)")
    g.add_argument("--n-exponents", type=int, default=5, help="how many exponents, 1..5 (default 5)")
    g.add_argument("--dt", type=float, default=Benettin.dt, help="RK4 step, s (default %(default)s)")
    g.add_argument("--t-transient", type=float, default=Benettin.t_transient, help="s (default %(default)s)")
    g.add_argument("--t-measure", type=float, default=Benettin.t_measure, help="s (default %(default)s)")
    g.add_argument("--t-renorm", type=float, default=Benettin.t_renorm, help="QR interval, s (default %(default)s)")
    g.add_argument("--n-blocks", type=int, default=Benettin.n_blocks, help="blocks for the standard error")
    v = p.add_argument_group("regime evidence (an evidence window after the Lyapunov run; see helijax._analysis.evidence)")
    v.add_argument("--observable", default="omega_x", help="state component whose spectrum is analysed "
                   "(default %(default)s)")
    v.add_argument("--budget", type=float, default=4.0, help="most evidence windows of t_measure while the orbit "
                   "still converges, >= 1 (default %(default)s)")
    e = p.add_argument_group("equilibrium search")
    e.add_argument("--n-starts", type=int, default=4096, help="Newton starts (default %(default)s)")
    _add_model_options(p)
    p.set_defaults(func=_cmd_point)


def _add_model_options(p) -> None:
    """One option per model parameter, named as in the paper (read back by ``_params_from_args``)."""
    from ._model import CHANNELS, PARAM_NAMES, PARAM_UNITS, SENSORS, TABLE1

    m = p.add_argument_group("model parameters (Table 1 names; default: Table 1, T_t = 4 N)")
    for name in PARAM_NAMES:
        if name in ("channel", "sensor"):
            choices = CHANNELS if name == "channel" else SENSORS
            m.add_argument(f"--{name}", choices=choices, default=None)
            continue
        default = TABLE1[name][0] if name in TABLE1 else None
        hint = f"{PARAM_UNITS.get(name, '')}" + (f", default {default}" if default is not None else "")
        m.add_argument(f"--{name}", type=str, default=None, metavar="X", help=hint)


def _number(name: str, text: str) -> float | str:
    if name == "T_t" and text == "trim":
        return text
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"parameter {name!r} must be a number, got {text!r}") from None


def _params_from_args(args) -> Any:
    from ._model import PARAM_NAMES, HeliParams

    overrides: dict[str, Any] = {}
    for name in PARAM_NAMES:
        v = getattr(args, name, None)
        if v is None:
            continue
        overrides[name] = v if name in ("channel", "sensor") else _number(name, v)
    return HeliParams(**overrides)


def _cmd_point(args) -> int:
    import jax.numpy as jnp

    from ._equilibria import exact_exponents, find_equilibria
    import jax

    from ._engine import lyapunov_batch, resolve_backend
    from ._lyapunov import Benettin
    from ._model import divergence, parse_state, vector_field
    from ._status import Status

    params = _params_from_args(args)
    y0 = parse_state(args.y0)
    want_eq = args.equilibria or not args.lyapunov
    want_ly = args.lyapunov or not args.equilibria
    spec = None
    if want_ly:
        # Validate every setting before any compute starts.
        spec = Benettin(args.dt, args.t_transient, args.t_measure, args.t_renorm, args.n_blocks)
        if not 1 <= args.n_exponents <= 5:
            raise ValueError(f"--n-exponents must be in 1..5, got {args.n_exponents}")
        from ._analysis.evidence import EvidenceSpec, observable_index
        from ._model import STATE_NAMES

        ev_spec = EvidenceSpec(observable=observable_index(args.observable, STATE_NAMES), budget=args.budget)
    if want_eq and args.n_starts < 1:
        raise ValueError(f"--n-starts must be >= 1, got {args.n_starts}")

    out: dict[str, Any] = {"parameters": params.describe(), "y0": y0.tolist()}
    if want_eq:
        t = time.perf_counter()
        eq = find_equilibria(params, n_starts=args.n_starts)
        out["equilibria"] = [
            {
                "state": np.asarray(s).tolist(),
                "eigenvalues": [[float(z.real), float(z.imag)] for z in np.asarray(ev)],
                "label": lab,
                "residual": float(r),
                "eigenvalue_sum": float(np.sum(np.asarray(ev)).real),
            }
            for s, ev, lab, r in zip(eq.states, eq.eigenvalues, eq.labels, eq.residual)
        ]
        out["equilibria_search"] = {"n_starts": args.n_starts, "wall_s": time.perf_counter() - t}
    if want_ly:
        t = time.perf_counter()
        # The batch engine on one lane: the same code, hence the same bits, as
        # this point inside a sweep with the same settings (no early exit here:
        # a single point runs its full time).
        r = lyapunov_batch(vector_field, y0[None], params, k=args.n_exponents, spec=spec)
        evidence = _point_evidence(r, params, ev_spec, args) if args.n_exponents >= 2 else None
        r = jax.tree_util.tree_map(lambda x: x[0], r)
        lam = np.asarray(r.exponents)
        out["lyapunov"] = {
            "exponents": lam.tolist(),
            "stderr": np.asarray(r.stderr).tolist(),
            "kaplan_yorke": float(r.kaplan_yorke),
            "status": Status.describe(int(r.status)),
            "sum": float(np.sum(lam)),
            "divergence": float(divergence(params)) if float(params.k) == 0.0 else None,
            "final_state": np.asarray(r.final_state).tolist(),
            "settings": {"dt": spec.dt, "t_transient": spec.t_transient, "t_measure": spec.t_measure,
                         "t_renorm": spec.t_renorm, "n_blocks": spec.n_blocks, "method": "Benettin QR, RK4",
                         "backend": resolve_backend("auto")},
            "wall_s": time.perf_counter() - t,
            "evidence": evidence,
        }
        # An orbit that ends on an equilibrium has exact exponents: the real
        # parts of the Jacobian's eigenvalues there. Report them beside the
        # finite-time estimate so the reader sees its O(1/T) error.
        y_end = jnp.asarray(r.final_state)
        t_end = spec.t_transient + spec.t_measure
        exact = exact_exponents(vector_field, y_end, params, t_end) if int(r.status) == 0 else None
        if exact is not None:
            out["lyapunov"]["converged_to_equilibrium"] = {
                "state": np.asarray(y_end).tolist(),
                "residual": float(jnp.max(jnp.abs(vector_field(t_end, y_end, params)))),
                "exact_exponents": exact[: args.n_exponents].tolist(),
            }
    if args.json:
        print(json.dumps(out, allow_nan=True))
    else:
        _print_point(out)
    return 0


def _point_evidence(r, params, ev_spec, args) -> dict[str, Any]:
    """The regime of one point with the evidence behind it (``helijax._analysis.evidence``), as JSON-ready values."""
    from ._analysis.evidence import EvidenceFlag, regime_with_evidence
    from ._model import vector_field
    from ._analysis.regimes import Regime

    e = regime_with_evidence(vector_field, r, params, spec=ev_spec)
    freq = e["frequency"][0]
    return {
        "regime": Regime(int(e["regime"][0])).name.lower(),
        "regime_from_exponents": Regime(int(e["regime_exponents"][0])).name.lower(),
        "evidence": EvidenceFlag.describe(int(e["regime_evidence"][0])),
        "observable": args.observable,
        "frequencies_hz": [float(f) for f in freq[np.isfinite(freq)]],
        "amplitudes": [float(a) for a in e["amplitude"][0][np.isfinite(freq)]],
        "base_frequencies_hz": [float(f) for f in e["base_frequency"][0] if np.isfinite(f)],
        "frequency_tolerance_hz": 0.5 / ev_spec.window(args.t_measure),
        "k01": float(e["k01"][0]),
        "converging": bool(e["converging"][0]),
        "t_measure_used": float(e["t_measure_used"][0]),
    }


def _fmt_complex(re: float, im: float) -> str:
    return f"{re:+.4f}" if abs(im) < 1e-12 else f"{re:+.4f}{im:+.4f}j"


def _print_point(out: dict[str, Any]) -> None:
    from ._model import STATE_NAMES

    p = out["parameters"]
    print(f"parameters: I_x={p['I_x']:g} I_y={p['I_y']:g} I_z={p['I_z']:g}  T_m={p['T_m']:.4f} N  "
          f"T_t={p['T_t']:.4f} N  Q_m={p['Q_m']:.4f} N m  k={p['k']:g}")
    if "equilibria" in out:
        eqs = out["equilibria"]
        n = out["equilibria_search"]["n_starts"]
        print(f"\n{len(eqs)} equilibria in the search box (from {n} Newton starts):")
        hdr = "  ".join(f"{s:>10}" for s in STATE_NAMES)
        print(f"  {'#':>2}  {hdr}  label")
        for i, e in enumerate(eqs):
            st = "  ".join(f"{v:10.5f}" for v in e["state"])
            print(f"  {i:>2}  {st}  {e['label']}")
            evs = ", ".join(_fmt_complex(a, b) for a, b in e["eigenvalues"])
            print(f"      eigenvalues: {evs}   (sum {e['eigenvalue_sum']:+.6f}, |f(E)| {e['residual']:.1e})")
    if "lyapunov" in out:
        ly = out["lyapunov"]
        s = ly["settings"]
        print(f"\nLyapunov spectrum from y0={out['y0']} ({s['method']}, dt={s['dt']} s, "
              f"transient {s['t_transient']} s, measured {s['t_measure']} s, QR every {s['t_renorm']} s):")
        if ly["status"] != "ok":
            print(f"  orbit failed: {ly['status']} (exponents are NaN); last state {ly['final_state']}")
        for i, (lam, err) in enumerate(zip(ly["exponents"], ly["stderr"]), 1):
            print(f"  L{i} = {lam:+.4f} ± {err:.4f}  1/s")
        print(f"  Kaplan-Yorke dimension: {ly['kaplan_yorke']:.4f}")
        if ly["divergence"] is not None and len(ly["exponents"]) == 5:
            print(f"  sum = {ly['sum']:+.8f}  (exact: divergence -2/tau = {ly['divergence']:+.8f})")
        print(f"  ± is one standard error from {s['n_blocks']} block means")
        ev = ly.get("evidence")
        if ev:
            print(f"  regime: {ev['regime']}  (exponents alone: {ev['regime_from_exponents']}; "
                  f"evidence: {ev['evidence']})")
            if ev["frequencies_hz"]:
                fs = ", ".join(f"{f:.5f} ({a:.2g})" for f, a in zip(ev["frequencies_hz"], ev["amplitudes"]))
                print(f"  {ev['observable']} spectrum, Hz (amplitude): {fs}")
                bs = ", ".join(f"{f:.5f}" for f in ev["base_frequencies_hz"]) or "none"
                print(f"  base frequencies: {bs}  (peaks matched within {ev['frequency_tolerance_hz']:.2g} Hz)")
                k01 = (f"0-1 test K = {ev['k01']:.2f} (chaos > 0.5)" if np.isfinite(ev["k01"]) else
                       "0-1 test not run (too few periods of the strongest line in the window)")
                print(f"  {k01}; amplitude "
                      f"{'still converging' if ev['converging'] else 'settled'}; "
                      f"measured {ev['t_measure_used']:g} s in all")
        conv = ly.get("converged_to_equilibrium")
        if conv:
            exact = ", ".join(f"{v:+.4f}" for v in conv["exact_exponents"])
            print(f"  the orbit converged to an equilibrium (|f| = {conv['residual']:.1e}); its exact exponents,")
            print(f"  the real parts of the Jacobian's eigenvalues there, are: {exact}")


def _add_run(sub) -> None:
    p = sub.add_parser(
        "run",
        help="run a sweep script (sweeps/NAME.py) into an HDF5 file",
        description="Run a sweep script: the same as `python SCRIPT --out FILE.h5 ...`.",
        epilog="example:\n  helijax run sweeps/fig6c_inertia_map.py --out fig6c.h5 --resolution 32\n"
        "  helijax run sweeps/fig6c_inertia_map.py --out fig6c.h5 --resume   # after Ctrl-C or a crash\n"
        "  helijax run sweeps/fig6c_inertia_map.py --out fig6c.h5 --executor dask-local --workers 2\n"
        "  helijax run sweeps/fig6c_inertia_map.py --out fig6c.h5 --executor dask --scheduler tls://HOST:8786 \\\n"
        "      --tls-ca-file ca.pem --tls-cert client.pem --tls-key client.key\n"
        "`helijax run SCRIPT --help` lists every option of the script.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("script", help="a sweep script defining build(resolution) -> SweepSpec")
    p.add_argument("args", nargs=argparse.REMAINDER,
                   help="--out FILE.h5 [--resolution N] [--resume] [--executor {in-process,dask-local,dask}] "
                   "[--workers N] [--scheduler ADDRESS] [--tls-ca-file F --tls-cert F --tls-key F]")
    p.set_defaults(func=_cmd_run)


def _cmd_run(args) -> int:
    from ._sweep.scripts import load_sweep_script, sweep_main

    build = load_sweep_script(args.script)
    return sweep_main(build, args.args, script=args.script, prog=f"helijax run {args.script}")


def _add_reproduce(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="run every figure of the paper and write DIR/report.md",
        description="Run the sweeps of Figs. 3-7, compare every quantitative claim of the paper with the "
        "computed value, and write DIR/report.md with the figures embedded.",
        epilog="examples:\n  helijax reproduce --quick --out repro      # coarse grids, about 5 min on 2 cores\n"
        "  helijax reproduce --full --out repro-full  # publication resolution, resumable\n"
        "  helijax reproduce --quick --backend xla --out repro-xla   # the same in XLA's arithmetic",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--quick", dest="mode", action="store_const", const="quick", help="coarse grids (default)")
    g.add_argument("--full", dest="mode", action="store_const", const="full", help="publication resolution")
    # Tiny grids and short runs, for the installed-wheel test: exercises everything, its numbers mean nothing.
    g.add_argument("--smoke", dest="mode", action="store_const", const="smoke", help=argparse.SUPPRESS)
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--backend", choices=("native", "xla", "auto"), default="auto",
                   help="where the Lyapunov runs go: native (numba threads, CPU), xla (jit + vmap), or auto "
                        "(native on a CPU; default). Orbits may differ between them; verdicts must not")
    p.add_argument("--reuse", action="store_true",
                   help="keep the result files in DIR/data whose config matches (a file of another config is "
                        "refused) and rewrite the report from them: e.g. after an upgrade of helijax's rules")
    p.set_defaults(func=_cmd_reproduce, mode="quick")


def _cmd_reproduce(args) -> int:
    from ._report import main_reproduce

    return main_reproduce(args.mode, args.out, progress=not args.no_progress, backend=args.backend,
                          reuse=args.reuse)


def _add_report_table(sub) -> None:
    p = sub.add_parser("report-table", help="copy the report's claims table into the README",
                       description="Write the claims table of REPORT into README, between its report-table markers "
                                   "(--check: only say whether the copy is current; exit 1 if not).")
    p.add_argument("--report", default="docs/report_quick.md", help="the report (default: %(default)s)")
    p.add_argument("--readme", default="README.md", help="the README (default: %(default)s)")
    p.add_argument("--check", action="store_true", help="compare only; exit status 1 where they differ")
    p.set_defaults(func=_cmd_report_table)


def _cmd_report_table(args) -> int:
    from ._report import sync_readme

    same = sync_readme(args.report, args.readme, check=args.check)
    state = "current" if same else ("differs from " + args.report if args.check else "updated from " + args.report)
    print(f"{args.readme}: report table {state}")
    return 1 if args.check and not same else 0


def _add_plot(sub) -> None:
    p = sub.add_parser(
        "plot",
        help="PNG figures from a sweep or runs file",
        description="Write every applicable figure of a helijax HDF5 file as PNG: maps with regime contours, "
        "regime maps, basins, spectra with error bands, time series, 3-D phase portraits.",
        epilog="examples:\n  helijax plot fig6c.h5 --out figures/\n  helijax plot fig6c.h5 --overlay curves.h5   # bifurcation curves from helijax continue --curves",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", help="a helijax .h5 file")
    p.add_argument("--out", default=None, help="output directory (default: beside the file)")
    p.add_argument("--overlay", default=None, metavar="CURVES.h5",
                   help="draw the bifurcation curves of a `helijax continue --curves` file over the 2-D maps")
    p.set_defaults(func=_cmd_plot)


def _cmd_plot(args) -> int:
    import os

    if not os.path.isfile(args.file):
        raise ValueError(f"no such file: {args.file}")
    try:
        from .plot import plot_file
    except ImportError as exc:
        raise ValueError(f"plotting needs matplotlib: pip install 'helijax[plot]' ({exc})") from None
    if args.overlay is not None and not os.path.isfile(args.overlay):
        raise ValueError(f"no such file: {args.overlay}")
    if args.out:
        os.makedirs(args.out, exist_ok=True)
    for path in plot_file(args.file, args.out, overlay=args.overlay):
        print(path)
    return 0


def _add_file_command(sub, name: str, func, file_help: str, *, help: str, description: str,
                      example: str = "fig6c.h5") -> None:
    """A subcommand whose one argument is a sweep file."""
    p = sub.add_parser(name, help=help, description=description, epilog=f"example:\n  helijax {name} {example}",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", help=file_help)
    p.set_defaults(func=func)


def _add_status(sub) -> None:
    _add_file_command(sub, "status", _cmd_status, "a helijax sweep .h5 file",
                      help="progress, ETA and executor of a sweep file, running or not",
                      description="Print how far a sweep file is (tiles and points done), whether a process is "
                      "writing it, its executor, the rate of this run and the ETA. Reads only; safe while the "
                      "sweep runs.")


def _cmd_status(args) -> int:
    from ._store import format_status, sweep_status

    print(format_status(sweep_status(args.file)))
    return 0


def _add_continue(sub) -> None:
    from ._bifurcation.cli import add_parser

    add_parser(sub, _add_model_options)
    sub.choices["continue"].set_defaults(func=_cmd_continue)


def _cmd_continue(args) -> int:
    from ._bifurcation.cli import cmd_continue

    return cmd_continue(args, _params_from_args(args))


def _add_attractors(sub) -> None:
    _add_file_command(sub, "attractors", _cmd_attractors, "a finished helijax ensemble sweep .h5 file",
                      help="recompute the attractors and regime fractions of a finished ensemble sweep file",
                      description="Recompute the whole-sweep datasets of an ensemble sweep (regime_fraction "
                      "with its Wilson bounds; attractor, n_attractors, attractor_fraction, ... of "
                      "helijax._analysis.attractors) from the members stored in FILE, and replace them in place. "
                      "Crash-safe: a kill keeps every tile; run it again.",
                      example="fig6a_fractions.h5")


def _cmd_attractors(args) -> int:
    from ._sweep import recompute_attractors

    out = recompute_attractors(args.file)
    print(f"{out['path']}: {len(out['datasets'])} datasets recomputed ({', '.join(out['datasets'])})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="helijax", description="Sweeps of the hover attitude dynamics of a small helicopter.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_point(sub)
    _add_run(sub)
    _add_reproduce(sub)
    _add_plot(sub)
    _add_report_table(sub)
    _add_status(sub)
    _add_continue(sub)
    _add_attractors(sub)
    from ._explore.cli import add_explore_parser

    add_explore_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from ._errors import HelijaxError

    try:
        return args.func(args)
    except (HelijaxError, ValueError) as exc:
        print(f"helijax {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"helijax {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
