"""Crash-safe recordings (issue 14, finding 7): a killed writer loses at most a fraction of a
second, a file without a footer still reads, every CRC is checked, and replay refuses a
malformed record with exit status 2 and its byte offset."""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from recovery.cli import main
from recovery.offline.recording import RecordingWriter, read_recording
from recovery.offline.replay import RecordingError

RATE = 0.1


def write_run(path: Path, seconds: float = 3.0, **writer_kwargs) -> list[tuple[str, float]]:
    """A recording with /detection, /estimate and /command at 10 Hz; its (topic, t) list."""
    out = []
    with RecordingWriter(path, **writer_kwargs) as rec:
        for k in range(int(round(seconds / RATE))):
            t = RATE * k
            rec.write("/detection", t, {"corners": np.full((4, 2), 100.0 + k),
                                        "present": [True] * 4, "inferred": [False] * 4,
                                        "scores": [0.9] * 4, "score": 0.9,
                                        "image_size": [640, 360]})
            rec.write("/estimate", t, {"x": 0.1 * k, "y": 3.0, "yaw": 0.2, "v": 0.3,
                                       "omega": 0.0, "cov": np.eye(5) * 1e-3})
            rec.write("/command", t, {"v_left": 0.2, "v_right": 0.25, "status": "ok",
                                      "state": "APPROACH"})
            out += [("/detection", t), ("/estimate", t), ("/command", t)]
    return out


def messages(path: Path) -> list[tuple[str, float, dict]]:
    return [(m.topic, m.t, m.record) for m in read_recording(path)]


def test_sigkill_loses_at_most_a_fraction_of_a_second(tmp_path):
    path = tmp_path / "killed.mcap"
    script = textwrap.dedent(f"""
        import sys, time
        import numpy as np
        from recovery.offline.recording import RecordingWriter
        rec = RecordingWriter(sys.argv[1])
        image = np.zeros((360, 640, 3), np.uint8)
        for k in range(40):
            t = {RATE} * k
            rec.write_image(t, image)
            rec.write("/detection", t, {{"corners": None, "present": [False] * 4}})
            rec.write("/command", t, {{"v_left": 0.2, "v_right": 0.2, "state": "APPROACH"}})
        print("written", t, flush=True)
        time.sleep(600)   # killed here, the writer never closed
    """)
    proc = subprocess.Popen([sys.executable, "-c", script, str(path)], stdout=subprocess.PIPE,
                            text=True, cwd=Path(__file__).resolve().parents[3])
    try:
        line = proc.stdout.readline()
        assert line.startswith("written"), line
        last_written = float(line.split()[1])
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(timeout=60)
        proc.stdout.close()
    assert path.stat().st_size > 0
    got = messages(path)
    assert got, "nothing recovered"
    lost_s = last_written - max(t for _, t, _ in got)
    assert lost_s <= 1.0
    assert lost_s <= 0.25 + RATE + 1e-9   # the writer's bound: flush_span_s + one interval
    # what was recovered is complete for each frame time before the loss
    times = sorted({t for _, t, _ in got})
    assert len(times) >= 40 - int(round((0.25 + RATE) / RATE)) - 1


def test_a_killed_multi_chunk_recording_still_replays(tmp_path):
    """A file cut anywhere after its first chunks (no footer, no summary) keeps every complete
    chunk; replay reads it."""
    from recovery.offline.replay import load_recording

    full = tmp_path / "full.mcap"
    written = write_run(full, seconds=3.0)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    # fractions of the chunks after the first (which holds every channel's JSON schema; the
    # summary, with copies of them, is larger than 3 s of these records); 1.5: all chunks, the
    # summary cut half-way
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]
    header_end = 8 + 9 + struct.unpack_from("<Q", data, 9)[0]
    first_end = header_end + 9 + struct.unpack_from("<Q", data, header_end + 1)[0]
    for frac in (0.3, 0.5, 1.5):
        at = int(first_end + (summary_start - first_end) * frac) if frac < 1 \
            else (summary_start + len(data)) // 2
        cut.write_bytes(data[:at])
        got = messages(cut)
        assert 0 < len(got) <= len(written)
        assert frac > 1 or len(got) < len(written)
        assert [(tp, round(t, 6)) for tp, t, _ in got] == \
            [(tp, round(t, 6)) for tp, t in written[:len(got)]]        # a prefix, in order
        rec = load_recording(cut)
        assert rec.truncated_at is not None and rec.lost_bytes > 0
        assert len(rec.frames) == len({t for tp, t, _ in got if tp == "/detection"})
    assert messages(full) and len(messages(full)) == len(written)


def test_bit_flips_in_chunks_are_detected(tmp_path):
    path = tmp_path / "run.mcap"
    write_run(path, seconds=2.0)
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(7)
    bad = tmp_path / "bad.mcap"
    # 40 single-bit flips across the file, as the fault review did: every one is refused
    for pos in rng.integers(8, len(data) - 8, size=40):
        flipped = bytearray(data)
        flipped[pos] ^= 1 << int(rng.integers(0, 8))
        bad.write_bytes(bytes(flipped))
        with pytest.raises(RecordingError, match="byte"):
            messages(bad)


