"""The evidence analysis in native code: :func:`helijax._analysis.evidence.analyse` for many lanes at once.

:func:`analyse_spectrum` and :func:`zero_one` are the XLA analysis transcribed by hand into
numba kernels that take one lane per loop iteration, with the lanes split over threads, and
batched ``scipy.fft`` calls (pocketfft, threaded) between them. They follow the XLA version
step for step, so they agree to rounding (tests/test_evidence_native.py): the peak search,
Newton refinement and weighted least-squares fit (its Gram matrix grown a row at a time,
solved with partial pivoting) per peak; significance, order, the one/two-base structure, the
alias guard and the amplitude trend per lane; and the 0-1 test, whose FFTs are only as long as
the decimated series needs (N + N/10, not the whole window), with one inverse FFT for the sum
of p's and q's autocorrelations (the only sum D_c uses). On XLA's CPU backend the same
analysis costs ~5x the CPU time (vmapped sin/cos, and every lane's 0-1 test at the window's
full length).
"""

from __future__ import annotations



import numpy as np
from numba import njit as _njit

from . import kernel as nat
from .vecmath import cos64 as _cos
from .vecmath import sin64 as _sin
from .window import _lock

# --- the analysis: frequencies, structure, amplitude trend, 0-1 test ----------------------
#
# :func:`helijax._analysis.evidence.analyse` in numba, one lane per loop iteration, lanes
# split over threads (nogil kernels); the FFTs between the kernels are batched
# scipy.fft calls (pocketfft) over all lanes of a chunk. The arithmetic is the
# XLA version's, step for step (same formulas, same order of the peaks, the
# same pivoting in the fit's solve), so it agrees to rounding; sin and cos are
# _vecmath's branch-free ones, so the loops over samples vectorise.
# tests/test_evidence_native.py compares the two on varied series.

# fastmath given, never inherited from a caller (see _vecmath._JIT); the two reductions set their own.
_AJIT = dict(cache=True, nogil=True, error_model="numpy", fastmath=False)
_TWO_PI = 2.0 * np.pi


@_njit(**_AJIT)
def _centre(lo, hi, x, w, xc, wr, finite):
    """Per lane: finite flag; the series less its Hann-weighted mean (zero if not finite), and that times w."""
    m = x.shape[1]
    sw = 0.0
    for k in range(m):
        sw += w[k]
    for i in range(lo, hi):
        ok = True
        for k in range(m):
            if not np.isfinite(x[i, k]):
                ok = False
        finite[i] = ok
        s = 0.0
        if ok:
            for k in range(m):
                s += w[k] * x[i, k]
        mean = s / sw
        for k in range(m):
            v = (x[i, k] if ok else 0.0) - mean
            xc[i, k] = v
            wr[i, k] = w[k] * v


# Sums over the samples may be reassociated (vectorised): they differ from XLA's, which
# sums in its own blocked order, at rounding either way.
@_njit(**{**_AJIT, "fastmath": {"reassoc", "contract"}})
def _dot(a, b):
    s = 0.0
    for k in range(a.shape[0]):
        s += a[k] * b[k]
    return s


@_njit(**{**_AJIT, "fastmath": {"reassoc", "contract"}})
def _sums6(a, tw, c, s):
    """The windowed Fourier sum of ``a`` at the phases whose cos and sin are ``c``, ``s``, and its first two
    derivatives in f (up to the factors 2 pi t, in ``tw``): C, S, C', S', C'', S''."""
    C = S = C1 = S1 = C2 = S2 = 0.0
    for k in range(a.shape[0]):
        ak = a[k]
        at = ak * tw[k]
        att = at * tw[k]
        C += ak * c[k]
        S += ak * s[k]
        C1 += at * s[k]
        S1 += at * c[k]
        C2 += att * c[k]
        S2 += att * s[k]
    return C, S, -C1, S1, -C2, -S2


