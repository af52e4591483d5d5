"""Contacts on the tool for the wrench watcher (:mod:`predictor.service.wrench`): when one starts,
what fails while it lasts, and when it ends.

A contact starts on a deviation from the expected wrench that a force through the fingers or a
held part explains (:func:`~predictor.service.wrench_checks.point_contact`, with up to
``wrench_contact_torsion`` of its torque along the force: a pad's friction twists), that does not
pull the tool along its axis, is not the expectation amplified or reversed on every channel (a
gain, a sign flip: a push lessens the tool's load), and has grown since the last reading by no
more than ``wrench_contact_stiffness`` times the tool's speed in any direction (fingers brushing
an object's side on the way down) and the fingers' speed across, plus ``wrench_contact_margin``.
At rest nothing grows: a step there is the sensor's. After a gross flag (a fault in progress) a
contact does not start on one reading, however it grew: it starts on ``wrench_contact_resume``
failed readings in a row that a contact explains, each within that bound of the one before, the
tool moving (a contact that began while a fault covered the stream; a fault's own steps break
the run).

While it lasts a channel is failed where it jumps beyond that bound and off the model. It ends
once the reading is back within the gate, or within half the monitor's onset thresholds of the
expectation, for three readings. While the fingers hold, the part's weight may pull, and, the
fingers closed, a contact steady within 3 deviations for ``wrench_hold_settle`` readings (and no
heavier than ``wrench_payload_max_kg``) is the grasp settled: its load joins the watcher's offsets
(kept in :attr:`ContactTracker.held`, given back when the fingers open). With the fingers open
(while a change of the payload is still learned after they opened) a steady load is a contact's.
"""

from __future__ import annotations

import math

import numpy as np

from predictor.service.settings import ServiceSettings
from predictor.service.wrench_checks import RF, RT, TOOL_Z, factor, point_contact, pulls, torque_tol
from predictor.service.wrench_grip import Fingers
from predictor.service.wrench_floats import factor_floats, point_contact_floats, pulls_floats, torque_tol_floats

__all__ = ["ContactTracker"]

RESUME_SPEED = 1e-3
"""The tool speed (m/s) above which a contact may start after a fault covered its beginning: at
rest nothing grows, and a fault's steady readings follow one another as well as a contact's."""


