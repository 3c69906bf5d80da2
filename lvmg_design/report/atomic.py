"""A report set (xlsx, csv folder, md + PNGs) swapped in as one unit, or not at all.

How a set is written (:class:`Staging`):

1. everything is rendered into ``<parent>/.lvmg-report-<pid>-<random>/new/`` beside the target;
2. only when all of it exists, ``journal.json`` is written there (atomically): the list of names
   to move into ``<parent>``. From this moment the new set is complete and wins;
3. the commit, with SIGINT and SIGTERM held back (``pthread_sigmask``) so that an interrupt cannot
   land between two renames: for every name, the existing artefact (if any) is moved into
   ``old/`` of the staging folder, then the new one is renamed into place. Each step is one
   ``os.replace`` on the same file system. An error during the commit puts the old artefacts
   back (the old set is restored, the new one dropped);
4. the staging folder is deleted (also on an exception, SIGINT or SIGTERM before step 3: the
   old set was never touched).

A process killed with SIGKILL (or a power cut) during step 3 leaves its staging folder with the
journal. :func:`recover` -- run at the start of every report write into the same folder --
finishes such an interrupted commit (roll forward: the journal proves the new set is complete),
and deletes staging folders without a journal (the old set is intact). Staging folders of a
process that is still running are left alone.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import signal
from pathlib import Path

from .. import _signals

PREFIX = ".lvmg-report-"
JOURNAL = "journal.json"


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _owner(stage: Path) -> int | None:
    try:
        return int(stage.name[len(PREFIX):].split("-")[0])
    except ValueError:
        return None


@contextlib.contextmanager
def _signals_held():
    """SIGINT and SIGTERM are held back (delivered on exit) while the renames run."""
    sigs = {signal.SIGINT, signal.SIGTERM}
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    except (AttributeError, ValueError, OSError):    # no pthread_sigmask (Windows) or not main thread
        old = None
    try:
        yield
    finally:
        if old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _move_aside(final: Path, old_dir: Path) -> None:
    if final.exists() or final.is_symlink():
        old_dir.mkdir(exist_ok=True)
        os.replace(final, old_dir / final.name)


def _commit(stage: Path, parent: Path, names: list[str]) -> None:
    """Step 3: swap every name in; on an error put back what was moved and re-raise."""
    new_dir, old_dir = stage / "new", stage / "old"
    done: list[str] = []
    try:
        for name in names:
            src = new_dir / name
            if not (src.exists() or src.is_symlink()):
                continue                       # moved already (a commit being finished by recover)
            _move_aside(parent / name, old_dir)
            os.replace(src, parent / name)
            done.append(name)
    except BaseException:
        for name in reversed(done):            # restore the old set
            with contextlib.suppress(OSError):
                os.replace(parent / name, new_dir / name)
                if (old_dir / name).exists():
                    os.replace(old_dir / name, parent / name)
        for name in names:
            if (old_dir / name).exists() and not (parent / name).exists():
                with contextlib.suppress(OSError):
                    os.replace(old_dir / name, parent / name)
        raise


def recover(parent: Path) -> list[str]:
    """Finish or drop the staging folders in ``parent`` of processes no longer running.

    Returns what was done, one line per staging folder (for tests and logs).
    """
    done: list[str] = []
    try:
        entries = list(Path(parent).iterdir())
    except OSError:
        return done
    for stage in entries:
        if not (stage.name.startswith(PREFIX) and stage.is_dir()):
            continue
        pid = _owner(stage)
        if pid is not None and _alive(pid):
            continue
        journal = stage / JOURNAL
        if journal.exists():
            try:
                names = json.loads(journal.read_text(encoding="utf-8"))["names"]
                _commit(stage, Path(parent), list(names))
                done.append(f"finished the interrupted commit of {stage.name}")
            except (OSError, ValueError, KeyError, TypeError):
                done.append(f"could not finish {stage.name}; left in place")
                continue
        else:
            done.append(f"removed the incomplete {stage.name}")
        shutil.rmtree(stage, ignore_errors=True)
    return done


class Staging:
    """Context manager of one report write into ``parent`` (see the module docstring).

    ``path(name)`` is where to render the artefact ``name`` (a file or a folder);
    ``commit()`` swaps all of them in as one set.
    """

    def __init__(self, parent: Path):
        self.parent = Path(parent)
        self.names: list[str] = []

    def __enter__(self) -> Staging:
        try:
            self.parent.mkdir(parents=True, exist_ok=True)
            recover(self.parent)
            self.stage = self.parent / f"{PREFIX}{os.getpid()}-{secrets.token_hex(4)}"
            stage = self.stage
            # the forced exit after an interrupt (lvmg_design._signals) removes the staging folder too
            self._cleanup = _signals.on_exit(lambda: shutil.rmtree(stage, ignore_errors=True))
            (self.stage / "new").mkdir(parents=True)
        except OSError as exc:
            raise _report_error(self.parent, exc) from None
        return self

    def path(self, name: str) -> Path:
        """Where to render ``name``; it is committed in the order of these calls."""
        if name not in self.names:
            self.names.append(name)
        return self.stage / "new" / name

    def scratch(self) -> Path:
        """A folder for intermediate files that are not part of the set (plots before copying)."""
        p = self.stage / "scratch"
        p.mkdir(exist_ok=True)
        return p

    def commit(self) -> list[Path]:
        """Steps 2-3: journal the complete set, then swap it in with interrupts held back."""
        tmp = self.stage / (JOURNAL + ".tmp")
        tmp.write_text(json.dumps({"names": self.names}), encoding="utf-8")
        with _signals.critical(), _signals_held():     # not after an interrupt; the forced exit waits
            os.replace(tmp, self.stage / JOURNAL)
            _commit(self.stage, self.parent, self.names)
        return [self.parent / n for n in self.names]

    def __exit__(self, exc_type, exc, tb) -> None:
        with _signals_held():
            shutil.rmtree(self.stage, ignore_errors=True)
            _signals.forget(self._cleanup)
        if isinstance(exc, OSError):   # disk full, permissions changed meanwhile: nothing was swapped in
            raise _report_error(self.parent, exc) from None


def _report_error(where: Path, exc: OSError):
    from ..errors import SpecError

    return SpecError([("--report", f"cannot write the report in {where} ({exc.strerror or exc})")])
