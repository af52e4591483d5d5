"""The grasp window judged whole: faulted runs repaired from the sound samples, contacts and clean
windows left as read, and the monitor classifying the repaired window."""

from __future__ import annotations

import numpy as np
import pytest

from common.streams import WRENCH
from predictor.bundled import DEFAULT_GRASP_MODEL
from predictor.datasets import default_data_dir, read_lp
from predictor.modelio import load_model
from predictor.service import PredictorService
from predictor.service.window_repair import RepairSettings, judge_window, repair_window

PERIOD = round(WRENCH.period_ms * 1e6)
REST = np.array([-1.0, -1.0, 63.0, -3.0, -1.0, 0.0])


def quiet(seed: int = 3) -> np.ndarray:
    """A window at rest: the tool's weight and the sensor's noise, in whole counts."""
    return REST + np.random.default_rng(seed).integers(-2, 3, (15, 6))


def replayed(window: np.ndarray, repair: bool = True) -> tuple[str, np.ndarray]:
    """The class a fresh service with the shipped classifier gives ``window`` replayed from its
    onset, and the masked values it emitted ((15, 6))."""
    service = PredictorService({"streams": [WRENCH.name]})
    service.set_classifier(load_model(DEFAULT_GRASP_MODEL))
    if not repair:
        service.watcher(WRENCH.name).monitor.repair = None
    service.trigger_window(0)
    masked = [service.observe(WRENCH.name, j * PERIOD, sample).masked for j, sample in enumerate(window)]
    (event,) = service.take_events()
    return event.data["class"], np.array(masked)


def classified(window: np.ndarray, repair: bool = True) -> str:
    return replayed(window, repair)[0]


def test_a_clean_window_and_a_smooth_load_are_left_as_read():
    ramp = quiet() + np.arange(15)[:, None] * np.array([0.0, 2.0, -15.0, -6.0, 1.0, 0.0])
    for window in (quiet(), ramp):
        repaired, unsound = repair_window(window)
        assert not unsound.any()
        assert np.array_equal(repaired, window)


def test_a_spike_on_two_samples_of_two_channels_is_repaired_from_the_sound_samples():
    clean = quiet()
    faulted = clean.copy()
    faulted[5:7, [0, 2]] += 600
    repaired, unsound = repair_window(faulted)
    assert np.argwhere(unsound).tolist() == [[5, 0], [5, 2], [6, 0], [6, 2]]
    assert np.abs(repaired - clean).max() <= 4  # the line between sound samples, within the noise
    assert np.array_equal(repaired[~unsound], faulted[~unsound])


def test_the_spiked_window_classifies_as_its_clean_twin():
    clean = quiet()
    faulted = clean.copy()
    faulted[5:7, [0, 2]] += 600
    assert classified(faulted, repair=False) != classified(clean)  # the spike alone changes the class
    verdict, masked = replayed(faulted)
    assert verdict == classified(clean)
    assert np.array_equal(masked, faulted)  # the stream as emitted: only the classifier's input is repaired


class SureOfTheWindow:
    """A classifier that is sure of one window (``known``, as collected) and unsure of any other."""

    classes = ["normal", "collision", "fr_collision", "obstruction"]

    def __init__(self, known: np.ndarray) -> None:
        self.known = known

    def predict_proba(self, windows: np.ndarray) -> np.ndarray:
        return np.array([[0.1, 0.1, 0.1, 0.7] if np.array_equal(w, self.known) else [0.4, 0.2, 0.2, 0.2]
                         for w in windows])


def classified_by(classifier, window: np.ndarray) -> str:
    """The class a fresh service holding ``classifier`` gives ``window`` replayed from its onset."""
    service = PredictorService({"streams": [WRENCH.name]})
    service.set_classifier(classifier)
    service.trigger_window(0)
    for j, sample in enumerate(window):
        service.observe(WRENCH.name, j * PERIOD, sample)
    (event,) = service.take_events()
    return event.data["class"]


