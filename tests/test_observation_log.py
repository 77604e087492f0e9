"""The builder's compact run records (``fgslam.graph.observations``) and the front end's
per-landmark rows (``fgslam.frontend.landmark_rows``) read as the lists and dicts they replace."""

import numpy as np
import pytest

from fgslam.frontend.landmark_rows import AUDIT_ROWS, LandmarkRows
from fgslam.graph import observations as obs_mod
from fgslam.graph.observations import LeftPositions, ObservationLog


def _entries(n: int) -> list:
    lms = [(0, ()), (1, (3,)), (1, (3, 4)), (2, (5,))]
    return [(k // 3, 10 * k + 1, lms[(k * 7) % 4]) for k in range(n)]


def test_the_log_reads_as_the_list_of_tuples_it_replaces(monkeypatch):
    monkeypatch.setattr(obs_mod, "CHUNK", 5)  # several growths
    monkeypatch.setattr(obs_mod, "_ITER_CHUNK", 3)
    entries = _entries(23)
    log = ObservationLog()
    assert not log and len(log) == 0 and list(log) == []
    for e in entries:
        log.append(e)
    assert len(log) == 23 and bool(log)
    assert list(log) == entries
    assert log[7:] == entries[7:] and log[-4:] == entries[-4:] and log[30:] == []
    assert log[::2] == entries[::2]
    assert log[0] == entries[0] and log[-1] == entries[-1]
    assert all(type(v) is int for s, r, _ in log for v in (s, r))
    with pytest.raises(IndexError):
        log[23]
    # One tuple object per landmark, whatever object an entry came with.
    assert log[2][2] is log[6][2]


def test_the_logs_queries_are_the_list_comprehensions_they_replace():
    entries = _entries(40)
    log = ObservationLog(entries)
    for lm in {e[2] for e in entries} | {(9, ())}:
        assert log.rows_of_landmark(lm) == [(s, r) for s, r, o in entries if o == lm]
    gone = [0, 2, 5, 13]
    assert log.landmarks_outside(gone) == {o for s, _, o in entries if s not in gone}
    assert log.landmarks_outside(range(20)) == set()
    log.drop_snapshots(gone)
    kept = [e for e in entries if e[0] not in gone]
    assert list(log) == kept and len(log) == len(kept)
    log.append((99, 5, (0, ())))
    assert list(log) == [*kept, (99, 5, (0, ()))]
    with pytest.raises(ValueError):
        log.columns["s"][0] = 1  # a read-only view


def test_left_positions_read_as_a_dict_of_arrays():
    left = LeftPositions(5, 2)
    assert 1 not in left and len(left) == 0 and 7 not in left and -1 not in left
    left[1] = np.array([0.5, -2.0])
    assert 1 in left and np.int64(1) in left and len(left) == 1
    got = left[1]
    assert got.tolist() == [0.5, -2.0]
    got[0] = 9.0  # a copy
    assert left[1][0] == 0.5
    with pytest.raises(KeyError):
        left[2]


def test_landmark_rows_keep_the_count_the_first_snapshot_and_the_latest_rows():
    rows = [(s, 100 + s) for s in [5, 6, 3, *range(7, 40)]]
    kept = LandmarkRows()
    for s, r in rows:
        kept.add(s, r)
    assert len(kept) == len(rows) and kept.first == 3
    assert kept.recent(AUDIT_ROWS) == rows[-AUDIT_ROWS:] and kept.recent(4) == rows[-4:]
    assert kept.before(4) and not kept.before(3)
    with pytest.raises(ValueError):
        kept.recent(AUDIT_ROWS + 1)
    assert not LandmarkRows().before(10)
