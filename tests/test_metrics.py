"""Tests of protocols.metrics against hand-computed and published values."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import signal
from scipy.optimize import brentq

from protocols.metrics import (
    BodePoint,
    MetricsError,
    absolute_error,
    butter_lowpass,
    cutoff_hz,
    find_cutoff,
    interaction_force_index,
    ramp_metrics,
    resample_uniform,
    rmse,
    sine_gain,
    sparc,
    sparc_of_signal,
    step_response,
    step_segments,
    step_summary,
    sweep_gains,
    zero_phase_pre_echo_s,
)

FS_HZ = 200.0  # Myoshirt logging rate, [M] II-G


# --------------------------------------------------------------------------- helpers


def _eq15_step_reference(t_s: np.ndarray) -> np.ndarray:
    """[M] eq. 15: (sgn(sin(2 pi 0.125 t)) + 1) * ceil(t / 8 s) * 7.5 N."""
    return (np.sign(np.sin(2.0 * np.pi * 0.125 * t_s)) + 1.0) * np.ceil(t_s / 8.0) * 7.5


def _second_order_step(x: np.ndarray, zeta: float, wn: float) -> np.ndarray:
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), 0 for x < 0."""
    wd = wn * math.sqrt(1.0 - zeta**2)
    phi = math.acos(zeta)
    y = 1.0 - np.exp(-zeta * wn * x) / math.sqrt(1.0 - zeta**2) * np.sin(wd * x + phi)
    return np.where(x >= 0.0, y, 0.0)


def _gaussian(t: np.ndarray, amp: float, dur: float, loc: float) -> np.ndarray:
    """Gaussian speed profile as in the SPARC reference scripts (movements.py)."""
    return amp * np.exp(-((5.0 * (t - loc) / dur) ** 2))


def _mjt(t: np.ndarray, amp: float, dur: float, loc: float) -> np.ndarray:
    """Minimum-jerk speed profile 30 tau^4 - 60 tau^3 + 30 tau^2 (peak 1.875 amp)."""
    tau = np.clip((t + 0.5 * dur - loc) / dur, 0.0, 1.0)
    return amp * (30.0 * tau**4 - 60.0 * tau**3 + 30.0 * tau**2)


def _submovements(profile, n: int, interval_s: float = 0.45, dur_s: float = 1.0) -> np.ndarray:
    t = np.arange(0.0, (n - 1) * interval_s + dur_s, 0.01)
    return sum(profile(t, 1.0, dur_s, i * interval_s + 0.5 * dur_s) for i in range(n))


# --------------------------------------------------------------------------- resampling


def test_resample_uniform_interpolates_linearly_without_extrapolating() -> None:
    t = np.array([0.0, 0.3, 1.0, 1.05])
    x = 10.0 * t  # a line: linear interpolation must be exact
    t_new, x_new = resample_uniform(t, x, 10.0)
    np.testing.assert_allclose(t_new, np.arange(11) * 0.1, atol=1e-12)
    np.testing.assert_allclose(x_new, 10.0 * t_new, atol=1e-12)
    assert t_new[-1] <= t[-1]


def test_resample_uniform_rejects_non_increasing_time() -> None:
    with pytest.raises(MetricsError, match="t_s"):
        resample_uniform(np.array([0.0, 0.1, 0.1]), np.zeros(3), 100.0)
    with pytest.raises(MetricsError, match="rate_hz"):
        resample_uniform(np.array([0.0, 0.1]), np.zeros(2), 0.0)


# --------------------------------------------------------------------------- Butterworth


def _amplitude_at(t: np.ndarray, y: np.ndarray, freq_hz: float) -> tuple[float, float]:
    design = np.column_stack(
        (np.sin(2 * np.pi * freq_hz * t), np.cos(2 * np.pi * freq_hz * t), np.ones_like(t))
    )
    (a, b, _), *_ = np.linalg.lstsq(design, y, rcond=None)
    return math.hypot(a, b), math.atan2(b, a)