@_njit(**_AJIT)
def _newton(a, tw, f0, lo, hi, iters, cbuf, sbuf):
    """:func:`helijax._analysis.evidence._newton_max` on one series ``a`` (= w r)."""
    m = a.shape[0]
    f = f0
    for _ in range(iters):
        for k in range(m):
            ph = tw[k] * f
            cbuf[k] = _cos(ph)
            sbuf[k] = _sin(ph)
        C, S, C1, S1, C2, S2 = _sums6(a, tw, cbuf, sbuf)
        d1 = 2 * (C * C1 + S * S1)
        d2 = 2 * (C1 * C1 + C * C2 + S1 * S1 + S * S2)
        step = -d1 / d2 if d2 < 0 else 0.0
        f = min(max(f + step, lo), hi)
    return f


@_njit(**_AJIT)
def _solve(A, b, n):
    """Solve the leading n x n system A x = b in place (LU with partial pivoting, as LAPACK's getrf/getrs)."""
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            b[k], b[p] = b[p], b[k]
        for i in range(k + 1, n):
            l = A[i, k] / A[k, k]
            A[i, k] = l
            for j in range(k + 1, n):
                A[i, j] -= l * A[k, j]
            b[i] -= l * b[k]
    for k in range(n - 1, -1, -1):
        s = b[k]
        for j in range(k + 1, n):
            s -= A[k, j] * b[j]
        b[k] = s / A[k, k]


@_njit(**_AJIT)
def _power(spec, i, k):
    return 0.0 if k < 2 else spec[i, k].real ** 2 + spec[i, k].imag ** 2


@_njit(**_AJIT)
def _peak(lo, hi, p, spec, finite, xc, wr, w, t, tw, df, iters, fs, near, rows, G, rhs, coef):
    """Peak ``p`` of every lane in [lo, hi): the strongest line of the residual's spectrum ``spec``
    (rfft of w r), refined; its basis rows; the weighted least-squares fit of x on all rows so far;
    the new residual (times w) in ``wr``. See :func:`helijax._analysis.evidence.frequencies`."""
    m = xc.shape[1]
    nf = spec.shape[1]
    P = fs.shape[1]
    cbuf = np.empty(m)
    sbuf = np.empty(m)
    n = 2 * (p + 1)
    A = np.empty((n, n))
    bb = np.empty(n)
    for i in range(lo, hi):
        if not finite[i]:
            continue
        # argmax of the power with bins 0 and 1 zeroed (the mean's leakage); NaN counts as the largest, as in XLA.
        j = 0
        best = 0.0
        for k in range(2, nf):
            v = spec[i, k].real ** 2 + spec[i, k].imag ** 2
            if np.isnan(v):
                j = k
                break
            if v > best:
                best = v
                j = k
        j = min(max(j, 1), nf - 2)

        la = np.log(_power(spec, i, j - 1) + 1e-300)
        lb = np.log(_power(spec, i, j) + 1e-300)
        lc = np.log(_power(spec, i, j + 1) + 1e-300)
        den = la - 2 * lb + lc
        off = 0.5 * (la - lc) / den if den < 0 else 0.0
        f0 = (j + min(max(off, -0.5), 0.5)) * df
        fr = _newton(wr[i], tw, f0, f0 - 0.5 * df, f0 + 0.5 * df, iters, cbuf, sbuf)
        nr = False
        for q in range(p):
            if abs(fs[i, q] - fr) < 2 * df:
                nr = True
        near[i, p] = nr
        fs[i, p] = fr
        fw = _TWO_PI * fr
        for k in range(m):
            ph = fw * t[k]
            rows[i, p, k] = _cos(ph)
            rows[i, P + p, k] = _sin(ph)
        # The Gram matrix of the weighted basis, one new row and column per basis row.
        for r_new in (p, P + p):
            for k in range(m):
                sbuf[k] = rows[i, r_new, k] * w[k]
            for q in range(p + 1):
                for r_old in (q, P + q):
                    s = _dot(sbuf, rows[i, r_old])
                    G[i, r_new, r_old] = s
                    G[i, r_old, r_new] = s
            rhs[i, r_new] = _dot(sbuf, xc[i])
        # XLA's order of the rows: cos_0..cos_p, sin_0..sin_p.
        for a in range(n):
            ra = a if a <= p else P + a - (p + 1)
            bb[a] = rhs[i, ra]
            for b in range(n):
                rb = b if b <= p else P + b - (p + 1)
                A[a, b] = G[i, ra, rb]
        _solve(A, bb, n)
        for a in range(n):
            ra = a if a <= p else P + a - (p + 1)
            coef[i, ra] = bb[a]
        fit = cbuf  # free again: the sum of the fitted sinusoids, row by row in XLA's order
        fit[:] = 0.0
        for q in list(range(p + 1)) + list(range(P, P + p + 1)):
            cq = coef[i, q]
            for k in range(m):
                fit[k] += cq * rows[i, q, k]
        for k in range(m):
            wr[i, k] = w[k] * (xc[i, k] - fit[k])


