"""Outputs are written as one set (issue #20, case 8): an interrupted command leaves the previous
complete outputs or the new complete ones, never a mix; stale files of an earlier set are removed
(or, without a manifest, listed); files the user keeps in the folder are kept."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fgslam.errors import DataFormatError, FgslamError
from fgslam.io import channel_format, read_data, write_channel_data
from fgslam.io import outputs as O
from fgslam.io.files import existing_folder

HEADER = {
    "format": "fgslam-channel/1",
    "dimension": 2,
    "snapshots": 3,
    "anchors": [{"id": 4, "position_m": [1.0, 2.0]}],
}


def tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (staging folders left out) with its bytes."""
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not p.relative_to(folder).parts[0].startswith(O.STAGE_PREFIX)
    }


def write_set(folder: Path, files: dict[str, str], **kw) -> O.OutputSet:
    with O.OutputSet(folder, kw.pop("name", "test"), **kw) as staged:
        for rel, text in files.items():
            (staged.path / rel).parent.mkdir(parents=True, exist_ok=True)
            (staged.path / rel).write_text(text)
    return staged


def small_folder(folder: Path) -> None:
    """A hand-written fgslam-channel/1 folder (no manifest, as a user or an older fgslam writes)."""
    folder.mkdir(parents=True)
    (folder / "header.json").write_text(json.dumps(HEADER))
    (folder / "snapshots.csv").write_text("snapshot,time_s\n0,0\n1,0.1\n2,0.2\n")
    (folder / "paths.csv").write_text("snapshot,anchor,toa_s\n0,4,1e-8\n2,4,2e-8\n2,4,3e-8\n")


# --------------------------------------------------------------------------- the helper