def test_the_window_as_collected_is_read_where_the_classifier_is_surer_of_it():
    window = quiet()
    window[5:7, [0, 2]] += 600
    judged = judge_window(window)
    assert not np.array_equal(judged.window, window)  # the repair would change it
    assert 0 < judged.evidence <= RepairSettings().certain  # but not beyond doubt
    assert classified_by(SureOfTheWindow(window), window) == "obstruction"  # the repaired window would read "normal"


def test_the_repaired_window_is_read_where_its_evidence_is_beyond_a_healthy_windows():
    window = quiet()
    window[5:7, [0, 2]] += 1500
    assert judge_window(window).evidence > RepairSettings().certain
    assert classified_by(SureOfTheWindow(window), window) == "normal"  # the classifier is surer of the collected one


def test_the_evidence_is_nil_on_a_clean_window_infinite_on_a_missing_value_and_grows_with_a_spike():
    missing = quiet()
    missing[8, 3] = np.nan
    spikes = [quiet() + np.where(np.arange(15)[:, None] == 6, size, 0.0) * np.eye(6)[1] for size in (100, 300, 900)]
    assert judge_window(quiet()).evidence == 0.0
    assert judge_window(missing).evidence == np.inf
    evidence = [judge_window(w).evidence for w in spikes]
    assert 0 < evidence[0] < evidence[1] < evidence[2]


def test_a_pulse_shared_by_a_contact_is_kept():
    """An obstruction's impact: two samples moving the force and the torques together, by
    different amounts (not one fault's), and the torque about the tool axis small."""
    window = quiet()
    window[5:7] += np.array([[-30, 120, -800, 190, 310, 20], [-25, 135, -1200, 470, 600, 35]])
    repaired, unsound = repair_window(window)
    assert not unsound.any() and np.array_equal(repaired, window)


@pytest.mark.parametrize("fault", ["bias", "gain", "twist"])
def test_one_fault_on_every_channel_is_repaired(fault):
    """Every channel moving over the same samples, as a contact moves them, but by one fault."""
    clean = quiet() + np.array([30.0, -40.0, 90.0, 80.0, -60.0, 15.0])  # a load on every channel
    faulted = clean.copy()
    if fault == "bias":  # one size on the forces and the torques across the tool axis
        faulted[4:7, :5] += 200
    elif fault == "gain":  # the line times one factor
        faulted[4:7] *= 3.0
    else:  # a replaced stretch: the torque about the tool axis as large as the force
        faulted[4:7] = [[900, -2400, 1800, -700, 3100, -2000], [-1500, 300, -2600, 2200, -900, 1700],
                        [400, 1900, 2500, -3000, 600, -2500]]
    repaired, unsound = repair_window(faulted)
    assert np.array_equal(unsound, faulted != clean)
    assert np.abs(repaired - clean).max() <= 4


def test_a_missing_value_is_interpolated_from_its_channel():
    window = quiet()
    faulted = window.copy()
    faulted[8, 3] = np.nan
    repaired, unsound = repair_window(faulted)
    assert np.argwhere(unsound).tolist() == [[8, 3]]
    assert repaired[8, 3] == pytest.approx((window[7, 3] + window[9, 3]) / 2)


@pytest.mark.skipif(default_data_dir() is None, reason="CELLTWIN_UCI_DATA not set")
def test_the_repair_leaves_every_real_lp1_windows_class_as_it_was():
    real = read_lp(default_data_dir() / "lp1.data")
    model = load_model(DEFAULT_GRASP_MODEL)
    windows = np.asarray(real.windows, dtype=float)
    repaired = np.array([repair_window(w)[0] for w in windows])
    assert np.array_equal(model.predict(repaired), model.predict(windows))