def test_replay_exits_2_with_the_position_of_a_malformed_record(tmp_path, capsys):
    path = tmp_path / "missing_field.mcap"
    with RecordingWriter(path) as rec:
        rec.write("/calibration", 0.0, {"T_world_cam": np.eye(4), "n_frames": 1})
        for k in range(3):
            det = {"corners": np.full((4, 2), 50.0), "present": [True] * 4,
                   "inferred": [False] * 4, "scores": [1.0] * 4, "score": 1.0}
            if k == 2:
                del det["present"]
            rec.write("/detection", 0.1 * (k + 1), det)
    assert main(["replay", str(path), "--tracker", "ekf"]) == 2
    err = capsys.readouterr().err
    assert "'present'" in err and "at byte" in err and "/detection" in err
    # a changed bit anywhere in a finished file: exit 2 too, with the record's offset
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x10
    path.write_bytes(bytes(data))
    assert main(["replay", str(path), "--tracker", "ekf"]) == 2
    assert "at byte" in capsys.readouterr().err


def test_the_calibrations_corner_count_round_trips_and_is_checked(tmp_path):
    from recovery.offline.replay import load_recording

    det = {"corners": np.full((4, 2), 50.0), "present": [True] * 4, "inferred": [False] * 4,
           "scores": [1.0] * 4, "score": 1.0}
    for corners, ok in ((3, True), (None, True), (5, False)):
        path = tmp_path / f"cal_{corners}.mcap"
        record = {"T_world_cam": np.eye(4), "n_frames": 10}
        if corners is not None:
            record["n_corners"] = corners
        with RecordingWriter(path) as rec:
            rec.write("/calibration", 0.0, record)
            rec.write("/detection", 0.1, det)
        if ok:
            assert load_recording(path).calibration.n_corners == (corners or 4)  # older: 4
        else:
            with pytest.raises(RecordingError, match="n_corners"):
                load_recording(path)


@pytest.mark.parametrize("record, message", [
    ({"corners": [[1, 2]] * 3, "present": [True] * 4, "inferred": [False] * 4,
      "scores": [1] * 4, "score": 1}, "corners"),
    ({"corners": [[1, 2]] * 4, "present": [1, 1, 1, 1], "inferred": [False] * 4,
      "scores": [1] * 4, "score": 1}, "present"),
    ({"corners": [[1, 2]] * 4, "present": [True] * 4, "inferred": [False] * 4,
      "scores": [1] * 4, "score": "high"}, "score"),
])
def test_load_recording_names_the_bad_field(tmp_path, record, message):
    from recovery.offline.replay import load_recording

    path = tmp_path / "bad_field.mcap"
    with RecordingWriter(path) as rec:
        rec.write("/detection", 0.1, record)
    with pytest.raises(RecordingError, match=f"'{message}'.*|at byte"):
        load_recording(path)


# ------------------------------------------------------------------ property tests
_RUN: dict[str, bytes] = {}


def _run_bytes() -> tuple[bytes, list]:
    """One finished multi-chunk recording (small flush span: many chunks), made once."""
    if "data" not in _RUN:
        with tempfile.TemporaryDirectory() as d:
            p = Path(d) / "run.mcap"
            write_run(p, seconds=1.5, flush_span_s=0.15)
            _RUN["data"] = p.read_bytes()
            _RUN["messages"] = messages(p)
    return _RUN["data"], _RUN["messages"]


def _read_bytes(data: bytes):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.mcap"
        p.write_bytes(data)
        return messages(p)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_any_single_bit_flip_is_refused(data):
    raw, _ = _run_bytes()
    pos = data.draw(st.integers(0, len(raw) - 1), label="byte")
    bit = data.draw(st.integers(0, 7), label="bit")
    flipped = bytearray(raw)
    flipped[pos] ^= 1 << bit
    with pytest.raises(RecordingError):
        _read_bytes(bytes(flipped))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_any_truncation_reads_a_prefix_or_refuses(data):
    raw, full = _run_bytes()
    cut = data.draw(st.integers(0, len(raw) - 1), label="cut")
    try:
        got = _read_bytes(raw[:cut])
    except RecordingError:
        assert cut < 64   # only a file too short for its header and first chunk is refused
        return
    assert got == full[:len(got)]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(["/detection", "/estimate", "/command", "/tracks"]),
                          st.floats(0.0, 0.3),
                          st.dictionaries(st.text(min_size=1, max_size=5),
                                          st.one_of(st.integers(-10**6, 10**6),
                                                    st.floats(allow_nan=False,
                                                              allow_infinity=False),
                                                    st.text(max_size=8), st.booleans(),
                                                    st.none()),
                                          max_size=4)),
                min_size=1, max_size=40))
def test_what_is_written_reads_back(items):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.mcap"
        t, expected = 0.0, []
        with RecordingWriter(p, flush_span_s=0.1) as rec:
            for topic, dt, record in items:
                t += dt
                record = {k: v for k, v in record.items() if k != "t"}
                rec.write(topic, t, record)
                expected.append((topic, t, {"t": t, **record}))
        got = messages(p)
    ns = [(tp, round(t * 1e9), r) for tp, t, r in got]
    want = sorted(((tp, round(t * 1e9), r) for tp, t, r in expected), key=lambda e: e[1])
    assert ns == want