@_njit(**_AJIT)
def _structure(fz, sig, tol, n1, n2, ia, ib, max_div, false_match, order_max):
    """:func:`helijax._analysis.evidence.base_structure` of one lane (fz: frequencies, 0 where not significant)."""
    p = fz.shape[0]
    nsig = 0
    for k in range(p):
        nsig += sig[k]
    one = False
    base1 = np.nan
    bestc = -1.0
    for i in range(p):
        for d in range(1, max_div + 1):
            cand = fz[i] / d
            cs = cand if cand > 0 else 1.0
            ok = sig[i] and cand > 2 * tol
            if ok:
                for k in range(p):
                    if sig[k]:
                        nn = np.rint(fz[k] / cs)
                        if not (abs(fz[k] - nn * cand) <= tol and nn >= 1):
                            ok = False
            if ok and nsig > 1:
                ok = min(2 * tol / cs, 1.0) ** max(nsig - 1, 0) <= false_match
            if ok:
                one = True
                if cand > bestc:
                    bestc = cand
                    base1 = cand
    fmax = fz[0]
    for k in range(p):
        fmax = max(fmax, fz[k])
    fmx = fmax if fmax > 0 else 1.0
    nc = n1.shape[0]
    ba, bbase = np.nan, np.nan
    any_good = False
    for pi in range(ia.shape[0]):
        a, b = ia[pi], ib[pi]
        fa, fb = fz[a], fz[b]
        if not (sig[a] and sig[b]):
            continue
        # explained: every significant peak hits some combination.
        explained = True
        chance2 = 1.0
        for k in range(p):
            need = 10 * order_max
            for ci in range(nc):
                combo = n1[ci] * fa + n2[ci] * fb
                if abs(fz[k] - combo) <= tol:
                    need = min(need, abs(n1[ci]) + abs(n2[ci]))
            hitany = need < 10 * order_max
            if sig[k] and not hitany:
                explained = False
            if sig[k] and k != a and k != b:
                count = 0
                for ci in range(nc):
                    combo = n1[ci] * fa + n2[ci] * fb
                    if combo > 0 and combo <= fmax + tol and abs(n1[ci]) + abs(n2[ci]) <= need:
                        count += 1
                chance2 *= min(count * 2 * tol / fmx, 1.0)
        if not explained:
            continue
        r = fb / (fa if fa > 0 else 1.0)
        dep = False
        for o in range(1, order_max + 1):
            ra = np.rint(o * r)
            if abs(o * fb - ra * fa) <= tol:
                dep = True
        if dep:
            continue
        if nsig <= 2 or chance2 <= false_match:
            any_good = True
            ba, bbase = fa, fb
            break
    two = (not one) and any_good
    if one:
        return one, two, base1, np.nan
    if two:
        return one, two, ba, bbase
    return one, two, np.nan, np.nan


