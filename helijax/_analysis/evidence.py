"""Regime evidence beyond the signs of the exponents: frequencies, amplitude trend, 0-1 test.

The exponents' zero band (3 se + 3/T) cannot tell a 2-torus from a cycle that
attracts slowly (its L2 of a few 1e-3 /s lies inside the band), nor an orbit
still spiralling onto a cycle or an equilibrium. This module looks at the
orbit itself. From each point's final state of the Lyapunov run it integrates
the state only (no tangents: ~1/(k+1) of the Lyapunov run's cost per step,
with helijax's own :func:`~helijax._lyapunov.rk4_step`) over an *evidence
window*, recording one component (the observable, ω_x by default) every
``sample_steps`` steps, and derives from that series:

* **frequencies**: Laskar's NAFF idea done with an FFT: the strongest peak of
  the Hann-windowed spectrum, its frequency refined by maximising the windowed
  Fourier integral (Newton's method on its power, to rounding, far below 1/T), its
  sinusoid fitted (weighted least squares over all peaks found so far) and
  subtracted, and again, ``n_peaks`` times. A peak within 2 bins (the Hann
  main lobe's half-width, 2/T) of a stronger one is unresolved and dropped;
  one below ``rel_amplitude`` of the strongest is not significant.
* **structure**: whether every significant peak is ``n f_b`` for one base
  frequency f_b (a cycle: its fundamental and harmonics) or ``n1 f_a + n2 f_b``
  for two (a 2-torus), each within ``1/(2T)``: two frequencies closer than that
  beat over more than twice the window, so no window of length T tells them
  apart (the tolerance is the resolution, not a tuned number).
* **amplitude trend**: the amplitude of the strongest line (its Hann-windowed
  projection) in the window's three thirds, a1, a2, a3. An orbit that converges geometrically
  (onto a cycle or an equilibrium) has q = (a3-a2)/(a2-a1) in (0, 1), and
  Aitken's extrapolation a_inf = a3 + (a3-a2) q/(1-q) says where it goes:
  to zero (decaying onto an equilibrium: a sink whose rate is inside the
  exponents' zero band) or to a finite amplitude, reached when the remaining
  change |a_inf - a3| is below ``amp_rtol`` of a3. A change over the window
  below ``amp_rtol`` is settled outright.
* **0-1 test** (Gottwald & Melbourne 2004, 2009; modified, regression form):
  K, the median over ``n_c`` random c in (pi/5, 4pi/5) of the correlation of
  n with the mean square displacement D_c(n) of the translation variables
  (p, q), n <= N/10. Its known weakness is oversampling: a finely sampled flow
  looks smooth at short lags and K drops towards 0 for chaos too. The series
  is therefore decimated to ``samples_per_period_01`` (4) samples per period of
  the strongest peak before the test: consecutive samples a quarter turn apart,
  coarse enough for the test yet leaving ~4 samples per period over the window.
  (Half a period, with a phase-coherent flow such as Rossler's, aliases into
  a near-alternating series and K falls to ~0.2.) A window with fewer than
  ``MIN_PERIODS_01`` periods of its strongest line gets no test (K NaN, the
  ``no_01`` flag): its regression would run over a handful of lags. K is a
  cross-check: the rules call a positive L1 chaotic unless K and the
  spectrum both say regular, and a regular spectrum in the band with K > 0.5
  a conflict. It is computed only on the window whose evidence counts.

On the native backend (a CPU with numba) the window and the analysis run in
native code (:mod:`helijax._native`; the window falls back to XLA where the
field cannot be transcribed); on the XLA backend (a GPU) both run in XLA
(:func:`record`, :func:`analyse`). The two analyses agree to rounding.

The rules that combine this evidence with the exponents are in
:func:`helijax._analysis.regimes.refine_regime` (and the README).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._errors import EvidenceError
# The rules' numbers and the helpers the native analysis shares live in a leaf module, so that
# _evidence_native needs nothing from here (no import cycle); they stay importable from here.
from .._rules import (
    FALSE_MATCH, K01_CHAOS, MAX_DIVISOR, MAX_ORDER_TWO, MIN_PERIODS_01, NEWTON_ITERS, _smooth_at_least, c_values,
    k01_stride,
)
from .._tangent import rk4_step
from .regimes import EvidenceFlag
from .._status import Status


class EvidenceSpec(eqx.Module):
    """Settings of the evidence window (a frozen spec; see the module docstring).

    Arguments:
        observable: the index of the state component recorded (0: ω_x for the helicopter).
        t_window: the length of one evidence window (None: the Lyapunov run's t_measure).
        budget: the most evidence time, in windows (>= 1): an orbit still converging
            is run on, window after window, up to ``floor(budget)`` windows.
        n_samples: samples per window (the FFT length; the sampling step is
            ``t_window / n_samples`` rounded to whole RK4 steps).
        n_peaks: spectral peaks extracted per window.
        rel_amplitude: a peak weaker than this fraction of the strongest is not significant.
        amp_rtol: the relative amplitude change called settled.
        n_c: random c values of the 0-1 test.
        samples_per_period_01: the 0-1 test's sampling, per period of the strongest peak.
    """

    observable: int = 0
    t_window: float | None = None
    budget: float = 4.0
    n_samples: int = 8192
    n_peaks: int = 8
    rel_amplitude: float = 1e-3
    amp_rtol: float = 1e-2
    n_c: int = 32
    samples_per_period_01: float = 4.0

    def __check_init__(self):
        if isinstance(self.observable, bool) or not isinstance(self.observable, (int, np.integer)) or self.observable < 0:
            raise EvidenceError(f"observable must be a state component index >= 0, got {self.observable!r}")
        if self.t_window is not None and not (isinstance(self.t_window, (int, float)) and math.isfinite(self.t_window)
                                              and self.t_window > 0):
            raise EvidenceError(f"t_window must be None or a positive number, got {self.t_window!r}")
        if not (isinstance(self.budget, (int, float)) and not isinstance(self.budget, bool)
                and math.isfinite(self.budget) and self.budget >= 1):
            raise EvidenceError(f"budget must be a number >= 1 (evidence windows), got {self.budget!r}")
        for name, least in (("n_samples", 256), ("n_peaks", 1), ("n_c", 4)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
                raise EvidenceError(f"{name} must be an integer >= {least}, got {v!r}")
        for name in ("rel_amplitude", "amp_rtol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 < v < 1):
                raise EvidenceError(f"{name} must be in (0, 1), got {v!r}")
        if not (isinstance(self.samples_per_period_01, (int, float)) and self.samples_per_period_01 > 0):
            raise EvidenceError(f"samples_per_period_01 must be positive, got {self.samples_per_period_01!r}")

    def check_state(self, n: int, names: tuple[str, ...] | None = None) -> None:
        """A one-line error unless the observable is a component of an n-state."""
        if self.observable >= n:
            what = f" {names}" if names else ""
            raise EvidenceError(f"unknown observable {self.observable}: the state has {n} components{what}")

    def window(self, t_measure: float) -> float:
        return float(self.t_window if self.t_window is not None else t_measure)

    def sample_steps(self, t_measure: float, dt: float) -> int:
        """RK4 steps between samples (>= 1)."""
        return max(1, round(self.window(t_measure) / self.n_samples / dt))

    @property
    def max_windows(self) -> int:
        return int(math.floor(self.budget))


def observable_index(observable: int | str, names: tuple[str, ...]) -> int:
    """The index of an observable given by name (e.g. ``"omega_x"``) or index; one-line error if unknown."""
    if isinstance(observable, str):
        if observable not in names:
            from .._model import did_you_mean

            raise EvidenceError(f"unknown observable {observable!r}{did_you_mean(observable, names)}; "
                                f"choose from {names}")
        return names.index(observable)
    if isinstance(observable, bool) or not isinstance(observable, (int, np.integer)) or not 0 <= observable < len(names):
        raise EvidenceError(f"unknown observable {observable!r}: choose a component of {names}")
    return int(observable)


# --- the window: state-only RK4, a decimated observable ------------------------------


def record(f: Callable, y0: Float[Array, " n"], args: Any, t0: Float[Array, ""], dt: float, sample_steps: int,
           n_samples: int, observable: int):
    """Integrate ``dy/dt = f(t, y, args)`` from ``(t0, y0)`` and record ``y[observable]`` every ``sample_steps``.

    Arguments:
        f: the vector field.
        y0: the start state (the Lyapunov run's final state).
        args: the field's parameters.
        t0: the start time (the field may depend on time).
        dt: the RK4 step (the Lyapunov run's).
        sample_steps: steps between samples.
        n_samples: how many samples.
        observable: the component recorded.

    Returns ``(series (n_samples,), final state, status)``; a lane that fails is
    frozen at its last good state and its later samples are NaN. Jittable, vmappable.
    """
    dtv = jnp.asarray(dt, y0.dtype)

    def sample(carry, _):
        y, i, status = carry
        y_new = jax.lax.fori_loop(0, sample_steps, lambda j, u: rk4_step(f, t0 + (i + j) * dtv, u, args, dtv), y)
        bad = ~jnp.all(jnp.isfinite(y_new))
        status = jnp.where((status == Status.OK) & bad, Status.NONFINITE, status)
        ok = status == Status.OK
        y_out = jnp.where(ok, y_new, y)
        return (y_out, i + sample_steps, status), jnp.where(ok, y_new[observable], jnp.nan)

    (y, _, status), series = jax.lax.scan(sample, (y0, jnp.asarray(0), jnp.asarray(Status.OK, jnp.int32)), None,
                                          length=n_samples)
    return series, y, status


# --- frequencies --------------------------------------------------------------------


def _newton_max(a: Float[Array, " m"], dt_s: float, f0, lo, hi, iters: int = NEWTON_ITERS):
    """The maximiser of ``|sum a e^(-2 pi i f t)|^2`` near ``f0`` in ``[lo, hi]``, by Newton's method.

    Each iteration evaluates the windowed Fourier sum and its first two
    derivatives in f from one set of cosines and sines (golden section needs
    two per iteration and ~28 iterations for the same 1e-6 of a bin); from
    the interpolated FFT peak (~1e-2 of a bin off) it converges quadratically.
    A step is taken only where the power is concave and is kept inside the bracket.
    """
    tw = 2 * jnp.pi * (jnp.arange(a.shape[-1]) * dt_s)

    def body(_, f):
        ph = tw * f
        c, s = jnp.cos(ph), jnp.sin(ph)
        C, S = jnp.sum(a * c), jnp.sum(a * s)
        at = a * tw
        C1, S1 = -jnp.sum(at * s), jnp.sum(at * c)
        att = at * tw
        C2, S2 = -jnp.sum(att * c), -jnp.sum(att * s)
        d1 = 2 * (C * C1 + S * S1)
        d2 = 2 * (C1 * C1 + C * C2 + S1 * S1 + S * S2)
        step = jnp.where(d2 < 0, -d1 / jnp.where(d2 < 0, d2, -1.0), 0.0)
        return jnp.clip(f + step, lo, hi)

    return jax.lax.fori_loop(0, iters, body, f0)


def frequencies(x: Float[Array, " m"], dt_s: float, n_peaks: int, rel_amplitude: float):
    """The strongest ``n_peaks`` frequencies of a sampled series, refined far below 1/T (NAFF-style).

    Arguments:
        x: the series, equally spaced by ``dt_s``; NaN anywhere gives all-NaN.
        dt_s: the sampling step.
        n_peaks: how many peaks.
        rel_amplitude: peaks weaker than this fraction of the strongest are not significant.

    Returns ``(freq (n_peaks,) in cycles per time unit, amplitude (n_peaks,), significant (n_peaks,))``,
    strongest first. Jittable, vmappable.
    """
    m = x.shape[-1]
    T = m * dt_s
    t = jnp.arange(m) * dt_s
    w = 0.5 - 0.5 * jnp.cos(2 * jnp.pi * jnp.arange(m) / m)  # Hann
    finite = jnp.all(jnp.isfinite(x))
    x = jnp.where(finite, x, 0.0)
    x = x - jnp.sum(w * x) / jnp.sum(w)
    df = 1.0 / T

    # Peak after peak (unrolled: n_peaks is small and static): the strongest line
    # of the residual, refined; then the weighted least-squares fit of x on the
    # cos/sin of all the frequencies found so far (Gram-Schmidt of NAFF), whose
    # basis rows are computed once, when their frequency is found.
    fs, cos_rows, sin_rows, near = [], [], [], []
    r = x
    for _ in range(n_peaks):
        P = jnp.abs(jnp.fft.rfft(w * r)) ** 2
        P = P.at[:2].set(0.0)  # the mean's leakage
        j = jnp.clip(jnp.argmax(P), 1, P.shape[0] - 2)
        la, lb, lc = jnp.log(P[j - 1] + 1e-300), jnp.log(P[j] + 1e-300), jnp.log(P[j + 1] + 1e-300)
        den = la - 2 * lb + lc
        off = jnp.where(den < 0, 0.5 * (la - lc) / den, 0.0)
        f0 = (j + jnp.clip(off, -0.5, 0.5)) * df
        fr = _newton_max(w * r, dt_s, f0, f0 - 0.5 * df, f0 + 0.5 * df)
        # Unresolved: within the Hann main lobe's half-width (2 bins) of a peak already found.
        near.append(jnp.any(jnp.abs(jnp.stack(fs) - fr) < 2 * df) if fs else jnp.asarray(False))
        fs.append(fr)
        ph = 2 * jnp.pi * fr * t
        cos_rows.append(jnp.cos(ph))
        sin_rows.append(jnp.sin(ph))
        B = jnp.stack(cos_rows + sin_rows)
        Bw = B * w[None, :]
        c = jnp.linalg.solve(Bw @ B.T, Bw @ x)
        r = x - c @ B
    fs, near = jnp.stack(fs), jnp.stack(near)
    amp = jnp.sqrt(c[:n_peaks] ** 2 + c[n_peaks:] ** 2)
    significant = (amp >= rel_amplitude * jnp.max(amp)) & ~near & (fs > 2 * df) & (fs < 0.5 / dt_s - 2 * df) & finite
    order = jnp.argsort(-jnp.where(significant, amp, -1.0))
    nan = jnp.asarray(jnp.nan, fs.dtype)
    return (jnp.where(significant, fs, nan)[order], jnp.where(significant, amp, nan)[order], significant[order])


def base_structure(freq: Float[Array, " p"], significant: Bool[Array, " p"], tol: float):
    """Whether the significant peaks are harmonics of one base frequency, or combinations of two.

    Arguments:
        freq: peak frequencies (NaN where not significant).
        significant: which peaks count.
        tol: the matching tolerance (``1/(2T)``: see the module docstring).

    Returns ``(one, two, bases (2,))``: ``one`` when every peak is ``n f_b``
    (n >= 1) for some f_b = f_i / d, d <= MAX_DIVISOR; ``two`` when every peak
    is ``n1 f_a + n2 f_b`` with |n1| + |n2| <= MAX_ORDER_TWO for two peaks f_a,
    f_b whose ratio is not such a harmonic relation. ``bases`` are the base
    frequencies found (NaN where none). Jittable, vmappable.
    """
    p = freq.shape[-1]
    fz = jnp.where(significant, freq, 0.0)
    # One base: candidates f_i / d.
    d = jnp.arange(1, MAX_DIVISOR + 1)
    cand = (fz[:, None] / d[None, :]).reshape(-1)
    cand_ok = jnp.repeat(significant, MAX_DIVISOR)
    n = jnp.round(fz[None, :] / jnp.where(cand > 0, cand, 1.0)[:, None])
    fits = (jnp.abs(fz[None, :] - n * cand[:, None]) <= tol) & (n >= 1)
    # A match must not be chance: a random frequency falls within tol of some
    # harmonic of b with probability 2 tol / b, so the peaks beyond the base
    # are explained by chance with probability (2 tol / b)^(peaks - 1), which
    # must stay below FALSE_MATCH (a dense comb of tiny bases fits anything).
    nsig = jnp.sum(significant)
    chance1 = jnp.minimum(2 * tol / jnp.where(cand > 0, cand, 1.0), 1.0) ** jnp.maximum(nsig - 1, 0)
    fits_all = jnp.all(fits | ~significant[None, :], axis=1) & cand_ok & (cand > 2 * tol) & ((nsig <= 1) | (chance1 <= FALSE_MATCH))
    # Prefer the largest base that explains everything (the fundamental, not a subharmonic).
    best = jnp.argmax(jnp.where(fits_all, cand, -1.0))
    one = jnp.any(fits_all)
    base1 = jnp.where(one, cand[best], jnp.nan)
    # Two bases: pairs of peaks.
    o = MAX_ORDER_TWO
    n1, n2 = np.meshgrid(np.arange(-o, o + 1), np.arange(-o, o + 1), indexing="ij")
    keep = (np.abs(n1) + np.abs(n2) <= o) & ((n1 != 0) | (n2 != 0))
    n1, n2 = jnp.asarray(n1[keep]), jnp.asarray(n2[keep])
    ia, ib = np.triu_indices(p, 1)
    fa, fb = fz[ia], fz[ib]
    pair_ok = significant[ia] & significant[ib]
    combo = n1[None, :] * fa[:, None] + n2[None, :] * fb[:, None]  # (pairs, combos)
    hit = jnp.abs(fz[None, None, :] - combo[:, :, None]) <= tol  # (pairs, combos, peaks)
    explained = jnp.all(jnp.any(hit, axis=1) | ~significant[None, :], axis=1)
    # The pair must be independent: f_b is not (nearly) a rational with small terms of f_a.
    ra = jnp.round(jnp.outer(jnp.arange(1, o + 1), fb / jnp.where(fa > 0, fa, 1.0)))  # (o, pairs)
    dep = jnp.any(jnp.abs(jnp.arange(1, o + 1)[:, None] * fb[None, :] - ra * fa[None, :]) <= tol, axis=0)
    # Chance, as for one base: a peak explained at order o could have landed on
    # any of the combinations of order <= o in (0, f_max], which cover a
    # fraction (their count x 2 tol / f_max) of the band; the product over the
    # peaks beyond the two bases is the chance of the whole fit.
    order = jnp.abs(n1) + jnp.abs(n2)
    fmax = jnp.max(fz)
    need = jnp.min(jnp.where(hit, order[None, :, None], 10 * o), axis=1)  # (pairs, peaks)
    inband = (combo > 0) & (combo <= fmax + tol)  # (pairs, combos)
    count = jnp.sum(inband[:, :, None] & (order[None, :, None] <= need[:, None, :]), axis=1)  # (pairs, peaks)
    own = (jnp.arange(p)[None, :] == ia[:, None]) | (jnp.arange(p)[None, :] == ib[:, None])
    frac = jnp.minimum(count * 2 * tol / jnp.where(fmax > 0, fmax, 1.0), 1.0)
    chance2 = jnp.prod(jnp.where(significant[None, :] & ~own, frac, 1.0), axis=1)
    good = explained & pair_ok & ~dep & ((nsig <= 2) | (chance2 <= FALSE_MATCH))
    two = ~one & jnp.any(good)
    bi = jnp.argmax(good)
    bases = jnp.where(one, jnp.stack([base1, jnp.nan]), jnp.where(two, jnp.stack([fa[bi], fb[bi]]), jnp.nan))
    return one, two, bases


# --- amplitude trend -----------------------------------------------------------------


def amplitude_trend(x: Float[Array, " m"], f1: Float[Array, ""], dt_s: float, amp_rtol: float):
    """Whether the oscillation's amplitude has settled, is converging, or decays to zero.

    Arguments:
        x: the series over the window.
        f1: the strongest frequency (NaN: none; the half peak-to-peak is used then).
        dt_s: the sampling step.
        amp_rtol: the relative change called settled.

    The amplitude of each third is that of the line at f1 (a Hann-windowed
    projection): constant on a torus, whose peak-to-peak wanders with the
    beat between its frequencies. Returns ``(converging, decaying, a3,
    a_inf)``: the last third's amplitude and Aitken's extrapolation of the
    thirds (see the module docstring). Jittable, vmappable.
    """
    m = x.shape[-1]
    h = m // 3
    thirds = jnp.stack([x[:h], x[h:2 * h], x[2 * h:3 * h]])
    thirds = thirds - jnp.mean(thirds, axis=1, keepdims=True)
    w = 0.5 - 0.5 * jnp.cos(2 * jnp.pi * jnp.arange(h) / h)
    t = jnp.arange(h) * dt_s
    fl = jnp.where(jnp.isfinite(f1), f1, 0.0)
    z = jnp.sum(w * thirds * jnp.exp(-2j * jnp.pi * fl * t), axis=1)
    line = 2 * jnp.abs(z) / jnp.sum(w)
    p2p = 0.5 * (jnp.max(thirds, axis=1) - jnp.min(thirds, axis=1))
    a = jnp.where(jnp.isfinite(f1), line, p2p)
    a1, a2, a3 = a[0], a[1], a[2]
    d1, d2 = a2 - a1, a3 - a2
    changed = jnp.abs(a3 - a1) > amp_rtol * jnp.maximum(a3, a1)
    geometric = (d1 * d2 > 0) & (jnp.abs(d2) < jnp.abs(d1))
    q = jnp.where(geometric, d2 / jnp.where(d1 != 0, d1, 1.0), 0.0)
    a_inf = jnp.where(geometric, a3 + d2 * q / (1.0 - q), jnp.nan)
    decaying = changed & geometric & (d2 < 0) & (a_inf <= amp_rtol * a1)
    remaining = jnp.abs(a_inf - a3) > amp_rtol * a3
    converging = changed & ~decaying & (~geometric | remaining)
    return converging, decaying, a3, a_inf


# --- the 0-1 test --------------------------------------------------------------------


def zero_one_test(x: Float[Array, " m"], stride: Int[Array, ""], cs: Float[Array, " c"]) -> Float[Array, ""]:
    """Gottwald and Melbourne's 0-1 test for chaos (modified, regression form): K in about [0, 1].

    Arguments:
        x: the series.
        stride: use every ``stride``-th sample (the test's sampling; >= 1).
        cs: the c values, random in (pi/5, 4pi/5); K is the median over them.

    Jittable, vmappable.
    """
    m = x.shape[-1]
    stride = jnp.maximum(stride, 1)
    N = m // stride
    j = jnp.arange(m)
    idx = jnp.minimum(j * stride, m - 1)
    inside = j < N
    phi = jnp.where(inside, x[idx], 0.0)
    Nf = N.astype(x.dtype)
    phi = jnp.where(inside, phi - jnp.sum(phi) / Nf, 0.0)
    ncut = jnp.maximum(N // 10, 3)
    nmax = m // 10
    ns = jnp.arange(1, nmax + 1)
    nmask = ns <= ncut
    # Zero padding to L >= m + nmax keeps the correlation linear up to lag nmax; the
    # smallest 5-smooth such L (9216 for m = 8192, not the power of two 16384).
    L = _smooth_at_least(m + nmax)

    def one_c(c):
        p = jnp.cumsum(phi * jnp.cos(c * (j + 1)))
        q = jnp.cumsum(phi * jnp.sin(c * (j + 1)))
        p, q = jnp.where(inside, p, 0.0), jnp.where(inside, q, 0.0)
        # M(n) = mean_{k < N-n} |z_{k+n} - z_k|^2, with the cross term an autocorrelation (FFT).
        def msd(u):
            s2 = jnp.cumsum(u**2)
            tot = s2[-1]
            head = s2[jnp.clip(N - ns - 1, 0, m - 1)]  # sum_{k < N-n} u_k^2
            tail = tot - s2[jnp.clip(ns - 1, 0, m - 1)]  # sum_{k >= n} u_k^2
            U = jnp.fft.rfft(u, L)
            ac = jnp.fft.irfft(U * jnp.conj(U), L)[ns]
            return head + tail - 2 * ac

        cnt = jnp.maximum(Nf - ns, 1.0)
        M = (msd(p) + msd(q)) / cnt
        E = jnp.sum(phi) / Nf  # zero after centring; kept for the formula
        D = M - E**2 * (1 - jnp.cos(ns * c)) / (1 - jnp.cos(c))
        w = nmask.astype(x.dtype)
        k = jnp.sum(w)
        nm = jnp.sum(w * ns) / k
        Dm = jnp.sum(w * D) / k
        cov = jnp.sum(w * (ns - nm) * (D - Dm))
        var = jnp.sqrt(jnp.sum(w * (ns - nm) ** 2) * jnp.sum(w * (D - Dm) ** 2))
        return jnp.where(var > 0, cov / var, 0.0)

    return jnp.median(jax.vmap(one_c)(cs))


def _k01(x, f1, dt_s: float, spec: EvidenceSpec):
    m = x.shape[-1]
    stride, testable = k01_stride(f1, dt_s, m * dt_s, spec)
    k01 = zero_one_test(x, stride, jnp.asarray(c_values(spec.n_c), x.dtype))
    return jnp.where(testable & jnp.all(jnp.isfinite(x)), k01, jnp.nan)


def analyse(x: Float[Array, " m"], dt_s: float, spec: EvidenceSpec, *, k01: bool = True) -> dict[str, Array]:
    """The evidence of one window's series (see the module docstring). Jittable, vmappable.

    ``k01=False`` skips the 0-1 test (``k01`` NaN): the batch driver runs it
    only on the window whose evidence counts.
    """
    m = x.shape[-1]
    T = m * dt_s
    freq, amp, sig = frequencies(x, dt_s, spec.n_peaks, spec.rel_amplitude)
    one, two, bases = base_structure(freq, sig, 0.5 / T)
    # Above a quarter of the sampling rate the second harmonic aliases to a
    # line that looks independent (a false torus): no structure is claimed.
    alias = ~(freq[0] < 0.25 / dt_s)
    one, two = one & ~alias, two & ~alias
    bases = jnp.where(alias, jnp.nan, bases)
    conv, dec, a3, a_inf = amplitude_trend(x, freq[0], dt_s, spec.amp_rtol)
    finite = jnp.all(jnp.isfinite(x))
    return {"frequency": freq, "amplitude": amp, "base_frequency": bases, "one_base": one & finite,
            "two_base": two & finite, "converging": conv & finite, "decaying": dec & finite,
            "amplitude_end": a3, "amplitude_limit": a_inf,
            "k01": _k01(x, freq[0], dt_s, spec) if k01 else jnp.full((), jnp.nan, x.dtype), "finite": finite}


# --- the batch driver ------------------------------------------------------------------

_cache: dict[Any, Callable] = {}


def _record_fn(f, dt: float, sample_steps: int, n_samples: int, observable: int, in_axes, args_tree):
    key = ("record", f, float(dt), sample_steps, n_samples, observable, str(in_axes), args_tree)
    fn = _cache.get(key)
    if fn is None:
        fn = _cache[key] = jax.jit(jax.vmap(lambda y, a, t0: record(f, y, a, t0, dt, sample_steps, n_samples,
                                                                    observable), in_axes=(0, in_axes, 0)))
    return fn


def _analyse_fn(spec: EvidenceSpec, dt_s: float, what: str):
    key = (what, spec, float(dt_s))
    fn = _cache.get(key)
    if fn is None:
        one = ((lambda x: analyse(x, dt_s, spec, k01=False)) if what == "spectrum"
               else (lambda x, f1: _k01(x, f1, dt_s, spec)))
        fn = _cache[key] = jax.jit(jax.vmap(one))
    return fn


#: Lanes per XLA call (the window in XLA, the analysis): XLA holds ~20 MB of
#: window intermediates per lane, so a whole 512-point tile in one call would
#: need ~10 GB (measured: 2.0 GB RSS at 64 lanes, 5.6 GB at 256).
CHUNK_LANES = 32


def _chunks(todo: np.ndarray):
    from .._engine import bucket

    for lo in range(0, len(todo), CHUNK_LANES):
        part = todo[lo:lo + CHUNK_LANES]
        yield part, part[bucket(len(part))]


def window_series(f: Callable, y: np.ndarray, args: Any, t: np.ndarray, dt: float, sample_steps: int,
                  spec: EvidenceSpec, *, in_axes: Any = None, backend: str = "native"):
    """The observable's series over one evidence window for every lane of ``y`` (NumPy in and out).

    ``backend="native"`` runs :mod:`helijax._native`'s kernel (falling back
    to XLA where the field has a primitive it cannot transcribe); ``"xla"``
    runs :func:`record`, vmapped, at most ``CHUNK_LANES`` lanes a call.
    Returns ``(series (b, n_samples), final states (b, n), status (b,))``.
    """
    from .._native.codegen import Unsupported
    from .._engine import _take

    if backend == "native":
        from .._native import window as native_window

        try:
            return native_window.record(f, y, args, in_axes, t, dt, sample_steps, spec.n_samples, spec.observable)
        except Unsupported:
            pass
    fn = _record_fn(f, dt, sample_steps, spec.n_samples, spec.observable, in_axes,
                    jax.tree_util.tree_structure(args))
    idx_all = np.arange(len(y))
    parts = []
    for part, idx in _chunks(idx_all):
        got = fn(y[idx], _take(args, in_axes, idx) if in_axes is not None else args, t[idx])
        parts.append(jax.tree_util.tree_map(lambda v, m=len(part): np.asarray(v)[:m], got))
    return tuple(np.concatenate(v) for v in zip(*parts))


def analyse_batch(x: np.ndarray, dt_s: float, spec: EvidenceSpec, f1: np.ndarray | None = None, *,
                  backend: str = "xla"):
    """:func:`analyse` without the 0-1 test of every row of ``x`` (b, n_samples); with ``f1`` (the
    rows' strongest frequencies), the 0-1 test's K alone.

    ``backend="native"`` runs :mod:`helijax._native.spectrum`'s numba transcription
    (the CPU path: ~5x less CPU time than XLA on CPU, equal to rounding);
    ``"xla"`` runs :func:`analyse` jitted and vmapped, at most ``CHUNK_LANES``
    rows a call, spread over the local JAX devices (round robin, dispatched
    asynchronously); a row's result does not depend on its device or chunk.
    """
    if backend == "native":
        from .._native import spectrum as native_spectrum

        x = np.asarray(x, float)
        if f1 is None:
            return native_spectrum.analyse_spectrum(x, dt_s, spec)
        return native_spectrum.zero_one(x, np.asarray(f1, float), dt_s, spec)
    fn = _analyse_fn(spec, dt_s, "spectrum" if f1 is None else "k01")
    devs = jax.local_devices()
    pending = []
    for i, (part, idx) in enumerate(_chunks(np.arange(len(x)))):
        ins = (x[idx],) if f1 is None else (x[idx], f1[idx])
        pending.append((len(part), fn(*jax.device_put(ins, devs[i % len(devs)]))))
    parts = [jax.tree_util.tree_map(lambda v, m=m: np.asarray(v)[:m], got) for m, got in pending]
    return jax.tree_util.tree_map(lambda *v: np.concatenate(v), *parts)


def evidence_batch(f: Callable, y_end: Float[Array, "b n"], args: Any, t_end: Float[Array, " b"], dt: float,
                   t_measure: float, spec: EvidenceSpec, *, in_axes: Any = None, lanes: Int[Array, " l"] | None = None,
                   backend: str = "auto", chaotic: Bool[ArrayLike, " b"] | None = None) -> dict[str, np.ndarray]:
    """The evidence of each lane's orbit, from its state at the end of the Lyapunov run (see the module docstring).

    Arguments:
        f: the vector field.
        y_end: the Lyapunov runs' final states (b, n).
        args: the field's parameters, batched along ``in_axes``.
        t_end: the time of each final state.
        dt: the RK4 step the Lyapunov run used.
        t_measure: its measuring time (the default window length).
        spec: the :class:`EvidenceSpec`.
        in_axes: the batch axes of ``args`` (as for ``jax.vmap``).
        lanes: the lanes that need evidence (default: all); the others get
            NaN frequencies and ``flags = 0``.
        backend: where the window is integrated and analysed: "native" (numba, see
            :mod:`helijax._native`), "xla", or "auto" (as for the Lyapunov
            run: native on a CPU with numba).
        chaotic: the lanes whose exponents say chaotic (L1 above the zero band;
            default none). A broadband window of such a lane is its evidence:
            it is not run on, and not flagged converging.

    An orbit still converging after a window is run on from where it ended,
    up to ``spec.max_windows`` windows; the last window's evidence counts.
    Why not a chaotic lane's broadband window: the trend of a broadband orbit's
    strongest peak is the chaos's own fluctuation, not a convergence (as for
    ``decaying``), and :func:`~helijax._analysis.regimes.refine_regime` keeps
    such a lane chaotic whatever its trend. Run on, it looked geometric often
    enough that 2198 of the 2558 chaotic lanes of the full Fig. 4 map ran the
    whole budget (4 windows), as much kernel time as their Lyapunov runs
    (2026-12-21). Whether a later window would have caught a chaotic
    transient's end depended on that noise; now it never does, as it never
    did for a lane whose trend happened to be flat.
    Returns NumPy arrays per lane: ``frequency``, ``amplitude`` (n_peaks),
    ``base_frequency`` (2), ``flags`` (:class:`EvidenceFlag` without the
    exponent-dependent CONFLICT bit), ``converging``, ``k01``, ``t_evidence``, and
    ``state_end`` (b, n) / ``t_state_end``: each lane's state and time at the end of its last window
    (lanes not examined: ``y_end``, ``t_end``).
    """
    from .._engine import _take, resolve_backend

    backend = resolve_backend(backend)
    y_end = np.asarray(y_end, float)
    b, n = y_end.shape
    spec.check_state(n)
    P = spec.n_peaks
    out = {"frequency": np.full((b, P), np.nan), "amplitude": np.full((b, P), np.nan),
           "base_frequency": np.full((b, 2), np.nan), "flags": np.zeros(b, np.int16),
           "converging": np.zeros(b, bool), "k01": np.full(b, np.nan), "t_evidence": np.zeros(b),
           "state_end": np.asarray(y_end, float).copy(), "t_state_end": np.asarray(t_end, float) + np.zeros(b)}
    todo = np.arange(b) if lanes is None else np.asarray(lanes, int)
    if todo.size == 0:
        return out
    steps = spec.sample_steps(t_measure, dt)
    t_win = steps * spec.n_samples * dt
    y = y_end.copy()
    t = np.asarray(t_end, float) + np.zeros(b)
    chaos = np.zeros(b, bool) if chaotic is None else np.broadcast_to(np.asarray(chaotic, bool), (b,))
    for window in range(spec.max_windows):
        sub = _take(args, in_axes, todo) if in_axes is not None else args
        x, y_new, status = window_series(f, y[todo], sub, t[todo], dt, steps, spec, in_axes=in_axes, backend=backend)
        ev = analyse_batch(x, steps * dt, spec, backend=backend)
        y[todo] = y_new
        t[todo] += t_win
        out["t_evidence"][todo] += t_win
        ok = (status == Status.OK) & ev["finite"]
        broadband = ~ev["one_base"] & ~ev["two_base"] & ok
        ev["converging"] = ev["converging"] & ~(broadband & chaos[todo])
        # The 0-1 test only on the window whose evidence counts (it is a third of the analysis).
        goes_on = ev["converging"] & ok & (window < spec.max_windows - 1)
        last = np.flatnonzero(~goes_on)
        if last.size:
            ev["k01"][last] = analyse_batch(x[last], steps * dt, spec, f1=ev["frequency"][last, 0],
                                            backend=backend)
        untested = ~goes_on & ok & np.isnan(ev["k01"])
        for k in ("frequency", "amplitude", "base_frequency", "k01"):
            out[k][todo] = ev[k]
        fl = np.full(len(todo), int(EvidenceFlag.EXAMINED), np.int16)
        fl |= np.where(ev["one_base"], int(EvidenceFlag.ONE_BASE), 0).astype(np.int16)
        fl |= np.where(ev["two_base"], int(EvidenceFlag.TWO_BASE), 0).astype(np.int16)
        fl |= np.where(broadband, int(EvidenceFlag.BROADBAND), 0).astype(np.int16)
        fl |= np.where(ev["converging"], int(EvidenceFlag.CONVERGING), 0).astype(np.int16)
        fl |= np.where(ev["decaying"], int(EvidenceFlag.DECAYING), 0).astype(np.int16)
        fl |= np.where(ev["k01"] > K01_CHAOS, int(EvidenceFlag.CHAOS_01), 0).astype(np.int16)
        fl |= np.where(untested, int(EvidenceFlag.NO_01), 0).astype(np.int16)
        out["flags"][todo] = fl
        out["converging"][todo] = ev["converging"]
        todo = todo[ev["converging"] & ok]
        if todo.size == 0:
            break
    # Where the orbit ended: an orbit still converging was run on for up to max_windows windows, so its
    # end lies closer to its attractor than the Lyapunov run's (the Floquet search starts there).
    out["state_end"], out["t_state_end"] = y, t
    return out


def regime_with_evidence(f: Callable, result, args: Any = None, *, spec: EvidenceSpec | None = None,
                         in_axes: Any = None, t0: float = 0.0, backend: str = "auto") -> dict[str, np.ndarray]:
    """The regime of each point of a Lyapunov result, decided with the evidence of its orbit.

    Arguments:
        f: the vector field the result was computed for.
        result: a batched :class:`~helijax.LyapunovResult` (lanes first), k >= 2.
        args: the field's parameters, batched along ``in_axes``.
        spec: the :class:`EvidenceSpec` (default settings if None).
        in_axes: the batch axes of ``args``.
        t0: the Lyapunov run's initial time.
        backend: where the evidence window is integrated and analysed (see :func:`evidence_batch`).

    Only points whose exponent label is periodic, quasi-periodic or chaotic
    get an evidence window. Returns NumPy arrays per point: ``regime``
    (after :func:`helijax._analysis.regimes.refine_regime`), ``regime_exponents`` (before),
    ``regime_evidence`` (:class:`EvidenceFlag` bits), ``frequency`` (n_peaks,
    in cycles per time unit: Hz for the helicopter), ``amplitude``,
    ``base_frequency`` (2), ``converging``, ``k01`` and ``t_measure_used``
    (the Lyapunov run's measured time plus the evidence windows run).
    """
    from .regimes import NEEDS_EVIDENCE, Regime, classify, refine_regime

    spec = spec or EvidenceSpec()
    r = result
    b = r.benettin
    y_end = np.asarray(r.final_state, float)
    if y_end.ndim != 2:
        raise EvidenceError(f"result must be batched (lanes, n), got final_state of shape {y_end.shape}")
    spec.check_state(y_end.shape[1])
    reg0 = np.asarray(classify(r))
    need = np.isin(reg0, [int(x) for x in NEEDS_EVIDENCE]) & (np.asarray(r.status) == Status.OK)
    t_end = np.full(len(y_end), t0 + b.t_transient + b.t_measure)
    ev = evidence_batch(f, y_end, args, t_end, b.dt, b.t_measure, spec, in_axes=in_axes, lanes=np.flatnonzero(need),
                        backend=backend, chaotic=reg0 == int(Regime.CHAOTIC))
    reg, flags = refine_regime(reg0, ev["flags"])
    used = np.asarray(r.blocks_used) * b.t_block + ev["t_evidence"]
    return {"regime": reg, "regime_exponents": reg0, "regime_evidence": flags, "frequency": ev["frequency"],
            "amplitude": ev["amplitude"], "base_frequency": ev["base_frequency"], "converging": ev["converging"],
            "k01": ev["k01"], "t_measure_used": used}
