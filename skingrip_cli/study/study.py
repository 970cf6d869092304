"""A study is a directory: ``study.yaml`` (the frozen protocol, its sha256, seed, rig) and
``study.sqlite`` (everything recorded)."""

from __future__ import annotations

import functools
import json
import os
import secrets
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from skingrip_cli import __version__
from skingrip_cli.errors import ConfigError, StudyError, UsageError
from skingrip_cli.protocol import LoadedProtocol, Protocol, parse_protocol_text, sha256_text
from skingrip_cli.randomization import check_seed, plan_schedule
from skingrip_cli.rigs import RIG_NAMES as RIGS
from skingrip_cli.rigs import rig_facts
from skingrip_cli.study import audit, store

STUDY_FILE = "study.yaml"
DB_FILE = "study.sqlite"


TICK_BATCH = 2000  # rows a scratch study keeps before it writes them (at the latest when it closes)


@dataclass
class Study:
    """An open study. ``scratch``: a throw-away copy (the simulator's and the demo's per-participant
    copies in a temporary directory, thrown away on any failure and merged into the real study
    with :func:`~skingrip_cli.study.merge.merge_copy`): its store does not wait for the disk
    (synchronous=OFF), it keeps no audit log (:func:`~skingrip_cli.study.audit.open_connection`),
    and its per-tick rows (:meth:`record_tick`) are written in batches. A study that is kept is
    never opened as scratch: its ticks are committed as they happen and every write is logged."""

    root: Path
    protocol: Protocol
    protocol_text: str
    protocol_sha256: str
    seed: int
    rig: str
    tool_version: str
    created_at: str
    _operator: str | None = field(default=None, repr=False)
    _conn: sqlite3.Connection | None = field(default=None, repr=False)
    scratch: bool = False
    _ticks: dict[str, list[tuple]] = field(default_factory=dict, repr=False)  # a scratch study's rows not yet written
    _n_ticks: int = field(default=0, repr=False)

    @property
    def operator(self) -> str:
        """Who is running this command: --operator, else $SKINGRIP_OPERATOR, else asked once at the
        terminal; refused (UsageError, exit 2) when none of these names one."""
        if self._operator is None:
            self._operator = audit.require_operator()
        return self._operator

    @operator.setter
    def operator(self, name: str | None) -> None:
        self._operator = audit.check_operator(name) if name else None

    @property
    def db_path(self) -> Path:
        return self.root / DB_FILE

    @property
    def conn(self) -> sqlite3.Connection:
        if self._conn is None:
            self._conn = audit.open_connection(self.db_path, durable=not rig_facts(self.rig).rehearsal,
                                               operator=lambda: self.operator, scratch=self.scratch)
        return self._conn

    def record_tick(self, sql: str, params: tuple) -> None:
        """A per-tick INSERT: committed at once (autocommit), so a killed process loses at most the
        tick in flight; in a scratch study kept and written with the others in one transaction by
        :meth:`flush` (every :data:`TICK_BATCH` rows, and when the study closes)."""
        if not self.scratch:
            self.conn.execute(sql, params)
            return
        self._ticks.setdefault(sql, []).append(params)
        self._n_ticks += 1
        if self._n_ticks >= TICK_BATCH:
            self.flush()

    def flush(self) -> None:
        """Write the per-tick rows a scratch study holds back (nothing to do in any other study)."""
        if not self._ticks:
            return
        pending, self._ticks, self._n_ticks = self._ticks, {}, 0
        conn = self.conn
        with conn:
            conn.execute("BEGIN IMMEDIATE")
            for sql, rows in pending.items():
                conn.executemany(sql, rows)

    def close(self) -> None:
        if self._conn is not None:
            try:
                self.flush()
            finally:
                self._conn.close()
                self._conn = None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        from skingrip_cli.errors import disk_trouble

        try:
            if exc is not None and self._conn is not None:
                audit.failed(self._conn, exc)
            self.close()
        except Exception as closing:
            if exc is None or disk_trouble(closing) is None:
                raise
            # the disk that ended the command refuses its last writes too: what ended it is what
            # the operator needs to read, and what was committed before stays
            if self._conn is not None:
                self._conn.close()
                self._conn = None


def find_study_dir(study: str | Path | None) -> Path:
    """--study DIR, else $SKINGRIP_STUDY, else the current directory."""
    if study:
        return Path(study)
    env = os.environ.get("SKINGRIP_STUDY")
    if env:
        return Path(env)
    return Path.cwd()


def _study_yaml(loaded: LoadedProtocol, seed: int, rig: str, created_at: str) -> str:
    header = {
        "skingrip_study": 1,
        "tool_version": __version__,
        "created_at": created_at,
        "rig": rig,
        "seed": seed,
        "protocol_source": str(loaded.path),
        "protocol_sha256": loaded.sha256,
    }
    text = "# skingrip study: the protocol below is frozen; its sha256 is checked on every open.\n"
    text += yaml.safe_dump(header, sort_keys=False)
    body = loaded.text if loaded.text.endswith("\n") else loaded.text + "\n"
    text += "protocol: |2+\n" + "".join("  " + line for line in body.splitlines(True))
    return text