def test_a_commit_replaces_the_set_removes_stale_files_and_keeps_the_users(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_set(out, {"a.txt": "old a", "sub/b.txt": "old b", "old_only.txt": "x"})
    (out / "notes.txt").write_text("mine")
    (out / "sub" / "mine.txt").write_text("mine too")
    staged = write_set(out, {"a.txt": "new a", "sub/c.txt": "new c"})
    assert tree(out) == {
        O.MANIFEST_FILE: (out / O.MANIFEST_FILE).read_bytes(),
        "a.txt": b"new a",
        "notes.txt": b"mine",
        "sub/c.txt": b"new c",
        "sub/mine.txt": b"mine too",
    }
    assert O.read_manifest(out) == {"test": ["a.txt", "sub/c.txt"]}
    assert staged.removed == ["old_only.txt", "sub/b.txt"]
    write_set(out, {"a.txt": "a"})
    assert not (out / "sub" / "c.txt").exists() and (out / "sub" / "mine.txt").exists()
    write_set(out, {"other/x.txt": "x"})
    assert not (out / "a.txt").exists()
    write_set(out, {"a.txt": "a"})
    assert not (out / "other").exists()  # emptied by the stale removal, so removed


def test_sets_sharing_a_folder_remove_only_their_own_files(tmp_path: Path) -> None:
    """A run written into its data folder must not remove the data (another set's files); a
    file belongs to the set that wrote it last."""
    out = tmp_path / "data"
    write_set(out, {"header.json": "h", "paths.csv": "p"}, name="channel")
    write_set(out, {"trajectory.csv": "t", "map.png": "m"}, name="run")
    write_set(out, {"trajectory.csv": "t2"}, name="run")
    assert sorted(tree(out)) == [O.MANIFEST_FILE, "header.json", "paths.csv", "trajectory.csv"]
    assert O.read_manifest(out) == {
        "channel": ["header.json", "paths.csv"],
        "run": ["trajectory.csv"],
    }
    write_set(out, {"a.txt": "a", "shared.txt": "from a"}, name="a")
    write_set(out, {"shared.txt": "from b"}, name="b")
    write_set(out, {"a.txt": "a"}, name="a")
    assert (out / "shared.txt").read_text() == "from b"


def test_an_interrupt_while_writing_keeps_the_previous_set(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_set(out, {"a.txt": "old a", "b.txt": "old b"})
    (out / "notes.txt").write_text("mine")
    before = tree(out)
    with pytest.raises(KeyboardInterrupt), O.OutputSet(out, "test") as staged:
        (staged.path / "a.txt").write_text("new a")  # half of the new set
        raise KeyboardInterrupt
    assert tree(out) == before
    assert not list(out.glob(O.STAGE_PREFIX + "*"))


def test_owned_names_are_removed_even_without_a_manifest(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "odometry.csv").write_text("old")
    (out / "notes.txt").write_text("mine")
    write_set(out, {"paths.csv": "new"}, owned=("paths.csv", "odometry.csv"))
    assert sorted(tree(out)) == [O.MANIFEST_FILE, "notes.txt", "paths.csv"]


def test_known_names_without_a_manifest_are_kept_and_listed(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "map.png").write_text("an older fgslam's figure")
    with O.OutputSet(out, "test", known=("map.png", "map.json")) as staged:
        (staged.path / "map.json").write_text("{}")
        assert staged.unlisted_earlier() == ["map.png"]
    assert (out / "map.png").exists()
    with O.OutputSet(out, "test", known=("map.png", "map.json")) as staged:
        assert staged.unlisted_earlier() == []  # a manifest now says map.png is not fgslam's


def test_a_manifest_cannot_remove_files_outside_the_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    (tmp_path / "outside.txt").write_text("keep")
    out.mkdir()
    manifest = {"format": O.MANIFEST_FORMAT, "sets": {"test": ["../outside.txt", "/etc/hostname"]}}
    (out / O.MANIFEST_FILE).write_text(json.dumps(manifest))
    write_set(out, {"a.txt": "a"})
    assert (tmp_path / "outside.txt").read_text() == "keep"


class Killed(BaseException):
    """Stands for a process killed outright (nothing after it runs)."""


def test_a_commit_cut_half_way_is_refused_by_readers_and_finished_by_the_next_write(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "run"
    data_dir = out / "data"
    small_folder(data_dir)
    write_set(out, {"a.txt": "old a", "b.txt": "old b", "stale.txt": "s"})
    real_replace, calls = os.replace, []

    def dying_replace(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise Killed
        real_replace(src, dst)

    monkeypatch.setattr(O.os, "replace", dying_replace)
    with pytest.raises(Killed):
        write_set(out, {"a.txt": "new a", "b.txt": "new b"})
    monkeypatch.setattr(O.os, "replace", real_replace)
    assert (out / "a.txt").read_text() == "new a" and (out / "b.txt").read_text() == "old b"
    for folder in (out, data_dir):
        with pytest.raises(DataFormatError, match=r"incomplete \(an interrupted write\?\)$"):
            existing_folder(folder)
    with pytest.raises(DataFormatError, match="incomplete"):
        read_data(data_dir)
    with (
        pytest.raises(Killed),
        O.OutputSet(data_dir, "channel"),
    ):  # finished first by the next write into the folder or into one inside it
        assert (out / "b.txt").read_text() == "new b" and not (out / "stale.txt").exists()
        assert not (out / O.COMMIT_DIR).exists()
        raise Killed
    assert O.read_manifest(out) == {"test": ["a.txt", "b.txt"]}
    read_data(data_dir)


@pytest.fixture
def ctrl_c_raises():
    """SIGINT as in the command line (a pytest-xdist worker may ignore it)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_signals_during_the_commit_are_held_and_delivered_after(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, ctrl_c_raises
) -> None:
    out = tmp_path / "out"
    write_set(out, {"a.txt": "old a", "b.txt": "old b"})
    real_rename = os.rename

    def interrupted_rename(src, dst):
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C at the worst moment
        real_rename(src, dst)

    monkeypatch.setattr(O.os, "rename", interrupted_rename)
    with pytest.raises(KeyboardInterrupt):
        write_set(out, {"a.txt": "new a", "b.txt": "new b"})
    assert (out / "a.txt").read_text() == "new a" and (out / "b.txt").read_text() == "new b"
    assert not (out / O.COMMIT_DIR).exists()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_stages_of_dead_processes_are_removed_live_ones_kept(tmp_path: Path) -> None:
    out = tmp_path / "out"
    dead = out / f"{O.STAGE_PREFIX}999999999-abc"  # above any pid_max
    live = out / f"{O.STAGE_PREFIX}{os.getpid()}-abc"
    dead.mkdir(parents=True)
    live.mkdir()
    write_set(out, {"a.txt": "a"})
    assert not dead.exists() and live.exists()


def test_a_file_where_a_folder_goes_fails_before_anything_moves(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_set(out, {"a.txt": "old"})
    (out / "sub").write_text("a user's file named like fgslam's folder")
    with pytest.raises(FgslamError, match="sub: is a file where fgslam writes a folder"):
        write_set(out, {"a.txt": "new", "sub/b.txt": "b"})
    assert (out / "a.txt").read_text() == "old" and not (out / O.COMMIT_DIR).exists()


def test_a_folder_on_another_disk_is_refused_before_anything_moves(tmp_path: Path) -> None:
    elsewhere = Path("/dev/shm")
    if not elsewhere.is_dir() or os.stat(elsewhere).st_dev == os.stat(tmp_path).st_dev:
        pytest.skip("no second file system to link to")
    out = tmp_path / "out"
    write_set(out, {"a.txt": "old"})
    target = elsewhere / f"fgslam-test-{os.getpid()}"
    target.mkdir()
    try:
        (out / "sub").symlink_to(target)
        with pytest.raises(FgslamError, match="on another disk"):
            write_set(out, {"a.txt": "new", "sub/b.txt": "b"})
        assert (out / "a.txt").read_text() == "old" and not (out / O.COMMIT_DIR).exists()
    finally:
        (out / "sub").unlink()
        target.rmdir()


# --------------------------------------------------------------------------- the channel writer


def test_an_interrupted_channel_write_keeps_the_previous_folder_readable(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    src = tmp_path / "src"
    small_folder(src)
    data = read_data(src)
    out = tmp_path / "data"
    write_channel_data(out, data)
    (out / "notes.txt").write_text("mine")
    before = tree(out)

    def interrupt(*_args) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(channel_format, "write_truth", interrupt)  # after paths.csv is staged
    with pytest.raises(KeyboardInterrupt):
        write_channel_data(out, data)
    assert tree(out) == before
    assert read_data(out).num_snapshots == 3


def test_a_channel_rewrite_removes_the_formats_stale_files_and_keeps_others(tmp_path: Path) -> None:
    src = tmp_path / "src"
    small_folder(src)
    (src / "odometry.csv").write_text("snapshot,dx_m,dy_m,dyaw_rad\n0,1,0,0\n1,1,0,0\n")
    (src / "notes.txt").write_text("mine")
    write_channel_data(src, dataclasses.replace(read_data(src), odometry=None))
    assert not (src / "odometry.csv").exists() and (src / "notes.txt").exists()
    assert O.read_manifest(src) == {"channel": ["header.json", "paths.csv", "snapshots.csv"]}


# --------------------------------------------------------------------------- interrupting runs

SHORT = [
    "mosaic-room-2d",
    "--quiet",
    "--no-bound",
    "--set",
    "trajectory.loop=false",
    "--set",
    "trajectory.waypoints_m=[[1.5, 1.5], [2.5, 1.4]]",
]

#: A child that runs ``fgslam`` commands (``main``, what the console script calls) one per line of
#: stdin, so that the imports are paid once: SIGINT is taken only while a command runs.
SERVER = r"""
import json, os, signal, sys
from fgslam.cli.main import main
signal.signal(signal.SIGINT, signal.SIG_IGN)
reply, sys.stdout = sys.stdout, open(os.devnull, "w")  # the commands' report is not the reply
for line in sys.stdin:
    rc = "late"
    try:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        print("start", file=reply, flush=True)
        rc = main(json.loads(line))
    except KeyboardInterrupt:
        pass
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    print(f"done {rc}", file=reply, flush=True)
"""


class Server:
    def __init__(self) -> None:
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
        self.proc = subprocess.Popen(
            [sys.executable, "-c", SERVER],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            env=env,
        )

    def run(self, argv: list[str], interrupt_after_s: float | None = None) -> tuple[str, float]:
        """``(exit code, seconds)`` of one command, SIGINT sent ``interrupt_after_s`` after it
        started (if it is still running then)."""
        assert self.proc.stdin and self.proc.stdout
        self.proc.stdin.write(json.dumps(argv) + "\n")
        self.proc.stdin.flush()
        assert self.proc.stdout.readline().strip() == "start"
        t0 = time.perf_counter()
        if interrupt_after_s is not None:
            time.sleep(interrupt_after_s)
            self.proc.send_signal(signal.SIGINT)
        line = self.proc.stdout.readline().split()
        assert line and line[0] == "done", line
        return line[1], time.perf_counter() - t0

    def close(self) -> None:
        assert self.proc.stdin
        self.proc.stdin.close()
        self.proc.wait(timeout=30)


def test_interrupting_a_run_at_any_moment_leaves_the_old_or_the_new_outputs(
    tmp_path: Path,
) -> None:
    """The previous set: a run of seed 1 with its figures, a file an earlier fgslam listed and a
    user's file. The new run (seed 2, ``--no-plots``: data/ with truth, every result file; the
    figures are what it must remove, as in the issue) is interrupted at fractions of its own
    measured time, so the delays hold on a loaded machine. Whatever the delay, ``out`` holds the
    old set to the byte or the new set complete, the user's file in both."""
    server = Server()
    try:
        old, ref = tmp_path / "old", tmp_path / "ref"
        assert server.run(["run", *SHORT, "--seed", "1", "--out", str(old)])[0] == "0"
        (old / "stale.csv").write_text("an earlier run's file")
        manifest = json.loads((old / O.MANIFEST_FILE).read_text())
        manifest["sets"]["run"].append("stale.csv")
        (old / O.MANIFEST_FILE).write_text(json.dumps(manifest))
        (old / "notes.txt").write_text("the user's")
        new_run = ["run", *SHORT, "--seed", "2", "--no-plots", "--out"]
        rc, took_s = server.run([*new_run, str(ref)])
        assert rc == "0"
        old_tree, ref_tree = tree(old), tree(ref)
        assert {"map.png", "stale.csv"} <= set(old_tree) - set(ref_tree)
        assert {"data/header.json", "data/truth/trajectory.csv", "map.ply"} <= set(ref_tree)
        outcomes = []
        # The last one is not interrupted: the new set is always checked at least once.
        for i, fraction in enumerate((0.25, 0.6, 0.8, 0.9, 0.95, 1.0, 1.1, 1.5, None)):
            out = tmp_path / f"out{i}"
            for rel, content in old_tree.items():
                (out / rel).parent.mkdir(parents=True, exist_ok=True)
                (out / rel).write_bytes(content)
            delay_s = None if fraction is None else fraction * took_s
            rc, _ = server.run([*new_run, str(out)], interrupt_after_s=delay_s)
            got = tree(out)
            assert not (out / O.COMMIT_DIR).exists()
            if got == old_tree:
                outcomes.append("old")
                continue
            # The new set complete: the reference's files and the user's, nothing of the old
            # set; every file as the reference's but metrics.json, which holds the run's timings.
            assert set(got) == set(ref_tree) | {"notes.txt"}, (fraction, rc)
            assert got["notes.txt"] == b"the user's"
            for rel, content in ref_tree.items():
                if rel != "metrics.json":
                    assert got[rel] == content, (fraction, rel)
            json.loads(got["metrics.json"])
            read_data(out / "data")
            outcomes.append("new")
        print("OUTCOMES", took_s, outcomes)
        assert outcomes[0] == "old", outcomes  # a quarter of the way in nothing is written yet
        assert outcomes[-1] == "new", outcomes
    finally:
        server.close()