def test_butter_lowpass_passes_1hz_and_attenuates_50hz() -> None:
    """Zero-phase gain is |H|^2 of the bilinear 2nd-order Butterworth:
    |H(f)|^2 = 1 / (1 + (tan(pi f / fs) / tan(pi fc / fs))^4).
    At fs = 200 Hz, fc = 10 Hz: 50 Hz -> tan(pi/4) / tan(pi/20) = 6.3138, so the forward-
    backward gain is 1 / (1 + 6.3138^4) = 6.289e-4 (-64.0 dB); 1 Hz -> 0.99990.
    """
    t = np.arange(0.0, 10.0, 1.0 / FS_HZ)
    x = np.sin(2 * np.pi * 1.0 * t) + np.sin(2 * np.pi * 50.0 * t)
    y = butter_lowpass(x, FS_HZ, cutoff_hz=10.0, order=2)
    middle = (t >= 2.0) & (t < 8.0)  # away from the filter's edge transients

    def expected(f: float) -> float:
        ratio = math.tan(math.pi * f / FS_HZ) / math.tan(math.pi * 10.0 / FS_HZ)
        return 1.0 / (1.0 + ratio**4)

    amp_1, phase_1 = _amplitude_at(t[middle], y[middle], 1.0)
    amp_50, _ = _amplitude_at(t[middle], y[middle], 50.0)
    assert expected(50.0) == pytest.approx(6.289e-4, rel=1e-3)
    assert amp_1 == pytest.approx(expected(1.0), abs=1e-4)
    assert amp_50 == pytest.approx(expected(50.0), rel=0.02)
    assert abs(phase_1) < 1e-4  # zero phase: no lag added


def test_butter_lowpass_rejects_short_signal_and_bad_cutoff() -> None:
    with pytest.raises(MetricsError, match="at least 10 samples"):
        butter_lowpass(np.zeros(9), FS_HZ)
    assert butter_lowpass(np.ones(10), FS_HZ) == pytest.approx(np.ones(10))
    with pytest.raises(MetricsError, match="cutoff_hz"):
        butter_lowpass(np.zeros(100), FS_HZ, cutoff_hz=100.0)
    with pytest.raises(MetricsError, match="order"):
        butter_lowpass(np.zeros(100), FS_HZ, order=0)


# --------------------------------------------------------------------------- RMSE / ramp


def test_rmse_hand_computed() -> None:
    """errors 0, 1, -2, 0 -> mean square 5/4 -> sqrt(1.25) = 1.1180340."""
    assert rmse(np.array([1.0, 2.0, 3.0, 4.0]), np.array([1.0, 1.0, 5.0, 4.0])) == pytest.approx(
        math.sqrt(1.25)
    )
    with pytest.raises(MetricsError, match="same length"):
        rmse(np.zeros(3), np.zeros(4))


def test_ramp_metrics_hand_computed() -> None:
    """e = ref - meas = -1, 0, 1, 2: mean 0.5, mean square 1.5 -> rmse sqrt(1.5) = 1.2247,
    sd (ddof=0) = sqrt(1.5 - 0.25) = sqrt(1.25) = 1.1180."""
    rmse_n, sd_n = ramp_metrics(np.array([0.0, 1.0, 2.0, 3.0]), np.ones(4))
    assert rmse_n == pytest.approx(math.sqrt(1.5))
    assert sd_n == pytest.approx(math.sqrt(1.25))


def test_ramp_metrics_constant_lag_on_eq16_ramp() -> None:
    """A measurement 0.1 s late on the 50 N/s ramp of [M] eq. 16 is 5 N short everywhere on
    the ramp: rmse = 5 N, sd = 0 (pure bias)."""
    t = np.arange(0.5, 2.5, 1.0 / FS_HZ)
    ref = 50.0 * t
    measured = 50.0 * (t - 0.1)
    rmse_n, sd_n = ramp_metrics(ref, measured)
    assert rmse_n == pytest.approx(5.0)
    assert sd_n == pytest.approx(0.0, abs=1e-9)


# --------------------------------------------------------------------------- SPARC


def test_sparc_matches_published_reference_example() -> None:
    """Provenance: docstring example of `sparc` in the authors' reference implementation,
    github.com/siva82kb/SPARC, scripts/smoothness.py (repeated in the authors' monalysa
    package): t = np.arange(-1, 1, 0.01); move = exp(-5 t^2); sparc(move, fs=100.) ->
    '-1.41403'.
    """
    t = np.arange(-1.0, 1.0, 0.01)
    assert f"{sparc(np.exp(-5.0 * t**2), 100.0):.5f}" == "-1.41403"


