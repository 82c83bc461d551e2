"""helijax: JAX sweeps of the hover attitude dynamics of a small-scale helicopter.

The public API; everything else lives in private modules.
"""

from importlib.metadata import PackageNotFoundError as _PackageNotFoundError, version as _version

from ._runtime import configure as _configure

# float64, one JAX device per CPU core, reproducible arithmetic: see _runtime.
_configure()

from ._equilibria import Equilibria as Equilibria  # noqa: E402
from ._equilibria import Stability as Stability  # noqa: E402
from ._equilibria import classify_eigenvalues as classify_eigenvalues  # noqa: E402
from ._equilibria import find_equilibria as find_equilibria  # noqa: E402
from ._equilibria import jacobian as jacobian  # noqa: E402
from ._integrate import RK4 as RK4  # noqa: E402
from ._integrate import Solver as Solver  # noqa: E402
from ._integrate import Trajectory as Trajectory  # noqa: E402
from ._integrate import simulate as simulate  # noqa: E402
from ._engine import EarlyExit as EarlyExit  # noqa: E402
from ._engine import lyapunov_batch as lyapunov_batch  # noqa: E402
from ._lyapunov import Benettin as Benettin  # noqa: E402
from ._lyapunov import LyapunovResult as LyapunovResult  # noqa: E402
from ._lyapunov import kaplan_yorke as kaplan_yorke  # noqa: E402
from ._lyapunov import lyapunov_spectrum as lyapunov_spectrum  # noqa: E402
from ._model import EULER_NAMES as EULER_NAMES  # noqa: E402
from ._model import PARAM_NAMES as PARAM_NAMES  # noqa: E402
from ._model import STATE_NAMES as STATE_NAMES  # noqa: E402
from ._model import TABLE1 as TABLE1  # noqa: E402
from ._model import HeliParams as HeliParams  # noqa: E402
from ._model import batch_axes as batch_axes  # noqa: E402
from ._model import divergence as divergence  # noqa: E402
from ._model import euler_rates as euler_rates  # noqa: E402
from ._model import vector_field as vector_field  # noqa: E402
from ._model import vector_field_euler as vector_field_euler  # noqa: E402
from ._system import Model as Model  # noqa: E402
from . import models as models  # noqa: E402
from ._analysis.regimes import Regime as Regime  # noqa: E402
from ._analysis.evidence import EvidenceFlag as EvidenceFlag  # noqa: E402
from ._analysis.evidence import EvidenceSpec as EvidenceSpec  # noqa: E402
from ._analysis.evidence import regime_with_evidence as regime_with_evidence  # noqa: E402
from ._errors import EvidenceError as EvidenceError  # noqa: E402
from ._analysis.regimes import classify as classify  # noqa: E402
from ._analysis.regimes import regime_outputs as regime_outputs  # noqa: E402
from ._runtime import runtime_info as runtime_info  # noqa: E402
from ._store import load as load  # noqa: E402
from ._sweep import Axis as Axis  # noqa: E402
from ._sweep.ensemble import Ensemble as Ensemble  # noqa: E402
from ._sweep.refinement import Refinement as Refinement  # noqa: E402
from ._sweep.rounds import Sequential as Sequential  # noqa: E402
from ._errors import SweepError as SweepError  # noqa: E402
from ._sweep import SweepSpec as SweepSpec  # noqa: E402
from ._sweep import OUTPUTS as OUTPUTS  # noqa: E402
from ._sweep import EVIDENCE_OUTPUTS as EVIDENCE_OUTPUTS  # noqa: E402
from ._sweep import DEFAULT_OUTPUTS as DEFAULT_OUTPUTS  # noqa: E402
from ._sweep.runs import Run as Run  # noqa: E402
from ._sweep.runs import RunsSpec as RunsSpec  # noqa: E402
from ._sweep.scripts import run_spec as run_spec  # noqa: E402
from ._sweep import run_sweep as run_sweep  # noqa: E402
from ._sweep.scripts import sweep_main as sweep_main  # noqa: E402
from ._errors import ClusterError as ClusterError  # noqa: E402
from ._errors import FieldError as FieldError  # noqa: E402
from ._errors import HelijaxError as HelijaxError  # noqa: E402
from ._status import Exit as Exit  # noqa: E402
from ._status import Status as Status  # noqa: E402
from ._bifurcation.continuation import Branch as Branch  # noqa: E402
from ._bifurcation.continuation import ContinuationError as ContinuationError  # noqa: E402
from ._bifurcation.continuation import Curve as Curve  # noqa: E402
from ._bifurcation.continuation import Event as BifurcationEvent  # noqa: E402
from ._bifurcation.continuation import continue_all as continue_all  # noqa: E402
from ._bifurcation.continuation import continue_curve as continue_curve  # noqa: E402
from ._bifurcation.continuation import continue_equilibrium as continue_equilibrium  # noqa: E402
from ._bifurcation.continuation import load_curves as load_curves  # noqa: E402
from ._bifurcation.shooting import Cycle as Cycle  # noqa: E402
from ._bifurcation.shooting import CycleError as CycleError  # noqa: E402
from ._bifurcation.shooting import CycleStatus as CycleStatus  # noqa: E402
from ._bifurcation.shooting import Shooting as Shooting  # noqa: E402
from ._bifurcation.shooting import find_cycle as find_cycle  # noqa: E402
from ._bifurcation.shooting import find_cycles as find_cycles  # noqa: E402
from ._bifurcation.shooting import floquet as floquet  # noqa: E402
from ._bifurcation.floquet import floquet_outputs as floquet_outputs  # noqa: E402
from ._bifurcation.cycle_branches import CycleBranch as CycleBranch  # noqa: E402
from ._bifurcation.cycle_branches import CycleEvent as CycleEvent  # noqa: E402
from ._bifurcation.cycle_branches import continue_cycle as continue_cycle  # noqa: E402
from ._bifurcation.cycle_branches import load_cycle_branches as load_cycle_branches  # noqa: E402
from ._bifurcation.cycle_branches import save_cycle_branches as save_cycle_branches  # noqa: E402
from ._bifurcation.cycle_curves import CycleCurve as CycleCurve  # noqa: E402
from ._bifurcation.cycle_curves import continue_cycle_curve as continue_cycle_curve  # noqa: E402
from ._analysis.attractors import Features as Features  # noqa: E402
from ._analysis.attractors import attractor_outputs as attractor_outputs  # noqa: E402
from ._analysis.attractors import features as attractor_features  # noqa: E402
from ._analysis.attractors import find_symmetries as find_symmetries  # noqa: E402
from ._analysis.attractors import polish_equilibria as polish_equilibria  # noqa: E402
from ._analysis.attractors import symmetry_defects as symmetry_defects  # noqa: E402
from ._analysis.basins import basin_entropy as basin_entropy  # noqa: E402
from ._analysis.transients import settle as settle  # noqa: E402

