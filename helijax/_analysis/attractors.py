"""Attractors of an ensemble: identify them per parameter point, match them across parameters.

Pure NumPy on per-member features (:class:`Features`). The design follows Attractors.jl
(Datseris, Rossi and Wagemakers, Chaos 33, 073151 (2023)): members are grouped by features
of their measured segments ("featurizing"), and along a parameter axis an attractor keeps
its id while its features move continuously (the idea of ``MatchBySSSetDistance``: nearest
first, one to one). What differs: every tolerance of the grouping is a significance test on
the block statistics of the run, not a user-chosen radius.

**Grouping one parameter point** (the members of every state-axis cell of the point together):

* *no attractor* (-1): members not computed or numerically failed (``valid`` False,
  ``Regime.DIVERGED``).
* *equilibria* (settled regime SINK): by their polished states; two are the same when
  ``|E_a - E_b| <= ATTRACTOR_RTOL * max(1, |E|)`` (:data:`helijax._analysis.regimes.ATTRACTOR_RTOL`, whose
  derivation from the sink's contraction is given there).
* *escapes* (settled regime UNBOUNDED, the yaw spin-up of Eq. 12 without yaw damping): a fate,
  not a bounded attractor. As Attractors.jl does for escape to infinity, each escape gets its
  own id: members are grouped by the direction of escape (the component of largest
  ``|final_state|`` and its sign), so spin-ups to +omega_z and -omega_z are two ids, mirror
  images of each other where a symmetry maps one to the other. They enter
  ``attractor_fraction`` but not ``n_attractors`` (``attractor_kind`` tells them apart).
* *bounded non-equilibrium* members (periodic, quasi-periodic, chaotic, intermittent,
  undetermined): members of the same settled regime (a periodic member and an intermittent
  one are not on one attractor) are compared by their feature vector
  ``v = (state_mean, abs_mean, exponents)`` with standard errors
  ``(state_mean_se, abs_mean_se, stderr)``. Members a and b are on the same attractor
  when for every finite component ``|v_a - v_b| <= z sqrt(se_a^2 + se_b^2) + b_a + b_b``, with
  ``z`` the two-sided normal quantile of ``ALPHA / (d (M - 1))`` (Bonferroni over the d
  components and the M - 1 comparisons: the chance of splitting one attractor in two is below
  ``ALPHA = 0.27 %`` per point) and ``b`` the known bias of each component: Benettin's
  ``C_BIAS / T`` for exponents (the zero band's bias term), a rounding floor
  ``1e-9 (1 + |v|)`` for the averages. Members join the group of the first unassigned member
  they match (deterministic in member order); then a group whose mean passes the same test
  against the mean of a larger group of its regime (standard errors of the means) joins it,
  so that an outlying first member does not split its attractor.

**Symmetry.** For each sign vector s of :func:`find_symmetries`, an attractor A is mapped to
``s A``: ``state_mean -> s * state_mean`` (``abs_mean`` and the exponents are invariant). B is A's
mirror image when ``s A`` passes the same test against B with the groups' standard errors.
``attractor_class`` is the smallest id among the attractors related by symmetry (a mirror
pair: one class); ``attractor_mirror`` is the image under the first symmetry that maps A to
another id (-1 where A is self-symmetric or its image was not seen at any point with it).

**Matching across "param" axes**: between neighbouring points along each param axis,
candidate pairs of the same kind (equilibrium, bounded, escape in the same direction) are
ranked by the distance of ``(state_mean, abs_mean)`` (a centroid distance, one of
``MatchBySSSetDistance``'s; the distance of the exponents where the averages are missing),
matched nearest first and one to one, up to ``match_threshold`` (default unlimited, as in
Attractors.jl; an id that vanished is not revived, their ``use_vanished = false``). Ids are the connected components of the matches,
joined nearest first, never joining two attractors of one point. An unmatched attractor
starts a new id (born); an id that finds no partner ends (dies).
"""

from __future__ import annotations

import dataclasses
import itertools
import warnings
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float, Int

from .basins import basin_entropy, basin_entropy_attrs, default_eps
from .._lyapunov import LyapunovResult
from .regimes import ATTRACTOR_RTOL, C_BIAS, Regime
from .stats import fractions
from .._status import Exit, Status
from .transients import ALPHA, settle

#: Relative rounding floor of a time average (a periodic orbit's block means can agree to ~1e-12).
ROUND_FLOOR = 1e-9
#: Most state components :func:`find_symmetries` enumerates (2^n - 1 sign vectors).
MAX_SYMMETRY_DIM = 12


class Kind:
    """``attractor_kind`` codes."""

    EQUILIBRIUM = 0
    BOUNDED = 1  # periodic, quasi-periodic, chaotic, intermittent, undetermined
    ESCAPE = 2  # unbounded spin-up: a fate, not a bounded attractor

    names = ("equilibrium", "bounded", "escape")