def test_sparc_single_submovement_in_expected_range() -> None:
    """A single smooth (Gaussian or minimum-jerk) submovement lies near -1.4.
    Provenance: only the Gaussian value is published (-1.41403, see the test above); the
    values at this sampling (-1.4141 Gaussian, -1.4058 minimum jerk, 100 Hz, 1 s) were
    computed with this port of the reference algorithm, so only a range is asserted."""
    t = np.arange(-0.5, 0.5, 0.01)
    for profile in (_gaussian, _mjt):
        value = sparc(profile(t, 1.0, 1.0, 0.0), 100.0)
        assert -1.6 < value < -1.35


@pytest.mark.parametrize("profile", [_gaussian, _mjt])
def test_sparc_decreases_with_number_of_submovements(profile) -> None:
    """[B]: smoothness must decrease with the number of submovements; submovements of 1 s
    every 0.45 s (overlapping, as in the reference scripts' generate_movement)."""
    values = [sparc(_submovements(profile, n), 100.0) for n in range(1, 6)]
    assert all(b < a for a, b in itertools.pairwise(values)), values


def test_sparc_is_amplitude_and_duration_invariant() -> None:
    """[B]: dimensionless - independent of amplitude and (nearly) of duration."""
    t = np.arange(-0.5, 0.5, 0.001)
    base = sparc(_gaussian(t, 1.0, 1.0, 0.0), 1000.0)
    assert sparc(_gaussian(t, 7.0, 1.0, 0.0), 1000.0) == pytest.approx(base, rel=1e-12)
    t_long = np.arange(-1.0, 1.0, 0.001)
    assert sparc(_gaussian(t_long, 1.0, 2.0, 0.0), 1000.0) == pytest.approx(base, abs=0.02)


def test_sparc_of_signal_differentiates_position_first() -> None:
    """Position = integral of a Gaussian speed: SPARC of the position signal equals SPARC
    of the speed it was made from; a falling signal (force release) gives the same value."""
    dt = 1.0 / FS_HZ
    t = np.arange(-1.0, 1.0, dt)
    speed = _gaussian(t, 1.0, 1.0, 0.0)
    position = np.cumsum(speed) * dt
    expected = sparc(speed, FS_HZ)
    assert sparc_of_signal(position, FS_HZ) == pytest.approx(expected, abs=0.01)
    assert sparc_of_signal(-position, FS_HZ) == pytest.approx(
        sparc_of_signal(position, FS_HZ), rel=1e-12
    )


def test_sparc_edge_cases() -> None:
    assert math.isnan(sparc(np.zeros(50), 100.0))
    assert math.isnan(sparc_of_signal(np.full(50, 3.0), 100.0))
    with pytest.raises(MetricsError, match="fc_hz"):
        sparc(np.ones(50), 10.0, fc_hz=10.0)
    with pytest.raises(MetricsError, match="amp_th"):
        sparc(np.ones(50), 100.0, amp_th=0.0)


# --------------------------------------------------------------------------- sine / Bode


def test_sine_gain_recovers_gain_and_phase_with_noise() -> None:
    """[M] eq. 17 reference (1 + sin) * 75 N; measured 0.7 * amplitude, 0.6 rad late, with
    2 N white noise and a record of 5.3 periods (the partial period is dropped)."""
    rng = np.random.default_rng(7)
    f = 0.5
    t = np.arange(0.0, 5.3 / f, 1.0 / FS_HZ)
    ref = (1.0 + np.sin(2 * np.pi * f * t)) * 75.0
    measured = 75.0 + 0.7 * 75.0 * np.sin(2 * np.pi * f * t - 0.6) + rng.normal(0, 2.0, t.size)
    gain, phase = sine_gain(t, ref, measured, f)
    assert gain == pytest.approx(0.7, abs=0.01)
    assert phase == pytest.approx(-0.6, abs=0.02)


def test_sine_gain_needs_a_whole_period() -> None:
    t = np.arange(0.0, 0.9, 1.0 / FS_HZ)
    with pytest.raises(MetricsError, match="one period"):
        sine_gain(t, np.sin(2 * np.pi * t), np.sin(2 * np.pi * t), 1.0)


