"""How the masker did on each stream of a run, from the run's own records: one function for the
run summary (``celltwin run``) and the post-mortem report (``celltwin logs report``).

Inputs are what a log holds: per stream, the ``true``, ``observed`` and ``flags`` stages (one row
per value) with their times, and the fault events (each occurrence's ``fault_start``, with its
kind and target elements, and its ``fault_end``). From them, value by value and element by element:

- **failed**: an occurrence on the stream targets the element at the value's time (from its
  start up to, not including, the value at which its end was recorded; to the end of the run for
  one still open). The whole span counts, whether or not the fault changed this very value (a
  spike or a dropout fails some values of its span), so this differs from the fault layer's
  per-value truth (``FaultLayer.last_truth``) that ``celltwin service eval`` scores with;
- **detectable**: failed, and its error ``|observed - true|`` exceeds ``min(3 noise, 2% of the
  span)`` or is not finite (:func:`predictor.service.scoring.detectable`; the noise of a healthy
  value: :func:`noise_and_span`);
- **clean**: no occurrence targets it.

Figures: recall on the detectable values, false alarms per clean value, recall per fault kind
(a value two occurrences target counts under the one that started last), and the time from each
occurrence's start to the first flag on one of its targets during its span, median over the
occurrences that have a detectable value (those never flagged counted apart).

Pure: arrays and event dicts in (``{"t_ns", "kind", "source", "data"}``, as
:meth:`common.events.Event.as_dict` gives them), plain dicts out.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Iterable, Iterator, Optional

import numpy as np

from common.devices import WRIST_FT, ir_noise_std
from common.events import Event
from common.streams import CATALOGUE, FAULT_EVENTS, GRASP_OUTCOME, IR, WRENCH
from logs.reader import pair_faults

__all__ = ["NO_PREDICTOR", "NOT_WATCHED", "describe_detection", "describe_grasps", "detection", "grasp_figures", "grasp_problems", "noise_and_span", "stream_detection", "watched_streams"]

NOT_WATCHED = "not watched"
"""What the summary and the report say of a run whose masker is off (``predictor.mode: off``)."""

NO_PREDICTOR = "no predictor watches these streams"
"""Why a run with faults has no detection figures where its masker is ``passthrough`` (a mission
with no predictor, or one that names it): it flags nothing, so no figure would say anything of a
predictor. The run summary and the report both say it."""

_OPEN_END = 2**63 - 1
"""The end of an occurrence still open when the run ended: it fails every value after its start."""


def noise_and_span(stream: str, true: np.ndarray) -> tuple[np.ndarray | float, np.ndarray]:
    """The noise deviation of a healthy value of ``stream`` at ``true`` and the span of its valid
    range, per element: the IR ring's noise at the true counts (:func:`common.devices.ir_noise_std`),
    the wrist sensor's per-channel white noise (:data:`common.devices.WRIST_FT`), 0 for commands and
    encoder counts (a healthy command is the planner's, a count the wheel's)."""
    s = CATALOGUE[stream]
    low, high = s.bounds
    span = high - low
    if stream == IR.name:
        return ir_noise_std(true), span
    if stream == WRENCH.name:
        return np.asarray(WRIST_FT.noise_std_counts, dtype=float), span
    return 0.0, span


def _pct(v: float | None, digits: int) -> str:
    return "n/a" if v is None else f"{100 * v:.{digits}f}%"


def describe_detection(d: dict) -> str:
    """One stream's detection figures (:func:`stream_detection`) in the words the run summary and
    the report share."""
    recall = (f"recall {_pct(d['recall'], 1)} of {d['detectable']:,} detectable" if d["detectable"]
              else "no detectable failed values")
    text = f"{recall}, false alarms {_pct(d['false_alarm'], 2)} of {d['clean']:,} clean"
    if d["median_ms_to_detect"] is not None:
        text += f", median time to detect {d['median_ms_to_detect']:.0f} ms"
    if d["missed_occurrences"]:
        text += f"; {d['missed_occurrences']} of {d['occurrences']} occurrences never flagged"
    return text


def describe_grasps(g: dict) -> str:
    """The grasp verdicts' figures (:func:`grasp_figures`) in the words the summary and the report share."""
    said = ", ".join(f"{c} {n}" for c, n in g["per_class"].items()) or "no window opened"
    own = g.get("own") or {}
    if not g["judged"] and own.get("approaches"):
        return (f"{g['verdicts']} grasp verdicts ({said}); {_pct(own['agreement'], 1)} agree with the robot's own "
                f"outcome of its {own['approaches']} approaches (grasp made: {NO_VERDICT}; not made: a failure)")
    if not g["judged"]:
        return f"{g['verdicts']} grasp verdicts ({said}); no staged outcomes to judge them by"
    return (f"{g['verdicts']} grasp verdicts ({said}); {_pct(g['accuracy'], 1)} agree with the {g['judged']} "
            f"staged outcomes (no verdict: {g.get('no_verdict', NO_VERDICT)})")