def init_study(root: str | Path, loaded: LoadedProtocol, *, rig: str = "sim", seed: int | None = None,
               operator: str | None = None, scratch: bool = False) -> Study:
    """Create a study: freeze the protocol, make the database, store the full allocation table.

    ``operator`` overrides the command's (--operator, $SKINGRIP_OPERATOR, asked) for the new
    study's writes. ``scratch``: a throw-away study, opened as :class:`Study` describes (its
    creation is not logged either). Refuses an existing study; on any failure nothing is left behind."""
    root = Path(root)
    rig_facts(rig)  # an unknown rig is refused (exit 2) before anything is made
    if (root / STUDY_FILE).exists() or (root / DB_FILE).exists():
        raise StudyError(f"{root} already holds a study; nothing was changed")
    if root.exists() and not root.is_dir():
        raise StudyError(f"{root} exists and is not a directory")
    if seed is None:
        seed = secrets.randbits(32)
    check_seed(seed)
    made = [d for d in (root, *root.absolute().parents) if not d.exists()]  # deepest first
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StudyError(f"cannot create the study directory {root}: {exc.strerror}") from None
    created_at = store.now()
    tmp_yaml = root / (STUDY_FILE + ".tmp")
    conn = None
    try:
        tmp_yaml.write_text(_study_yaml(loaded, seed, rig, created_at), encoding="utf-8")
        if _study_meta(tmp_yaml.read_text(encoding="utf-8")).get("protocol") != loaded.text.rstrip("\n") + "\n":
            raise UsageError(f"{loaded.path}: the protocol holds characters that cannot be frozen into study.yaml")
        conn = audit.open_connection(root / DB_FILE, durable=not rig_facts(rig).rehearsal,
                                     operator=(lambda: operator) if operator else audit.require_operator, scratch=scratch)
        with conn:
            conn.execute("BEGIN")
            conn.executemany(
                "INSERT INTO schedule (participant, slot, effector, limb, repetition, trajectories, block) VALUES (?,?,?,?,?,?,?)",
                [
                    (s.participant, s.slot, s.effector, s.limb, s.repetition, json.dumps(list(s.trajectories)), s.block)
                    for s in plan_schedule(loaded.protocol, seed)
                ],
            )
        conn.close()
        tmp_yaml.replace(root / STUDY_FILE)
    except BaseException:
        if conn is not None:
            conn.audit = None  # nothing to log: the study is not kept
            conn.close()  # before its files go, so closing cannot bring a -wal back
        for p in (tmp_yaml, root / DB_FILE, root / (DB_FILE + "-wal"), root / (DB_FILE + "-shm")):
            p.unlink(missing_ok=True)
        for d in made:  # the directories this call created, parents included
            try:
                d.rmdir()
            except OSError:
                break
        raise
    study = open_study(root, scratch=scratch)
    if operator:
        study.operator = operator
    return study


@functools.lru_cache(maxsize=4)
def _study_meta(text: str):
    """study.yaml's content (read only: the same object for the same text, so :func:`init_study`'s
    check of what it wrote and the :func:`open_study` after it parse it once)."""
    return yaml.safe_load(text)


def _frozen_protocol(path: Path, text: str) -> Protocol:
    """Validate the frozen protocol; problems name their line in study.yaml, not in the text."""
    try:
        return parse_protocol_text(text, str(path))
    except ConfigError as exc:
        lines = path.read_text(encoding="utf-8").splitlines()
        offset = next((i for i, line in enumerate(lines, start=1) if line.startswith("protocol:")), 0)
        raise ConfigError(path, [(n + offset if n else n, key, msg) for n, key, msg in exc.problems]) from None


def open_study(root: str | Path | None, *, scratch: bool = False) -> Study:
    """The study in ``root`` (see :func:`find_study_dir`); ``scratch``: a throw-away copy of one,
    opened as :class:`Study` describes."""
    root = find_study_dir(root)
    path = root / STUDY_FILE
    if not path.is_file():
        raise StudyError(
            f"no study in {root} (no {STUDY_FILE}); create one with `skingrip study init DIR --protocol FILE`, "
            "or point to it with --study DIR or $SKINGRIP_STUDY"
        )
    try:
        meta = _study_meta(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise StudyError(f"{path} is damaged: {exc}") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("protocol"), str) or not isinstance(meta.get("protocol_sha256"), str):
        raise StudyError(f"{path} is not a skingrip study file")
    if isinstance(meta.get("seed"), bool) or not isinstance(meta.get("seed"), int) or meta.get("rig") not in RIGS:
        raise StudyError(f"{path} is damaged: its seed or rig was edited after the study was created")
    text = meta["protocol"]
    if sha256_text(text) != meta["protocol_sha256"]:
        raise StudyError(f"{path}: the frozen protocol no longer matches its sha256; it was edited after the study was created")
    protocol = _frozen_protocol(path, text)
    if not (root / DB_FILE).is_file():
        raise StudyError(f"{root / DB_FILE} is missing")
    return Study(
        root=root,
        protocol=protocol,
        protocol_text=text,
        protocol_sha256=meta["protocol_sha256"],
        seed=int(meta["seed"]),
        rig=str(meta["rig"]),
        tool_version=str(meta.get("tool_version", "")),
        created_at=str(meta.get("created_at", "")),
        _operator=audit.given_operator(),
        scratch=scratch,
    )