def _first_order_sweep(freqs: list[float], corner_hz: float):
    """Stepped sine through 1 / (s / wc + 1): 8 periods per frequency, analyse the last 5."""
    t_parts, ref_parts, segments = [], [], []
    t0 = 0.0
    for f in freqs:
        n = round(8.0 / f * FS_HZ)
        tk = t0 + np.arange(n) / FS_HZ
        t_parts.append(tk)
        ref_parts.append(np.sin(2 * np.pi * f * (tk - t0)))
        segments.append((f, t0 + 3.0 / f, t0 + 8.0 / f))
        t0 = t0 + n / FS_HZ
    t = np.concatenate(t_parts)
    ref = np.concatenate(ref_parts)
    system = signal.lti([1.0], [1.0 / (2 * np.pi * corner_hz), 1.0])
    _, measured, _ = signal.lsim(system, ref, t)
    return t, ref, measured, segments


def test_sweep_and_cutoff_of_first_order_system() -> None:
    """First-order low pass with corner 1 Hz: |H| = 1 / sqrt(1 + (f/fc)^2), -3 dB where
    (f/fc)^2 = 10^0.3 - 1, f = 0.99763 Hz; phase at the corner -pi/4."""
    freqs = [0.2, 0.4, 0.6, 0.8, 0.9, 1.1, 1.4, 2.0, 3.0]
    t, ref, measured, segments = _first_order_sweep(freqs, 1.0)
    points = sweep_gains(t, ref, measured, segments)
    assert all(isinstance(p, BodePoint) for p in points)
    for p in points:
        expected_db = -10.0 * math.log10(1.0 + p.freq_hz**2)
        assert p.gain_db == pytest.approx(expected_db, abs=0.05)
        assert p.phase_rad == pytest.approx(-math.atan(p.freq_hz), abs=0.01)
    fc = cutoff_hz([p.freq_hz for p in points], [p.gain_db for p in points])
    assert fc == pytest.approx(0.99763, abs=0.01)


def test_cutoff_interpolates_in_log_frequency() -> None:
    """-3 dB halfway (in dB) between 1 Hz (0 dB) and 10 Hz (-6 dB) -> 10^0.5 = 3.1623 Hz."""
    assert cutoff_hz([1.0, 10.0], [0.0, -6.0]) == pytest.approx(10**0.5)


def test_cutoff_none_when_never_crossed() -> None:
    result = find_cutoff([0.05, 0.5, 2.5], [0.5, -1.0, -2.5])
    assert result.freq_hz is None
    assert result.status == "not_reached"
    assert cutoff_hz([0.05, 0.5, 2.5], [0.5, -1.0, -2.5]) is None


def test_cutoff_none_when_first_point_already_past() -> None:
    """Like DF/DFF in [M] III-A: past -3 dB at the lowest frequency -> not located."""
    result = find_cutoff([0.05, 0.5, 2.5], [-4.0, -5.0, -8.0])
    assert result.freq_hz is None
    assert result.status == "already_past"
    assert find_cutoff([0.05, 0.5], [-3.0, -5.0]).freq_hz == pytest.approx(0.05)


def test_inverted_criterion_on_rising_magnitude() -> None:
    """[M] III-B / Fig. 4: +3 dB crossing of a rising magnitude. Lead 1 + s / wz with
    corner 0.7 Hz: |H| = sqrt(1 + (f / 0.7)^2) reaches +3 dB at f = 0.99763 * 0.7 =
    0.69834 Hz."""
    freqs = np.array([0.1, 0.2, 0.4, 0.6, 0.65, 0.75, 0.9, 1.0])
    gains_db = 10.0 * np.log10(1.0 + (freqs / 0.7) ** 2)
    fc = cutoff_hz(freqs, gains_db, threshold_db=3.0, direction="above")
    assert fc == pytest.approx(0.69834, abs=0.005)
    assert cutoff_hz(freqs, gains_db, threshold_db=-3.0, direction="below") is None
    with pytest.raises(MetricsError, match="direction"):
        cutoff_hz(freqs, gains_db, direction="up")  # type: ignore[arg-type]


# --------------------------------------------------------------------------- steps