@_njit(**_AJIT)
def _trend(x, f1, dt_s, amp_rtol, wh):
    """:func:`helijax._analysis.evidence.amplitude_trend` of one lane: (converging, decaying, a3, a_inf)."""
    m = x.shape[0]
    h = m // 3
    sw = 0.0
    for k in range(h):
        sw += wh[k]
    fin = np.isfinite(f1)
    fl = f1 if fin else 0.0
    a = np.empty(3)
    for third in range(3):
        o = third * h
        mu = 0.0
        for k in range(h):
            mu += x[o + k]
        mu /= h
        zr = 0.0
        zi = 0.0
        hi_ = -np.inf
        lo_ = np.inf
        fw = _TWO_PI * fl
        for k in range(h):
            v = x[o + k] - mu
            ph = fw * (k * dt_s)
            zr += wh[k] * v * _cos(ph)
            zi -= wh[k] * v * _sin(ph)
            hi_ = max(hi_, v)
            lo_ = min(lo_, v)
        a[third] = 2 * np.sqrt(zr * zr + zi * zi) / sw if fin else 0.5 * (hi_ - lo_)
    a1, a2, a3 = a[0], a[1], a[2]
    d1, d2 = a2 - a1, a3 - a2
    changed = abs(a3 - a1) > amp_rtol * max(a3, a1)
    geometric = (d1 * d2 > 0) and (abs(d2) < abs(d1))
    q = d2 / (d1 if d1 != 0 else 1.0) if geometric else 0.0
    a_inf = a3 + d2 * q / (1.0 - q) if geometric else np.nan
    decaying = changed and geometric and d2 < 0 and a_inf <= amp_rtol * a1
    remaining = abs(a_inf - a3) > amp_rtol * a3
    converging = changed and not decaying and ((not geometric) or remaining)
    return converging, decaying, a3, a_inf


@_njit(**_AJIT)
def _finish(lo, hi, x, finite, fs, near, coef, df, dt_s, rel_amplitude, amp_rtol, wh, n1, n2, ia, ib,
            max_div, false_match, order_max, o_freq, o_amp, o_base, o_one, o_two, o_conv, o_dec, o_a3, o_ainf):
    """Significance and order of the peaks, their structure, the alias guard and the amplitude trend, per lane."""
    P = fs.shape[1]
    T = x.shape[1] * dt_s
    amp = np.empty(P)
    sig = np.zeros(P, np.bool_)
    key = np.empty(P)
    idx = np.empty(P, np.int64)
    fz = np.empty(P)
    for i in range(lo, hi):
        if not finite[i]:
            o_one[i] = o_two[i] = o_conv[i] = o_dec[i] = False
            o_a3[i] = o_ainf[i] = np.nan
            continue
        amax = -np.inf
        for q in range(P):
            amp[q] = np.sqrt(coef[i, q] ** 2 + coef[i, P + q] ** 2)
            amax = np.nan if (np.isnan(amp[q]) or np.isnan(amax)) else max(amax, amp[q])
        for q in range(P):
            f = fs[i, q]
            sig[q] = (amp[q] >= rel_amplitude * amax) and not near[i, q] and f > 2 * df and f < 0.5 / dt_s - 2 * df
            key[q] = -(amp[q] if sig[q] else -1.0)
            idx[q] = q
        # A stable sort of the peaks by decreasing amplitude (insertion sort: P is small).
        for q in range(1, P):
            v = idx[q]
            r = q - 1
            while r >= 0 and key[idx[r]] > key[v]:
                idx[r + 1] = idx[r]
                r -= 1
            idx[r + 1] = v
        for q in range(P):
            s = idx[q]
            o_freq[i, q] = fs[i, s] if sig[s] else np.nan
            o_amp[i, q] = amp[s] if sig[s] else np.nan
            fz[q] = fs[i, s] if sig[s] else 0.0
        sig_o = np.empty(P, np.bool_)
        for q in range(P):
            sig_o[q] = sig[idx[q]]
        one, two, b0, b1 = _structure(fz, sig_o, 0.5 / T, n1, n2, ia, ib, max_div, false_match, order_max)
        f1 = o_freq[i, 0]
        alias = not (f1 < 0.25 / dt_s)
        o_one[i] = one and not alias
        o_two[i] = two and not alias
        o_base[i, 0] = np.nan if alias else b0
        o_base[i, 1] = np.nan if alias else b1
        conv, dec, a3, ainf = _trend(x[i], f1, dt_s, amp_rtol, wh)
        o_conv[i], o_dec[i], o_a3[i], o_ainf[i] = conv, dec, a3, ainf


