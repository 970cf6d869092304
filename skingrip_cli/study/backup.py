"""``skingrip study backup DEST``: a verified copy of a study, taken while it may be in use.

The database is copied with SQLite's online backup API in one step: one read transaction, so
the copy is a consistent snapshot and a trial writing its ticks in another process (WAL) is
never blocked. Then study.yaml and the stored image and mask files are copied, the copy is
verified (:func:`skingrip_cli.study.verify.verify_study`: integrity, chain, rows, files) and the
backup is logged in the study's audit log. Restore: copy DEST back, or point ``--study`` at it.
"""

from __future__ import annotations

import shutil
import sqlite3
from dataclasses import dataclass
from pathlib import Path

from skingrip_cli.errors import FaultError, UsageError
from skingrip_cli.study import audit
from skingrip_cli.study.verify import VerifyReport, verify_study

FILE_DIRS = ("images", "masks")


@dataclass
class BackupResult:
    dest: Path
    files: int  # image and mask files copied
    bytes: int  # the database copy's size
    report: VerifyReport


def _check_dest(study, dest: Path) -> None:
    if dest.exists() and (not dest.is_dir() or any(dest.iterdir())):
        raise UsageError(f"{dest} already exists and is not an empty directory; give a new directory for the backup")
    try:
        inside = dest.resolve().is_relative_to(study.root.resolve())
    except OSError:
        inside = False
    if inside:
        raise UsageError(f"{dest} is inside the study {study.root}; give a directory outside it")


def backup_study(study, dest: str | Path) -> BackupResult:
    """Copy ``study`` into the new directory ``dest``, verify the copy, log the backup.

    Refuses (exit 2) an existing non-empty ``dest``; a copy that fails verification is kept for
    inspection and reported (exit 1)."""
    from skingrip_cli.study.study import DB_FILE, STUDY_FILE

    dest = Path(dest)
    _check_dest(study, dest)
    _ = study.operator  # refused (exit 2) before anything is copied when nobody is named
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copy2(study.root / STUDY_FILE, dest / STUDY_FILE)
    target = sqlite3.connect(str(dest / DB_FILE))
    try:
        study.conn.backup(target)  # pages=-1: the whole database in one step, one consistent snapshot
        target.execute("PRAGMA journal_mode=WAL")
    finally:
        target.close()
    files = 0
    for name in FILE_DIRS:  # after the snapshot: every file its rows name exists by now
        src = study.root / name
        if src.is_dir():
            shutil.copytree(src, dest / name, copy_function=shutil.copy2)
            files += sum(1 for p in (dest / name).rglob("*") if p.is_file())
    report = verify_study(dest)
    s = audit.session(study.conn)
    if s is not None:
        s.note(backup={"dest": str(dest.resolve()), "verified": report.ok, "audit_rows": report.audit_rows,
                       "head_hash": report.head_hash, "files": files})
    result = BackupResult(dest=dest, files=files, bytes=(dest / DB_FILE).stat().st_size, report=report)
    if not report.ok:
        raise BackupFailed(result)
    return result


class BackupFailed(FaultError):
    """The copy was made but does not verify (exit 1)."""

    def __init__(self, result: BackupResult):
        self.result = result
        first = "; ".join(f.message() for f in result.report.findings[:3])
        super().__init__(f"the backup in {result.dest} does not verify: {first}")