def test_step_segments_of_eq15() -> None:
    """[M] eq. 15 at 200 Hz: 0 -> 15 N, back to 0 at 4 s, 0 -> 30 N at 8 s, 0 at 12 s.
    sin(pi) evaluates to +1.2e-16 in floating point, so each switch shows one sample after
    the nominal instant."""
    t = np.arange(0.0, 16.0, 1.0 / FS_HZ)
    segments = step_segments(t, _eq15_step_reference(t))
    assert [(a, b) for _, _, a, b in segments] == [
        (0.0, 15.0),
        (15.0, 0.0),
        (0.0, 30.0),
        (30.0, 0.0),
    ]
    starts = [s[0] for s in segments]
    np.testing.assert_allclose(starts, [0.005, 4.005, 8.005, 12.005], atol=1e-9)
    assert segments[0][1] == pytest.approx(4.0)
    assert segments[-1][1] == pytest.approx(t[-1])


def test_step_segments_groups_a_multi_sample_change() -> None:
    t = np.arange(6) * 0.1
    assert step_segments(t, np.array([0.0, 0.0, 1.0, 2.0, 2.0, 2.0])) == [
        (pytest.approx(0.2), pytest.approx(0.5), 0.0, 2.0)
    ]
    assert step_segments(t, np.zeros(6)) == []


ZETA = 0.5
WN = 2.0 * math.pi  # [rad/s]


def _analytic_step_numbers() -> tuple[float, float, float]:
    """Overshoot exp(-pi zeta / sqrt(1 - zeta^2)) = 16.303 %; 10-90 % rise time and 5 %
    settling time by root finding on the analytic response: wn tr = 1.6376, wn ts = 5.2891
    (tr = 0.2606 s, ts = 0.8418 s at wn = 2 pi rad/s)."""
    overshoot = 100.0 * math.exp(-math.pi * ZETA / math.sqrt(1.0 - ZETA**2))

    def s(x: float) -> float:
        return float(_second_order_step(np.array([x]), ZETA, WN)[0])

    rise = brentq(lambda x: s(x) - 0.9, 0.0, 0.5) - brentq(lambda x: s(x) - 0.1, 0.0, 0.5)
    grid = np.arange(0.0, 4.0, 1e-5)
    last_out = grid[np.flatnonzero(np.abs(_second_order_step(grid, ZETA, WN) - 1.0) > 0.05)[-1]]
    settle = brentq(lambda x: abs(s(x) - 1.0) - 0.05, last_out, last_out + 1e-4)
    return overshoot, rise, settle


def test_step_response_of_second_order_system() -> None:
    overshoot, rise, settle = _analytic_step_numbers()
    assert overshoot == pytest.approx(16.3, abs=0.01)
    assert rise * WN == pytest.approx(1.6376, abs=1e-3)
    t = np.arange(0.0, 4.0, 1.0 / FS_HZ)
    ref = np.where(t >= 0.5, 20.0, 5.0)
    measured = 5.0 + 15.0 * _second_order_step(t - 0.5, ZETA, WN)
    m = step_response(t, ref, measured, 0.5, t[-1], 5.0, 20.0)
    assert m.overshoot_pct == pytest.approx(overshoot, abs=0.05)
    assert m.rise_time_s == pytest.approx(rise, abs=0.002)
    assert m.settling_time_s == pytest.approx(settle, abs=0.002)


def test_filtered_square_wave_settles_when_the_next_edge_is_left_out() -> None:
    """Eq. 15's square wave through the analysis' zero-phase filter: the next edge shows early."""
    fs = 200.0
    t = np.arange(0.0, 8.0, 1.0 / fs)
    ref = np.where((t >= 0.0) & (t < 4.0), 105.0, 0.0)
    # A response that settles within 0.5 s at 2.4 N above the reference (inside the band).
    response = np.where(t < 4.0, 107.4 * (1.0 - np.exp(-t / 0.1)), 0.0)
    filtered = butter_lowpass(response, fs, 10.0)
    end = 4.0 - 1.0 / fs  # the window ends on the last sample before the falling edge
    guard = zero_phase_pre_echo_s(fs, 10.0)
    assert 0.05 < guard < 0.15
    blind = step_response(t, ref, filtered, 0.0, end, 0.0, 105.0, band_abs=3.0)
    guarded = step_response(t, ref, filtered, 0.0, end, 0.0, 105.0, 3.0, guard)
    assert math.isnan(blind.settling_time_s)  # the filter's pre-echo of the edge leaves the band
    # It enters the band (105 +- 5.25 N) from below where 107.4 (1 - exp(-t / 0.1)) = 99.75 N.
    assert guarded.settling_time_s == pytest.approx(0.1 * math.log(107.4 / 7.65), abs=0.01)