@_njit(**_AJIT)
def _k01_table(cs, n, cos_t, sin_t):
    """cos(c (j + 1)) and sin(c (j + 1)) for j < n, per c: the same for every lane."""
    for ci in range(cs.shape[0]):
        c = cs[ci]
        for j in range(n):
            cos_t[ci, j] = _cos(c * (j + 1))
            sin_t[ci, j] = _sin(c * (j + 1))


@_njit(**_AJIT)
def _k01_fill(lo, hi, lanes, x, stride, N, cos_t, sin_t, buf, E):
    """The 0-1 test's translation variables p_c, q_c (cumulative sums), zero-padded, per lane and c."""
    nc = cos_t.shape[0]
    L = buf.shape[3]
    for g in range(lo, hi):
        i = lanes[g]
        n = N[g]
        st = stride[g]
        phi = np.empty(n)
        s = 0.0
        for j in range(n):
            phi[j] = x[i, j * st]
            s += phi[j]
        mean = s / n
        s = 0.0
        for j in range(n):
            phi[j] -= mean
            s += phi[j]
        E[g] = s / n
        for ci in range(nc):
            p = 0.0
            q = 0.0
            for j in range(n):
                p += phi[j] * cos_t[ci, j]
                q += phi[j] * sin_t[ci, j]
                buf[g, ci, 0, j] = p
                buf[g, ci, 1, j] = q
            for j in range(n, L):
                buf[g, ci, 0, j] = 0.0
                buf[g, ci, 1, j] = 0.0


@_njit(**_AJIT)
def _k01_power(lo, hi, U, out):
    """|U_p|^2 + |U_q|^2 per lane, c and frequency: the spectrum of the sum of the two autocorrelations."""
    for g in range(lo, hi):
        for ci in range(U.shape[1]):
            for k in range(U.shape[3]):
                a, b = U[g, ci, 0, k], U[g, ci, 1, k]
                out[g, ci, k] = a.real * a.real + a.imag * a.imag + (b.real * b.real + b.imag * b.imag)