@dataclasses.dataclass(frozen=True)
class Features:
    """Per-member features of a measured segment. Every array has leading shape (*grid, M).

    Attributes:
        regime: each member's :class:`Regime` value (transient and intermittent included), int (*grid, M).
        settled_regime: the regime of the blocks after the settle time, int (*grid, M).
        exponents: the Lyapunov exponents (*grid, M, k); NaN where not computed.
        stderr: their standard errors (*grid, M, k).
        state_mean: the time average of ``y`` over the settled blocks (*grid, M, n).
        state_mean_se: its standard error from the block-to-block scatter (*grid, M, n).
        abs_mean: the time average of ``|y_i|`` over the settled blocks (*grid, M, n).
        abs_mean_se: its standard error (*grid, M, n).
        final_state: the polished equilibrium for sinks, else the last state (*grid, M, n).
        valid: False for members not computed or numerically failed, bool (*grid, M).
        t_measured: optional (*grid, M), time units: the length of the settled segment the features
            average over; it sets the exponents' bias ``C_BIAS / T`` in the grouping test.
    """

    regime: np.ndarray  # int  (*grid, M): Regime value of the member (TRANSIENT/INTERMITTENT included)
    settled_regime: np.ndarray  # int  (*grid, M): regime of the blocks after the settle time
    exponents: np.ndarray  # float (*grid, M, k): NaN where not computed
    stderr: np.ndarray  # float (*grid, M, k)
    state_mean: np.ndarray  # float (*grid, M, n): time average of y over the settled blocks
    state_mean_se: np.ndarray  # float (*grid, M, n): its standard error from the block-to-block scatter
    abs_mean: np.ndarray  # float (*grid, M, n): time average of |y_i| over the settled blocks
    abs_mean_se: np.ndarray  # float (*grid, M, n)
    final_state: np.ndarray  # float (*grid, M, n): the polished equilibrium for sinks, else the last state
    valid: np.ndarray  # bool (*grid, M): False for members not computed / numerically failed
    t_measured: np.ndarray | None = None

    def __post_init__(self):
        shape = np.shape(self.regime)
        if len(shape) < 1:
            raise ValueError("Features: regime must have shape (*grid, M)")
        for name in ("settled_regime", "valid") + (("t_measured",) if self.t_measured is not None else ()):
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"Features.{name} has shape {np.shape(getattr(self, name))}, regime has {shape}")
        n = np.shape(self.state_mean)[-1] if np.ndim(self.state_mean) else -1
        for name in ("state_mean", "state_mean_se", "abs_mean", "abs_mean_se", "final_state"):
            if np.shape(getattr(self, name)) != shape + (n,):
                raise ValueError(f"Features.{name} has shape {np.shape(getattr(self, name))}, expected {shape + (n,)}")
        k = np.shape(self.exponents)[-1] if np.ndim(self.exponents) else -1
        for name in ("exponents", "stderr"):
            if np.shape(getattr(self, name)) != shape + (k,):
                raise ValueError(f"Features.{name} has shape {np.shape(getattr(self, name))}, expected {shape + (k,)}")

    @property
    def shape(self) -> tuple[int, ...]:
        return np.shape(self.regime)

    def _flat(self, order: Sequence[int], rows: int) -> dict[str, np.ndarray]:
        """Every field with the grid axes permuted to ``order`` and reshaped to (rows, members, ...)."""
        g = len(self.shape) - 1
        perm = list(order) + [g]
        out = {}
        for f in dataclasses.fields(self):
            a = getattr(self, f.name)
            if a is None:
                continue
            a = np.asarray(a)
            a = np.transpose(a, perm + list(range(g + 1, a.ndim)))
            out[f.name] = a.reshape((rows, -1) + a.shape[g + 1:])
        return out


