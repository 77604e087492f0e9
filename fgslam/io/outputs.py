"""Writing a command's outputs as one set: the previous complete set, or the new complete one.

An :class:`OutputSet` stages everything a command writes in a hidden folder inside the output
folder, then switches the files into place in one commit:

1. the staged files are flushed to disk and a journal (the list of files to move and of stale
   files to remove) is written into the staging folder;
2. the staging folder is renamed to ``.fgslam-commit`` — from then on the commit is decided;
3. each file is renamed onto its place (``os.replace``, atomic per file; the folder stays the
   same, so unrelated files the user keeps in it are untouched), stale files are removed, the
   manifest ``.fgslam-manifest.json`` (the files of each set written into the folder, by the
   set's name) is replaced, and
   ``.fgslam-commit`` is removed.

SIGINT, SIGTERM and SIGHUP are held back during steps 2–3 (a millisecond) and delivered after,
so an interrupt leaves the previous set (before step 2) or the new one (after). A process killed
outright during step 3 leaves ``.fgslam-commit``: the next :class:`OutputSet` on the folder
finishes the commit from its journal, and :func:`fgslam.io.files.existing_folder` refuses the
folder until then. "Stale" is a file the manifest lists under this set's name that this set
does not write, or one of the names the caller owns (a format's own files, e.g.
``odometry.csv``): those are removed; nothing else in the folder is touched.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path
from types import TracebackType

from fgslam.errors import FgslamError

MANIFEST_FILE = ".fgslam-manifest.json"
MANIFEST_FORMAT = "fgslam-outputs/1"
COMMIT_DIR = ".fgslam-commit"
JOURNAL_FILE = ".fgslam-journal.json"
STAGE_PREFIX = ".fgslam-stage-"
_HELD_SIGNALS = tuple(
    getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name)
)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):  # not every platform opens folders
        _fsync_file(path)


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` through a temporary name in the same folder: a reader
    sees the old content or the new, never a part."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # as open() would create it, not mkstemp's 0600
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP held back inside the block and re-sent after it (main thread
    only: signal handlers cannot be set from another thread, which signals do not reach)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    previous = {
        s: signal.signal(s, lambda signum, _frame: pending.append(signum)) for s in _HELD_SIGNALS
    }
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        for s in dict.fromkeys(pending):
            os.kill(os.getpid(), s)


def _relative_files(root: Path) -> list[str]:
    """Every file under ``root`` as a POSIX path relative to it, sorted."""
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if not p.is_dir())


def read_manifest(folder: Path) -> dict[str, list[str]]:
    """``{set name: files}`` of the sets committed into ``folder`` ({} without a readable
    manifest; names that point outside the folder are dropped)."""
    try:
        doc = json.loads((folder / MANIFEST_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    sets = doc.get("sets") if isinstance(doc, dict) else None
    if not isinstance(sets, dict):
        return {}
    return {
        str(name): [f for f in files if isinstance(f, str) and _inside(f)]
        for name, files in sets.items()
        if isinstance(files, list)
    }


def _inside(rel: str) -> bool:
    """``rel`` names a file strictly inside ``folder`` (a manifest cannot point elsewhere)."""
    parts = Path(rel).parts
    return bool(parts) and not Path(rel).is_absolute() and ".." not in parts


def _remove_empty_parents(folder: Path, path: Path) -> None:
    parent = path.parent
    while parent != folder and folder in parent.parents:
        try:
            parent.rmdir()
        except OSError:  # not empty (a user's file) or gone
            return
        parent = parent.parent


def finish_commit(folder: Path) -> bool:
    """Finish the commit a killed process left in ``folder/.fgslam-commit``; False if none."""
    commit = folder / COMMIT_DIR
    if not commit.is_dir():
        return False
    try:
        journal = json.loads((commit / JOURNAL_FILE).read_text(encoding="utf-8"))
        files, stale = list(journal["files"]), list(journal["stale"])
        sets = dict(journal["sets"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise FgslamError(
            f"{commit}: an interrupted write's journal is unreadable ({exc}); "
            "remove the folder and write the outputs again"
        ) from None
    for rel in files:
        src, dst = commit / rel, folder / rel
        if src.exists():
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, dst)
    for rel in stale:
        path = folder / rel
        if _inside(rel) and not path.is_dir():
            path.unlink(missing_ok=True)
            _remove_empty_parents(folder, path)
    manifest = {"format": MANIFEST_FORMAT, "sets": sets}
    write_text_atomic(folder / MANIFEST_FILE, json.dumps(manifest, indent=1) + "\n")
    shutil.rmtree(commit, ignore_errors=True)
    _fsync_dir(folder)
    return True


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # alive, another user's
        return True
    return True


def _remove_dead_stages(folder: Path) -> None:
    """Staging folders of processes that died before their commit (nothing of theirs is live)."""
    for stage in folder.glob(STAGE_PREFIX + "*"):
        pid_text = stage.name[len(STAGE_PREFIX) :].split("-", 1)[0]
        if stage.is_dir() and pid_text.isdigit() and not _pid_alive(int(pid_text)):
            shutil.rmtree(stage, ignore_errors=True)


class OutputSet:
    """Stage a command's outputs and commit them into ``folder`` as one set (module docstring).

    ``name`` tells the sets that share a folder apart (``"channel"``, ``"run"``, ...): a run
    written into its data folder removes none of the data's files. Use as a context manager:
    write into :attr:`path`; on a normal exit the set is committed, on
    an exception (KeyboardInterrupt included) the staged files are dropped and ``folder`` keeps
    its previous set. ``owned`` names (relative to ``folder``) are files the caller's format owns:
    removed when this set does not write them, even without a manifest. ``last`` names are
    renamed last (a reader's marker of a complete folder, e.g. ``header.json``).
    """

    def __init__(
        self,
        folder: str | os.PathLike[str],
        name: str,
        owned: Iterable[str] = (),
        last: Iterable[str] = (),
        known: Iterable[str] = (),
    ):
        self.folder = Path(folder)
        self.name = name
        self.owned = tuple(owned)
        self.last = tuple(last)
        #: Names an fgslam command of this kind writes: in a folder without a manifest (written
        #: before manifests existed) such files that this set does not write are kept and listed
        #: by :meth:`unlisted_earlier`, as nothing proves fgslam wrote them.
        self.known = tuple(known)
        self.path = self.folder  # the staging folder once entered
        #: Files the commit removed (relative to ``folder``), for the caller to report.
        self.removed: list[str] = []
        #: Files the commit wrote (relative to ``folder``).
        self.files: list[str] = []

    def __enter__(self) -> OutputSet:
        if self.folder.exists() and not self.folder.is_dir():
            raise FgslamError(f"{self.folder}: is a file; give a folder to write the outputs into")
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise FgslamError(
                f"{self.folder}: cannot create the output folder ({exc.strerror})"
            ) from None
        for place in (*reversed(self.folder.resolve().parents), self.folder):
            finish_commit(place)  # a folder this one is in too: its commit would overwrite ours
        _remove_dead_stages(self.folder)
        self.path = Path(tempfile.mkdtemp(prefix=f"{STAGE_PREFIX}{os.getpid()}-", dir=self.folder))
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is not None:
            shutil.rmtree(self.path, ignore_errors=True)
            return
        try:
            self.commit()
        except BaseException:
            shutil.rmtree(self.path, ignore_errors=True)
            raise

    def _check_places(self, files: list[str]) -> None:
        """Each file's place is free for a file (not a folder, no file where a folder must be)
        and on the staging folder's disk (a rename cannot cross disks), checked before the commit
        is decided so that it cannot fail half-way."""
        device = os.stat(self.path).st_dev
        for rel in files:
            dst = self.folder / rel
            if dst.is_dir():
                raise FgslamError(f"{dst}: is a folder where fgslam writes a file; move it away")
            for parent in dst.parents:
                if parent == self.folder:
                    break
                if parent.exists() and not parent.is_dir():
                    raise FgslamError(f"{parent}: is a file where fgslam writes a folder")
            place = next(p for p in dst.parents if p.exists())  # the rename is in there
            if os.stat(place).st_dev != device:
                raise FgslamError(
                    f"{place}: on another disk than {self.folder} (a link or a mount point); "
                    "fgslam switches its outputs into place by renaming, within one disk"
                )

    def unlisted_earlier(self) -> list[str]:
        """Files of an earlier run this set does not write, kept: in a folder without a manifest,
        the :attr:`known` names present there that are neither staged nor owned."""
        if self.name in read_manifest(self.folder):
            return []
        staged = set(_relative_files(self.path))
        return [
            rel
            for rel in self.known
            if rel not in staged and rel not in self.owned and (self.folder / rel).is_file()
        ]

    def commit(self) -> None:
        """Switch the staged files into place (see the module docstring)."""
        stage, folder = self.path, self.folder
        files = _relative_files(stage)
        order = sorted(files, key=lambda rel: (Path(rel).name in self.last, rel))
        self._check_places(files)
        written = set(files)
        sets = read_manifest(folder)
        candidates = dict.fromkeys([*sets.get(self.name, []), *self.owned])
        stale = [
            rel
            for rel in candidates
            if rel not in written and rel != MANIFEST_FILE and (folder / rel).is_file()
        ]
        # This set's files are its own now, whichever set wrote them before.
        sets = {n: [f for f in fs if f not in written] for n, fs in sets.items() if n != self.name}
        sets[self.name] = files
        for rel in files:
            _fsync_file(stage / rel)
        journal = {"files": order, "stale": stale, "sets": sets}
        (stage / JOURNAL_FILE).write_text(json.dumps(journal, indent=1) + "\n", encoding="utf-8")
        _fsync_file(stage / JOURNAL_FILE)
        with _signals_held():
            finish_commit(folder)  # a concurrent or killed commit first, so renames cannot clash
            os.rename(stage, folder / COMMIT_DIR)
            _fsync_dir(folder)
            finish_commit(folder)
        self.files, self.removed = files, stale
