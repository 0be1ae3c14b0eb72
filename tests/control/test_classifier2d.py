"""The 2-D classifier: ONE mode for both axes from the vector reference's spectrum (the twin's
hysteretic element is one vector element with one state). It is the planar classifier when axis b
is constant, it does not depend on the choice of axes, and the 2-D multi-modal controller switches
two 2-D estimators by it."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from srm.control.baseline import PerAxisModel2D
from srm.control.classifier import (
    HIGH_OMEGA,
    LOW_OMEGA,
    NFFT,
    W_L,
    WINDOW,
    classify_modes,
    classify_modes_2d,
    desa_frequency,
    desa_frequency_2d,
    detect_frequency,
    detect_frequency_2d,
    detect_modes,
    detect_modes_2d,
    modes_from_frequency,
    stft_dominant_frequency,
    stft_dominant_frequency_2d,
)
from srm.control.controller import SCHEMES_2D, make_controller_2d
from srm.control.loop import run_closed_loop_2d
from srm.control.plants import OneDofPlant, PairPlant2D
from srm.control.references import (
    circle_reference,
    concatenate,
    figure_eight_reference,
    lift_reference,
    sine_reference,
    step_reference,
)
from srm.sysid.inertia import RodInertia
from srm.sysid.plant import PlantModel
from srm.sysid.static_map import RestorativeMap

RATE = 25.0
HALF = WINDOW // 2
# Steps held 10 s (longer than the 8 s window: a step sequence is low-omega), a 0.2 Hz sine faded
# in and out over half a period, a step back: 50 s, segments "step", "sine", "step".
STEP_SINE = concatenate(
    step_reference([0.3, -0.2], dwell=10.0, rate=RATE),
    sine_reference(0.4, 0.2, duration=20.0, rate=RATE, fade_in=2.5, fade_out=2.5),
    step_reference([0.1], dwell=10.0, rate=RATE, initial=0.0),
)
PLANAR = {  # the planar classifiers' modes of STEP_SINE
    "offline": classify_modes(STEP_SINE.r1, rate=RATE),
    "causal": classify_modes(STEP_SINE.r1, rate=RATE, causal=True),
    "realtime": detect_modes(STEP_SINE.r1, rate=RATE),
}


def modes_2d(r: np.ndarray, classifier: str) -> np.ndarray:
    """The 2-D classifier's modes of r (n, 2): offline or causal STFT, or the real-time one."""
    if classifier == "realtime":
        return detect_modes_2d(r, rate=RATE)
    return classify_modes_2d(r, rate=RATE, causal=classifier == "causal")


def rotate(r: np.ndarray, angle: float) -> np.ndarray:
    """r (n, 2) in axes turned by ``angle`` (rad): every sample rotated by one constant matrix."""
    c, s = math.cos(angle), math.sin(angle)
    return r @ np.array([[c, -s], [s, c]]).T


def test_a_constant_axis_b_is_the_planar_classifier_bit_for_bit() -> None:
    """Axis b held at -0.35 rad: its windows are flat and add no spectrum, its differences are
    exactly 0, so every frequency and mode is the planar one of axis a, to the last bit."""
    r = np.stack([STEP_SINE.r1, np.full(STEP_SINE.n, -0.35)], axis=1)
    planar = stft_dominant_frequency(STEP_SINE.r1, rate=RATE)
    two = stft_dominant_frequency_2d(r, rate=RATE)
    assert np.array_equal(two.dominant, planar.dominant)
    assert np.array_equal(two.flat, planar.flat) and 0 < planar.flat.mean() < 1
    moving = ~planar.flat
    assert np.array_equal(two.magnitude[moving], planar.magnitude[moving])
    assert np.all(two.magnitude[planar.flat] == 0.0)  # a flat window has no spectrum
    for causal, name in ((False, "offline"), (True, "causal")):
        assert np.array_equal(classify_modes_2d(r, rate=RATE, causal=causal), PLANAR[name])
    assert np.array_equal(
        desa_frequency_2d(r, rate=RATE), desa_frequency(STEP_SINE.r1, rate=RATE), equal_nan=True
    )
    f = detect_frequency(STEP_SINE.r1, rate=RATE)
    assert np.array_equal(detect_frequency_2d(r, rate=RATE), f) and f.max() > W_L
    assert np.array_equal(detect_modes_2d(r, rate=RATE), PLANAR["realtime"])


@pytest.mark.parametrize("plane", [math.pi / 2, 2.4])
@pytest.mark.parametrize("classifier", ["offline", "causal", "realtime"])
def test_a_planar_reference_in_any_bending_plane_has_the_planar_modes(
    plane: float, classifier: str
) -> None:
    """The step+sine reference lifted into the plane at ``plane`` rad from axis a (pi / 2: all on
    axis b): both axes move (or a alone stands still), and the modes are the planar ones."""
    lifted = lift_reference(STEP_SINE, plane).r1
    modes = modes_2d(lifted, classifier)
    assert np.array_equal(modes, PLANAR[classifier])
    assert 0.3 < modes.mean() < 0.5  # it switches: the sine part is high-omega