def test_rise_of_a_filtered_instant_step_is_the_filters_own() -> None:
    """The zero-phase filter is halfway up at the step: its rise starts before the window."""
    fs = 200.0
    t = np.arange(0.0, 4.0, 1.0 / fs)
    ref = np.where(t >= 2.0, 50.0, 0.0)
    filtered = butter_lowpass(ref, fs, 10.0)
    # The filter's own 10-90 % rise, found on the whole record.
    t10 = t[np.argmax(filtered >= 5.0)]
    t90 = t[np.argmax(filtered >= 45.0)]
    lead = zero_phase_pre_echo_s(fs, 10.0)
    truncated = step_response(t, ref, filtered, 2.0, t[-1], 0.0, 50.0)
    full = step_response(t, ref, filtered, 2.0, t[-1], 0.0, 50.0, start_guard_s=lead)
    assert full.rise_time_s == pytest.approx(t90 - t10, abs=1.5 / fs)
    assert truncated.rise_time_s < 0.6 * full.rise_time_s  # cut at the window start
    assert full.overshoot_pct == truncated.overshoot_pct


def test_rise_does_not_start_in_a_residual_of_the_phase_before() -> None:
    """A tendon still held at 20 % of the next step by stiction: the rise starts at the step."""
    fs = 200.0
    t = np.arange(0.0, 4.0, 1.0 / fs)
    ref = np.where(t >= 2.0, 50.0, 0.0)
    measured = np.where(t >= 2.0, 10.0 + 40.0 * (1.0 - np.exp(-(t - 2.0) / 0.05)), 10.0)
    m = step_response(t, ref, measured, 2.0, t[-1], 0.0, 50.0, start_guard_s=0.085)
    t90 = 2.0 - 0.05 * math.log(1.0 - 35.0 / 40.0)  # 10 + 40 (1 - e^(-x / 0.05)) = 45 N
    assert m.rise_time_s == pytest.approx(t90 - 2.0, abs=1.0 / fs)


def test_step_response_falling_step_mirrors_rising() -> None:
    t = np.arange(0.0, 3.0, 1.0 / FS_HZ)
    ref = np.where(t >= 0.0, 0.0, 30.0)
    measured = 30.0 - 30.0 * _second_order_step(t, ZETA, WN)
    falling = step_response(t, ref, measured, 0.0, t[-1], 30.0, 0.0)
    rising = step_response(t, 30.0 - ref, 30.0 - measured, 0.0, t[-1], 0.0, 30.0)
    assert falling.overshoot_pct == pytest.approx(rising.overshoot_pct)
    assert falling.rise_time_s == pytest.approx(rising.rise_time_s)
    assert falling.settling_time_s == pytest.approx(rising.settling_time_s)


def test_step_response_that_never_rises_or_settles_gives_nan() -> None:
    t = np.arange(0.0, 4.0, 1.0 / FS_HZ)
    ref = np.full(t.size, 10.0)
    short = 8.0 * _second_order_step(t, 0.9, WN)  # settles at 80 % of the step
    m = step_response(t, ref, short, 0.0, t[-1], 0.0, 10.0)
    assert m.overshoot_pct == 0.0
    assert math.isnan(m.rise_time_s)
    assert math.isnan(m.settling_time_s)
    ringing = 10.0 * (1.0 + 0.2 * np.sin(2 * np.pi * 2.0 * t)) * (t > 0.1)
    m = step_response(t, ref, ringing, 0.0, t[-1], 0.0, 10.0)
    assert m.overshoot_pct == pytest.approx(20.0, abs=0.1)
    assert math.isfinite(m.rise_time_s)
    assert math.isnan(m.settling_time_s)