@_njit(**_AJIT)
def _k01_finish(lo, hi, buf, ac, N, E, cs, K):
    """K per lane: the median over c of the correlation of n with D_c(n), n <= max(N/10, 3)."""
    nc = cs.shape[0]
    kc = np.empty(nc)
    for g in range(lo, hi):
        n = N[g]
        ncut = max(n // 10, 3)
        for ci in range(nc):
            c = cs[ci]
            M = np.zeros(ncut + 1)
            for u in range(2):
                tot = 0.0
                s2 = np.empty(n)
                for j in range(n):
                    tot += buf[g, ci, u, j] ** 2
                    s2[j] = tot
                for lag in range(1, ncut + 1):
                    head = s2[min(max(n - lag - 1, 0), n - 1)]
                    tail = tot - s2[min(lag - 1, n - 1)]
                    M[lag] += head + tail
            for lag in range(1, ncut + 1):
                M[lag] -= 2 * ac[g, ci, lag]
            nm = 0.0
            for lag in range(1, ncut + 1):
                nm += lag
            nm /= ncut
            Dm = 0.0
            e2 = E[g] ** 2
            for lag in range(1, ncut + 1):
                M[lag] = M[lag] / max(n - lag, 1.0) - e2 * (1 - np.cos(lag * c)) / (1 - np.cos(c))
                Dm += M[lag]
            Dm /= ncut
            cov = 0.0
            vn = 0.0
            vd = 0.0
            for lag in range(1, ncut + 1):
                cov += (lag - nm) * (M[lag] - Dm)
                vn += (lag - nm) ** 2
                vd += (M[lag] - Dm) ** 2
            var = np.sqrt(vn * vd)
            kc[ci] = cov / var if var > 0 else 0.0
        K[g] = np.nan if np.any(np.isnan(kc)) else np.median(kc)


_pool: list = []


def _threaded(kern, b: int, *args) -> None:
    """Run ``kern(lo, hi, *args)`` over lanes [0, b) split in contiguous parts, one per worker thread."""
    threads = max(1, min(nat.default_threads(), b))
    if threads == 1:
        kern(0, b, *args)
        return
    from concurrent.futures import ThreadPoolExecutor

    with _lock:
        if not _pool or _pool[0][0] < threads:
            _pool[:] = [(threads, ThreadPoolExecutor(threads, thread_name_prefix="helijax-evidence"))]
        pool = _pool[0][1]
    cuts = np.linspace(0, b, threads + 1).round().astype(int)
    for fut in [pool.submit(kern, int(lo), int(hi), *args) for lo, hi in zip(cuts[:-1], cuts[1:]) if hi > lo]:
        fut.result()


def _fft_workers() -> int:
    return max(1, nat.default_threads())


def _combos(order: int):
    n1, n2 = np.meshgrid(np.arange(-order, order + 1), np.arange(-order, order + 1), indexing="ij")
    keep = (np.abs(n1) + np.abs(n2) <= order) & ((n1 != 0) | (n2 != 0))
    return n1[keep].astype(np.float64), n2[keep].astype(np.float64)


#: Lanes per call of the spectrum's kernels: a lane holds its 2 n_peaks basis rows (1 MB at 8192 samples).
SPECTRUM_LANES = 64


def analyse_spectrum(x: np.ndarray, dt_s: float, spec) -> dict[str, np.ndarray]:
    """:func:`helijax._analysis.evidence.analyse` (``k01=False``) of every row of ``x`` (b, m), in native code."""
    nat.vector_bits()  # before numba's first compilation in this process, as for the kernels
    x = np.asarray(x, np.float64)
    parts = [_spectrum(x[lo:lo + SPECTRUM_LANES], dt_s, spec) for lo in range(0, len(x), SPECTRUM_LANES)]
    if len(parts) == 1:
        return parts[0]
    return {k: np.concatenate([q[k] for q in parts]) for k in parts[0]}


def _spectrum(x: np.ndarray, dt_s: float, spec) -> dict[str, np.ndarray]:
    import scipy.fft

    from .. import _rules as ev

    x = np.ascontiguousarray(np.asarray(x, np.float64))
    b, m = x.shape
    P = spec.n_peaks
    T = m * dt_s
    df = 1.0 / T
    k = np.arange(m)
    w = 0.5 - 0.5 * np.cos(2 * np.pi * k / m)
    t = k * dt_s
    tw = 2 * np.pi * (k * dt_s)
    h = m // 3
    wh = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(h) / h)
    xc, wr = np.empty_like(x), np.empty_like(x)
    finite = np.zeros(b, np.bool_)
    _threaded(_centre, b, x, w, xc, wr, finite)
    fs, near = np.zeros((b, P)), np.zeros((b, P), np.bool_)
    rows = np.empty((b, 2 * P, m))
    G, rhs, coef = np.zeros((b, 2 * P, 2 * P)), np.zeros((b, 2 * P)), np.zeros((b, 2 * P))
    for p in range(P):
        S = scipy.fft.rfft(wr, axis=1, workers=_fft_workers())
        _threaded(_peak, b, p, S, finite, xc, wr, w, t, tw, df, ev.NEWTON_ITERS, fs, near, rows, G, rhs, coef)
    n1, n2 = _combos(ev.MAX_ORDER_TWO)
    ia, ib = np.triu_indices(P, 1)
    out = {"frequency": np.full((b, P), np.nan), "amplitude": np.full((b, P), np.nan),
           "base_frequency": np.full((b, 2), np.nan)}
    for key in ("one_base", "two_base", "converging", "decaying"):
        out[key] = np.zeros(b, np.bool_)
    out["amplitude_end"], out["amplitude_limit"] = np.full(b, np.nan), np.full(b, np.nan)
    _threaded(_finish, b, x, finite, fs, near, coef, df, dt_s, spec.rel_amplitude, spec.amp_rtol, wh, n1, n2,
              ia.astype(np.int64), ib.astype(np.int64), ev.MAX_DIVISOR, ev.FALSE_MATCH, ev.MAX_ORDER_TWO,
              out["frequency"], out["amplitude"], out["base_frequency"], out["one_base"], out["two_base"],
              out["converging"], out["decaying"], out["amplitude_end"], out["amplitude_limit"])
    out["k01"] = np.full(b, np.nan)
    out["finite"] = finite
    return out


