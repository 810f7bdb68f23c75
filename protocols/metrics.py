"""Signal-analysis metrics of the protocol reports (pure numpy/scipy).

Sources:
- [M] Georgarakis et al., "Control for gravity compensation in tendon-driven upper limb
  exosuits" (Myoshirt), BioRob 2020: sec. II-E (testbench step eq. 15, ramp eq. 16, sine
  sweep eq. 17), II-G (200 Hz logging, 10 Hz 2nd-order Butterworth, RMSE eq. 19, -3 dB
  half-power bandwidth, SPARC), III (cut-off frequencies, inverted +3 dB criterion), Table I.
- [R] Tran & Tran, RAUPEX, eq. 7 (normalised square sums AE and IF).
- [B] Balasubramanian, Melendez-Calderon, Roby-Brami, Burdet, "On the analysis of movement
  smoothness", J NeuroEng Rehabil 12:112 (2015) and the authors' reference implementation
  (`sparc` in github.com/siva82kb/SPARC, scripts/smoothness.py).

All signals are 1-D float arrays sampled uniformly; times are in [s], rates in [Hz]. Every
function validates its inputs and raises `MetricsError` (a `ValueError`) naming the bad field.
The typical report pipeline is `resample_uniform` -> `butter_lowpass` -> metric, as in [M] II-G.
See docs/metrics.md for the reasoning behind each choice.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

FloatArray = NDArray[np.float64]

Direction = Literal["below", "above"]
DIRECTIONS: tuple[Direction, ...] = ("below", "above")

CutoffStatus = Literal["crossed", "not_reached", "already_past"]

AngleUnit = Literal["rad", "deg"]
ANGLE_UNITS: tuple[AngleUnit, ...] = ("rad", "deg")

# Step-response definitions (see step_response): rise time between 10 % and 90 % of the
# commanded step, settling into a band of +/-5 % of the step size around the target.
RISE_LOW_FRACTION = 0.10
RISE_HIGH_FRACTION = 0.90
SETTLING_BAND_FRACTION = 0.05
# A response only counts as settled if it then stays in the band for at least this fraction
# of the analysed window: a ringing response that happens to be inside the band at the last
# few samples has not been shown to settle.
SETTLING_MIN_DWELL_FRACTION = 0.2


class MetricsError(ValueError):
    """An input to a metric is outside what the metric can be computed for."""


# --------------------------------------------------------------------------- validation


def _as_signal(name: str, x: ArrayLike, min_len: int = 1) -> FloatArray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 1:
        raise MetricsError(f"{name} must be a 1-D array, got shape {arr.shape}")
    if arr.size < min_len:
        raise MetricsError(f"{name} must hold at least {min_len} samples, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise MetricsError(f"{name} must be finite (no NaN or inf)")
    return arr


def _same_length(name_a: str, a: FloatArray, name_b: str, b: FloatArray) -> None:
    if a.shape != b.shape:
        raise MetricsError(
            f"{name_a} and {name_b} must have the same length, got {a.size} and {b.size}"
        )


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise MetricsError(f"{name} must be a finite number > 0, got {value}")
    return value


def _times(name: str, t_s: ArrayLike, min_len: int = 2) -> FloatArray:
    t = _as_signal(name, t_s, min_len=min_len)
    if np.any(np.diff(t) <= 0.0):
        raise MetricsError(f"{name} must be strictly increasing")
    return t


# --------------------------------------------------------------------------- preprocessing


def resample_uniform(t_s: ArrayLike, x: ArrayLike, rate_hz: float) -> tuple[FloatArray, FloatArray]:
    """Resample a signal onto a uniform time grid by linear interpolation.

    [M] II-G logs every signal at 200 Hz; simulation records may come at the engine rate or
    with jitter, so the metrics first bring them to one uniform grid.

    Args:
        t_s: sample times [s], shape (n,), strictly increasing, n >= 2.
        x: samples, shape (n,).
        rate_hz: rate of the new grid [Hz], > 0.

    Returns:
        (t_new [s], x_new): the grid starts at t_s[0] and steps by 1/rate_hz up to the last
        grid point not after t_s[-1] (never extrapolates).
    """
    t = _times("t_s", t_s)
    values = _as_signal("x", x)
    _same_length("t_s", t, "x", values)
    rate = _positive("rate_hz", rate_hz)
    # The small tolerance keeps the last point when the duration is an exact multiple of the
    # period but floating-point rounding puts it a hair beyond t_s[-1].
    n = math.floor((t[-1] - t[0]) * rate + 1e-9) + 1
    t_new = t[0] + np.arange(n, dtype=np.float64) / rate
    t_new = np.minimum(t_new, t[-1])
    return t_new, np.interp(t_new, t, values)


def butter_lowpass(
    x: ArrayLike, fs_hz: float, cutoff_hz: float = 10.0, order: int = 2
) -> FloatArray:
    """Zero-phase Butterworth low-pass filter ([M] II-G: 2nd order, 10 Hz).

    The filter is run forward and backward (`scipy.signal.sosfiltfilt`). The analysis is
    offline, so the acausal filter is available, and it adds no phase lag: a causal filter
    would delay the measured signal by a few milliseconds and that delay would be counted
    as tracking error (RMSE), as phase in the Bode analysis and as rise time. The price is
    that the magnitude response is squared: the combined filter has |H(fc)|^2 = 1/2, i.e.
    -6 dB at cutoff_hz (-3 dB per pass), and twice the roll-off of a single pass. [M] does
    not state whether its filter was causal; zero phase is the conservative choice for
    metrics that measure lag.

    Short signals are rejected, not passed through: `sosfiltfilt` pads by 3 * (2 * sections
    + 1) samples at each end (9 for order 2), and an unfiltered pass-through would silently
    mix filtered and unfiltered data into one report.

    Args:
        x: samples, shape (n,), n > 3 * (2 * ceil(order / 2) + 1) (n >= 10 for order 2).
        fs_hz: sampling rate [Hz], > 0.
        cutoff_hz: -3 dB frequency of one pass [Hz], 0 < cutoff_hz < fs_hz / 2.
        order: filter order, 1..8.

    Returns:
        Filtered samples, shape (n,).

    Raises:
        MetricsError: bad rate, cutoff or order, or a signal too short to filter.
    """
    fs = _positive("fs_hz", fs_hz)
    fc = _positive("cutoff_hz", cutoff_hz)
    if fc >= fs / 2.0:
        raise MetricsError(f"cutoff_hz must be below fs_hz / 2 = {fs / 2.0} Hz, got {fc}")
    if isinstance(order, bool) or not isinstance(order, int | np.integer) or not 1 <= order <= 8:
        raise MetricsError(f"order must be an integer within 1..8, got {order!r}")
    values = _as_signal("x", x)
    sos = signal.butter(int(order), fc, btype="low", fs=fs, output="sos")
    min_len = 3 * (2 * sos.shape[0] + 1) + 1
    if values.size < min_len:
        raise MetricsError(
            f"x must hold at least {min_len} samples for a zero-phase order-{order} filter, "
            f"got {values.size}"
        )
    return np.asarray(signal.sosfiltfilt(sos, values), dtype=np.float64)


# --------------------------------------------------------------------------- tracking error


def zero_phase_pre_echo_s(
    fs_hz: float, cutoff_hz: float = 10.0, order: int = 2, level: float = 0.01
) -> float:
    """How far ahead of a step `butter_lowpass` already moves its output [s].

    A zero-phase (forward-backward) filter is acausal: its output starts to change before a
    step in the input, by more than ``level`` of the step this long before it. A window that
    ends at the next edge of a square wave (eq. 15) therefore sees that edge early; a step
    metric must leave this much out at the window's end.

    Args:
        fs_hz: sampling rate [Hz], > 0.
        cutoff_hz, order: as in `butter_lowpass`.
        level: fraction of the step that counts as a departure, 0 < level < 1.
    """
    fs = _positive("fs_hz", fs_hz)
    if not (0.0 < level < 1.0):
        raise MetricsError(f"level must be within (0, 1), got {level}")
    n = max(64, math.ceil(20.0 * fs / _positive("cutoff_hz", cutoff_hz)))
    step = np.concatenate([np.zeros(n), np.ones(n)])
    response = butter_lowpass(step, fs, cutoff_hz, order)
    early = np.flatnonzero(np.abs(response[:n]) > level)
    return 0.0 if early.size == 0 else float(n - early[0]) / fs


def rmse(ref: ArrayLike, measured: ArrayLike) -> float:
    """Root mean square tracking error, [M] eq. 19.

    RMSE = sqrt(1/n * sum_{t=t0..T} (ref - measured)^2), over the samples given (the caller
    chooses the analysed window).

    Args:
        ref: reference samples, shape (n,), n >= 1 (e.g. F_ref [N] or theta_ref [rad]).
        measured: measured samples, shape (n,), same unit.

    Returns:
        RMSE in the unit of the inputs.
    """
    r = _as_signal("ref", ref)
    m = _as_signal("measured", measured)
    _same_length("ref", r, "measured", m)
    return float(np.sqrt(np.mean((r - m) ** 2)))


def ramp_metrics(ref: ArrayLike, measured: ArrayLike) -> tuple[float, float]:
    """RMSE and standard deviation of the ramp-tracking error ([M] eq. 16, Table I).

    Table I's ramp columns are "RMSE" and "St.Dev." under a "mean | standard deviation"
    caption, and the abstract quotes "RMSE mean|sd", so the paper's sd may be the spread of
    the RMSE over repeated trials. A single simulated run has no such spread, so the sd here
    is the population standard deviation (ddof=0) of the error e = ref - measured over the
    analysed window. With ddof=0, rmse^2 = mean(e)^2 + sd^2 exactly: sd is the fluctuating
    part of the error and the remainder is its bias. Spread over repeated runs, if wanted,
    is the sd of the returned RMSEs.

    Args:
        ref: reference force over the analysed window [N], shape (n,), n >= 1.
        measured: measured force [N], shape (n,).

    Returns:
        (rmse_N, sd_N) [N].
    """
    r = _as_signal("ref", ref)
    m = _as_signal("measured", measured)
    _same_length("ref", r, "measured", m)
    error = r - m
    return float(np.sqrt(np.mean(error**2))), float(np.std(error, ddof=0))


# --------------------------------------------------------------------------- smoothness


def sparc(
    speed: ArrayLike,
    fs_hz: float,
    pad_level: int = 4,
    fc_hz: float = 10.0,
    amp_th: float = 0.05,
) -> float:
    """Spectral arc length (SPARC) of a speed profile, [B] ([M] II-G, ref. [15]).

    Follows the authors' reference `sparc` step by step:
    1. zero-pad to nfft = 2^(ceil(log2(n)) + pad_level) points and take |FFT|, normalised
       by its maximum;
    2. keep the bins with f <= fc_hz (suppresses noise above the movement band);
    3. within those, keep the contiguous run from the first to the last bin whose normalised
       magnitude is >= amp_th (the adaptive cut-off);
    4. SPARC = -sum sqrt((df / (f_last - f_first))^2 + dM^2) over that run.

    The frequency grid is built as k * fs / nfft; the reference builds it with
    np.arange(0, fs, fs / nfft), which is the same grid up to floating-point rounding.
    The signal is used as given (no mean removal), as in the reference. Values are
    negative; more negative means less smooth. SPARC was designed and tested for discrete
    movements; applied to a multi-period signal it is still defined but is dominated by the
    repetition rate, so values are comparable only between runs of the same protocol.

    Args:
        speed: speed profile, shape (n,), n >= 2, any unit (the spectrum is normalised).
        fs_hz: sampling rate [Hz], > 0.
        pad_level: extra zero-padding exponent, integer 0..10.
        fc_hz: upper frequency bound [Hz], 0 < fc_hz <= fs_hz / 2 (beyond Nyquist the
            reference would walk into the mirrored half of the spectrum).
        amp_th: normalised amplitude threshold, 0 < amp_th <= 1.

    Returns:
        SPARC (dimensionless), or nan for an all-zero profile (no movement, the normalised
        spectrum is undefined).
    """
    x = _as_signal("speed", speed, min_len=2)
    fs = _positive("fs_hz", fs_hz)
    fc = _positive("fc_hz", fc_hz)
    if fc > fs / 2.0:
        raise MetricsError(f"fc_hz must be at most fs_hz / 2 = {fs / 2.0} Hz, got {fc}")
    if isinstance(pad_level, bool) or not isinstance(pad_level, int | np.integer):
        raise MetricsError(f"pad_level must be an integer within 0..10, got {pad_level!r}")
    if not 0 <= pad_level <= 10:
        raise MetricsError(f"pad_level must be an integer within 0..10, got {pad_level}")
    th = float(amp_th)
    if not (math.isfinite(th) and 0.0 < th <= 1.0):
        raise MetricsError(f"amp_th must be within (0, 1], got {amp_th}")

    nfft = int(2 ** (math.ceil(math.log2(x.size)) + int(pad_level)))
    magnitude = np.abs(np.fft.fft(x, nfft))
    peak = magnitude.max()
    if peak == 0.0:
        return math.nan
    magnitude = magnitude / peak
    freqs = np.arange(nfft, dtype=np.float64) * (fs / nfft)

    in_band = freqs <= fc
    f_sel = freqs[in_band]
    m_sel = magnitude[in_band]
    above = np.flatnonzero(m_sel >= th)
    # The DC bin of a non-negative speed profile is its maximum (=1), so `above` is never
    # empty for speeds; a signed signal may peak elsewhere, hence the explicit guard.
    if above.size == 0:
        return math.nan
    f_sel = f_sel[above[0] : above[-1] + 1]
    m_sel = m_sel[above[0] : above[-1] + 1]
    if f_sel.size < 2:
        return 0.0
    span = f_sel[-1] - f_sel[0]
    return float(-np.sum(np.sqrt((np.diff(f_sel) / span) ** 2 + np.diff(m_sel) ** 2)))


def sparc_of_signal(
    x: ArrayLike,
    fs_hz: float,
    pad_level: int = 4,
    fc_hz: float = 10.0,
    amp_th: float = 0.05,
) -> float:
    """SPARC of a position or force signal: SPARC of |dx/dt| ([M] II-G with [B] Table 3).

    [M] applies SPARC to the arm elevation and to the assistive force ("smoothness between
    reference and measured force"). SPARC is a single-signal measure of a speed profile, so
    each signal is differentiated first: [B] Table 3 recommends the speed |dx/dt| for
    position and the magnitude of the first derivative for force/torque. The reference and
    the measured signal are analysed separately (the reference value is the smoothness
    baseline of the task); the error signal is not a movement and is not analysed.
    The derivative uses central differences (np.gradient: second-order accurate, keeps the
    length); SPARC normalises the spectrum, so the derivative's unit and scale do not matter.

    Args:
        x: position [rad] or force [N] samples, shape (n,), n >= 3; filter first
            (butter_lowpass), since differentiation amplifies noise.
        fs_hz, pad_level, fc_hz, amp_th: as in `sparc`.

    Returns:
        SPARC of |dx/dt| (dimensionless); nan for a constant signal.
    """
    values = _as_signal("x", x, min_len=3)
    fs = _positive("fs_hz", fs_hz)
    speed = np.abs(np.gradient(values, 1.0 / fs))
    return sparc(speed, fs, pad_level=pad_level, fc_hz=fc_hz, amp_th=amp_th)


# --------------------------------------------------------------------------- sine / Bode


class BodePoint(NamedTuple):
    """One point of a swept-sine frequency response (a plain tuple to callers)."""

    freq_hz: float
    gain_db: float
    phase_rad: float


def _fit_sinusoid(t: FloatArray, y: FloatArray, omega: float) -> tuple[float, float]:
    """Least-squares fit y ~ a sin(wt) + b cos(wt) + c; returns (amplitude, phase [rad])."""
    design = np.column_stack((np.sin(omega * t), np.cos(omega * t), np.ones_like(t)))
    (a, b, _c), *_ = np.linalg.lstsq(design, y, rcond=None)
    # a sin + b cos = A sin(wt + phi) with a = A cos(phi), b = A sin(phi).
    return float(math.hypot(a, b)), float(math.atan2(b, a))


def _wrap_pi(angle: float) -> float:
    """Wrap to (-pi, pi]."""
    wrapped = (angle + math.pi) % (2.0 * math.pi) - math.pi
    return math.pi if wrapped == -math.pi else wrapped


def sine_gain(
    t_s: ArrayLike, ref: ArrayLike, measured: ArrayLike, freq_hz: float
) -> tuple[float, float]:
    """Gain and phase of `measured` relative to `ref` at one known frequency ([M] eq. 17/18).

    Both signals are fitted by least squares with A sin(2 pi f t + phi) + offset over the
    largest whole number of periods that fits from t_s[0] (later samples are dropped), so
    the offset of eq. 17 ((1 + sin) * 75 N) or eq. 18 (50 deg + ...) does not leak into the
    amplitude, and noise and harmonics at other frequencies average out. Transients after a
    frequency change are not removed here: pass a window that starts after them.

    Args:
        t_s: sample times [s], shape (n,), strictly increasing, covering >= 1 period.
        ref: reference samples, shape (n,).
        measured: measured samples, shape (n,), same unit as ref.
        freq_hz: the known excitation frequency [Hz], > 0.

    Returns:
        (gain, phase_rad): gain = A_measured / A_ref (linear); phase = phi_measured -
        phi_ref wrapped to (-pi, pi] [rad], negative when the measured signal lags.

    Raises:
        MetricsError: fewer than one whole period or fewer than 4 samples in it, or a
            reference with no component at freq_hz.
    """
    t = _times("t_s", t_s)
    r = _as_signal("ref", ref)
    m = _as_signal("measured", measured)
    _same_length("t_s", t, "ref", r)
    _same_length("t_s", t, "measured", m)
    f = _positive("freq_hz", freq_hz)

    period = 1.0 / f
    # Each sample stands for one sampling interval, so n samples cover n * dt: k periods
    # sampled N times each are k * N samples spanning only (k * N - 1) * dt from first to last.
    dt_mean = (t[-1] - t[0]) / (t.size - 1)
    n_periods = math.floor((t[-1] - t[0] + dt_mean) / period + 1e-9)
    if n_periods < 1:
        raise MetricsError(
            f"t_s must span at least one period (1 / freq_hz = {period} s), got {t[-1] - t[0]} s"
        )
    keep = t < t[0] + n_periods * period - 0.25 * dt_mean
    if np.count_nonzero(keep) < 4:
        raise MetricsError("t_s must hold at least 4 samples in the whole periods analysed")
    omega = 2.0 * math.pi * f
    tk = t[keep] - t[0]
    amp_ref, phase_ref = _fit_sinusoid(tk, r[keep], omega)
    amp_meas, phase_meas = _fit_sinusoid(tk, m[keep], omega)
    if amp_ref <= 1e-12 * max(1.0, float(np.max(np.abs(r[keep])))):
        raise MetricsError(f"ref has no component at freq_hz = {f} Hz; the gain is undefined")
    return amp_meas / amp_ref, _wrap_pi(phase_meas - phase_ref)


def sweep_gains(
    t_s: ArrayLike,
    ref: ArrayLike,
    measured: ArrayLike,
    segments: Sequence[tuple[float, float, float]],
) -> list[BodePoint]:
    """Frequency response of a stepped-sine sweep ([M] eq. 17 testbench, eq. 18 movement).

    Args:
        t_s: sample times [s], shape (n,), strictly increasing.
        ref: reference samples, shape (n,).
        measured: measured samples, shape (n,).
        segments: (freq_hz, t_start_s, t_end_s) per tested frequency; samples with
            t_start_s <= t <= t_end_s are analysed by `sine_gain` (choose t_start_s after
            the transient of the frequency change).

    Returns:
        One BodePoint(freq_hz, gain_db = 20 log10(gain), phase_rad) per segment, in the
        order given. Phases are wrapped to (-pi, pi] per point, not unwrapped across the
        sweep (a sparse sweep cannot be unwrapped reliably; use np.unwrap if it is dense).
    """
    t = _times("t_s", t_s)
    r = _as_signal("ref", ref)
    m = _as_signal("measured", measured)
    _same_length("t_s", t, "ref", r)
    _same_length("t_s", t, "measured", m)
    points: list[BodePoint] = []
    for i, segment in enumerate(segments):
        if len(segment) != 3:
            raise MetricsError(
                f"segments[{i}] must be (freq_hz, t_start_s, t_end_s), got {segment!r}"
            )
        freq, t0, t1 = (float(v) for v in segment)
        if not t1 > t0:
            raise MetricsError(f"segments[{i}] must have t_end_s > t_start_s, got {t0}..{t1}")
        window = (t >= t0) & (t <= t1)
        if np.count_nonzero(window) < 2:
            raise MetricsError(f"segments[{i}] ({t0}..{t1} s) holds fewer than 2 samples")
        gain, phase = sine_gain(t[window], r[window], m[window], freq)
        gain_db = 20.0 * math.log10(gain) if gain > 0.0 else -math.inf
        points.append(BodePoint(freq, gain_db, phase))
    return points


@dataclass(frozen=True)
class CutoffResult:
    """Outcome of a threshold search on a magnitude response.

    Attributes:
        freq_hz: the interpolated crossing frequency [Hz], or None when not located.
        status: "crossed" (freq_hz is set), "not_reached" (the magnitude stays on the near
            side of the threshold over the whole sweep: the cut-off lies above the highest
            frequency tested) or "already_past" (the first, lowest frequency is already
            beyond the threshold: the cut-off lies below the sweep, or the criterion does
            not apply, as for DF/DFF in [M] III-A).
    """

    freq_hz: float | None
    status: CutoffStatus


def find_cutoff(
    freqs_hz: ArrayLike,
    gains_db: ArrayLike,
    threshold_db: float = -3.0,
    direction: Direction = "below",
) -> CutoffResult:
    """First threshold crossing of a magnitude response, with the reason when there is none.

    "below" is the half-power definition of [M] II-G (magnitude drops below -3 dB);
    "above" with threshold_db = +3 dB is the inverted criterion [M] III-B / Fig. 4 uses for
    movement tracking, where the interaction force grows with frequency.

    The crossing is the first index i whose gain is at or past the threshold; the frequency
    is interpolated linearly in log10(frequency) between points i-1 and i (the Bode axis),
    gain linear in dB. When point 0 is already past the threshold the crossing cannot be
    located without extrapolating below the sweep, so no frequency is returned
    (status "already_past"), rather than reporting the lowest tested frequency, which would
    claim a bandwidth the data do not show. A gain exactly on the threshold at point 0 is a
    crossing at freqs_hz[0].

    Args:
        freqs_hz: tested frequencies [Hz], shape (k,), k >= 1, > 0, strictly increasing.
        gains_db: magnitude at those frequencies [dB], shape (k,).
        threshold_db: threshold [dB].
        direction: "below" or "above".

    Returns:
        CutoffResult(freq_hz, status).
    """
    f = _as_signal("freqs_hz", freqs_hz)
    g = _as_signal("gains_db", gains_db)
    _same_length("freqs_hz", f, "gains_db", g)
    if np.any(f <= 0.0):
        raise MetricsError("freqs_hz must be > 0 (log-frequency interpolation)")
    if np.any(np.diff(f) <= 0.0):
        raise MetricsError("freqs_hz must be strictly increasing")
    if direction not in DIRECTIONS:
        raise MetricsError(f"direction must be one of {DIRECTIONS}, got {direction!r}")
    thr = float(threshold_db)
    if not math.isfinite(thr):
        raise MetricsError(f"threshold_db must be finite, got {threshold_db}")

    past = g <= thr if direction == "below" else g >= thr
    hits = np.flatnonzero(past)
    if hits.size == 0:
        return CutoffResult(None, "not_reached")
    i = int(hits[0])
    if i == 0:
        if g[0] == thr:
            return CutoffResult(float(f[0]), "crossed")
        return CutoffResult(None, "already_past")
    frac = (thr - g[i - 1]) / (g[i] - g[i - 1])
    log_f = math.log10(f[i - 1]) + frac * (math.log10(f[i]) - math.log10(f[i - 1]))
    return CutoffResult(float(10.0**log_f), "crossed")


def cutoff_hz(
    freqs_hz: ArrayLike,
    gains_db: ArrayLike,
    threshold_db: float = -3.0,
    direction: Direction = "below",
) -> float | None:
    """Cut-off frequency [Hz] of a swept magnitude response, or None ([M] II-G, III).

    The frequency of `find_cutoff`: None both when the threshold is never crossed in the
    swept range and when the first point is already past it; use `find_cutoff` to tell the
    two apart.
    """
    return find_cutoff(freqs_hz, gains_db, threshold_db, direction).freq_hz


# --------------------------------------------------------------------------- step response


@dataclass(frozen=True)
class StepMetrics:
    """Response to one reference step ([M] Table I).

    Attributes:
        overshoot_pct: peak excursion beyond the target, in % of the step size; 0 when the
            response never passes the target.
        rise_time_s: time from 10 % to 90 % of the step [s]; nan if 90 % is never reached.
        settling_time_s: time from the step until the response stays within +/-5 % of the
            step size around the target [s]; nan if it has not settled by the window end
            (see step_response for the dwell rule).
    """

    overshoot_pct: float
    rise_time_s: float
    settling_time_s: float


def step_segments(
    t_s: ArrayLike, ref: ArrayLike, min_step: float | None = None
) -> list[tuple[float, float, float, float]]:
    """Steps of a piecewise-constant reference such as [M] eq. 15 (level switch every 4 s).

    A step is a change of the reference by more than `min_step` between two samples;
    consecutive changing samples (a reference that moves over a few samples) form one step.
    Detect on the unfiltered reference: a low-passed step is no longer piecewise constant.

    Args:
        t_s: sample times [s], shape (n,), strictly increasing, n >= 2.
        ref: reference samples, shape (n,).
        min_step: smallest change counted as a step, in the unit of ref, > 0; default
            1e-6 * max|ref| (numerical noise of a computed reference), 0-signal -> no steps.

    Returns:
        (t_start, t_end, from_value, to_value) per step: t_start is the first sample at the
        new level (the step instant, to within one sample), t_end the last sample before the
        next step (or the last sample of the record); both inclusive.
    """
    t = _times("t_s", t_s)
    r = _as_signal("ref", ref)
    _same_length("t_s", t, "ref", r)
    scale = float(np.max(np.abs(r)))
    if min_step is None:
        if scale == 0.0:
            return []
        tol = 1e-6 * scale
    else:
        tol = _positive("min_step", min_step)

    changed = np.flatnonzero(np.abs(np.diff(r)) > tol) + 1  # index of the sample after
    if changed.size == 0:
        return []
    # Group runs of consecutive changing samples into one step.
    breaks = np.flatnonzero(np.diff(changed) > 1) + 1
    groups = np.split(changed, breaks)
    starts = [int(g[0]) for g in groups]
    ends = [int(g[-1]) for g in groups]
    segments: list[tuple[float, float, float, float]] = []
    for k, (first, last) in enumerate(zip(starts, ends, strict=True)):
        next_first = starts[k + 1] if k + 1 < len(starts) else t.size
        segments.append(
            (float(t[first]), float(t[next_first - 1]), float(r[first - 1]), float(r[last]))
        )
    return segments


def _first_crossing_time(t: FloatArray, y: FloatArray, level: float) -> float:
    """Time at which y first reaches `level` (y rising), linearly interpolated; nan if never."""
    idx = np.flatnonzero(y >= level)
    if idx.size == 0:
        return math.nan
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    y0, y1 = y[i - 1], y[i]
    return float(t[i - 1] + (level - y0) / (y1 - y0) * (t[i] - t[i - 1]))


def _rise_start_time(
    t: FloatArray, r: FloatArray, t_step: float, t_search: float, t90: float
) -> float:
    """The 10 % crossing that begins the rise to ``t90`` [s], searched from ``t_search``.

    It is the last upward crossing of 10 % before ``t90`` (interpolated), so a residual
    above 10 % from the phase before does not count as the start of this rise. A response
    already above 10 % from ``t_search`` to ``t90`` starts its rise at the step, ``t_step``.
    """
    if not math.isfinite(t90):
        return math.nan
    span = np.flatnonzero((t >= t_search) & (t <= t90))
    below = span[r[span] < RISE_LOW_FRACTION]
    if below.size == 0:
        return float(t_step)
    j = int(below[-1])
    if j + 1 >= t.size:
        return math.nan
    r0, r1 = r[j], r[j + 1]
    return float(t[j] + (RISE_LOW_FRACTION - r0) / (r1 - r0) * (t[j + 1] - t[j]))


def step_response(
    t_s: ArrayLike,
    ref: ArrayLike,
    measured: ArrayLike,
    t_start: float,
    t_end: float,
    from_value: float,
    to_value: float,
    band_abs: float = 0.0,
    end_guard_s: float = 0.0,
    start_guard_s: float = 0.0,
) -> StepMetrics:
    """Overshoot, 10-90 % rise time and 5 % settling time of one step ([M] II-E, Table I).

    The response is normalised by the commanded step, r = (measured - from_value) /
    (to_value - from_value), so rising and falling steps are treated alike (0 -> 1) and a
    steady-state error shows up as a step that never rises or never settles, not as a
    different "final value" (the controller is judged against the reference it was given).
    - overshoot_pct = max(0, max(r) - 1) * 100;
    - rise_time_s = t(r first >= 0.9) - t(r first >= 0.1), linearly interpolated between
      samples; nan if 0.1 or 0.9 is never reached in the window;
    - settling_time_s = time after t_start at which r last enters the band |r - 1| <= 0.05
      (+/-5 % of the step size around to_value) and stays there to the window end,
      interpolated between samples; nan if it is outside the band at the window end, or
      has stayed inside for less than 20 % of the window (not shown to have settled).
    Filter noisy data first (butter_lowpass): noise leaving the band counts as unsettled.

    Args:
        t_s: sample times [s], shape (n,), strictly increasing.
        ref: reference samples, shape (n,) (only checked for shape; levels are explicit).
        measured: measured samples, shape (n,).
        t_start, t_end: analysed window [s], inclusive, from `step_segments`.
        from_value, to_value: reference levels before and after the step, different.
        band_abs: smallest half-width of the settling band [unit of measured]; the band is
            the wider of +/-5 % of the step and this (a controller with a deadband cannot be
            asked to settle inside it).
        end_guard_s: time left out at the window's end [s], >= 0: where ``measured`` was
            filtered zero-phase, the next edge already shows this early
            (`zero_phase_pre_echo_s`) and would read as leaving the band. Ignored if it would
            leave fewer than 2 samples.
        start_guard_s: how far before ``t_start`` the 10 % crossing of the rise may lie [s],
            >= 0: a zero-phase filter already moves this early before the step itself, and
            its output is halfway up at the step instant, so a fast response's rise begins
            before the window. Overshoot and settling stay within the window.

    Returns:
        StepMetrics; nan fields as described, never an exception for a poor response.
    """
    t = _times("t_s", t_s)
    r_ref = _as_signal("ref", ref)
    m = _as_signal("measured", measured)
    _same_length("t_s", t, "ref", r_ref)
    _same_length("t_s", t, "measured", m)
    t0, t1, y0, y1 = float(t_start), float(t_end), float(from_value), float(to_value)
    for name, value in (("t_start", t0), ("t_end", t1), ("from_value", y0), ("to_value", y1)):
        if not math.isfinite(value):
            raise MetricsError(f"{name} must be finite, got {value}")
    if y1 == y0:
        raise MetricsError("to_value must differ from from_value (the step size is zero)")
    guard = float(end_guard_s)
    lead = float(start_guard_s)
    for name, value in (("end_guard_s", guard), ("start_guard_s", lead)):
        if not (math.isfinite(value) and value >= 0.0):
            raise MetricsError(f"{name} must be a finite time >= 0 s, got {value}")
    if np.count_nonzero((t >= t0) & (t <= t1 - guard)) >= 2:
        t1 -= guard
    window = (t >= t0) & (t <= t1)
    if np.count_nonzero(window) < 2:
        raise MetricsError(f"the window {t0}..{t1} s must hold at least 2 samples")
    tw = t[window]
    r = (m[window] - y0) / (y1 - y0)

    overshoot = max(0.0, float(np.max(r)) - 1.0) * 100.0

    t90 = _first_crossing_time(tw, r, RISE_HIGH_FRACTION)
    t10 = _rise_start_time(t, (m - y0) / (y1 - y0), t0, t0 - lead, t90)
    rise = t90 - t10 if math.isfinite(t10) and math.isfinite(t90) else math.nan

    band = max(SETTLING_BAND_FRACTION, abs(float(band_abs)) / abs(y1 - y0))
    outside = np.flatnonzero(np.abs(r - 1.0) > band)
    if outside.size == 0:
        settling = 0.0
    else:
        j = int(outside[-1])
        if j == r.size - 1:
            settling = math.nan
        else:
            edge = 1.0 + band if r[j] > 1.0 else 1.0 - band
            t_in = tw[j] + (edge - r[j]) / (r[j + 1] - r[j]) * (tw[j + 1] - tw[j])
            dwell_needed = SETTLING_MIN_DWELL_FRACTION * (tw[-1] - tw[0])
            settling = float(t_in - t0) if tw[-1] - t_in >= dwell_needed else math.nan
    return StepMetrics(overshoot, rise, settling)


def _mean_sd(values: Sequence[float]) -> tuple[float, float]:
    finite = np.asarray([v for v in values if math.isfinite(v)], dtype=np.float64)
    mean = float(np.mean(finite)) if finite.size >= 1 else math.nan
    sd = float(np.std(finite, ddof=1)) if finite.size >= 2 else math.nan
    return mean, sd


def step_summary(
    t_s: ArrayLike,
    ref: ArrayLike,
    measured: ArrayLike,
    include_falling: bool = False,
    min_step: float | None = None,
    band_abs: float = 0.0,
    end_guard_s: float = 0.0,
    start_guard_s: float = 0.0,
) -> dict[str, float | int]:
    """Mean and sd of the step metrics over the steps of a record ([M] Table I, "mean | sd").

    Only rising steps (|to| > |from|, i.e. force build-up) are included by default. [M] does
    not say which steps enter Table I. In eq. 15 every other step falls back to 0 N, where
    the tendon is released: a tension-only cable cannot be pulled below zero, so a falling
    step can hardly overshoot and its dynamics are the passive release of the Bowden
    transmission rather than the controller's force build-up. Mixing both would bias the
    overshoot mean towards 0. `include_falling=True` adds them.

    A step on the last sample of the record (no response recorded) is skipped.
    Mean and sd ignore nan entries (a step that never reached 90 % or never settled);
    sd is the sample standard deviation (ddof=1) over the steps, nan with fewer than 2.

    Args:
        t_s: sample times [s], shape (n,), strictly increasing.
        ref: reference samples, shape (n,), unfiltered (see step_segments).
        measured: measured samples, shape (n,), filtered if noisy.
        include_falling: also include steps towards a smaller magnitude.
        min_step: as in step_segments.
        band_abs, end_guard_s, start_guard_s: as in step_response.

    Returns:
        dict with "n_steps" (steps analysed), "n_rise_nan", "n_settling_nan" (steps without
        a value) and "<metric>_mean" / "<metric>_sd" / "<metric>_median" for overshoot_pct,
        rise_time_s and settling_time_s (the median shows when a few steps carry the mean).
    """
    t = _times("t_s", t_s)
    r = _as_signal("ref", ref)
    m = _as_signal("measured", measured)
    _same_length("t_s", t, "ref", r)
    _same_length("t_s", t, "measured", m)
    results: list[StepMetrics] = []
    for t0, t1, y0, y1 in step_segments(t, r, min_step=min_step):
        if not include_falling and abs(y1) <= abs(y0):
            continue
        if t1 <= t0:  # a step on the very last sample has no response to analyse
            continue
        results.append(step_response(t, r, m, t0, t1, y0, y1, band_abs, end_guard_s, start_guard_s))
    summary: dict[str, float | int] = {
        "n_steps": len(results),
        "n_rise_nan": sum(1 for s in results if not math.isfinite(s.rise_time_s)),
        "n_settling_nan": sum(1 for s in results if not math.isfinite(s.settling_time_s)),
    }
    for field in ("overshoot_pct", "rise_time_s", "settling_time_s"):
        values = [getattr(s, field) for s in results]
        mean, sd = _mean_sd(values)
        finite = [v for v in values if math.isfinite(v)]
        summary[f"{field}_mean"] = mean
        summary[f"{field}_sd"] = sd
        summary[f"{field}_median"] = float(np.median(finite)) if finite else math.nan
    return summary


# --------------------------------------------------------------------------- RAUPEX eq. 7


def _angle_scale(angle_unit: str) -> float:
    if angle_unit not in ANGLE_UNITS:
        raise MetricsError(f"angle_unit must be one of {ANGLE_UNITS}, got {angle_unit!r}")
    return 1.0 if angle_unit == "rad" else 180.0 / math.pi


def absolute_error(theta_ref: ArrayLike, theta_meas: ArrayLike) -> float:
    """AE_k of [R] eq. 7: normalised square sum of the angular error.

    AE_k = int_0^Tc e_k^2 dt / int_0^Tc theta_Ok^2 dt, e_k = theta_Ok - theta_Rk.
    The normaliser is the operator's angle theta_Ok: pass it as theta_ref and the
    exoskeleton's angle theta_Rk as theta_meas. Despite its name AE is a ratio of squared
    quantities (dimensionless, independent of the angle unit). On a uniform grid the time
    step cancels from the ratio, so the integrals are sums (rectangle rule). The value
    depends on where theta = 0 is (the device's zero, arm hanging): AE is not
    shift-invariant.

    Args:
        theta_ref: operator joint angle theta_Ok [rad], shape (n,), not all zero.
        theta_meas: exoskeleton joint angle theta_Rk [rad], shape (n,).

    Returns:
        AE_k (dimensionless).
    """
    ref = _as_signal("theta_ref", theta_ref)
    meas = _as_signal("theta_meas", theta_meas)
    _same_length("theta_ref", ref, "theta_meas", meas)
    norm = float(np.sum(ref**2))
    if norm == 0.0:
        raise MetricsError("theta_ref must not be all zero (AE normalises by its square sum)")
    return float(np.sum((ref - meas) ** 2) / norm)


def interaction_force_index(
    force: ArrayLike, theta_ref: ArrayLike, angle_unit: AngleUnit = "rad"
) -> float:
    """IF_k of [R] eq. 7: square sum of the interaction force normalised by the angle's.

    IF_k = int_0^Tc f_Ok^2 dt / int_0^Tc theta_Ok^2 dt, taken literally: the normaliser is
    the operator's joint angle, so IF has the unit N^2 / (angle unit)^2. [R] does not state
    the angle unit. SI radians are the default; angle_unit="deg" evaluates the denominator
    with theta in degrees (IF_deg = IF_rad * (pi / 180)^2), the likelier reading of the
    paper's tabulated 10^-3 magnitudes for forces of a few newtons, which could not be
    confirmed. The time step cancels as in `absolute_error`.

    Args:
        force: interaction force at the cuff f_Ok [N], shape (n,).
        theta_ref: operator joint angle theta_Ok [rad], shape (n,), not all zero.
        angle_unit: "rad" or "deg", the unit the denominator is evaluated in.

    Returns:
        IF_k [N^2/rad^2] or [N^2/deg^2].
    """
    f = _as_signal("force", force)
    theta = _as_signal("theta_ref", theta_ref)
    _same_length("force", f, "theta_ref", theta)
    scale = _angle_scale(angle_unit)
    norm = float(np.sum((theta * scale) ** 2))
    if norm == 0.0:
        raise MetricsError("theta_ref must not be all zero (IF normalises by its square sum)")
    return float(np.sum(f**2) / norm)
