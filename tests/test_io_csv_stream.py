"""The streaming CSV reader (``fgslam.io.csvio``) gives the whole-file reader's table to the bit,
and its error, for any file: block boundaries anywhere, empty cells, blank tails, bad cells."""

import numpy as np
import pytest

from fgslam import values
from fgslam.errors import DataFormatError
from fgslam.io import csvio
from fgslam.io.csvio import Column, read_csv_table

COLUMNS = [
    Column("snapshot", integer=True),
    Column("x"),
    Column("y", optional=True, cells_optional=True),
    Column("z", optional=True, cells_optional=True, bounds=values.Range(-10.0, 10.0)),
]


def _body(n: int, rng: np.random.Generator) -> str:
    lines = []
    for k in range(n):
        y = "" if rng.random() < 0.3 else repr(float(rng.normal()))
        z = "" if rng.random() < 0.3 else f"{rng.uniform(-9, 9):.6e}"
        lines.append(f"{k},{float(rng.normal()) * 1e3!r},{y},{z}")
    return "\n".join(lines)


def _both(path):
    """(streamed, whole) outcome: the table's columns or the error's message."""

    def outcome(read):
        try:
            t = read(path, COLUMNS)
        except DataFormatError as exc:
            return str(exc)
        return t.n_rows, {k: (v.dtype.str, v.tobytes()) for k, v in t.columns.items()}

    return outcome(read_csv_table), outcome(csvio._read_whole)


@pytest.mark.parametrize("block", [7, 64, 1 << 18])
@pytest.mark.parametrize("tail", ["", "\n", "\n\n  \n\t", " "])
def test_streamed_tables_are_the_whole_files_to_the_bit(tmp_path, monkeypatch, block, tail):
    monkeypatch.setattr(csvio, "STREAM_BLOCK", block)
    rng = np.random.default_rng(block + len(tail))
    for n in (1, 2, 37):
        path = tmp_path / f"t{n}.csv"
        path.write_text("snapshot,x,y,z\n" + _body(n, rng) + tail)
        streamed, whole = _both(path)
        assert isinstance(streamed, tuple) and streamed == whole
        assert streamed[0] == n


BAD_BODIES = [
    "0,1.0,,\n\n1,2.0,,",  # an empty line
    "0,1.0,,\n1,,,",  # an empty required cell
    "0,1.0,,\n1,2.0,nan,",  # a literal nan
    "0,1.0,,\n1.0,2.0,,",  # a float in an integer column
    "0,1.0,,\n1,2.0,,20",  # beyond the bounds
    "0,1.0,,\n1,2.0,,1e999",  # an overflow
    "0,1.0,,\n1,2.0",  # too few cells
    "0,1.0,,\n1,2.0,,,",  # too many cells
    "0,1.0,,\n1,2.0,x,",  # a letter
    "0,1.0,,\n \n1,2.0,,",  # a line of spaces
    "\n0,1.0,,",  # an empty first line
    "0,1.0,,\r\n1,2.0,,\r\n",  # CR LF line ends (read, as LF)
    "0,1.0,,\n1,2.0,\u00e9,",  # not ASCII
    "0,1.0,,\n1,2.0,,\x1c",  # a separator str.rstrip takes
]


@pytest.mark.parametrize("body", BAD_BODIES)
@pytest.mark.parametrize("block", [3, 1 << 18])
def test_every_error_is_the_whole_file_readers(tmp_path, monkeypatch, body, block):
    monkeypatch.setattr(csvio, "STREAM_BLOCK", block)
    path = tmp_path / "bad.csv"
    path.write_bytes(("snapshot,x,y,z\n" + body).encode("utf-8"))
    streamed, whole = _both(path)
    assert streamed == whole


def test_a_bad_header_and_bad_bytes_report_as_before(tmp_path):
    path = tmp_path / "h.csv"
    path.write_bytes(b"snapshot,x,w\n0,1.0,\xff\n")
    streamed, whole = _both(path)
    assert streamed == whole and "not UTF-8" in streamed
    path.write_bytes(b"snapshot,x,w\n0,1.0,2\n")
    streamed, whole = _both(path)
    assert streamed == whole and "unknown column 'w'" in streamed
    path.write_bytes(b"\xef\xbb\xbfsnapshot,x\n0,1.0\n")  # a byte-order mark
    assert _both(path)[0] == _both(path)[1] and isinstance(_both(path)[0], tuple)
    with pytest.raises(DataFormatError, match="file not found"):
        read_csv_table(tmp_path / "none.csv", COLUMNS)


def test_the_stream_holds_no_object_per_line(tmp_path):
    import tracemalloc

    path = tmp_path / "big.csv"
    n = 40_000
    path.write_text("snapshot,x,y,z\n" + _body(n, np.random.default_rng(1)) + "\n")
    tracemalloc.start()
    table = read_csv_table(path, COLUMNS)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    held = sum(c.nbytes for c in table.columns.values())
    # The columns and a few blocks, not the text (about 2 MB) nor a str per line (about 5 MB).
    assert peak < held + 6 * csvio.STREAM_BLOCK + 500_000, (peak, held)


def test_a_folder_read_back_runs_as_the_data_written(tmp_path):
    """Absent measurement columns read as one NaN seen P times (no memory a path) and the run
    from the folder is the run on the data written, to the bit."""
    from fgslam.graph.options import GraphOptions
    from fgslam.io import read_data, write_channel_data
    from fgslam.pipeline import solve
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    data, _ = simulate(load_scenario("mosaic-room-2d", ["trajectory.rate_hz=0.5"]))
    write_channel_data(tmp_path / "d", data)
    back = read_data(tmp_path / "d")
    el = back.paths.aoa_el_rad
    assert el.shape == (len(back.paths),) and el.strides == (0,) and np.isnan(el).all()
    assert not el.flags.writeable
    a, b = solve(data, None, GraphOptions()), solve(back, None, GraphOptions())
    assert a.online_positions_m.tobytes() == b.online_positions_m.tobytes()
    assert a.builder.assoc.order.tobytes() == b.builder.assoc.order.tobytes()
    assert a.builder.assoc.faces.tobytes() == b.builder.assoc.faces.tobytes()
    assert list(a.builder.observations) == list(b.builder.observations)