@pytest.mark.parametrize("classifier", ["offline", "causal", "realtime"])
def test_a_rotated_circle_has_the_circle_s_modes(classifier: str) -> None:
    """A 0.2 Hz circle about (0.1, -0.2) rad and the same circle in axes turned by -2.5 rad."""
    circle = circle_reference(0.4, 0.2, duration=20.0, rate=RATE, center=(0.1, -0.2)).r1
    modes = modes_2d(circle, classifier)
    assert np.array_equal(modes_2d(rotate(circle, -2.5), classifier), modes)


def test_rotating_the_axes_leaves_the_frequencies_unchanged_to_roundoff() -> None:
    """The summed power and the vector Teager energy are rotation invariants: the dominant
    frequencies agree to the bin, the real-time frequency to roundoff."""
    lifted = lift_reference(STEP_SINE, 0.9).r1
    stft = stft_dominant_frequency_2d(lifted, rate=RATE).dominant
    assert np.abs(stft - stft_dominant_frequency(STEP_SINE.r1, rate=RATE).dominant).max() <= (
        RATE / NFFT
    )
    f = detect_frequency_2d(rotate(lifted, -0.4), rate=RATE)
    np.testing.assert_allclose(f, detect_frequency(STEP_SINE.r1, rate=RATE), rtol=1e-9, atol=0)


@pytest.mark.parametrize("frequency, expected", [(0.05, LOW_OMEGA), (0.2, HIGH_OMEGA)])
def test_a_circle_is_classified_by_its_frequency(frequency: float, expected: int) -> None:
    """Two periods (at least 20 s) of a 0.4 rad circle: every sample away from the ends (half a
    window offline, a window causal, the 0.8 s onset real-time) has the circle's mode, and the
    vector DESA reads the circle's frequency. Unlike a planar sine (whose 8 s window reads
    0.05 Hz as high-omega at some phases), a steady circle has one spectrum at every sample:
    |X_a|^2 + |X_b|^2 is that of exp(i omega t), which a time shift does not change."""
    ref = circle_reference(0.4, frequency, duration=max(2 / frequency, 20.0), rate=RATE)
    dominant = stft_dominant_frequency_2d(ref.r1, rate=RATE).dominant
    offline = modes_from_frequency(dominant)  # classify_modes_2d
    causal = classify_modes_2d(ref.r1, rate=RATE, causal=True)
    realtime = detect_modes_2d(ref.r1, rate=RATE)
    assert np.all(offline[HALF:-HALF] == expected)
    assert np.all(causal[WINDOW:] == expected)
    assert np.all(realtime[round(1.0 * RATE) :] == expected)
    assert np.ptp(dominant[WINDOW:-HALF]) <= RATE / NFFT  # one spectrum (past the fade-in)
    f = desa_frequency_2d(ref.r1, rate=RATE)[round(RATE) :]  # after the 0.5 s fade-in
    np.testing.assert_allclose(f, frequency, rtol=1e-6)