__all__ = [
    "Axis",
    "Benettin",
    "BifurcationEvent",
    "Branch",
    "ClusterError",
    "ContinuationError",
    "Curve",
    "Cycle",
    "CycleBranch",
    "CycleCurve",
    "CycleError",
    "CycleEvent",
    "CycleStatus",
    "DEFAULT_OUTPUTS",
    "DaskExecutor",
    "EULER_NAMES",
    "EVIDENCE_OUTPUTS",
    "EarlyExit",
    "Ensemble",
    "Equilibria",
    "EvidenceError",
    "EvidenceFlag",
    "EvidenceSpec",
    "Exit",
    "Features",
    "FieldError",
    "HeliParams",
    "HelijaxError",
    "LyapunovResult",
    "Model",
    "OUTPUTS",
    "PARAM_NAMES",
    "RK4",
    "Refinement",
    "Regime",
    "Run",
    "RunsSpec",
    "STATE_NAMES",
    "Sequential",
    "Shooting",
    "Solver",
    "Stability",
    "Status",
    "SweepError",
    "SweepSpec",
    "TABLE1",
    "Trajectory",
    "attractor_features",
    "attractor_outputs",
    "basin_entropy",
    "batch_axes",
    "classify",
    "classify_eigenvalues",
    "continue_all",
    "continue_curve",
    "continue_cycle",
    "continue_cycle_curve",
    "continue_equilibrium",
    "divergence",
    "euler_rates",
    "find_cycle",
    "find_cycles",
    "find_equilibria",
    "find_symmetries",
    "floquet",
    "floquet_outputs",
    "jacobian",
    "kaplan_yorke",
    "load",
    "load_curves",
    "load_cycle_branches",
    "lyapunov_batch",
    "lyapunov_spectrum",
    "models",
    "polish_equilibria",
    "refloquet_file",
    "regime_outputs",
    "regime_with_evidence",
    "run_spec",
    "run_sweep",
    "runtime_info",
    "save_cycle_branches",
    "settle",
    "simulate",
    "sweep_main",
    "symmetry_defects",
    "vector_field",
    "vector_field_euler",
]

#: Public names whose modules load on first use, so that ``import helijax`` stays light:
#: the Dask executor's module (it wraps dask.distributed), and the report's re-decision of a map file.
_LAZY = {"DaskExecutor": "._sweep.dask", "refloquet_file": "._report.floquet"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'helijax' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


try:
    __version__ = _version("helijax")
except _PackageNotFoundError:  # running from a source tree without install
    __version__ = "0.0.0+unknown"