def watched_streams(mission: Mapping[str, Any], streams: Iterable[str]) -> list[str]:
    """Of ``streams``, those the mission's masker watches, in catalogue order; ``mission``: the
    mission as a plain dict (``Mission.model_dump(mode="json")``, or a log's ``mission.yaml``).
    None in mode off; the service's ``params.streams`` (every catalogue stream by default); every
    stream for another masker."""
    predictor = mission.get("predictor") or {}
    if predictor.get("mode", "off") == "off":
        return []
    present = set(streams)
    chosen = present
    if predictor.get("masker") == "service":
        chosen = present & set((predictor.get("params") or {}).get("streams") or CATALOGUE)
    return [s for s in CATALOGUE if s in chosen] + sorted(chosen - set(CATALOGUE))


def _events(events: Iterable[Mapping[str, Any] | Event]) -> list[Event]:
    out = []
    for e in events:
        if isinstance(e, Event):
            out.append(e)
        else:
            out.append(Event(FAULT_EVENTS, int(e["t_ns"]), str(e["kind"]), str(e["source"]), e.get("data") or {}))
    return out


def _ratio(n: int, d: int) -> Optional[float]:
    return float(n / d) if d else None


def stream_detection(stream: str, t_ns: np.ndarray, true: np.ndarray, observed: np.ndarray, flags: np.ndarray,
                     events: Iterable[Mapping[str, Any] | Event]) -> dict[str, Any]:
    """The detection figures of one stream: ``t_ns`` (k,) ns, ``true``, ``observed`` (k, n) in the
    stream's unit, ``flags`` (k, n) bool, ``events`` the run's fault events (those of other
    streams are left out). Returns ``{"detectable", "flagged", "recall", "clean", "false_alarms",
    "false_alarm", "median_ms_to_detect", "occurrences", "missed_occurrences", "per_kind": {kind:
    {"detectable", "flagged", "recall"}}}`` (a ratio is None where its denominator is 0)."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    k = len(t_ns)
    n = CATALOGUE[stream].size if stream in CATALOGUE else (np.shape(true)[1] if np.ndim(true) > 1 else 1)
    true = np.asarray(true, dtype=float).reshape(k, n)
    observed = np.asarray(observed, dtype=float).reshape(k, n)
    flags = np.asarray(flags, dtype=bool).reshape(k, n)
    occurrences = sorted((o for o in pair_faults(_events(events), _OPEN_END) if o.stream == stream),
                         key=lambda o: (o.start_ns, o.name, o.occurrence))
    failed = np.zeros((k, n), dtype=bool)
    owner = np.full((k, n), -1, dtype=np.int64)  # per value, the occurrence failing it that started last
    spans = []
    for i, o in enumerate(occurrences):
        lo, hi = np.searchsorted(t_ns, o.start_ns, "left"), np.searchsorted(t_ns, o.end_ns, "left")
        if o.open:
            hi = k
        cols = np.array([c for c in o.indices if 0 <= c < n] if o.indices else range(n), dtype=np.int64)
        spans.append((lo, hi, cols))
        if hi > lo and len(cols):
            failed[lo:hi, cols] = True
            owner[lo:hi, cols] = i
    # deferred: importing predictor.service.scoring imports the predictor.service package, which
    # registers the service masker and loads every watcher; the runner imports this module, and a
    # mission that names no service should not load it (tests/cell/test_twin.py)
    from predictor.service.scoring import detectable

    noise, span = noise_and_span(stream, true) if stream in CATALOGUE else (0.0, np.inf)
    found = detectable(true, observed, failed, noise, span)
    clean = ~failed
    hit = flags & found
    false = flags & clean
    n_found, n_hit, n_clean, n_false = int(found.sum()), int(hit.sum()), int(clean.sum()), int(false.sum())
    per_kind: dict[str, dict[str, Any]] = {}
    kinds = np.array([o.kind for o in occurrences] + [""], dtype=object)[owner]  # owner -1: the "" at the end
    for kind in sorted({o.kind for o in occurrences}):
        sel = kinds == kind
        if not (failed & sel).any():
            continue
        d = int((found & sel).sum())
        f = int((hit & sel).sum())
        per_kind[kind] = {"detectable": d, "flagged": f, "recall": _ratio(f, d)}
    delays, missed = [], 0
    for o, (lo, hi, cols) in zip(occurrences, spans):
        if hi <= lo or not len(cols) or not found[lo:hi, cols].any():
            continue  # nothing of it could be seen: not an occurrence to detect
        rows = np.flatnonzero(flags[lo:hi, cols].any(axis=1))
        if len(rows):
            delays.append((int(t_ns[lo + rows[0]]) - o.start_ns) * 1e-6)
        else:
            missed += 1
    return {
        "detectable": n_found,
        "flagged": n_hit,
        "recall": _ratio(n_hit, n_found),
        "clean": n_clean,
        "false_alarms": n_false,
        "false_alarm": _ratio(n_false, n_clean),
        "median_ms_to_detect": float(np.median(delays)) if delays else None,
        "occurrences": len(delays) + missed,
        "missed_occurrences": missed,
        "per_kind": per_kind,
    }


def detection(stages: Mapping[str, Mapping[str, np.ndarray]], events: Iterable[Mapping[str, Any] | Event],
              streams: Sequence[str]) -> dict[str, dict[str, Any]]:
    """:func:`stream_detection` of each of ``streams`` that has values in ``stages`` (stream ->
    ``{"t_ns", "true", "observed", "flags"}``), in the order given."""
    events = _events(events)
    out = {}
    for s in streams:
        st = stages.get(s)
        if st is None or not len(st["t_ns"]):
            continue
        out[s] = stream_detection(s, st["t_ns"], st["true"], st["observed"], st["flags"], events)
    return out


NO_VERDICT = "normal"
"""The verdict read for a staged outcome the service gave none of (it saw no onset: normal;
``ok`` in LP3, :data:`NO_VERDICT_OF`)."""
NO_VERDICT_OF: dict[int, str] = {3: "ok"}
"""The no-failure class of a problem whose file does not call it ``normal``."""


def _says(v: Event, problem: int) -> tuple[bool, str]:
    """Whether verdict ``v`` classified its window for ``problem``, and the class it said (a
    verdict of a log before problems were named is problem 1's)."""
    listed = v.data.get("verdicts")
    if not listed:
        listed = [{"problem": v.data.get("problem", 1), "class": v.data.get("class")}]
    for x in listed:
        if x.get("problem") == problem:
            c = x.get("class")
            return True, "unclassified" if c is None else str(c)
    return False, ""


def _truth(e: Event, problem: int) -> str | None:
    """Staged outcome ``e``'s class in ``problem`` (LP1: its ``label``; others: ``labels``, keyed
    by the problem's number as a string or an integer), or None if it serves no such problem."""
    if problem == 1:
        c = e.data.get("label", e.data.get("class"))
        return None if c is None else str(c)
    labels = e.data.get("labels") or {}
    c = labels.get(str(problem), labels.get(problem))
    return None if c is None else str(c)


def _start_of(v: Event) -> int:
    """When verdict ``v``'s window started."""
    return int(v.data.get("window_start_ns", v.t_ns))


def _paired(vs: list[tuple[Event, str]], outcomes: list[Event], none: str) -> Iterator[str]:
    """The class said of each of ``outcomes`` (oldest first), as the service pairs them: the first
    verdict of ``vs`` (sorted by window start) not yet taken whose window started between the
    outcome's episode start (``start_ns``) and the outcome; ``none`` where there is no such verdict."""
    i = 0
    for e in outcomes:
        start_ns = e.data.get("start_ns")
        start = -1 if start_ns is None else int(start_ns)
        while i < len(vs) and _start_of(vs[i][0]) < start:
            i += 1
        if i < len(vs) and _start_of(vs[i][0]) <= e.t_ns:
            yield vs[i][1]
            i += 1
        else:
            yield none


def grasp_figures(verdicts: Iterable[Mapping[str, Any] | Event], outcomes: Iterable[Mapping[str, Any] | Event],
                  problem: int = 1) -> dict[str, Any]:
    """The service's grasp verdicts (``grasp_verdict`` events on ``predictor/events``) for UCI
    ``problem`` against the staged outcomes of that problem (``arm/grasp`` events: LP1's with a
    ``label``, the others' ``labels``), paired as the service pairs them
    (:class:`predictor.service.grasp_pairing.GraspPairing`): each outcome, oldest first, takes the
    first verdict for the problem whose window started between its episode's start
    (``start_ns``) and the outcome; none is the problem's no-failure class (:data:`NO_VERDICT`).
    A verdict without a class reads ``unclassified``.

    Returns ``{"verdicts": n, "per_class": {verdict class: n}, "staged": n, "judged": n,
    "accuracy": float | None, "no_verdict": the class an outcome without a verdict reads,
    "confusion": {staged class: {verdict class: n}}}``."""
    said_by = [(v, _says(v, problem)) for v in _events(verdicts) if v.kind == "grasp_verdict"]
    vs = sorted(((v, c) for v, (serves, c) in said_by if serves), key=lambda vc: (_start_of(vc[0]), vc[0].t_ns))
    staged = sorted(((e, t) for e in _events(outcomes) if (t := _truth(e, problem)) is not None), key=lambda et: et[0].t_ns)
    per_class: dict[str, int] = {}
    for _, c in vs:
        per_class[c] = per_class.get(c, 0) + 1
    confusion: dict[str, dict[str, int]] = {}
    right = 0
    for (e, truth), said in zip(staged, _paired(vs, [e for e, _ in staged], NO_VERDICT_OF.get(problem, NO_VERDICT))):
        row = confusion.setdefault(truth, {})
        row[said] = row.get(said, 0) + 1
        right += said == truth
    out = {"verdicts": len(vs), "per_class": dict(sorted(per_class.items())), "staged": len(staged),
           "judged": len(staged), "accuracy": _ratio(right, len(staged)), "no_verdict": NO_VERDICT_OF.get(problem, NO_VERDICT),
           "confusion": {k: dict(sorted(v.items())) for k, v in sorted(confusion.items())}}
    if problem == 1:
        out["own"] = _against_own(vs, _events(outcomes))
    return out


def _against_own(vs: list[tuple[Event, str]], events: list[Event]) -> dict[str, Any]:
    """LP1 verdicts ``vs`` (sorted by window start) against the robot's own outcomes
    (:data:`common.streams.GRASP_OUTCOME` events), paired as staged outcomes are: a verdict agrees
    when it says ``normal`` of an approach whose grasp was made, or a failure class of one that was
    not (the guard stopped it, or the fingers closed on nothing). ``{"approaches": n, "agree": k,
    "agreement": k / n | None, "confusion": {"made" | "not made": {verdict class: n}}}``."""
    own = sorted((e for e in events if e.kind == GRASP_OUTCOME), key=lambda e: e.t_ns)
    confusion: dict[str, dict[str, int]] = {}
    agree = 0
    for e, said in zip(own, _paired(vs, own, NO_VERDICT)):
        made = bool(e.data.get("made"))
        row = confusion.setdefault("made" if made else "not made", {})
        row[said] = row.get(said, 0) + 1
        agree += (said == NO_VERDICT) == made and said != "unclassified"
    return {"approaches": len(own), "agree": agree, "agreement": _ratio(agree, len(own)),
            "confusion": {k: dict(sorted(v.items())) for k, v in sorted(confusion.items())}}


def grasp_problems(verdicts: Iterable[Mapping[str, Any] | Event], outcomes: Iterable[Mapping[str, Any] | Event]
                   ) -> dict[int, dict[str, Any]]:
    """:func:`grasp_figures` of each problem but LP1 that the staged outcomes name (their
    ``labels``), by problem number."""
    vs, es = _events(verdicts), _events(outcomes)
    named = sorted({int(k) for e in es for k in (e.data.get("labels") or {}) if str(k) != "1"})
    return {n: grasp_figures(vs, es, n) for n in named}