@pytest.mark.parametrize("amp_a, amp_b, expected", [(0.5, 0.05, LOW_OMEGA), (0.1, 0.4, HIGH_OMEGA)])
def test_a_figure_eight_is_classified_by_its_dominant_component(
    amp_a: float, amp_b: float, expected: int
) -> None:
    """The 1:2 figure eight, f = 0.07 Hz along a (below w_l), 2 f = 0.14 Hz across (above).

    The dominant component is the one of larger amplitude for the STFT (the peak |X| of a sine
    grows with its amplitude) and, for the real-time detector, the one of larger acceleration
    (eq. 1 with the vector Teager energy reads cos Omega^ = sum_i w_i cos Omega_i / sum_i w_i,
    w_i = Psi[v_i] = 4 A_i^2 sin^2(Omega_i / 2) sin^2 Omega_i ~ (A_i Omega_i^2)^2). Both cases
    are chosen so both agree: a at 0.5 rad against b at 0.05 rad (accelerations 0.5 : 0.2) is
    low-omega, a at 0.1 rad against b at 0.4 rad (0.1 : 1.6) high-omega. A 16 s window: the
    paper's 8 s one resolves only ~0.125 Hz (tests/control/test_classifier.py)."""
    f0, window = 0.07, 401
    ref = figure_eight_reference(amp_a, amp_b, f0, duration=40.0, rate=RATE)
    offline = classify_modes_2d(ref.r1, rate=RATE, window=window)
    assert np.all(offline[window // 2 : -(window // 2)] == expected)
    assert np.all(detect_modes_2d(ref.r1, rate=RATE)[round(10 * RATE) :] == expected)
    omega = 2 * math.pi * np.array([f0, 2 * f0]) / RATE  # rad/sample
    w = 4 * np.array([amp_a, amp_b]) ** 2 * np.sin(omega / 2) ** 2 * np.sin(omega) ** 2
    f_hat = math.acos(np.sum(w * np.cos(omega)) / np.sum(w)) * RATE / (2 * math.pi)
    f = desa_frequency_2d(ref.r1, rate=RATE)[round(RATE) :]  # after the 0.5 s fade-in
    np.testing.assert_allclose(f, f_hat, rtol=1e-6)
    assert (f_hat < W_L) == (expected == LOW_OMEGA)
    tilted = figure_eight_reference(amp_a, amp_b, f0, duration=40.0, rate=RATE, tilt=1.1)
    assert np.array_equal(detect_modes_2d(tilted.r1, rate=RATE), detect_modes_2d(ref.r1, rate=RATE))


@pytest.mark.parametrize(
    "function",
    [
        stft_dominant_frequency_2d,
        classify_modes_2d,
        desa_frequency_2d,
        detect_frequency_2d,
        detect_modes_2d,
    ],
)
@pytest.mark.parametrize("shape", [(300,), (300, 3), (2, 300), (300, 2, 1)])
def test_bad_shapes_name_the_argument_its_shape_and_the_allowed_one(function, shape) -> None:
    expected = rf"r must be .*\(n, 2\).*got shape {re.escape(str(shape))}"
    with pytest.raises(ValueError, match=expected):
        function(np.zeros(shape), rate=RATE)
    with pytest.raises(ValueError, match="r must be finite"):
        function(np.full((300, 2), np.nan), rate=RATE)


# --- the 2-D multi-modal controller ---------------------------------------------------------

K = 0.0129  # N m/rad
MODEL = PlantModel(
    inertia=RodInertia(mass_per_length=0.1716, length=0.06),
    damping=1.9e-5,
    restorative=RestorativeMap(a=(K, 0, 0, 0, 0), b=(K, 0, 0, 0, 0), c=0.0),
)


class Constant2D:
    """A 2-D estimator whose hat z is one constant vector; it counts its steps."""

    def __init__(self, value: tuple[float, float], name: str) -> None:
        self.value, self.name, self.steps = np.array(value), name, 0

    def reset(self) -> None:
        self.steps = 0

    def step(self, x1: np.ndarray, x2: np.ndarray, tau: np.ndarray) -> np.ndarray:
        assert x1.shape == x2.shape == tau.shape == (2,)
        self.steps += 1
        return self.value.copy()


@pytest.mark.parametrize("classifier", ["offline", "realtime"])
def test_the_2d_multi_modal_controller_serves_steps_low_and_the_sine_high(classifier: str) -> None:
    """Along the step+sine reference in the plane at 0.6 rad, two estimators that the output
    tells apart: hat z is the low one on the step part and the high one on the sine part (away
    from the switches: half a window offline, a second real-time), one mode for both axes; both
    are stepped on every sample."""
    low = Constant2D((1e-4, -2e-4), "low_omega")
    high = Constant2D((3e-4, 5e-4), "high_omega")
    ref = lift_reference(STEP_SINE, 0.6)
    ctl = make_controller_2d(
        "multi_modal",
        PerAxisModel2D(MODEL),
        estimators={"low_omega": low, "high_omega": high},
        reference=ref,
        classifier=classifier,
    )
    plants = [OneDofPlant(MODEL, substeps=5) for _ in "ab"]  # the plant only closes the loop
    res = run_closed_loop_2d(PairPlant2D(*plants), ctl, ref)
    assert not res.diverged and low.steps == high.steps == ref.n
    assert np.array_equal(res.mode, PLANAR[classifier])
    z = np.where((res.mode == HIGH_OMEGA)[:, None], high.value, low.value)
    assert np.array_equal(res.z_hat, z)
    margin = HALF if classifier == "offline" else round(RATE)
    first, sine, last = STEP_SINE.segments
    assert np.all(res.z_hat[first.start : first.stop - margin] == low.value)
    assert np.all(res.z_hat[sine.start + margin : sine.stop - margin] == high.value)
    assert np.all(res.z_hat[last.start + margin :] == low.value)


def test_make_controller_2d_multi_modal_needs_the_reference_and_both_estimators() -> None:
    assert "multi_modal" in SCHEMES_2D
    model = PerAxisModel2D(MODEL)
    both = {"low_omega": Constant2D((0, 0), "low"), "high_omega": Constant2D((0, 0), "high")}
    ref = lift_reference(STEP_SINE, 0.6)
    with pytest.raises(ValueError, match="'multi_modal' needs the reference"):
        make_controller_2d("multi_modal", model, estimators=both)
    with pytest.raises(ValueError, match="needs an estimator 'high_omega'"):
        make_controller_2d(
            "multi_modal", model, estimators={"low_omega": both["low_omega"]}, reference=ref
        )
    with pytest.raises(ValueError, match="classifies a Reference2D, got Reference"):
        make_controller_2d("multi_modal", model, estimators=both, reference=STEP_SINE)
    with pytest.raises(ValueError, match="rate"):
        make_controller_2d("multi_modal", model, estimators=both, reference=ref, rate=50.0)
    with pytest.raises(ValueError, match="classifier must be one of"):
        make_controller_2d("multi_modal", model, estimators=both, reference=ref, classifier="x")
