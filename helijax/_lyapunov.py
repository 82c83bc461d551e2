"""Lyapunov spectra of any vector field ``f(t, y, args)`` by Benettin's QR method.

The tangent dynamics are derived by JAX (``jax.linearize``, i.e. a jvp per
tangent column); nothing here knows about helicopters.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import warnings
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int, PyTree

from ._errors import FieldError
from ._status import Status
from ._tangent import VectorField, initial_tangents, rk4_step, tangent_field

#: A lane that diverged is rerun at dt / REFINE_FACTOR**level (see :meth:`Benettin.refined`).
REFINE_FACTOR = 4


def check_k(k: Any, n: int, *, least: int = 1, why: str = "") -> int:
    """``k`` as an int if it is a valid number of exponents (``least``..``n``), else a one-line ValueError.

    The one home of the range of k: the kernel, the batch engine, sweeps (``least=2``:
    regimes need L1 and L2), runs and the classifier all ask here.
    """
    if not (isinstance(k, (int, np.integer)) and not isinstance(k, bool) and least <= k <= n):
        raise ValueError(f"k must be an integer in {least}..{n}{f' ({why})' if why else ''}, got {k!r}")
    return int(k)


class Benettin(eqx.Module):
    """Settings of the Benettin/QR algorithm with fixed-step RK4 (a frozen spec).

    The defaults are for the helicopter of Eq. 12 (see the README, "Numerical
    defaults"): ``dt = 1e-3`` s keeps RK4's error on the chaotic orbit near E2
    below the statistical error of L1 (``dt = 1e-2`` shifts L1 by several
    standard errors); ``t_transient = 200`` s lets the orbit settle on its
    attractor; ``t_measure = 500`` s in ``n_blocks = 20`` blocks of 25 s gives
    block means that are nearly independent, so their spread is an honest
    standard error; ``t_renorm = 0.1`` s keeps the growth between QR steps
    below ``exp(0.1 * 20)`` for spectra as wide as this model's.

    Arguments:
        dt: the RK4 step.
        t_transient: time integrated before measuring (whole steps).
        t_measure: measuring time (whole renormalisations, a multiple of ``n_blocks``).
        t_renorm: time between QR re-orthonormalisations (whole steps).
        n_blocks: blocks whose means give the standard errors (>= 2).
        max_norm: escape bound of ``|y|_inf``.
        norm_dims: the leading components whose norm ``block_norm`` records (None: all).
        note: what :meth:`from_times` rounded ("" if nothing).
    """

    dt: float = 1e-3
    t_transient: float = 200.0
    t_measure: float = 500.0
    t_renorm: float = 0.1
    n_blocks: int = 20
    max_norm: float = 1e8
    #: Components whose Euclidean norm is averaged per block (``block_norm``),
    #: for growth/run-away diagnostics; None means the whole state. For the
    #: helicopter, 3 gives |omega|.
    norm_dims: int | None = None
    #: What :meth:`from_times` rounded to make the times whole ("" if nothing);
    #: stored with the settings in results and files.
    note: str = ""

    def __check_init__(self):
        for name in ("dt", "t_measure", "t_renorm", "max_norm"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")
        if not (math.isfinite(self.t_transient) and self.t_transient >= 0):
            raise ValueError(f"t_transient must be >= 0, got {self.t_transient!r}")
        if self.norm_dims is not None and not (isinstance(self.norm_dims, int) and self.norm_dims >= 1):
            raise ValueError(f"norm_dims must be None or an integer >= 1, got {self.norm_dims!r}")
        if not (isinstance(self.n_blocks, int) and self.n_blocks >= 2):
            raise ValueError(f"n_blocks must be an integer >= 2, got {self.n_blocks!r}")
        _steps("t_renorm", self.t_renorm, self.dt)
        _steps("t_transient", self.t_transient, self.dt)
        n_renorm = _steps("t_measure", self.t_measure, self.t_renorm, unit="t_renorm")
        if n_renorm % self.n_blocks:
            raise ValueError(
                f"t_measure={self.t_measure} holds {n_renorm} renormalisations, "
                f"not a multiple of n_blocks={self.n_blocks}"
            )

    @classmethod
    def from_times(cls, dt: float = 1e-3, t_transient: float | None = None, t_measure: float | None = None,
                   t_renorm: float | None = None, n_blocks: int = 20, *, renorm_steps: int | None = None,
                   round_times: bool = False, max_norm: float = 1e8, norm_dims: int | None = None) -> Benettin:
        """Settings from times a user derived from the system's own time scale (e.g. ``dt = period / 200``).

        The method needs ``t_renorm`` and ``t_transient`` to be whole numbers
        of steps, and ``t_measure`` a whole number of blocks of whole
        renormalisations. Times left out (None) take the defaults, rounded to
        that grid; times given are kept exactly, or refused, unless
        ``round_times``. ``note`` says what was rounded.

        Arguments:
            dt: the RK4 step.
            t_transient, t_measure, t_renorm, n_blocks: as in :class:`Benettin`.
            renorm_steps: the renormalisation interval in steps (instead of ``t_renorm``).
            round_times: round given times to the nearest whole steps / blocks too.
            max_norm, norm_dims: as in :class:`Benettin`.
        """
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        notes: list[str] = []
        if renorm_steps is not None:
            if t_renorm is not None:
                raise ValueError("give t_renorm or renorm_steps, not both")
            if isinstance(renorm_steps, bool) or not (isinstance(renorm_steps, (int, np.integer)) and renorm_steps >= 1):
                raise ValueError(f"renorm_steps must be a positive integer, got {renorm_steps!r}")
            t_renorm = int(renorm_steps) * dt
        else:
            t_renorm = _whole("t_renorm", t_renorm, cls.t_renorm, dt, "dt", 1, round_times, notes)
        t_transient = _whole("t_transient", t_transient, cls.t_transient, dt, "dt", 0, round_times, notes)
        nb = n_blocks if isinstance(n_blocks, int) else 1  # a bad n_blocks is refused by Benettin's check
        t_measure = _whole("t_measure", t_measure, cls.t_measure, nb * t_renorm, f"{nb} t_renorm", 1, round_times,
                           notes)
        return cls(dt, t_transient, t_measure, t_renorm, n_blocks, max_norm, norm_dims, "; ".join(notes))

    @property
    def steps_per_renorm(self) -> int:
        return _steps("t_renorm", self.t_renorm, self.dt)

    @property
    def transient_steps(self) -> int:
        return _steps("t_transient", self.t_transient, self.dt)

    @property
    def renorms_per_block(self) -> int:
        return _steps("t_measure", self.t_measure, self.t_renorm) // self.n_blocks

    @property
    def t_block(self) -> float:
        """Length of one statistics block in time units: what the block means and norms are per."""
        return self.renorms_per_block * self.t_renorm

    def refined(self, level: int) -> Benettin:
        """The same settings at step ``dt / REFINE_FACTOR**level`` (a diverged lane's rerun)."""
        if level == 0:
            return self
        return dataclasses.replace(self, dt=self.dt / REFINE_FACTOR**level)


def _steps(name: str, t: float, dt: float, unit: str = "dt") -> int:
    n = round(t / dt)
    if abs(n * dt - t) > 1e-9 * max(1.0, abs(t)):
        raise ValueError(f"{name}={t} is not a whole number of {unit}={dt} (round_times=True rounds it; "
                         "renorm_steps gives t_renorm in steps)")
    return n


def _whole(name: str, value: float | None, default: float, unit: float, unit_name: str, least: int,
           round_given: bool, notes: list[str]) -> float:
    """``value`` (or ``default``) as a whole multiple of ``unit``: unchanged where it already is one."""
    given = value is not None
    t = value if given else default
    if not (isinstance(t, (int, float)) and math.isfinite(t)) or t < 0 or (least >= 1 and t <= 0) \
            or (given and not round_given):
        return t  # exact, or refused with its own message by Benettin's check (a negative time is no rounding)
    n = round(t / unit)
    if n >= least and abs(n * unit - t) <= 1e-9 * max(1.0, abs(t)):
        return t  # already whole: the same number, bit for bit
    n = max(least, n)
    notes.append(f"{name} {t:g} rounded to {n * unit:.10g} ({n} x {unit_name})")
    return n * unit


class LyapunovResult(eqx.Module):
    """Result of :func:`lyapunov_spectrum`; fields may carry leading batch axes.

    Attributes:
        exponents: the spectrum, descending; NaN unless ``status == Status.OK``.
        stderr: the standard error of the block means, per exponent.
        kaplan_yorke: the Kaplan-Yorke dimension of ``exponents``.
        status: a :class:`Status` code per lane (no exception inside a batch).
        final_state: the state at the end of the run.
        max_abs: ``max |y|_inf`` over the measured run.
        block_exponents: the exponents of each block (the statistics' samples).
        block_norm: per block, the mean of ``|y[:norm_dims]|`` at the QR times (the run-away test's input).
        exit: how the lane ended, an :class:`Exit` code: ran to ``t_measure``, converged to an equilibrium
            (the exponents are then the Jacobian's eigenvalues there), or unbounded growth.
        blocks_used: how many blocks the statistics are over.
        benettin: the settings the run used, times as rounded to the step grid, with their ``note`` (static).
        block_state_mean: per block, the componentwise mean of ``y`` at the QR times (None in hand-built results).
        block_abs_mean: per block, the componentwise mean of ``|y|`` at the QR times.
    """

    exponents: Float[Array, "*batch k"]  # descending; NaN unless status == OK
    stderr: Float[Array, "*batch k"]  # standard error of the block means
    kaplan_yorke: Float[Array, "*batch"]
    status: Int[Array, "*batch"]  # Status
    final_state: Float[Array, "*batch n"]
    max_abs: Float[Array, "*batch"]  # max |y|_inf over the measured run
    block_exponents: Float[Array, "*batch blocks k"]
    block_norm: Float[Array, "*batch blocks"]  # per-block mean of |y[:norm_dims]| at the QR times
    #: How the lane ended: 0 ran to t_measure; 1 converged to an equilibrium
    #: (exponents are the Jacobian's eigenvalues there); 2 unbounded growth
    #: detected after ``blocks_used`` blocks. Only the batch engine exits early.
    exit: Int[Array, "*batch"]
    blocks_used: Int[Array, "*batch"]  # blocks the statistics are over
    #: The settings the run used (times as rounded, with their ``note``).
    benettin: Benettin = eqx.field(static=True)
    #: Per-block means of y and of |y| (componentwise) at the QR times, the
    #: features that tell attractors apart (issue 10); NaN where block_norm is.
    #: Both kernels fill them; None only in results built by hand without them.
    block_state_mean: Float[Array, "*batch blocks n"] | None = None
    block_abs_mean: Float[Array, "*batch blocks n"] | None = None

    @property
    def t_block(self) -> float:
        """Length of one block: what the block means and norms are per (the growth test's time unit)."""
        return self.benettin.t_block

    @property
    def t_measure(self) -> float:
        """The measuring time the run was set up for (the classifier's zero band is 3 se + 3 / t_measure)."""
        return self.benettin.t_measure


def kaplan_yorke(exponents: Float[ArrayLike, "*batch k"]) -> Float[Array, "*batch"]:
    """Kaplan-Yorke dimension ``j + S_j / |L_{j+1}|`` of descending exponents.

    ``j`` is the largest index with partial sum ``S_j >= 0``; 0 if ``L1 < 0``;
    ``k`` if no partial sum turns negative (then it is only a lower bound).
    NumPy in, NumPy out (lane by lane, so a lane's value never depends on its batch).

    Arguments:
        exponents: Lyapunov exponents in descending order, with any leading batch axes; NaN gives NaN.
    """
    xp = np if isinstance(exponents, np.ndarray) else jnp
    lam = xp.asarray(exponents)
    k = lam.shape[-1]
    csum = xp.cumsum(lam, axis=-1)
    nonneg = csum >= 0
    j = xp.sum(xp.cumprod(nonneg, axis=-1), axis=-1)  # leading run of S_i >= 0
    s_j = xp.where(j > 0, xp.take_along_axis(csum, xp.clip(j - 1, 0, None)[..., None], -1)[..., 0], 0.0)
    nxt = xp.take_along_axis(lam, xp.clip(j, 0, k - 1)[..., None], -1)[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        d = xp.where(j >= k, float(k), j + s_j / xp.abs(nxt))
    return xp.where(xp.all(xp.isfinite(lam), axis=-1), d, xp.nan)


def lyapunov_spectrum(
    f: VectorField,
    y0: Float[ArrayLike, " n"],
    args: PyTree = None,
    *,
    k: int | None = None,
    dt: float = Benettin.dt,
    t_transient: float | None = None,
    t_measure: float | None = None,
    t_renorm: float | None = None,
    n_blocks: int = Benettin.n_blocks,
    renorm_steps: int | None = None,
    round_times: bool = True,
    max_norm: float = Benettin.max_norm,
    norm_dims: int | None = None,
    t0: float = 0.0,
) -> LyapunovResult:
    """The k largest Lyapunov exponents of ``dy/dt = f(t, y, args)`` from ``y0``.

    Benettin's algorithm: RK4 with step ``dt`` on the state for ``t_transient``,
    then on state plus k tangent vectors for ``t_measure``, re-orthonormalised
    by QR every ``t_renorm``. ``stderr`` is the standard error of the mean over
    ``n_blocks`` equal blocks. Jittable and vmappable over ``y0`` and ``args``;
    an orbit that blows up returns NaN exponents and a nonzero ``status``.
    The defaults suit the helicopter (Eq. 12); see :class:`Benettin`.

    Arguments:
        f: the vector field ``f(t, y, args)``, pure and traceable by JAX (no
            Python ``if`` on ``y``: use ``jnp.where`` or ``jax.lax.cond``).
        y0: the initial state, shape (n,).
        args: the field's parameters (any PyTree).
        k: how many exponents (1..n; default n).
        dt: the RK4 step.
        t_transient: time integrated before measuring (default 200, rounded to whole steps).
        t_measure: measuring time (default 500, rounded to whole blocks of renormalisations).
        t_renorm: time between QR re-orthonormalisations (default 0.1, rounded to whole steps).
        n_blocks: blocks of the measuring time whose means give ``stderr``.
        renorm_steps: the renormalisation interval in steps, instead of ``t_renorm``.
        round_times: round times that are not whole numbers of steps (or blocks)
            to the nearest that are (default; False refuses them, as ChaosTools-style
            times such as ``t_measure = 80 periods`` rarely are). A warning and
            ``result.benettin.note`` say what was rounded; ``result.benettin`` holds the times used.
        max_norm: escape bound of ``|y|_inf`` (status ESCAPED beyond it).
        norm_dims: the leading components whose norm ``block_norm`` records (None: all).
        t0: the initial time.

    Returns a :class:`LyapunovResult`, whose ``benettin`` holds the settings used.
    """
    spec = Benettin.from_times(dt, t_transient, t_measure, t_renorm, n_blocks, renorm_steps=renorm_steps,
                               round_times=round_times, max_norm=max_norm, norm_dims=norm_dims)
    if spec.note:
        warnings.warn(f"helijax: {spec.note} (the values used are in result.benettin)", stacklevel=2)
    return lyapunov_kernel(f, spec, y0, args, k=k, t0=t0)


def lyapunov_kernel(
    f: VectorField, spec: Benettin, y0: Float[ArrayLike, " n"], args: PyTree = None, *,
    k: int | None = None, t0: float = 0.0,
) -> LyapunovResult:
    """:func:`lyapunov_spectrum` with its settings as one :class:`Benettin` spec."""
    y0 = jnp.asarray(y0)
    if y0.ndim != 1:
        raise ValueError(f"y0 must be a 1-D state vector, got shape {y0.shape}")
    n = y0.shape[0]
    k = n if k is None else check_k(k, n)
    if not jnp.issubdtype(y0.dtype, jnp.floating):
        y0 = y0.astype(jnp.result_type(float))
    # Python-number leaves would be static under filter_jit, and derived
    # quantities (e.g. Q_m = C_m T_m^1.5 + D_m) then folded in Python rather
    # than computed by XLA: an ulp apart from a batched run, which chaos
    # amplifies. As arrays they are computed the same way alone and in a sweep.
    args = jax.tree_util.tree_map(lambda x: jnp.asarray(x) if isinstance(x, (int, float)) else x, args)
    with traceable(f):
        return _benettin(f, spec, int(k), y0, args, jnp.asarray(t0, y0.dtype))


@contextlib.contextmanager
def traceable(f: Callable):
    """Turn JAX's error for a field that branches on its traced state into a one-line helijax error."""
    try:
        yield
    except jax.errors.ConcretizationTypeError as exc:
        what = getattr(f, "__name__", type(f).__name__)
        raise FieldError(
            f"vector field {what!r} uses the traced state (or time) as a Python bool or number, e.g. `if y[0] > 0:`; "
            "write jnp.where(cond, a, b) or jax.lax.cond(cond, if_true, if_false, ...) instead "
            f"({type(exc).__name__})") from None


@eqx.filter_jit
def _benettin(f, spec: Benettin, k: int, y0, args, t0) -> LyapunovResult:
    dtype = y0.dtype
    dt = jnp.asarray(spec.dt, dtype)
    g = tangent_field(f)

    def state_step(i, y):
        return rk4_step(f, t0 + i * dt, y, args, dt)

    y = jax.lax.fori_loop(0, spec.transient_steps, state_step, y0)
    i0 = spec.transient_steps

    def renorm(carry, _):
        (y, Q, i, status, vmax), (ysum, asum) = carry

        def step(j, s):
            return rk4_step(g, t0 + (i + j) * dt, s, args, dt)

        y_new, Q_new = jax.lax.fori_loop(0, spec.steps_per_renorm, step, (y, Q))
        Q_new, R = jnp.linalg.qr(Q_new)
        logs = jnp.log(jnp.abs(jnp.diagonal(R)))
        vabs = jnp.max(jnp.abs(y_new))
        vnorm = jnp.linalg.norm(y_new[: spec.norm_dims])
        finite = jnp.all(jnp.isfinite(y_new)) & jnp.all(jnp.isfinite(logs))
        new_status = jnp.where(
            status != Status.OK,
            status,
            jnp.where(~finite, Status.NONFINITE, jnp.where(vabs > spec.max_norm, Status.ESCAPED, Status.OK)),
        )
        keep = new_status == Status.OK
        # A lane that failed is frozen at its last good state, so one bad lane
        # never floods the batch with NaN and final_state stays informative.
        y_out = jnp.where(keep, y_new, y)
        Q_out = jnp.where(keep, Q_new, Q)
        vmax = jnp.where(keep, jnp.maximum(vmax, vabs), vmax)
        logs = jnp.where(keep, logs, 0.0)
        vnorm = jnp.where(keep, vnorm, jnp.nan)
        # Running sums in the carry (as the native kernel, in the same order), not stacked samples.
        ysamp = jnp.where(keep, y_new, jnp.nan)
        sums = (ysum + ysamp, asum + jnp.abs(ysamp))
        return ((y_out, Q_out, i + spec.steps_per_renorm, new_status, vmax), sums), (logs, vnorm)

    def block(carry, _):
        zero = jnp.zeros_like(carry[0])
        (carry, (ysum, asum)), (logs, vnorm) = jax.lax.scan(renorm, (carry, (zero, zero)), None,
                                                             length=spec.renorms_per_block)
        rpb = spec.renorms_per_block
        return carry, (jnp.sum(logs, axis=0), jnp.mean(vnorm), ysum / rpb, asum / rpb)

    Q0 = jnp.asarray(initial_tangents(y0.shape[0], k, dtype))
    status0 = jnp.where(
        jnp.all(jnp.isfinite(y)), Status.OK, Status.NONFINITE
    ).astype(jnp.int32)
    carry0 = (y, Q0, jnp.asarray(i0), status0, jnp.max(jnp.abs(jnp.where(jnp.isfinite(y), y, 0.0))))
    (y_end, _, _, status, vmax), (block_logs, block_norm, block_mean, block_abs) = jax.lax.scan(
        block, carry0, None, length=spec.n_blocks
    )
    return summarise(block_logs, block_norm, status, y_end, vmax, spec, block_state_mean=block_mean,
                     block_abs_mean=block_abs)


def _block_sum(xp, x):
    """Sum over the blocks axis (-2); with NumPy in a fixed order, block by block,
    so a lane's sum does not depend on how many lanes share the array (NumPy
    picks pairwise or strided loops by shape)."""
    if xp is jnp:
        return jnp.sum(x, axis=-2)
    acc = np.zeros(x.shape[:-2] + x.shape[-1:], x.dtype)
    for b in range(x.shape[-2]):
        acc = acc + x[..., b, :]
    return acc


def _block_field(xp, x, mask, block_norm, final_state, nan):
    """A per-block (*batch, blocks, n) mean, NaN wherever ``block_norm`` is NaN or the block was not run."""
    shape = mask.shape + (xp.asarray(final_state).shape[-1],)
    if x is None:
        return xp.full(shape, nan, dtype=nan.dtype)
    ok = mask & ~xp.isnan(xp.asarray(block_norm))
    return xp.where(ok[..., None], xp.asarray(x), nan)


def summarise(block_logs: Float[ArrayLike, "*batch blocks k"], block_norm: Float[ArrayLike, "*batch blocks"],
              status: Int[ArrayLike, "*batch"], final_state: Float[ArrayLike, "*batch n"],
              max_abs: Float[ArrayLike, "*batch"], spec: Benettin,
              blocks_used: Int[ArrayLike, "*batch"] | None = None,
              exit: Int[ArrayLike, "*batch"] | None = None,
              block_state_mean: Float[ArrayLike, "*batch blocks n"] | None = None,
              block_abs_mean: Float[ArrayLike, "*batch blocks n"] | None = None) -> LyapunovResult:
    """Exponents and standard errors from per-block sums of ``log|R_jj|``; shared by both backends.

    ``blocks_used`` (default: all) counts the leading blocks a lane ran
    before an early exit; the mean and the standard error are over those.
    ``block_state_mean`` / ``block_abs_mean`` (default: NaN) are the per-block
    means of y and |y| at the QR times, masked like ``block_norm``.
    """
    xp = np if isinstance(block_logs, np.ndarray) else jnp
    dtype = block_logs.dtype
    nb = block_logs.shape[-2]
    used = xp.full(block_logs.shape[:-2], nb) if blocks_used is None else xp.asarray(blocks_used)
    mask = xp.arange(nb) < used[..., None]  # (*batch, blocks)
    cnt = xp.maximum(used, 1).astype(dtype)[..., None]
    blocks = block_logs / spec.t_block
    lam = _block_sum(xp, xp.where(mask[..., None], blocks, 0.0)) / cnt
    dev = xp.where(mask[..., None], blocks - lam[..., None, :], 0.0)
    err = xp.sqrt(_block_sum(xp, dev**2) / xp.maximum(cnt - 1, 1) / cnt)
    order = xp.argsort(-lam, axis=-1)
    lam = xp.take_along_axis(lam, order, -1)
    err = xp.take_along_axis(err, order, -1)
    blocks = xp.take_along_axis(blocks, order[..., None, :], -1)
    status = xp.asarray(status)
    ok = (status == Status.OK)[..., None]
    nan = xp.asarray(xp.nan, dtype)
    lam = xp.where(ok, lam, nan)
    err = xp.where(ok & (used[..., None] >= 2), err, nan)
    blocks = xp.where(ok[..., None] & mask[..., None], blocks, nan)
    return LyapunovResult(
        exponents=lam,
        stderr=err,
        kaplan_yorke=kaplan_yorke(lam),
        status=status,
        final_state=xp.asarray(final_state),
        max_abs=xp.asarray(max_abs),
        block_exponents=blocks,
        block_norm=xp.where(mask, xp.asarray(block_norm), nan),
        block_state_mean=_block_field(xp, block_state_mean, mask, block_norm, final_state, nan),
        block_abs_mean=_block_field(xp, block_abs_mean, mask, block_norm, final_state, nan),
        exit=xp.zeros(status.shape, xp.int8) if exit is None else xp.asarray(exit).astype(xp.int8),
        blocks_used=used.astype(xp.int32),
        benettin=spec,
    )