def test_a_reading_held_while_the_load_moves_is_repaired():
    clean = quiet() + np.arange(15)[:, None] * np.array([0.0, 0.0, -10.0, -6.0, 6.0, 0.0])
    faulted = clean.copy()
    faulted[6:10, 2:5] = faulted[5, 2:5]  # stuck at the reading before, on three moving channels
    repaired, unsound = repair_window(faulted)
    assert np.array_equal(unsound, faulted != clean)
    assert np.abs(repaired - clean).max() <= 4


def test_a_fault_after_a_collisions_ringing_is_repaired():
    """The onset rings on every channel; a bias on one channel later is judged against the
    samples around it, not against the ringing."""
    clean = quiet()
    clean[:4] += np.array([[150, -120, 90, -200, 260, 40], [-90, 80, -60, 120, -150, -25],
                           [40, -30, 30, -60, 70, 10], [-15, 10, -10, 20, -25, -4]])
    faulted = clean.copy()
    faulted[8:11, 2] += 150
    repaired, unsound = repair_window(faulted)
    assert np.argwhere(unsound).tolist() == [[8, 2], [9, 2], [10, 2]]
    assert np.abs(repaired - clean).max() <= 4


def test_a_spike_reaching_the_last_sample_is_repaired_from_the_trend_before_it():
    clean = quiet() + np.arange(15)[:, None] * np.array([0.0, 0.0, -10.0, -6.0, 6.0, 0.0])
    faulted = clean.copy()
    faulted[12:, 1] += 600
    repaired, unsound = repair_window(faulted)
    assert unsound[12:, 1].all() and unsound.sum() <= 4  # the run, and at most the sound sample before it
    assert np.abs(repaired - clean).max() <= 8  # the trend of three noisy samples carried on


def test_a_burst_of_noise_on_four_channels_is_repaired():
    """Four channels moving together over four samples, as a contact moves them, but each one's
    deviation changing sign from sample to sample."""
    clean = quiet()
    faulted = clean.copy()
    faulted[5:9, :4] += np.array([[60, -45, 30, 80], [-70, 50, -40, -35], [40, -80, 65, 55], [-55, 35, -50, -90]])
    repaired, unsound = repair_window(faulted)
    assert np.array_equal(unsound, faulted != clean)
    assert np.abs(repaired - clean).max() <= 4



def test_a_sign_flip_of_a_loaded_channel_after_a_collisions_ringing_is_repaired():
    """The onset rings on every channel, Fz among them; Fz, loaded, read negated later on."""
    clean = quiet()
    clean[:4] += np.array([[180, 100, 60, -180, 370, 10], [-10, 5, 10, -35, 35, -2],
                           [0, -4, -20, 0, -8, 0], [-10, -2, 0, 3, -20, 0]])
    faulted = clean.copy()
    faulted[6:10, 2] *= -1
    repaired, unsound = repair_window(faulted)
    assert np.argwhere(unsound).tolist() == [[6, 2], [7, 2], [8, 2], [9, 2]]
    assert np.abs(repaired - clean).max() <= 6


def test_a_spike_reaching_the_last_sample_is_not_repaired_towards_it():
    """A spike on the last five samples: a run ending before the last sample (the best of those
    inside the window, on this noise) would take the last, spiked, sample as sound and draw its
    line to it."""
    clean = quiet(4)
    faulted = clean.copy()
    faulted[10:, [0, 2]] += 600 * np.array([[-1, 1], [1, -1], [1, -1], [-1, -1], [1, -1]])
    repaired, unsound = repair_window(faulted)
    assert unsound[10:, [0, 2]].all()
    assert np.abs(repaired - clean).max() <= 12  # the trend of noisy samples carried on


def test_a_step_that_stays_on_two_channels_leaves_the_samples_before_it_as_read():
    """A load stepping on two channels and staying: the samples before the step are no run to
    set on a line towards it."""
    window = quiet()
    window[10:, [0, 2]] += 600
    assert not repair_window(window)[1][:9].any()