def _masked_stats(x: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean over the masked blocks (axis -2) and its standard error from the block-to-block scatter."""
    m = mask[..., None]
    n = np.maximum(mask.sum(-1), 1)[..., None].astype(float)
    mean = np.where(m, x, 0.0).sum(-2) / n
    var = np.where(m, (x - mean[..., None, :]) ** 2, 0.0).sum(-2) / np.maximum(n - 1, 1)
    return mean, np.sqrt(var / n)


def features(result: LyapunovResult, settled: dict[str, np.ndarray] | None = None, *,
             block_state_mean: np.ndarray | None = None, block_abs_mean: np.ndarray | None = None,
             final_state: np.ndarray | None = None, f: Callable | None = None, args=None, in_axes=None,
             t: float | None = None) -> Features:
    """The :class:`Features` of each lane of a Lyapunov run, averaged over its settled blocks.

    Arguments:
        result: a :class:`LyapunovResult` with any batch shape (*grid, M).
        settled: :func:`helijax._analysis.transients.settle` of it (computed if None).
        block_state_mean, block_abs_mean: per-block time averages of y and |y|, (*grid, M, blocks, n);
            default the result's own ``block_state_mean`` / ``block_abs_mean`` where it has them.
            Without them the averages are NaN (the grouping then uses the exponents alone),
            except for sinks.
        final_state: polished equilibria (:func:`polish_equilibria`) to use for sinks; default
            the result's final state (the early-exit test stops at ``|f| <= 1e-10 (1 + |y|)``).
        f, args, in_axes: the field, to polish the final states of sinks here (Newton,
            :func:`polish_equilibria`): a sink that contracts slowly is still ``exp(-|L1| T)``
            from its equilibrium after a full run, more than the grouping's ``1e-6``. ``args``
            and ``in_axes`` describe the result's lanes flattened (as for ``lyapunov_batch``);
            a polish whose residual ``|f|`` is not below ``1e-10 (1 + |y|)`` is not used.
        t: the time at which to polish (default the end of the run, ``t_transient + t_measure``).

    The exponents are the means over the settled blocks (the run's own where it settled before
    the measurement); sinks that exited early keep their Jacobian exponents (stderr 0) and
    their state as the averages (an equilibrium's time average is itself).
    """
    s = settle(result) if settled is None else settled
    be = np.asarray(result.block_exponents, float)
    shape = be.shape[:-2]
    B = be.shape[-2]
    used = np.asarray(result.blocks_used)
    sb = np.asarray(s["settle_block"])
    mask = (np.arange(B) >= sb[..., None]) & (np.arange(B) < used[..., None])
    nblk = mask.sum(-1)
    spec = result.benettin
    exps, errs = _masked_stats(np.where(np.isfinite(be), be, 0.0), mask)
    order = np.argsort(-exps, axis=-1)
    exps, errs = np.take_along_axis(exps, order, -1), np.take_along_axis(errs, order, -1)
    own = (sb == 0)[..., None] | (nblk < 2)[..., None]
    exps = np.where(own, np.asarray(result.exponents, float), exps)
    errs = np.where(own, np.asarray(result.stderr, float), errs)
    fs = np.asarray(result.final_state, float) if final_state is None else np.asarray(final_state, float)
    n = fs.shape[-1]
    if f is not None and final_state is None:
        te = float(spec.t_transient + spec.t_measure) if t is None else float(t)
        flat = fs.reshape(-1, n)
        pol = polish_equilibria(f, flat, args, in_axes=in_axes, t=te)
        res = np.max(np.abs(np.asarray(jax.vmap(lambda y, a: f(te, y, a), in_axes=(0, in_axes))(
            jnp.asarray(pol), args))), axis=-1)
        good = np.isfinite(res) & (res <= 1e-10 * (1.0 + np.max(np.abs(pol), axis=-1)))
        sink_lane = (np.asarray(s["settled_regime"]) == Regime.SINK).reshape(-1)
        fs = np.where((good & sink_lane)[:, None], pol, flat).reshape(fs.shape)
    sink_exit = (np.asarray(result.exit) == Exit.EQUILIBRIUM) | (nblk == 0)
    bsm = getattr(result, "block_state_mean", None) if block_state_mean is None else block_state_mean
    bam = getattr(result, "block_abs_mean", None) if block_abs_mean is None else block_abs_mean
    out = {}
    for name, blocks, at_sink in (("state", bsm, fs), ("abs", bam, np.abs(fs))):
        if blocks is None:
            mean, se = np.full(shape + (n,), np.nan), np.full(shape + (n,), np.nan)
        else:
            blocks = np.asarray(blocks, float)
            mean, se = _masked_stats(np.where(np.isfinite(blocks), blocks, 0.0), mask)
        settled_reg = np.asarray(s["settled_regime"])
        # A sink's average is its equilibrium: blocks may be absent (early exit) or still carry the approach.
        sink = sink_exit[..., None] | (settled_reg == Regime.SINK)[..., None]
        out[name] = (np.where(sink, at_sink, mean), np.where(sink, 0.0, se))
    status = np.asarray(result.status)
    t_meas = np.where(nblk > 0, nblk * spec.t_block, spec.t_measure).astype(float)
    return Features(regime=np.asarray(s["regime"]), settled_regime=np.asarray(s["settled_regime"]),
                    exponents=exps, stderr=errs, state_mean=out["state"][0], state_mean_se=out["state"][1],
                    abs_mean=out["abs"][0], abs_mean_se=out["abs"][1], final_state=fs,
                    valid=(status == Status.OK), t_measured=t_meas)


def polish_equilibria(f: Callable, states: Float[np.ndarray, "lanes n"], args=None, *, in_axes=None,
                      t: float = 0.0, steps: int = 3) -> Float[np.ndarray, "lanes n"]:
    """Newton-polished equilibria of ``f(t, ., args)`` from nearby states (a sink's final state).

    ``in_axes`` says which leaves of ``args`` carry the lane axis (``jax.vmap``'s convention).
    A step that is not finite (a singular Jacobian) leaves the state as it was.

    Arguments:
        f: the vector field ``f(t, y, args)``.
        states: one state per lane (shape ``(lanes, n)``), each near an equilibrium.
        args: the field's parameters, shared or per lane (see ``in_axes``).
        in_axes: which leaves of ``args`` carry the lane axis (None: none do).
        t: the time at which ``f`` is evaluated.
        steps: Newton steps per lane.

    Returns:
        The polished states, shape ``(lanes, n)``.
    """
    def one(y, a):
        def step(y, _):
            J = jax.jacfwd(lambda u: f(t, u, a))(y)
            d = jnp.linalg.solve(J, f(t, y, a))
            return jnp.where(jnp.all(jnp.isfinite(d)), y - d, y), None
        return jax.lax.scan(step, y, None, length=steps)[0]

    return np.asarray(jax.jit(jax.vmap(one, in_axes=(0, in_axes)))(jnp.asarray(states, float), args))


def find_symmetries(f: Callable, args, n: int, *, t: float = 0.0, samples: int = 64, seed: int = 0,
                    scale: float | Sequence[float] = 1.0, rtol: float = 1e-9) -> list[np.ndarray]:
    """Sign vectors s (entries +-1, not all +1) with ``f(t, s*y, args) == s*f(t, y, args)`` at random y.

    Every one of the ``2^n - 1`` sign flips is tested at ``samples`` states drawn from a normal
    distribution of standard deviation ``scale`` (per component); a flip is a symmetry when
    ``|f(s y) - s f(y)| <= rtol (1 + |f(y)|_inf)`` at every sample (rounding only: an exact
    symmetry of the formulas gives differences of a few ulp, a broken one O(1)).

    Arguments:
        f: the vector field ``f(t, y, args)``.
        args: its parameters.
        n: the state dimension (at most 12).
        t: the time at which to evaluate it (a switched controller: before or after t_on).
        samples, seed, scale: the random test states.
        rtol: the rounding tolerance.
    """
    signs, defect = symmetry_defects(f, args, n, t=t, samples=samples, seed=seed, scale=scale)
    return [signs[i] for i in np.flatnonzero(defect <= rtol)]


def symmetry_defects(f: Callable, args, n: int, *, t: float = 0.0, samples: int = 64, seed: int = 0,
                     scale: float | Sequence[float] = 1.0) -> tuple[Int[np.ndarray, "s n"], Float[np.ndarray, " s"]]:
    """Every sign flip s (all but the identity) and how far it is from a symmetry of ``f``:
    ``max over the samples of |f(s y) - s f(y)|_inf / (1 + |f(y)|_inf)`` (0 to rounding for a symmetry).

    A small but nonzero defect is an approximate symmetry (e.g. one broken by small constant
    torques): its attractors come in near-mirror pairs that are nevertheless distinct.

    Arguments:
        f: the vector field ``f(t, y, args)``.
        args: its parameters.
        n: the state dimension (at most 12).
        t: the time at which to evaluate it (a switched controller: before or after t_on).
        samples: how many random test states.
        seed: the seed of the test states.
        scale: the standard deviation of the test states, one number or one per component.

    Returns:
        ``(flips, defects)``: every sign flip as a row of +-1 (shape ``(2^n - 1, n)``, in the order of
        ``itertools.product((1, -1), repeat=n)`` without the identity) and its defect.

    Raises:
        ValueError: ``f`` returns a state of another shape than ``n`` components.
    """
    if not (isinstance(n, (int, np.integer)) and 1 <= n <= MAX_SYMMETRY_DIM):
        raise ValueError(f"find_symmetries: n must be an integer in 1..{MAX_SYMMETRY_DIM}, got {n!r}")
    rng = np.random.default_rng(seed)
    y = rng.standard_normal((samples, n)) * np.asarray(scale, float)
    fy = jax.vmap(lambda u: f(t, u, args))
    F = np.asarray(fy(jnp.asarray(y)))
    if F.shape != (samples, n):
        raise ValueError(f"find_symmetries: f returns shape {F.shape[1:]} for a state of {n} components")
    signs = np.array([s for s in itertools.product((1.0, -1.0), repeat=n)][1:])  # all but the identity
    Fs = np.asarray(fy(jnp.asarray((signs[:, None, :] * y[None]).reshape(-1, n)))).reshape(len(signs), samples, n)
    rel = np.max(np.abs(Fs - signs[:, None, :] * F[None]), axis=-1) / (1.0 + np.max(np.abs(F), axis=-1))[None]
    return signs.astype(int), np.max(rel, axis=-1)


# --- grouping one parameter point ---------------------------------------------------------


def _z(alpha: float) -> float:
    from scipy import stats as _st  # lazily: scipy.stats costs 0.6 s at import

    return float(_st.norm.isf(alpha / 2.0))


def _vectors(F: dict[str, np.ndarray]):
    """Feature vectors, standard errors and bias terms of the bounded test, (..., d)."""
    v = np.concatenate([F["state_mean"], F["abs_mean"], F["exponents"]], -1)
    se = np.concatenate([F["state_mean_se"], F["abs_mean_se"], F["stderr"]], -1)
    k = F["exponents"].shape[-1]
    nn = F["state_mean"].shape[-1]
    t = F.get("t_measured")
    eb = (C_BIAS / t)[..., None] * np.ones(k) if t is not None else np.zeros(F["exponents"].shape)
    sb = ROUND_FLOOR * (1.0 + np.abs(v[..., : 2 * nn]))
    return v, np.where(np.isfinite(se), se, 0.0), np.concatenate([sb, eb], -1)


def _match(va, sa, ba, vb, sb, bb, z) -> np.ndarray:
    """Do the rows of b pass the equality test against a (components NaN on either side skipped)?"""
    fin = np.isfinite(va) & np.isfinite(vb)
    ok = np.abs(va - vb) <= z * np.sqrt(sa**2 + sb**2) + ba + bb
    return np.all(ok | ~fin, axis=-1) & np.any(fin, axis=-1)


def _kind(settled: np.ndarray, valid: np.ndarray, regime: np.ndarray) -> np.ndarray:
    kind = np.full(settled.shape, -1, np.int8)
    ok = valid & (regime != Regime.DIVERGED) & (settled != Regime.DIVERGED)
    kind = np.where(ok, Kind.BOUNDED, kind)
    kind = np.where(ok & (settled == Regime.SINK), Kind.EQUILIBRIUM, kind)
    return np.where(ok & (settled == Regime.UNBOUNDED), Kind.ESCAPE, kind).astype(np.int8)


@dataclasses.dataclass
class _Local:
    """One attractor found at one parameter point."""

    point: int
    kind: int
    members: np.ndarray
    key: tuple  # escape direction (component, sign); () otherwise
    v: np.ndarray  # group mean of the feature vector (bounded) / equilibrium (+ |E|, exponents)
    se: np.ndarray
    bias: np.ndarray
    centroid: np.ndarray  # (state_mean, abs_mean) for matching
    regime: int
    L1: float


def _group_point(p: int, F: dict[str, np.ndarray]) -> tuple[list[_Local], np.ndarray]:
    """Group the members of one parameter point; returns the local attractors and each member's index."""
    M = F["regime"].shape[0]
    kind = _kind(F["settled_regime"], F["valid"], F["regime"])
    local = np.full(M, -1, np.int32)
    keys: list[tuple] = []
    n_groups = 0
    v, se, bias = _vectors(F)
    nn = F["state_mean"].shape[-1]
    d = np.maximum(np.sum(np.isfinite(v), -1), 1)
    z = _z(ALPHA / (np.max(d) * max(M - 1, 1)))
    fs = F["final_state"]
    direction = np.argmax(np.abs(np.where(np.isfinite(fs), fs, 0.0)), -1)
    dsign = np.sign(np.take_along_axis(fs, direction[:, None], -1)[:, 0])
    while True:
        free = np.flatnonzero((local < 0) & (kind >= 0))
        if free.size == 0:
            break
        a = free[0]
        if kind[a] == Kind.EQUILIBRIUM:
            E = fs[a]
            hit = free[(kind[free] == Kind.EQUILIBRIUM) & (np.linalg.norm(fs[free] - E, axis=-1)
                                                           <= ATTRACTOR_RTOL * max(1.0, float(np.linalg.norm(E))))]
            key: tuple = ()
        elif kind[a] == Kind.ESCAPE:
            key = (int(direction[a]), float(dsign[a]))
            hit = free[(kind[free] == Kind.ESCAPE) & (direction[free] == key[0]) & (dsign[free] == key[1])]
        else:
            key = ()
            same = (kind[free] == Kind.BOUNDED) & (F["settled_regime"][free] == F["settled_regime"][a])
            same &= _match(v[a], se[a], bias[a], v[free], se[free], bias[free], z)
            hit = free[same]
        hit = np.union1d(hit, [a]).astype(int)
        local[hit] = n_groups
        keys.append(key)
        n_groups += 1

    def summary(hit):
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a component NaN in every member stays NaN
            return np.nanmean(v[hit], 0), np.sqrt(np.sum(se[hit] ** 2, 0)) / len(hit)

    # A group's first member is its reference, and an outlying first member can leave a few members
    # of its attractor out. Second pass: a bounded group whose mean passes the test against the mean
    # of a larger group of the same regime (each with the standard error of its mean) joins it.
    sizes = np.bincount(local[local >= 0], minlength=n_groups)
    for g in np.argsort(sizes, kind="stable"):
        hit = np.flatnonzero(local == g)
        if hit.size == 0 or kind[hit[0]] != Kind.BOUNDED:
            continue
        vg, sg = summary(hit)
        best, best_dev = -1, np.inf
        for h in range(n_groups):
            other = np.flatnonzero(local == h)
            if h == g or other.size < hit.size or kind[other[0]] != Kind.BOUNDED \
                    or F["settled_regime"][other[0]] != F["settled_regime"][hit[0]]:
                continue
            vh, sh = summary(other)
            if _match(vg, sg, bias[hit[0]], vh, sh, bias[other[0]], z):
                dev = np.nanmax(np.abs(vg - vh) / np.maximum(np.sqrt(sg**2 + sh**2), 1e-300))
                if dev < best_dev:
                    best, best_dev = h, dev
        if best >= 0:
            local[hit] = best

    groups: list[_Local] = []
    final = np.full(M, -1, np.int32)
    for g in range(n_groups):
        hit = np.flatnonzero(local == g)
        if hit.size == 0:
            continue
        final[hit] = len(groups)
        vm, sm = summary(hit)
        regs, counts = np.unique(F["settled_regime"][hit], return_counts=True)
        L1 = F["exponents"][hit, 0]
        groups.append(_Local(point=p, kind=int(kind[hit[0]]), members=hit, key=keys[g], v=vm, se=sm,
                             bias=np.mean(bias[hit], 0), centroid=vm[: 2 * nn], regime=int(regs[np.argmax(counts)]),
                             L1=float(np.nanmean(L1)) if np.any(np.isfinite(L1)) else np.nan))
    return groups, final


def _mirrors(A: _Local, B: _Local, s: np.ndarray, nn: int, z: float) -> bool:
    """Is B the image of A under the sign flip s?"""
    if A.kind != B.kind:
        return False
    if A.kind == Kind.ESCAPE:
        return B.key == (A.key[0], A.key[1] * float(s[A.key[0]]))
    va = A.v.copy()
    va[:nn] = s * va[:nn]
    if A.kind == Kind.EQUILIBRIUM:
        E = B.v[:nn]
        return bool(np.linalg.norm(va[:nn] - E) <= ATTRACTOR_RTOL * max(1.0, float(np.linalg.norm(E))))
    return bool(_match(va, A.se, A.bias, B.v, B.se, B.bias, z))


def _distance(A: _Local, B: _Local) -> float:
    """Centroid distance of (mean y, mean |y|); the exponents' distance where the averages are missing."""
    fin = np.isfinite(A.centroid) & np.isfinite(B.centroid)
    if fin.any():
        return float(np.linalg.norm((A.centroid - B.centroid)[fin]))
    k = len(A.v) - len(A.centroid)
    ea, eb = A.v[len(A.centroid):], B.v[len(B.centroid):]
    fin = np.isfinite(ea) & np.isfinite(eb)
    return float(np.linalg.norm((ea - eb)[fin])) if k and fin.any() else 0.0


class _Union:
    def __init__(self, n: int, points: list[int]):
        self.parent = list(range(n))
        self.points = [{p} for p in points]

    def find(self, i: int) -> int:
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return i

    def join(self, i: int, j: int, exclusive: bool = True) -> bool:
        a, b = self.find(i), self.find(j)
        if a == b:
            return True
        if exclusive and self.points[a] & self.points[b]:
            return False  # never two attractors of one point under one id
        a, b = min(a, b), max(a, b)
        self.parent[b] = a
        self.points[a] |= self.points[b]
        return True


def _check_axes(shape: tuple[int, ...], axes) -> tuple[list[int], list[int]]:
    grid = shape[:-1]
    if len(axes) != len(grid):
        raise ValueError(f"attractor_outputs: {len(axes)} axes for features with grid shape {grid}")
    P, S = [], []
    for i, ax in enumerate(axes):
        if len(ax) != 3:
            raise ValueError(f"attractor_outputs: axis {i} must be (name, kind, values), got {ax!r}")
        name, kind, values = ax
        if kind not in ("param", "state"):
            raise ValueError(f"attractor_outputs: axis {name!r} has kind {kind!r}; use 'param' or 'state'")
        if len(np.atleast_1d(values)) != grid[i]:
            raise ValueError(f"attractor_outputs: axis {name!r} has {len(np.atleast_1d(values))} values, "
                             f"the features {grid[i]}")
        (P if kind == "param" else S).append(i)
    return P, S


def attractor_outputs(features: Features, axes: Sequence[tuple[str, str, np.ndarray]],
                      symmetries: Sequence[np.ndarray] = (), *, match_threshold: float = np.inf,
                      basin_eps: int | None = None) -> dict[str, tuple[tuple[str, ...], np.ndarray, dict]]:
    """Identify attractors per parameter point, match them across the parameter axes, and return the
    datasets to store: name -> (dims, array, attrs) (the rules: see the module docstring).

    Arguments:
        features: the members' :class:`Features`, shape (*grid, M).
        axes: the grid axes as ``(name, kind, values)``, kind "param" or "state": members of the
            cells of one parameter point (all state axes) are grouped together; along "param"
            axes attractors are matched.
        symmetries: sign vectors (:func:`find_symmetries`) for the mirror relations.
        match_threshold: the largest centroid distance at which two attractors of neighbouring
            points may continue one another (default unlimited, as in Attractors.jl).
        basin_eps: box side (cells) of the basin entropy on two state axes (default 5, fewer
            on grids under 10 cells a side).

    Returns at least ``attractor`` (*grid, member) int16, ``n_attractors`` (*grid),
    ``attractor_fraction`` (+ ``_low``, ``_high``) (*grid, attractor_id), ``attractor_regime``,
    ``attractor_kind``, ``attractor_class``, ``attractor_mirror`` (attractor_id), ``attractor_L1``
    (*grid, attractor_id), and with two state axes ``basin_entropy``, ``boundary_basin_entropy``
    (param axes). Per-point quantities are those of the parameter point, repeated over its state cells.
    """
    shape = features.shape
    P, S = _check_axes(shape, axes)
    grid = shape[:-1]
    psizes = [grid[i] for i in P]
    ssizes = [grid[i] for i in S]
    nP = int(np.prod(psizes, dtype=int))
    F = features._flat(P + S, nP)
    nn = F["state_mean"].shape[-1]
    sym = [np.asarray(s, float) for s in symmetries]
    for s in sym:
        if s.shape != (nn,) or not np.all(np.abs(s) == 1):
            raise ValueError(f"attractor_outputs: a symmetry must be a vector of {nn} entries +-1, got {s.tolist()}")

    locals_: list[_Local] = []
    member_local = np.full(F["regime"].shape, -1, np.int64)
    for p in range(nP):
        groups, loc = _group_point(p, {k: v[p] for k, v in F.items()})
        member_local[p] = np.where(loc >= 0, loc + len(locals_), -1)
        locals_ += groups

    # Matching along the param axes: candidate pairs between neighbours, nearest first, one to one.
    at_point: list[list[int]] = [[] for _ in range(nP)]
    for i, g in enumerate(locals_):
        at_point[g.point].append(i)
    edges = []
    for p in range(nP):
        idx = np.unravel_index(p, psizes) if psizes else ()
        for ax in range(len(P)):
            if idx[ax] + 1 >= psizes[ax]:
                continue
            q = int(np.ravel_multi_index(tuple(i + (j == ax) for j, i in enumerate(idx)), psizes))
            cand = []
            for a in at_point[p]:
                for b in at_point[q]:
                    A, B = locals_[a], locals_[b]
                    if A.kind != B.kind or A.key != B.key:
                        continue
                    d = _distance(A, B)
                    if d <= match_threshold:
                        cand.append((d, a, b))
            used_a, used_b = set(), set()
            for d, a, b in sorted(cand):
                if a not in used_a and b not in used_b:
                    used_a.add(a)
                    used_b.add(b)
                    edges.append((d, a, b))
    uf = _Union(len(locals_), [g.point for g in locals_])
    for d, a, b in sorted(edges):
        uf.join(a, b)
    roots, gid = {}, np.zeros(len(locals_), np.int64)
    for i in range(len(locals_)):  # ids in order of first appearance (point order, then member order)
        gid[i] = roots.setdefault(uf.find(i), len(roots))
    n_ids = len(roots)

    kinds = np.full(n_ids, -1, np.int8)
    regime_votes: list[dict[int, int]] = [dict() for _ in range(n_ids)]
    L1 = np.full((nP, n_ids), np.nan)
    for i, g in enumerate(locals_):
        kinds[gid[i]] = g.kind
        regime_votes[gid[i]][g.regime] = regime_votes[gid[i]].get(g.regime, 0) + len(g.members)
        L1[g.point, gid[i]] = g.L1
    att_regime = np.array([max(v, key=lambda r: (v[r], -r)) if v else Regime.UNDETERMINED for v in regime_votes],
                          np.int8)

    # Symmetry: mirror relations between ids, seen at points where both exist.
    Mmax = F["regime"].shape[1]
    zsym = _z(ALPHA / (3 * nn * max(Mmax, 2)))
    cls = _Union(n_ids, [0] * n_ids)
    mirror = np.full(n_ids, -1, np.int16)
    for si, s in enumerate(sym):
        for p in range(nP):
            for a in at_point[p]:
                for b in at_point[p]:
                    if _mirrors(locals_[a], locals_[b], s, nn, zsym):
                        ga, gb = int(gid[a]), int(gid[b])
                        cls.join(ga, gb, exclusive=False)
                        if ga != gb and mirror[ga] < 0:
                            mirror[ga] = gb
    att_class = np.array([cls.find(i) for i in range(n_ids)], np.int16)

    attractor = (np.where(member_local >= 0, gid[np.maximum(member_local, 0)], -1) if len(gid)
                 else np.full(member_local.shape, -1)).astype(np.int16)
    bounded = np.isin(np.arange(n_ids), np.flatnonzero(kinds != Kind.ESCAPE))
    present = np.zeros((nP, n_ids), bool)
    for i, g in enumerate(locals_):
        present[g.point, gid[i]] = True
    n_att = (present & bounded).sum(-1).astype(np.int16)
    frac, low, high, _ = fractions(np.maximum(attractor, 0), max(n_ids, 1), axis=-1, valid=attractor >= 0)
    frac, low, high = frac[:, :n_ids], low[:, :n_ids], high[:, :n_ids]

    # Back to the grid: (nP, members) -> (*P, *S, M) -> the axes' own order.
    names = [axes[i][0] for i in range(len(axes))]
    order = P + S
    inv = np.argsort(order)

    def to_grid(a: np.ndarray, per_point: bool, trail: tuple[int, ...] = ()) -> np.ndarray:
        if per_point:
            a = a.reshape(tuple(psizes) + (1,) * len(S) + trail)
            a = np.broadcast_to(a, tuple(psizes) + tuple(ssizes) + trail)
        else:
            a = a.reshape(tuple(psizes) + tuple(ssizes) + trail)
        return np.ascontiguousarray(np.transpose(a, list(inv) + list(range(len(order), a.ndim))))

    gdims = tuple(names)
    M = shape[-1]
    out: dict[str, tuple[tuple[str, ...], np.ndarray, dict]] = {}
    out["attractor"] = (gdims + ("member",), to_grid(attractor, False, (M,)),
                        {"long_name": "global attractor id of the member, matched across the parameter axes",
                         "units": "1", "note": "-1: no attractor (diverged or not computed)"})
    out["n_attractors"] = (gdims, to_grid(n_att, True),
                           {"long_name": "number of bounded attractors (equilibria and bounded orbits) found "
                                         "among the members of the parameter point (escapes not counted)",
                            "units": "1"})
    fattrs = {"units": "1", "note": "over the members with an attractor id (escapes included, diverged excluded) "
                                    "of the parameter point; 95 % Wilson score interval"}
    for key, arr, what in (("attractor_fraction", frac, "share of the members on the attractor"),
                           ("attractor_fraction_low", low, "lower 95 % Wilson bound of attractor_fraction"),
                           ("attractor_fraction_high", high, "upper 95 % Wilson bound of attractor_fraction")):
        out[key] = (gdims + ("attractor_id",), to_grid(arr, True, (n_ids,)), {"long_name": what, **fattrs})
    out["attractor_L1"] = (gdims + ("attractor_id",), to_grid(L1, True, (n_ids,)),
                           {"long_name": "mean largest Lyapunov exponent of the attractor's members at the point "
                                         "(NaN: not found there)", "units": "1/s"})
    out["attractor_regime"] = (("attractor_id",), att_regime,
                               {"long_name": "regime of the attractor (the most common settled regime of its members)",
                                **Regime.flag_attrs()})
    out["attractor_kind"] = (("attractor_id",), kinds,
                             {"long_name": "kind of attractor", "flag_values": [0, 1, 2],
                              "flag_meanings": " ".join(Kind.names)})
    out["attractor_class"] = (("attractor_id",), att_class,
                              {"long_name": "id of the attractor's class up to symmetry (the smallest id among its "
                                            "images; a mirror pair is one class)", "units": "1"})
    out["attractor_mirror"] = (("attractor_id",), mirror,
                               {"long_name": "id of the attractor's mirror image (-1: self-symmetric or none seen)",
                                "units": "1", "symmetries": " ".join("".join("+" if x > 0 else "-" for x in s)
                                                                      for s in sym) or "none"})
    if len(S) == 2:
        eps = basin_eps if basin_eps is not None else default_eps(ssizes)
        Sb = np.full(nP, np.nan)
        Sbb = np.full(nP, np.nan)
        for p in range(nP):
            lab = attractor[p].reshape(tuple(ssizes) + (M,))
            Sb[p], Sbb[p], _, _ = basin_entropy(lab, eps, valid=F["valid"][p].reshape(lab.shape))
        pd = tuple(names[i] for i in P)
        out["basin_entropy"] = (pd, Sb.reshape(psizes), basin_entropy_attrs("basin_entropy", eps))
        out["boundary_basin_entropy"] = (pd, Sbb.reshape(psizes), basin_entropy_attrs("boundary_basin_entropy", eps))
    return out