class ContactTracker:
    """The contact state of one wrench watcher (``period_s``: the stream's period, s)."""

    def __init__(self, settings: ServiceSettings, period_s: float, fingers: Fingers | None = None) -> None:
        s = settings
        self.fingers = fingers
        """The watcher's fingers: a contact settles as a grasp only while they are closed (None:
        while the reading's ``holding`` says so)."""
        self.gate, self.gate_flagged = s.wrench_gate, s.wrench_gate_flagged
        self.stiffness, self.margin = s.wrench_contact_stiffness, s.wrench_contact_margin
        self.torsion, self.period_s = s.wrench_contact_torsion, period_s
        self.hold_settle, self.resume = s.wrench_hold_settle, s.wrench_contact_resume
        self.held_force = (s.wrench_payload_max_kg * 9.81 / RF) ** 2
        self.small_force, self.small_torque = (s.onset_counts / 2) ** 2, (s.torque_counts / 2) ** 2
        self.reset()

    def reset(self) -> None:
        """No contact (a new episode)."""
        self.active = self.resumed = False
        """``resumed``: whether the last contact started on a trail of failed readings (:meth:`_start`)."""
        self.calm = self.steady = self.trail = 0
        """``trail``: failed readings in a row a contact explains, each following the one before
        within the bound (:meth:`_start`)."""
        self.last = [0.0] * 6
        """The deviation (counts) of the last failed reading a contact explained."""
        self.held = np.zeros(6)
        """The load of a settled grasp the offsets took (counts), given back when the fingers open."""

    def bound(self, dev_force: np.ndarray, vel: np.ndarray, fingers: float) -> float:
        """How much a contact force may grow in one sample (N), pushed along ``dev_force`` (N),
        with the tool at velocity ``vel`` (m/s) and the fingers at ``fingers`` (m/s)."""
        f = float(np.sqrt(dev_force @ dev_force))
        speed = math.sqrt(float(vel @ vel))
        across = 0.0 if f == 0 else fingers * abs(float(dev_force[1])) / f  # the fingers close along y
        return self.stiffness * (speed + across) * self.period_s + self.margin

    def starts(self, d, e, var, vel, fingers, prev_dev, mild: bool = True) -> bool:
        """Whether the deviation ``d`` from the expectation ``e`` (error variances ``var``) starts
        a contact, the last accepted deviation being ``prev_dev`` and ``mild`` whether the readings
        failed since were failed mildly; if so the contact is active (:meth:`_start`)."""
        if not point_contact(d, torque_tol(var), self.torsion):
            return self._shape(False)
        k = factor(e + d, e, np.sqrt(var), self.gate, self.gate_flagged)
        if k is not None and not 0.0 <= k <= 1.0:
            return self._shape(False)
        force = d[:3] * RF
        if pulls(force, var):
            return self._shape(False)
        bound = self.bound(force, vel, fingers)
        grown = (d[:3] - np.asarray(prev_dev)[:3]) * RF
        step = (d[:3] - np.asarray(self.last)[:3]) * RF
        return self._start(mild and float(np.sqrt(grown @ grown)) <= bound, float(np.sqrt(step @ step)) <= bound,
                           d, vel)

    def step(self, jump, d, r, var, vel, fingers, invalid, holding: bool):
        """A reading while the contact lasts (``jump``: from the last accepted reading; ``d``, ``r``:
        from the expectation, counts and deviations): ``(failed, settled)``, ``settled`` the load
        (6,) counts a settled grasp gives the offsets, or None."""
        force = d[:3] * RF
        bound_n = self.bound(force, vel, fingers)
        bound = np.empty(6)
        bound[:3] = bound_n / RF + 3.0
        bound[3:] = bound_n * TOOL_Z[1] / RT + 3.0
        with np.errstate(invalid="ignore"):
            failed = invalid | (~(np.abs(jump) <= bound) & ~(r <= self.gate))  # back at the model: the contact ends
        if (not failed.any() and (r > self.gate).any()
                and ((pulls(force, var) and not holding)
                     or not point_contact(d, torque_tol(var), self.torsion))):
            failed = r > self.gate  # no longer a load at one point: the channels off the model
        if holding and not failed.any() and self._grips():
            self.steady = self.steady + 1 if (np.abs(jump) <= 3.0 * np.sqrt(var)).all() else 0
            if self.steady >= self.hold_settle and float(d[:3] @ d[:3]) <= self.held_force:
                self.held = self.held + d
                self.active, self.steady = False, 0
                return failed, d
        small = float(d[:3] @ d[:3]) < self.small_force and float(d[3:] @ d[3:]) < self.small_torque
        self._calm(small or bool((r <= self.gate).all()))
        return failed, None

    def _grips(self) -> bool:
        """Whether the fingers are closed on what the contact may be (a grasp settles only
        between closed fingers: after they open, a load that stays is a contact's)."""
        return self.fingers is None or self.fingers.closed

    def _calm(self, calm: bool) -> None:
        """A reading with a small load or every channel inside its gate (``calm``): three in a row
        end the contact; any other starts the count again."""
        if calm:
            self.calm += 1
            if self.calm >= 3:
                self.active = False
        else:
            self.calm = 0

    def bound_floats(self, force: list[float], vel: np.ndarray, fingers: float) -> float:
        """:meth:`bound` of a force given as three floats (N)."""
        f = math.sqrt(float(np.dot(force, force)))
        speed = math.sqrt(float(vel @ vel))
        across = 0.0 if f == 0 else fingers * abs(force[1]) / f  # the fingers close along y
        return self.stiffness * (speed + across) * self.period_s + self.margin

    def starts_floats(self, d: list[float], e: list[float], var: list[float], vel: np.ndarray, fingers: float,
                      prev_dev, mild: bool = True) -> bool:
        """:meth:`starts` on lists of floats (``prev_dev`` a list or an array)."""
        if not point_contact_floats(d, torque_tol_floats(var), self.torsion):
            return self._shape(False)
        k = factor_floats([a + b for a, b in zip(e, d)], e, [math.sqrt(s) for s in var], self.gate, self.gate_flagged)
        if k is not None and not 0.0 <= k <= 1.0:
            return self._shape(False)
        force = [a * RF for a in d[:3]]
        if pulls_floats(force, var):
            return self._shape(False)
        prev = prev_dev.tolist() if isinstance(prev_dev, np.ndarray) else prev_dev
        last = self.last.tolist() if isinstance(self.last, np.ndarray) else self.last
        bound = self.bound_floats(force, vel, fingers)
        grown = [(a - b) * RF for a, b in zip(d[:3], prev[:3])]
        step = [(a - b) * RF for a, b in zip(d[:3], last[:3])]
        return self._start(mild and math.sqrt(float(np.dot(grown, grown))) <= bound,
                           math.sqrt(float(np.dot(step, step))) <= bound, d, vel)

    def _shape(self, contact: bool) -> bool:
        """A failed reading that no contact explains: the trail of contact-like readings breaks."""
        self.trail = 0
        return contact

    def _start(self, grew: bool, followed: bool, d, vel: np.ndarray) -> bool:
        """Whether a reading a contact explains starts one: it ``grew`` from the last accepted
        deviation within the bound (after readings failed mildly), or it ``followed`` the
        previous reading's deviation within the bound as the last ``wrench_contact_resume`` did,
        the tool moving (a contact that began under a fault: once the fault is gone its readings
        follow one another as a contact's do, where a fault's own steps do not)."""
        self.trail = self.trail + 1 if followed else 1
        self.last = d
        moving = float(vel @ vel) > RESUME_SPEED**2
        if grew or (self.trail >= self.resume and moving):
            self.resumed = not grew
            self.active, self.calm, self.trail = True, 0, 0
            return True
        return False

    def step_floats(self, jump: list[float], d: list[float], r: list[float], var: list[float], vel: np.ndarray,
                    fingers: float, holding: bool) -> tuple[list[bool], list[float] | None]:
        """:meth:`step` of a finite reading on lists of floats (:mod:`~predictor.service.wrench_floats`)."""
        gate = self.gate
        force = [a * RF for a in d[:3]]
        bound_n = self.bound_floats(force, vel, fingers)
        bounds = [bound_n / RF + 3.0] * 3 + [bound_n * TOOL_Z[1] / RT + 3.0] * 3
        failed = [not abs(j) <= b and not ri <= gate for j, b, ri in zip(jump, bounds, r)]
        if True not in failed and any(ri > gate for ri in r):
            if ((pulls_floats(force, var) and not holding)
                    or not point_contact_floats(d, torque_tol_floats(var), self.torsion)):
                failed = [ri > gate for ri in r]  # no longer a load at one point: the channels off the model
        if holding and True not in failed and self._grips():
            steady = all(abs(j) <= 3.0 * math.sqrt(s) for j, s in zip(jump, var))
            self.steady = self.steady + 1 if steady else 0
            if self.steady >= self.hold_settle and float(np.dot(d[:3], d[:3])) <= self.held_force:
                self.held = self.held + np.array(d)
                self.active, self.steady = False, 0
                return failed, d
        small = float(np.dot(d[:3], d[:3])) < self.small_force and float(np.dot(d[3:], d[3:])) < self.small_torque
        self._calm(small or all(ri <= gate for ri in r))
        return failed, None
