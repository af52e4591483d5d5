"""The service's settings: the one place its defaults are written.

Every watcher takes the :class:`ServiceSettings` of its service and reads what it needs; no
watcher constructor repeats a default. A setting whose value is a property of a device (the real
robot's onset rule, the Khepera's feedback gain) takes it from :mod:`common.devices`; what is a
property of the device and never a choice (the IR ring's noise and saturation, the LP window's
length) the watchers read from there directly.
"""

from __future__ import annotations

from typing import Optional

from pydantic import Field, field_validator

from common.config import Strict
from common.devices import (ENCODER_PULSE_M, KHEPERA_POSITION_ACCEL_MPS2, KHEPERA_POSITION_SPEED_MPS,
                            KHEPERA_POSITION_TOLERANCE_PULSES, LP_RULE, WHEEL_FEEDBACK_GAIN)
from common.streams import CATALOGUE

__all__ = ["ServiceSettings"]


class ServiceSettings(Strict):
    """The service's settings (a mission's ``predictor.params`` for masker ``service``)."""

    model: Optional[str] = "default"
    """The service model to warm-start from: ``default``, the IR warm start fitted from twin data
    and shipped with the package (:data:`predictor.bundled.DEFAULT_SERVICE_MODEL`, whose learned
    arrays only are read: the streams and every setting stay these), or a file written by
    ``celltwin service fit``; null: cold start (the IR rules decide until enough feedback has
    arrived)."""
    grasp_model: Optional[str] = "default"
    """Where the service watches a stream that classifies windows (``arm/wrench``) and its model
    file holds no classifier, the window classifier to load: ``default``, the twin-trained forest
    shipped with the package (:data:`predictor.bundled.DEFAULT_GRASP_MODEL`), or a model file
    written by ``celltwin train``; null: windows are reported without a class."""
    problem_models: dict[int, Optional[str]] = Field(default_factory=dict)
    """Per UCI problem 2 to 5, the window classifier of the windows opened in a skill phase that
    serves it (the arm's phase, shared on ``arm/phase``: a transfer serves 2, 3 and 5, a place 4
    and 5), read when a phase first names the problem: ``default``, the twin-trained forest
    shipped for that problem (:data:`predictor.bundled.DEFAULT_PROBLEM_MODELS`), or a model file
    of that problem; null: its verdicts carry no class. A problem not named takes ``default``.
    Problem 1's is ``grasp_model``."""
    streams: tuple[str, ...] = tuple(CATALOGUE)
    """Streams to watch (catalogue names)."""
    watchers: dict[str, str] = Field(default_factory=dict)
    """Per stream, the watcher to use instead of its catalogue entry's ``watcher`` (a name of
    :data:`predictor.service.protocol.WATCHERS`); streams not named keep the catalogue's."""
    false_alarm: float = Field(0.005, gt=0, lt=0.5)
    """Target false-alarm rate per clean IR value of the learned threshold."""
    learn_every: int = Field(200, ge=1)
    """Feedback values of a stream between its learning steps."""
    ir_buffer: int = Field(16384, ge=1)
    """Sensor values (rows of features) the IR learner keeps; the oldest are overwritten."""
    ir_train_steps: int = Field(25, ge=1)
    """Adam steps of the IR classifier per learning step (the first training takes 8 times as many)."""
    ir_retrain_loaded: bool = False
    """Whether the IR learner's learning steps retrain a classifier loaded from a model file and
    reset its threshold on the learning buffer. False: the loaded classifier and its threshold
    stay as fitted (the ring reconstruction and the floors still learn). Chosen on the tuning
    seeds of ``bench/ir_detect.py`` without the map: from the shipped model, retraining on the
    buffer (mostly the current run) gave 85.7% recall at 1.57% false alarms per clean value,
    keeping the fitted classifier 87.9% at 0.94% (before its threshold was calibrated)."""
    command_tolerance: float = Field(1e-6, ge=0)
    """Largest |observed - desired| of a command that is still healthy (the command's unit)."""
    command_gate: float = Field(6.0, gt=0)
    """Without a shared desired command: innovation standard deviations that flag a command."""
    command_q: float = Field(1e7, gt=0)
    """Without a shared desired command: white-noise acceleration variance of the command's
    filter (unit²/s³)."""
    command_r: float = Field(0.25, gt=0)
    """Measurement variance of the command's filter (unit²)."""
    command_floor: float = Field(1.0, ge=0)
    """Absolute margin added to the command's gate (unit)."""
    wheel_feedback_gain: float = Field(WHEEL_FEEDBACK_GAIN, ge=0)
    """Without a shared desired command, with ``agv/encoders`` watched too: the wheel
    controller's gain on the encoder counts (speed units per pulse; the Khepera's position mode,
    :data:`common.devices.WHEEL_FEEDBACK_GAIN`). The fallback gates the command plus this times
    the counts, which follows the plan alone; 0, or without the encoders: the command alone, at
    ``command_gate``."""
    wheel_gate: float = Field(4.0, gt=0)
    """Without a shared desired command, with the encoders watched: the largest distance (speed
    units) of a wheel's plan term (the command plus the counts term) from the line through its
    last two healthy values that is still healthy (the plan term never jumps; at a profile's
    corners the line is off by up to 3.3 units, 2.5 at the 99.5% quantile, on ``service_wheel``
    seeds 131-140); beyond it a fault starts (:class:`predictor.service.wheel.PlanTrack`)."""
    wheel_evidence_gate: float = Field(1.5, gt=0)
    """The same distance for a command that shows a fault's signature: exactly 0 while the other
    wheel's is not, exactly a command of the last four periods, or the sign reversed."""
    wheel_hold: int = Field(12, ge=1)
    """Flags in a row after which a wheel's track follows the value read (the plan moved on)."""
    wheel_line_gap: int = Field(0, ge=0)
    """Without a shared desired command: periods after its last point within which a wheel's own
    line may flag a value alone, where the other wheel cannot tell; 0: only with the other
    wheel's word (with the line alone too, 1.46% of clean values were flagged at 2, 0.78% at 1,
    against 0.33% at 0, on ``service_wheel`` seeds 131-140, M-shaped and labyrinth)."""
    wheel_blind_mask: bool = False
    """Without a shared desired command: replace a flagged wheel command whose expectation is sure
    (the other wheel's word, or a line the other wheel confirmed) and more than
    ``wheel_mask_gate`` away; off: every flagged command is passed through (flag only), since
    replacing some faults and not others made the tracking worse in some runs."""
    wheel_mask_gate: float = Field(4.0, ge=0)
    """With ``wheel_blind_mask``: the distance of a flagged command's plan term from the
    expected one beyond which it is replaced (a gross fault)."""
    wheel_anchor: float = Field(1.5, gt=0)
    """A healthy wheel command's plan term becomes a point of the line when it lies this close to
    the line, or continues the last two values read this smoothly (second difference)."""
    wheel_pair_tolerance: float = Field(0.05, gt=0)
    """Largest difference (speed units) between a wheel's plan term and what the other wheel's
    says (the two change in one ratio within a move of the position mode) that is still
    consistent: the two agree to rounding while both wheels are healthy."""
    wheel_profile: bool = True
    """Without a shared desired command, with the encoders watched: follow each move of the
    position mode through its speed profile (:class:`predictor.service.wheel_profile.MoveProfile`),
    which, once learned, decides a wheel's verdict and gives its exact plan term; elsewhere the
    other wheel and the lines decide. Off: those alone (on ``service_wheel`` seeds 131-140,
    ``bench/wheel_blind.py``, gross recall 20.9% at 0.33% false alarms per clean value; on: 81.4%
    at 0.24%)."""
    wheel_profile_tolerance: float = Field(1e-4, gt=0)
    """Largest distance (speed units) of a wheel's plan term from the move's profile that is still
    on it: the profile is exact to rounding (99% of the healthy values a confirmed profile judged
    on seeds 131-140 lay within 2e-8 of it; 1e-5 and 1e-3 give the same figures there). The fits
    that confirm a profile are held closer (:attr:`predictor.service.wheel_move.MoveState.FIT`)."""
    wheel_accel: float = Field(KHEPERA_POSITION_ACCEL_MPS2 / ENCODER_PULSE_M, gt=0)
    """The position mode's acceleration (pulses/s²; :data:`common.devices.KHEPERA_POSITION_ACCEL_MPS2`):
    the move profile's prior until a move confirms its own (the longer wheel of every move has it)."""
    wheel_cruise_speed: float = Field(KHEPERA_POSITION_SPEED_MPS / ENCODER_PULSE_M, gt=0)
    """The position mode's cruise speed (pulses/s; :data:`common.devices.KHEPERA_POSITION_SPEED_MPS`):
    a move accelerates for at most this over the acceleration (0.4 s), and is a triangle until then."""
    wheel_end_tolerance: float = Field(KHEPERA_POSITION_TOLERANCE_PULSES, ge=0)
    """How close to its target (pulses) each wheel is when the position mode ends a move
    (:data:`common.devices.KHEPERA_POSITION_TOLERANCE_PULSES`): with the move's profile known, the
    period of the end, and so the next move's start, follows from the encoder counts."""
    wheel_q: float = Field(1e6, gt=0)
    """Read by no watcher; accepted because model files store every setting, and the shipped
    default service model's settings hold it."""
    history_gate: float = Field(8.0, gt=0)
    """The ``history`` watcher (any stream): innovation standard deviations that flag a value."""
    history_q: float = Field(1e4, gt=0)
    """The ``history`` watcher's white-noise acceleration variance (unit²/s³)."""
    history_r: float = Field(1.0, gt=0)
    """The ``history`` watcher's measurement variance (unit²)."""
    history_floor: float = Field(2.0, ge=0)
    """The ``history`` watcher's absolute margin added to the gate (unit), so a filter settled to
    a tiny variance does not flag rounding."""
    counter_gate: float = Field(60.0, gt=0)
    """Counters (``agv/encoders``): largest healthy change of the rate between two samples (the
    stream's unit)."""
    counter_restart_after: int = Field(2, ge=1)
    """Counters: flagged readings in a row that continue the values read before them smoothly
    (second difference within ``counter_gate``) after which the counter is followed from the
    value read, at the rate of its readings. Wrong values drawn anew at every sample are never
    smooth, so they are never followed, however long they last (a rule that followed any value
    after four flags let a replaced count through)."""
    onset_counts: float = Field(LP_RULE.force_counts, gt=0)
    """Force deviation (norm, F/T counts) that starts a grasp window (the real robot's rule,
    :data:`common.devices.LP_RULE`: 20 counts, 3.3 N)."""
    torque_counts: float = Field(LP_RULE.torque_counts, gt=0)
    """Torque deviation (norm, F/T counts) that starts a grasp window (30 counts: 0.5 N·m)."""
    grasp_settle: int = Field(10, ge=1)
    """Quiet wrench samples after a window before the grasp monitor arms again."""
    grasp_baseline_guesses: int = Field(8, ge=1)
    """Samples the wrench watcher replaced (its guesses) after which an arming grasp monitor that
    has not had its baseline's readings takes the baseline from the last guesses: a fault that
    covers the stream as a motion starts would otherwise leave the baseline to a contact's first
    readings, and the window late."""
    grasp_still: int = Field(3, ge=0)
    """Control periods an arm joint command must stay the same before a change of it counts as a
    motion starting from rest (the grasp monitor then takes a new baseline)."""
    ir_ambient_gate: Optional[float] = Field(4.0, gt=0)
    """Without the map: noise deviations below a sensor's learned ambient floor that fail one IR
    reading (:mod:`predictor.service.ir_ambient`; a healthy sensor reads below it only by its
    noise); null: no reading is failed for lying below the floor (the floor is still learned)."""
    ir_ambient_mean_gate: float = Field(1.6, gt=0)
    """Without the map: deviations below the floor of the running mean of a sensor's deviations
    that fail its reading (a steady level below the floor: a black cap). With the holds of
    :mod:`predictor.service.ir_hold` on the tuning seeds: 4.5 / 1.9 89.69% at 0.45%, 4.0 / 1.9
    89.76% at 0.45%, 4.0 / 1.6 89.96% at 0.48% (kept), 4.0 / 1.5 90.00% at 0.50%."""
    ir_clear_gate: Optional[float] = Field(6.0, gt=0)
    """Without the map: noise deviations above the most a sensor can read where its rays were seen
    clear (:mod:`predictor.service.ir_surroundings`, placed by the masked encoder counts) that fail
    an IR reading; null: no learned surroundings."""
    ir_floor_veto: Optional[float] = Field(1.0, gt=0)
    """Without the map: an IR reading within this many noise deviations of its sensor's learned
    ambient floor is not failed by the classifier (the fixed rules still apply); null: no veto."""
    ir_settle: int = Field(6, ge=0)
    """Without the map: the first IR readings of an episode on which the classifier's flags are
    set aside (its history features still hold the warm start's levels, not this robot's: 69 of
    325 false alarms of the tuning seeds were there); the fixed rules and the other tests apply."""
    ir_hold_gate: Optional[float] = Field(10.0, gt=0)
    """Without the map: noise deviations from the held Kalman level beyond which a sensor failed
    at the previous reading stays failed while its reading lies nearer its previous raw reading
    than that level (:mod:`predictor.service.ir_hold`); null: no such hold."""
    ir_hold_readings: int = Field(4, ge=1)
    """Without the map: readings in a row after which that hold no longer applies (it costs the
    readings after a fault's end it keeps failed)."""
    ir_clear_gate_flagged: Optional[float] = Field(2.0)
    """Without the map: the surroundings' gate (``ir_clear_gate``) of a sensor they failed at the
    previous reading (a drift that crossed it once is followed until it comes back); null: none."""
    ir_ambient_gate_flagged: float = Field(2.0, gt=0)
    """Without the map: the floor's gate (``ir_ambient_gate``) of a sensor it failed at the previous reading."""
    map_gate: float = Field(3.2, gt=0)
    """An IR reading this many deviations from the map's prediction is failed (the prediction's
    own deviation beside the sensor's noise). Chosen on the tuning seeds of ``bench/ir_detect.py``
    (every bundled IR mission at seeds 101-106): 3.2 took the misses from 111 to 93 of 10,866 for
    0.34% -> 0.43% false alarms per clean value (3.0: 74 misses at 0.59%)."""
    map_gate_flagged: float = Field(2.2, gt=0)
    """The map gate of a sensor whose previous reading was failed (a fault tends to last: a
    replacement or a cap that landed once beyond the gate is watched closer until a reading
    falls back inside this one)."""
    map_trust: float = Field(3.0, ge=0)
    """Where the map's prediction is good to this many times the sensor's noise, it alone decides."""
    map_lost_sensors: int = Field(4, ge=1)
    """An IR reading with at least this many sensors failed by the map and not by the no-map path
    counts against the map (a pose estimate that lost the robot)."""
    map_lost_readings: int = Field(3, ge=1, le=10)
    """While at least this many of the last 10 IR readings counted against the map, the map is set
    aside and the no-map path decides. With a localised pose (every bundled IR mission at seeds
    101-106), no 10 readings held more than one reading with 4 such sensors, while 3 such sensors
    came in up to 6 of 10 (3 and 4 as the gates cost 2.9 and 1.5 points of recall in
    ``service_drift`` seed 103 and ``service_ir`` seed 104)."""
    seed: int = Field(0, ge=0)
    """Initial weights of the learned detectors."""
    # the wrench watcher
    wrench_gate: float = Field(4.5, gt=0)
    """``arm/wrench``: deviations (per channel, in its expected error's deviations) from the
    wrench predicted from the joint commands that flag a channel."""
    wrench_gate_flagged: float = Field(2.5, gt=0)
    """The gate of a channel whose previous value was failed, or whose reading has channels failed
    in no common pattern (a fault tends to last and to strike several channels)."""
    wrench_floor: float = Field(0.45, ge=0)
    """Counts added in quadrature to each channel's noise: the rounding to whole counts and the
    model's error at rest."""
    wrench_model_error: float = Field(0.15, ge=0)
    """Relative error of the predicted inertial load (the servo model's error in motion)."""
    wrench_servo_hz: float = Field(240.0, gt=0)
    """The arm's joint servo rate (Hz; the twin's physics rate)."""
    wrench_servo_frequency_hz: float = Field(4.0, gt=0)
    """The arm's joint servo natural frequency (Hz; :class:`robots.arm_config.ArmConfig`'s)."""
    wrench_servo_damping: float = Field(1.0, gt=0)
    """The arm's joint servo damping ratio."""
    wrench_interpolated: bool = False
    """The controller interpolates the joint targets between commands (``arm.interpolate``)."""
    wrench_contact_stiffness: float = Field(300000.0, gt=0)
    """Stiffness bound of a contact on the fingers (N/m): a contact force grows by at most this
    times the distance the tool moved into it (both pads, with margin)."""
    wrench_contact_torsion: float = Field(0.8, ge=0)
    """The share of a contact's torque that may act along its force (a pad's friction twists the
    tool about the push; a sensor's bias or gain on every channel puts all of it there)."""
    wrench_contact_margin: float = Field(1.0, ge=0)
    """Force change per sample (N) a contact may show beyond its stiffness bound."""
    wrench_contact_resume: int = Field(3, ge=1)
    """Failed readings in a row, each explained by a contact and following the one before within
    the contact's bound, that start a contact whatever failed before them (a contact that began
    while a fault covered the stream), the tool moving."""
    wrench_repeat: int = Field(3, ge=2)
    """Readings in a row equal in all six channels to one of the last eight that mark a held or
    replayed stream (stuck, delay)."""
    wrench_learn_rate: float = Field(0.03, gt=0, le=1)
    """Weight of each accepted reading in the learned sensor offsets."""
    wrench_inertia_rate: float = Field(0.05, ge=0)
    """Step of the learned share of the servo model's inertial load per channel (a normalised
    least-mean-squares step on accepted readings): a servo that tracks more softly than the model
    shows a smaller share; 0 keeps the model's."""
    wrench_payload_max_kg: float = Field(0.5, ge=0)
    """The heaviest part the fingers take (kg): after the fingers move, a residual that a part of
    up to this mass at the tool point explains is the payload, not a fault."""
    wrench_payload_hold: int = Field(100, ge=0)
    """Readings after the fingers move during which the payload is learned (the part is lifted
    off its station, or set down, within them)."""
    wrench_hold_settle: int = Field(5, ge=1)
    """Readings in a row a contact must stay within 3 deviations of its last value, while the
    fingers hold, to count as a settled grasp whose load the offsets take."""
    wrench_spread_quantile: float = Field(0.8, gt=0, lt=1)
    """The quantile of the residuals' size (per channel) the watcher follows as the healthy
    spread of its cell; the spread is that size over the same quantile of a normal deviation."""
    wrench_spread_step: float = Field(0.05, gt=0, le=1)
    """The running quantile's step (log): per reading it grows by ``exp(step * q)`` when the
    residual is larger, shrinks by ``exp(-step * (1 - q))`` when smaller."""
    wrench_spread_fast: float = Field(4.0, ge=1)
    """How much larger the running quantile's steps are over the first readings, so a cell
    whose healthy wrench moves more than the noise is learned within its first second."""
    wrench_spread_fast_readings: int = Field(50, ge=0)
    """Readings that take the larger steps."""
    wrench_spread_cap: float = Field(3.0, gt=0)
    """Gates beyond which a residual teaches the spread nothing (a gross fault)."""
    wrench_replace_axial: float = Field(1.0, ge=0)
    """The share of the servo model's predicted inertial load along the tool axis (Fz, Tz) by
    which a replaced channel may leave the range of the last accepted readings: a servo transient
    the model predicts shows in the masked wrench, so a window the healthy wrench opens on it
    opens on time (on the bench's runs the model predicts the axial jerk within 10%)."""
    wrench_replace_lateral: float = Field(0.4, ge=0)
    """The same share across the tool axis (Fx, Fy, Tx, Ty): the lateral jerk the twin's sensor
    reads is 35-45% of the model's, and a replacement of the whole of it opened windows the
    healthy wrench did not (0.5 and more: 4 false onsets of 25 on the bench's runs replayed)."""
    wrench_delay_on_time: float = Field(40.0, gt=0)
    """Evidence (summed differences of squared residuals, variance units) that a late stream's
    readings fit their own expectations, not those of ``lag`` readings before, that ends it."""
    wrench_delay_margin: float = Field(9.0, gt=0)
    """How much better (squared residuals, variance units) a late stream's reading must fit the
    expectation of ``lag`` readings before to count as late again (the hold starts over)."""
    wrench_delay_hold: int = Field(20, ge=0)
    """Readings after a replay at a lag (a late stream: its first readings repeat older ones)
    that are failed whole, started over by every reading that fits the expectation of ``lag``
    readings before better than its own (``wrench_delay_margin``) and ended by evidence that the
    readings are on time (``wrench_delay_on_time``): past the lag the late values are new, and at
    rest no test tells them from healthy ones. On the bench's runs replayed from their recorded
    streams, the evidence that ends it at 20, 30, 40 and 60 gave the late values a recall of 74%,
    89%, 96% and 96% for 0.32%, 0.34%, 0.44% and 0.51% false alarms per clean value in all."""

    @field_validator("problem_models")
    @classmethod
    def _problems_2_to_5(cls, value: dict[int, Optional[str]]) -> dict[int, Optional[str]]:
        wrong = sorted(set(value) - {2, 3, 4, 5})
        if wrong:
            raise ValueError(f"problems {wrong} are not 2, 3, 4 or 5 (problem 1's classifier is grasp_model)")
        return value
