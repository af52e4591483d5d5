"""`logs recover` on a file damaged in the middle: the chunks after a damaged one are kept (its
channels known from the summary), the bytes lost are the damaged chunk's, and the copy says it
is a recovered copy and what it lost, its fault occurrences whose end was lost told from open ones."""

import hashlib

from mcap.reader import make_reader

from common.streams import FAULT_EVENTS
from logs.reader import open_log
from logs.recover import recover


def _chunks(path):
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return summary, sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)


def _damage(source, target, chunk):
    data = bytearray(source.read_bytes())
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    for i in range(middle, middle + 64):
        data[i] ^= 0x5A
    target.write_bytes(bytes(data))


def _messages(path, keep=lambda t: True):
    """(topic, log time, SHA-256 of the payload) of every message whose log time ``keep`` takes."""
    with open(path, "rb") as f:
        return sorted((c.topic, m.log_time, hashlib.sha256(m.data).hexdigest())
                      for _, c, m in make_reader(f).iter_messages(log_time_order=False) if keep(m.log_time))


def test_a_damaged_first_chunk_loses_only_its_own_messages(small_run, tmp_path, celltwin):
    summary, chunks = _chunks(small_run.path)
    first = chunks[0]
    bad, good = tmp_path / "bad.mcap", tmp_path / "good.mcap"
    _damage(small_run.path, bad, first)
    kept = recover(bad, good)
    after = _messages(small_run.path, lambda t: t > first.message_end_time)
    assert after and _messages(good) == after, "every message of the chunks after the damaged one is kept"
    assert kept.messages == len(after) and kept.skipped == 1 and kept.chunks == len(chunks) - 1
    assert kept.unreadable == first.chunk_length, "the bytes lost are the damaged chunk's"
    assert kept.lost == summary.statistics.message_count - len(after)
    info = open_log(good).info()
    assert info.metadata["result"]["status"] == "recovered"
    assert info.metadata["result"]["run_status"] == open_log(small_run.path).info().metadata["result"]["status"]
    assert info.metadata["recovered"]["messages_lost"] == str(kept.lost)
    done = celltwin("logs", "info", good)
    assert done.returncode == 0, done.stderr
    assert "status       recovered: a copy of a damaged log, not the whole run" in done.stdout
    assert f"of the run's {summary.statistics.message_count} ({kept.lost} lost)" in done.stdout
    assert f"({first.chunk_length} unreadable)" in celltwin("logs", "recover", bad, tmp_path / "again.mcap").stdout


def test_a_fault_whose_end_lay_in_a_damaged_chunk_is_not_open_at_the_end(small_run, tmp_path):
    whole = open_log(small_run.path)
    [occurrence] = whole.fault_occurrences()
    assert not occurrence.open
    summary, chunks = _chunks(small_run.path)
    holding_end = next(c for c in chunks if c.message_start_time <= occurrence.end_ns <= c.message_end_time)
    assert holding_end.message_start_time > occurrence.start_ns, "the start lies in an earlier chunk"
    bad, good = tmp_path / "bad.mcap", tmp_path / "good.mcap"
    _damage(small_run.path, bad, holding_end)
    recover(bad, good)
    copy = open_log(good)
    [lost] = copy.fault_occurrences()
    assert lost.end_lost and not lost.open and lost.start_ns == occurrence.start_ns
    info = copy.info()
    assert info.faults_open == 0 and info.faults_end_lost == 1
    assert "1 whose end was lost in a damaged chunk" in "\n".join(info.lines())
    assert FAULT_EVENTS in copy.topics


def test_recovering_a_whole_file_keeps_its_result_as_it_was(small_run, tmp_path):
    kept = recover(small_run.path, tmp_path / "copy.mcap")
    assert kept.complete and kept.lost == 0 and kept.unreadable == 0
    copy, whole = open_log(tmp_path / "copy.mcap").info(), open_log(small_run.path).info()
    assert copy.metadata["result"] == whole.metadata["result"]
    assert _messages(tmp_path / "copy.mcap") == _messages(small_run.path)


def test_a_chunk_whose_record_header_is_damaged_is_stepped_over_to_the_next_indexed_record(small_run, tmp_path):
    summary, chunks = _chunks(small_run.path)
    second = chunks[1]
    data = bytearray(small_run.path.read_bytes())
    data[second.chunk_start_offset + 1:second.chunk_start_offset + 9] = b"\xff" * 8  # its record length
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    kept = recover(bad, tmp_path / "good.mcap")
    assert not kept.complete and "stepped over" in kept.damage
    lost = lambda t: second.message_start_time <= t <= second.message_end_time  # noqa: E731
    assert _messages(tmp_path / "good.mcap") == _messages(small_run.path, lambda t: not lost(t))
    indexed = [c.chunk_start_offset for c in chunks] + [m.offset for m in summary.metadata_indexes]
    following = min(o for o in indexed + [a.offset for a in summary.attachment_indexes] if o > second.chunk_start_offset)
    assert kept.unreadable == following - second.chunk_start_offset, "up to the next record the summary indexes"