def zero_one(x: np.ndarray, f1: np.ndarray, dt_s: float, spec) -> np.ndarray:
    """:func:`helijax._analysis.evidence._k01` of every row of ``x`` (b, m) whose strongest line is ``f1``, in native code.

    K is NaN where the test is not run (too few periods, or a non-finite series).
    """
    import scipy.fft

    from .. import _rules as ev

    nat.vector_bits()
    x = np.ascontiguousarray(np.asarray(x, np.float64))
    b, m = x.shape
    stride, testable = ev.k01_stride(np.asarray(f1, np.float64), dt_s, m * dt_s, spec)
    testable &= np.all(np.isfinite(x), axis=1)
    K = np.full(b, np.nan)
    cs = ev.c_values(spec.n_c).astype(np.float64)
    stride = np.maximum(stride, 1).astype(np.int64)
    N = m // stride
    # The autocorrelation is linear at the lags used (n <= N/10) when the FFT length is >= N + N/10:
    # lanes with the same FFT length go together, a few at a time (a lane's buffer is 2 n_c rows).
    L = np.array([ev._smooth_at_least(int(n) + max(int(n) // 10, 3)) for n in N])
    todo = np.flatnonzero(testable)
    n_max = int(N[todo].max()) if todo.size else 0
    cos_t, sin_t = np.empty((len(cs), n_max)), np.empty((len(cs), n_max))
    _k01_table(cs, n_max, cos_t, sin_t)
    for Lv in np.unique(L[todo]):
        group = todo[L[todo] == Lv]
        per = max(1, 2 ** 22 // (2 * len(cs) * int(Lv)))  # ~32 MB of buffer
        for lo in range(0, len(group), per):
            g = group[lo:lo + per].astype(np.int64)
            buf = np.empty((len(g), len(cs), 2, int(Lv)))
            E = np.empty(len(g))
            _threaded(_k01_fill, len(g), g, x, stride[g], N[g], cos_t, sin_t, buf, E)
            U = scipy.fft.rfft(buf, axis=-1, workers=_fft_workers())
            # Only the sum of p's and q's autocorrelations enters D_c: one inverse FFT for both.
            power = np.empty(U.shape[:2] + U.shape[3:])
            _threaded(_k01_power, len(g), U, power)
            ac = scipy.fft.irfft(power, int(Lv), axis=-1, workers=_fft_workers())
            Kg = np.empty(len(g))
            _threaded(_k01_finish, len(g), buf, ac, N[g], E, cs, Kg)
            K[g] = Kg
    return K