def test_step_summary_over_eq15_rising_steps() -> None:
    """LTI plant on the eq. 15 reference: every step has the same normalised response, so
    the rising-step means equal the analytic numbers and the sd is ~0."""
    overshoot, rise, settle = _analytic_step_numbers()
    t = np.arange(0.0, 24.0, 1.0 / FS_HZ)
    ref = _eq15_step_reference(t)
    measured = np.zeros_like(t)
    for t0, _, y0, y1 in step_segments(t, ref):
        measured += (y1 - y0) * _second_order_step(t - t0, ZETA, WN)
    summary = step_summary(t, ref, measured)
    assert summary["n_steps"] == 3  # 15, 30, 45 N
    assert summary["overshoot_pct_mean"] == pytest.approx(overshoot, abs=0.05)
    assert summary["rise_time_s_mean"] == pytest.approx(rise, abs=0.002)
    assert summary["settling_time_s_mean"] == pytest.approx(settle, abs=0.002)
    assert summary["rise_time_s_sd"] < 1e-3
    assert summary["n_rise_nan"] == 0
    assert step_summary(t, ref, measured, include_falling=True)["n_steps"] == 6


def test_step_summary_median_shows_a_step_that_carries_the_mean() -> None:
    """One of three steps stuck halfway for 1 s (stiction) moves the mean, not the median."""
    _, rise, _ = _analytic_step_numbers()
    t = np.arange(0.0, 24.0, 1.0 / FS_HZ)
    ref = _eq15_step_reference(t)
    measured = np.zeros_like(t)
    for k, (t0, _, y0, y1) in enumerate(step_segments(t, ref)):
        if k == 0:
            halves = _second_order_step(t - t0, ZETA, WN) + _second_order_step(
                t - t0 - 1.0, ZETA, WN
            )
            measured += (y1 - y0) * 0.5 * halves
        else:
            measured += (y1 - y0) * _second_order_step(t - t0, ZETA, WN)
    summary = step_summary(t, ref, measured)
    assert summary["rise_time_s_median"] == pytest.approx(rise, abs=0.002)
    assert summary["rise_time_s_mean"] > rise + 0.3


# --------------------------------------------------------------------------- RAUPEX eq. 7


def test_absolute_error_hand_computed() -> None:
    """theta_O = 1, 2, 2; theta_R = 1, 1, 3: sum e^2 = 0 + 1 + 1 = 2, sum theta_O^2 = 9."""
    assert absolute_error(np.array([1.0, 2.0, 2.0]), np.array([1.0, 1.0, 3.0])) == pytest.approx(
        2.0 / 9.0
    )
    with pytest.raises(MetricsError, match="theta_ref"):
        absolute_error(np.zeros(3), np.ones(3))


def test_interaction_force_index_hand_computed() -> None:
    """f = 3, 0, 0 N; theta_O = 1, 2, 2 rad: 9 / 9 = 1 N^2/rad^2; in degrees the
    denominator is 9 * (180/pi)^2, giving 3.0462e-4 N^2/deg^2."""
    f = np.array([3.0, 0.0, 0.0])
    theta = np.array([1.0, 2.0, 2.0])
    assert interaction_force_index(f, theta) == pytest.approx(1.0)
    assert interaction_force_index(f, theta, angle_unit="deg") == pytest.approx(3.0462e-4, rel=1e-4)
    with pytest.raises(MetricsError, match="angle_unit"):
        interaction_force_index(f, theta, angle_unit="grad")  # type: ignore[arg-type]


def test_settling_band_is_never_narrower_than_band_abs() -> None:
    """A response resting 2 N off a 15 N step never enters the 5 % band, but settles in a 3 N one."""
    t = np.arange(0.0, 4.0, 0.005)
    ref = np.where(t >= 1.0, 15.0, 0.0)
    measured = np.where(t >= 1.0, 13.0 * (1.0 - np.exp(-(t - 1.0) / 0.1)), 0.0)
    narrow = step_response(t, ref, measured, 1.0, 4.0, 0.0, 15.0)
    wide = step_response(t, ref, measured, 1.0, 4.0, 0.0, 15.0, band_abs=3.0)
    assert math.isnan(narrow.settling_time_s)
    # 13 (1 - exp(-x/0.1)) reaches 12 N (15 - 3) at x = 0.1 ln 13 = 0.2565 s.
    assert wide.settling_time_s == pytest.approx(0.2565, abs=0.01)
