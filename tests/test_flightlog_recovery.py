"""A writer killed mid-flight: the complete chunks survive, the loss is reported and bounded."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from flightops.flightlog import read_log, recover_log

ROOT = Path(__file__).resolve().parents[1]
RATE = 200.0  # Hz, state + setpoint + command per step

# The child: a 200 Hz loop logging through FlightLogWriter (default chunk_seconds = 1 s), stamping
# each message with the wall clock; every 0.1 s it prints the stamp of the newest message handed
# to the writer, so the parent knows what had been logged just before it kills the child.
CHILD = r"""
import sys, time
from flightops.flightlog import FlightLogWriter
writer = FlightLogWriter(sys.argv[1], mission={"name": "killed"}, vehicle={"profile": "paper"},
                         controller={"name": "pid"}, plan_json=None)
rate = float(sys.argv[2]); start = time.perf_counter(); k = 0; last_print = 0.0
while True:
    ns = time.time_ns(); t = k / rate
    writer.state(t, ns, [t, 0.0, 1.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 12.0)
    writer.setpoint(t, ns, [t, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.0, -1)
    writer.command(t, ns, 7.0, 0.0, 0.0, 0.0, 0.0, [0.0] * 9, [0.0] * 9)
    now = time.perf_counter() - start
    if now - last_print >= 0.1:
        print(k, ns, flush=True); last_print = now
    k += 1
    time.sleep(max(0.0, start + k / rate - time.perf_counter()))
"""


def test_sigkill_mid_flight_loses_at_most_one_second(tmp_path):
    path = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path), str(RATE)], stdout=subprocess.PIPE, text=True,
                             env=env, cwd=ROOT)
    try:
        rng = np.random.default_rng(7)
        run_for = 2.6 + rng.uniform(0.0, 0.8)  # s of flight before the kill (several chunks, a part chunk)
        first = None
        while True:
            line = child.stdout.readline()
            assert line, "the child stopped before it was killed"
            k, stamp = (int(v) for v in line.split())
            first = stamp if first is None else first
            if (stamp - first) / 1e9 >= run_for:
                break
        child.send_signal(signal.SIGKILL)
        killed_at = time.time_ns()
    finally:
        child.kill()
        child.wait(timeout=30)
    log = read_log(path)
    recovery = log.recovery
    assert not recovery.complete and ("footer" in recovery.reason or "inside" in recovery.reason)
    # What survives is a prefix of the flight, without holes, on every channel...
    n = len(log.state)
    assert n > RATE  # more than a second survived
    np.testing.assert_allclose(log.state.t, np.arange(n) / RATE)
    assert abs(len(log.setpoint) - n) <= 1 and abs(len(log.command) - n) <= 1
    # ...that reaches to within 1 s of the newest message the child had logged before the kill.
    last = int(log.state.log_time_ns[-1])
    print(f"kill: lost {(stamp - last) / 1e9:.3f} s before the last stamp; {recovery.describe()}")
    assert last >= stamp - 1_000_000_000, f"lost {(stamp - last) / 1e9:.3f} s before the last stamp"
    assert killed_at - last < 1_500_000_000 + (killed_at - stamp)
    assert recovery.last_log_time_ns >= last

    # `flightops log recover` rewrites it as a valid, indexed log that holds the same messages.
    fixed = tmp_path / "fixed.mcap"
    result = subprocess.run([sys.executable, "-m", "flightops", "log", "recover", str(path), "-o", str(fixed),
                             "--json"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert result.returncode == 0, result.stderr
    assert '"complete": false' in result.stdout
    again = read_log(fixed)
    assert again.recovery.complete
    np.testing.assert_array_equal(again.state.position, log.state.position)
    np.testing.assert_array_equal(again.command.log_time_ns, log.command.log_time_ns)
    assert again.mission == log.mission and again.controller == log.controller
    with open(fixed, "rb") as stream:  # an independent reader that needs the index
        summary = make_reader(stream).get_summary()
    assert summary.statistics.message_count == recovery.messages
    assert summary.statistics.chunk_count >= 1 and summary.chunk_indexes


def test_truncation_at_every_kind_of_place(tmp_path):
    """Cut a complete log at many places: each cut reads as a prefix, never an error; rerun's own
    recovering reader agrees on the messages that survive."""
    import rerun as rr

    from flightops.flightlog.synthetic import synthetic_flight

    full = tmp_path / "full.mcap"
    synthetic_flight(rate_hz=100.0, duration=8.0, seed=1).write(full, chunk_seconds=0.5)
    data = full.read_bytes()
    complete = read_log(full)
    rng = np.random.default_rng(11)
    cuts = sorted(set(rng.integers(len(data) // 4, len(data) - 1, 6).tolist() + [len(data) - 20]))
    with open(full, "rb") as stream:
        chunk_indexes = make_reader(stream).get_summary().chunk_indexes
    # A cut between a complete chunk and the end of its message indexes: rerun's reader may drop that
    # chunk ("no message indexes"), ours keeps it (the chunk is whole; its CRC checks): add one of each kind.
    index_gaps = [(c.chunk_start_offset + c.chunk_length, c.chunk_start_offset + c.chunk_length + c.message_index_length,
                   c) for c in chunk_indexes]
    cuts += [index_gaps[len(index_gaps) // 2][0] + 5, index_gaps[len(index_gaps) // 3][1] - 5]
    for cut in cuts:
        broken = tmp_path / f"cut{cut}.mcap"
        broken.write_bytes(data[:cut])
        log = read_log(broken)
        assert not log.recovery.complete and log.recovery.readable_bytes <= cut
        n = len(log.state)
        np.testing.assert_array_equal(log.state.position, complete.state.position[:n])
        ours = sum(log.topics.values())
        assert ours == log.recovery.messages
        theirs = sum(c.num_rows for c in rr.chunk.McapReader(broken, recover=True).stream()
                     if not c.is_static and c.entity_path in log.topics)
        gap = next((c for start, end, c in index_gaps if start < cut <= end), None)
        if gap is None:
            assert theirs == ours, cut
        else:  # rerun may drop the chunk whose indexes are cut; ours keeps all of it
            with_times = np.concatenate([log.state.log_time_ns, log.setpoint.log_time_ns])
            assert with_times.max() >= gap.message_end_time and theirs <= ours, cut
        fixed = tmp_path / f"fixed{cut}.mcap"
        report = recover_log(broken, fixed)
        assert report.messages == ours and read_log(fixed).recovery.complete


def test_recover_refuses_to_overwrite_its_input(tmp_path):
    from flightops.errors import InputError
    from flightops.flightlog.synthetic import synthetic_flight

    path = tmp_path / "a.mcap"
    synthetic_flight(duration=2.0).write(path)
    with pytest.raises(InputError):
        recover_log(path, path)
    assert read_log(path).recovery.complete


def test_a_damaged_chunk_is_skipped_and_the_chunks_after_it_are_kept(tmp_path):
    """Bytes overwritten inside one chunk's compressed data (a bad sector, a bit flip): that chunk
    is reported and skipped, every other chunk is read, and ``recover`` writes the rest."""
    from flightops.flightlog.synthetic import synthetic_flight

    full = tmp_path / "full.mcap"
    synthetic_flight(rate_hz=100.0, duration=8.0, seed=1).write(full, chunk_seconds=0.5)
    with open(full, "rb") as stream:
        index = sorted(make_reader(stream).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    complete = read_log(full)
    victim = index[len(index) // 2]
    data = bytearray(full.read_bytes())
    middle = victim.chunk_start_offset + victim.chunk_length // 2
    data[middle:middle + 64] = np.random.default_rng(5).integers(0, 256, 64, dtype=np.uint8).tobytes()
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    log = read_log(damaged)
    assert log.recovery.complete and len(log.recovery.damaged_chunks) == 1
    chunk = log.recovery.damaged_chunks[0]
    assert (chunk.offset, chunk.start_ns, chunk.end_ns) == (victim.chunk_start_offset, victim.message_start_time,
                                                           victim.message_end_time)
    assert "damaged chunk" in log.recovery.describe()
    lost = (complete.state.log_time_ns >= victim.message_start_time) & (complete.state.log_time_ns <= victim.message_end_time)
    assert 0 < lost.sum() < len(complete.state)
    np.testing.assert_array_equal(log.state.position, complete.state.position[~lost])  # later chunks kept
    assert log.state.log_time_ns[-1] == complete.state.log_time_ns[-1]
    fixed = tmp_path / "fixed.mcap"
    recover_log(damaged, fixed)
    again = read_log(fixed)
    assert again.recovery.complete and not again.recovery.damaged_chunks and len(again.state) == len(log.state)


@pytest.mark.parametrize("where", ["compression name", "compression length"])
def test_a_chunk_whose_own_header_is_damaged_is_skipped_too(tmp_path, where):
    """The chunk record's length holds but its header inside does not parse (a bad byte in the
    compression string, or its length field): that chunk is skipped, the ones after it kept."""
    from flightops.flightlog.synthetic import synthetic_flight

    full = tmp_path / "full.mcap"
    synthetic_flight(rate_hz=100.0, duration=5.0, seed=2).write(full, chunk_seconds=1.0)
    with open(full, "rb") as stream:
        index = sorted(make_reader(stream).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    victim = index[1]
    data = bytearray(full.read_bytes())
    at = victim.chunk_start_offset + 9 + 8 + 8 + 8 + 4  # opcode+length, start, end, size, crc: the compression string
    if where == "compression name":
        data[at + 4] = 0xFF  # "zstd" -> not UTF-8
    else:
        data[at:at + 4] = (60).to_bytes(4, "little")
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(bytes(data))
    complete, log = read_log(full), read_log(broken)
    assert log.recovery.complete and [c.offset for c in log.recovery.damaged_chunks] == [victim.chunk_start_offset]
    lost = (complete.state.log_time_ns >= victim.message_start_time) & (complete.state.log_time_ns <= victim.message_end_time)
    np.testing.assert_array_equal(log.state.log_time_ns, complete.state.log_time_ns[~lost])
