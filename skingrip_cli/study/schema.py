"""The study database schema, versioned through ``PRAGMA user_version``.

Each entry of MIGRATIONS upgrades the schema by one version; a study made by an older tool is
upgraded in place when opened. Never edit a released migration: append a new one.
"""


def _pty_then(at: str, effector: str | None = None) -> str:
    """SQL: which pseudo-terminal port the study's devices in effect at ``at`` had for
    ``effector`` (None: for any tool), in words; NULL when none had one. (A NULL left NULL
    changes no row's audit hash.)"""
    which = f"d.effector = {effector} AND " if effector else ""
    return ("(SELECT 'a pseudo-terminal port in the study''s devices then (' || COALESCE(d.capacitance_port, '') || ' '"
            " || COALESCE(d.motor_port, '') || '), found when the study was upgraded to schema 9' FROM devices d"
            f" WHERE {which}(d.capacitance_port LIKE '/dev/pts/%' OR d.motor_port LIKE '/dev/pts/%')"
            f" AND d.version = (SELECT MAX(e.version) FROM devices e WHERE e.effector = d.effector AND e.set_at <= {at})"
            " LIMIT 1)")


MIGRATIONS: list[str] = [
    # 1: the first schema of the study.
    """
    CREATE TABLE participants (
        id TEXT PRIMARY KEY,
        age_years REAL, sex TEXT, weight_kg REAL, height_cm REAL,
        enrolled_at TEXT NOT NULL
    );
    CREATE TABLE limb_measurements (
        participant TEXT NOT NULL REFERENCES participants(id),
        limb TEXT NOT NULL,
        length_cm REAL NOT NULL,
        diameters_cm TEXT NOT NULL,          -- JSON list, one per section, from start to end
        measured_at TEXT NOT NULL,
        PRIMARY KEY (participant, limb)
    );
    CREATE TABLE schedule (
        participant TEXT NOT NULL,
        slot INTEGER NOT NULL,
        effector TEXT NOT NULL,
        limb TEXT NOT NULL,
        repetition INTEGER NOT NULL,
        trajectories TEXT NOT NULL,          -- JSON list
        block INTEGER NOT NULL,
        PRIMARY KEY (participant, slot)
    );
    CREATE TABLE calibrations (
        id INTEGER PRIMARY KEY,
        participant TEXT NOT NULL REFERENCES participants(id),
        effector TEXT NOT NULL,
        version INTEGER NOT NULL,
        created_at TEXT NOT NULL,
        rig TEXT NOT NULL,
        method TEXT NOT NULL,                -- auto (simulated participant) or operator
        c_min TEXT NOT NULL, c_max TEXT NOT NULL, noise TEXT NOT NULL,   -- JSON lists per electrode
        thresholds TEXT NOT NULL,            -- JSON: {"s1": [6], "s2": x, "s3": x} or {"r": [6]}
        note TEXT,
        UNIQUE (participant, effector, version)
    );
    CREATE TABLE attempts (
        id INTEGER PRIMARY KEY,
        participant TEXT NOT NULL,
        slot INTEGER NOT NULL,
        attempt INTEGER NOT NULL,
        rig TEXT NOT NULL,
        status TEXT NOT NULL,                -- running, completed, aborted, interrupted
        abort_reason TEXT,
        started_at TEXT NOT NULL,
        ended_at TEXT,
        duration_s REAL,
        calibration_id INTEGER REFERENCES calibrations(id),
        pid INTEGER,
        hostname TEXT,
        UNIQUE (participant, slot, attempt),
        FOREIGN KEY (participant, slot) REFERENCES schedule(participant, slot)
    );
    CREATE TABLE samples (                   -- one row per control tick, committed as it happens
        attempt_id INTEGER NOT NULL REFERENCES attempts(id),
        tick INTEGER NOT NULL,
        t_s REAL NOT NULL,                   -- trial time, s
        trajectory INTEGER NOT NULL,
        phase TEXT NOT NULL,
        raw_1 REAL, raw_2 REAL, raw_3 REAL, raw_4 REAL, raw_5 REAL, raw_6 REAL, raw_7 REAL, raw_8 REAL,
        norm_1 REAL, norm_2 REAL, norm_3 REAL, norm_4 REAL, norm_5 REAL, norm_6 REAL, norm_7 REAL, norm_8 REAL,
        theta_left REAL, theta_right REAL,   -- controller motor state of eq. 1, rad
        motor_goal_left INTEGER, motor_goal_right INTEGER,
        motor_present_left INTEGER, motor_present_right INTEGER,
        motor_current_left_ma REAL, motor_current_right_ma REAL,
        y_m REAL, z_m REAL, x_m REAL, alpha_rad REAL, gamma_rad REAL, beta_rad REAL,
        PRIMARY KEY (attempt_id, tick)
    ) WITHOUT ROWID;
    CREATE TABLE events (
        id INTEGER PRIMARY KEY,
        attempt_id INTEGER REFERENCES attempts(id),
        participant TEXT,
        at TEXT NOT NULL,
        t_s REAL,
        kind TEXT NOT NULL,
        detail TEXT
    );
    CREATE TABLE likert (
        participant TEXT NOT NULL,
        slot INTEGER NOT NULL,
        attempt INTEGER NOT NULL,
        item TEXT NOT NULL,
        response INTEGER,                    -- NULL only when skipped = 1
        skipped INTEGER NOT NULL DEFAULT 0,
        answered_at TEXT NOT NULL,
        PRIMARY KEY (participant, slot, attempt, item)
    );
    CREATE TABLE preferences (
        participant TEXT PRIMARY KEY,
        preferred TEXT,
        reasons TEXT NOT NULL,               -- JSON list of reason keys
        free_text TEXT,
        answered_at TEXT NOT NULL
    );
    CREATE TABLE cleaning_scores (
        participant TEXT NOT NULL,
        slot INTEGER NOT NULL,
        attempt INTEGER NOT NULL,
        view TEXT NOT NULL,
        source TEXT NOT NULL,                -- operator (manual labelling) or simulator
        area_before REAL NOT NULL,
        area_after REAL NOT NULL,
        percent REAL NOT NULL,
        scored_at TEXT NOT NULL,
        PRIMARY KEY (participant, slot, attempt, view, source)
    );
    """,
    # 2: the study's devices (skingrip devices set): each effector's ports, one new version per
    # change. A NULL port means the tool profile's default.
    """
    CREATE TABLE devices (
        id INTEGER PRIMARY KEY,
        effector TEXT NOT NULL,
        version INTEGER NOT NULL,
        capacitance_port TEXT,               -- NULL: the profile's default
        motor_port TEXT,                     -- NULL: the profile's default (or a tool without motors)
        set_at TEXT NOT NULL,
        UNIQUE (effector, version)
    );
    """,
    # 3: limb registrations (skingrip register): where each limb is in robot joint coordinates,
    # one new version per registration; each attempt names the one it used.
    """
    CREATE TABLE registrations (
        id INTEGER PRIMARY KEY,
        participant TEXT NOT NULL REFERENCES participants(id),
        limb TEXT NOT NULL,
        version INTEGER NOT NULL,
        created_at TEXT NOT NULL,
        rig TEXT NOT NULL,
        base_x_m REAL NOT NULL,              -- base odometry with the tool over the limb's start
        lift_m REAL NOT NULL,                -- lift and arm with the tool's face on the top line there
        arm_m REAL NOT NULL,
        radius_m REAL NOT NULL,              -- measured radius at the start (first section's diameter / 2)
        y_sign INTEGER NOT NULL,             -- +1: driving forward goes from the start along the limb
        direction_rad REAL NOT NULL,         -- the limb's angle from the base's travel (assumed 0: one point)
        error_mm REAL,                       -- sim/emulated: distance from the simulated truth
        error_deg REAL,
        note TEXT,
        UNIQUE (participant, limb, version)
    );
    ALTER TABLE attempts ADD COLUMN registration_id INTEGER REFERENCES registrations(id);
    """,
    # 4: cameras and images (skingrip devices set --camera, capture, segment, label). Images and
    # masks are files under the study (images/, masks/), each with a row and its sha256; a new
    # take or a corrected mask is a new row, never an overwrite. Cleaning scores name the masks
    # they came from; typed scores (the operator's own labelling) have none.
    """
    CREATE TABLE cameras (
        id INTEGER PRIMARY KEY,
        view TEXT NOT NULL,                  -- top, side or bottom
        version INTEGER NOT NULL,
        source TEXT NOT NULL,                -- what OpenCV opens: a device index, /dev/videoN or a URL
        settings TEXT NOT NULL,              -- JSON: width, height, exposure, white balance, focus (automatic modes off)
        set_at TEXT NOT NULL,
        UNIQUE (view, version)
    );
    CREATE TABLE images (
        id INTEGER PRIMARY KEY,
        participant TEXT NOT NULL REFERENCES participants(id),
        slot INTEGER NOT NULL,
        attempt INTEGER NOT NULL,
        view TEXT NOT NULL,
        phase TEXT NOT NULL,                 -- before or after the trial
        take INTEGER NOT NULL,               -- 1, then 2... for each retake (the newest counts)
        path TEXT NOT NULL UNIQUE,           -- relative to the study directory (images/...)
        sha256 TEXT NOT NULL,
        width INTEGER NOT NULL,
        height INTEGER NOT NULL,
        captured_at TEXT NOT NULL,
        rig TEXT NOT NULL,
        camera_source TEXT NOT NULL,         -- the source it came from (sim:top on the sim rig)
        camera_settings TEXT NOT NULL,       -- JSON: the settings asked for and what the camera reported
        UNIQUE (participant, slot, attempt, view, phase, take)
    );
    CREATE TABLE masks (
        id INTEGER PRIMARY KEY,
        image_id INTEGER NOT NULL REFERENCES images(id),
        source TEXT NOT NULL,                -- automatic, reviewed, imported, or truth (the sim's own, for checks)
        reviewer TEXT,                       -- who reviewed or imported it (NULL for automatic and truth)
        version INTEGER NOT NULL,            -- per image, 1, 2... across all sources
        path TEXT NOT NULL UNIQUE,           -- relative to the study directory (masks/...)
        sha256 TEXT NOT NULL,
        cream_px INTEGER NOT NULL,
        limb_px INTEGER,
        created_at TEXT NOT NULL,
        based_on INTEGER REFERENCES masks(id),  -- the mask a review corrected
        note TEXT,
        UNIQUE (image_id, version)
    );
    -- cleaning scores: the source names where the areas came from (typed: the operator's own
    -- labelling, formerly "operator"; automatic, reviewed, imported: masks; simulator: the sim's
    -- surface grid); reviewed and imported scores are per reviewer; mask-based scores name their masks
    CREATE TABLE cleaning_scores_v4 (
        participant TEXT NOT NULL,
        slot INTEGER NOT NULL,
        attempt INTEGER NOT NULL,
        view TEXT NOT NULL,
        source TEXT NOT NULL,
        reviewer TEXT NOT NULL DEFAULT '',   -- '' for typed, automatic and simulator scores
        area_before REAL NOT NULL,
        area_after REAL NOT NULL,
        percent REAL NOT NULL,
        scored_at TEXT NOT NULL,
        mask_before INTEGER REFERENCES masks(id),
        mask_after INTEGER REFERENCES masks(id),
        PRIMARY KEY (participant, slot, attempt, view, source, reviewer)
    );
    INSERT INTO cleaning_scores_v4 (participant, slot, attempt, view, source, reviewer, area_before, area_after, percent, scored_at)
        SELECT participant, slot, attempt, view, CASE source WHEN 'operator' THEN 'typed' ELSE source END, '',
               area_before, area_after, percent, scored_at FROM cleaning_scores;
    DROP TABLE cleaning_scores;
    ALTER TABLE cleaning_scores_v4 RENAME TO cleaning_scores;
    """,
    # 5 (calibration per limb): the limb each calibration was taken on (NULL: before this
    # version, the first measured limb).
    """
    ALTER TABLE calibrations ADD COLUMN limb TEXT;
    """,
    # 6 (withdrawal, incidents): a participant's withdrawal (the tombstone that stays when their data
    # is deleted), the schedule's cancelled slots (the allocation itself is kept), why an attempt was
    # aborted as a kind (operator, safety, equipment, process, internal, interrupted), and incidents
    # and adverse events (drafts opened by safety stops, completed or dismissed by the operator).
    """
    CREATE TABLE withdrawals (
        participant TEXT PRIMARY KEY,        -- not a foreign key: the participant's row may be deleted
        withdrawn_at TEXT NOT NULL,
        reason TEXT NOT NULL,
        operator TEXT,
        slots_completed INTEGER NOT NULL,    -- slots completed before the withdrawal
        slots_cancelled INTEGER NOT NULL,
        data_deleted INTEGER NOT NULL DEFAULT 0,
        deleted TEXT,                        -- JSON: rows deleted per table and files deleted (--delete-data)
        data_deleted_at TEXT,                -- when, by whom and why the data was deleted (at the withdrawal or later)
        data_deleted_by TEXT,
        deletion_reason TEXT
    );
    ALTER TABLE schedule ADD COLUMN cancelled_at TEXT;   -- set when the participant withdrew before the slot was done
    ALTER TABLE attempts ADD COLUMN abort_kind TEXT;     -- operator, safety, equipment, process, internal, interrupted
    CREATE TABLE incidents (
        id INTEGER PRIMARY KEY,
        participant TEXT NOT NULL,
        slot INTEGER,
        attempt INTEGER,
        status TEXT NOT NULL CHECK (status IN ('draft', 'recorded', 'dismissed')),
        severity TEXT CHECK (severity IS NULL OR severity IN ('mild', 'moderate', 'severe')),
        category TEXT,
        description TEXT NOT NULL,
        source TEXT NOT NULL,                -- operator (incident add) or safety_stop (opened by an aborted trial)
        opened_at TEXT NOT NULL,
        opened_by TEXT,
        closed_at TEXT,
        closed_by TEXT,
        dismiss_reason TEXT
    );
    """,
    # 7 (records): consent per participant; notes; amendments (old, new, who, when, why) instead of
    # overwrites; protocol deviations with their reasons, including the operator's choice of
    # which attempt of a slot counts (kind counted_attempt). The three record tables are
    # append-only: an UPDATE is refused by a trigger.
    """
    ALTER TABLE participants ADD COLUMN consent_date TEXT;          -- YYYY-MM-DD the participant signed
    ALTER TABLE participants ADD COLUMN consent_form TEXT;          -- the form's version (protocol consent.form_version)
    ALTER TABLE participants ADD COLUMN consent_recorded_at TEXT;   -- when it was recorded (UTC)
    ALTER TABLE participants ADD COLUMN consent_operator TEXT;      -- who recorded it
    CREATE TABLE notes (
        id INTEGER PRIMARY KEY,
        participant TEXT NOT NULL,
        slot INTEGER,
        attempt INTEGER,
        attached_to TEXT NOT NULL,           -- participant, trial, score, questionnaire, session
        text TEXT NOT NULL,
        operator TEXT,
        created_at TEXT NOT NULL
    );
    CREATE TABLE amendments (
        id INTEGER PRIMARY KEY,
        target TEXT NOT NULL,                -- the table amended: participants, limb_measurements, likert, preferences, cleaning_scores
        participant TEXT NOT NULL,
        slot INTEGER,
        attempt INTEGER,
        key TEXT,                            -- which row within the participant (limb, Likert item, view)
        field TEXT NOT NULL,
        old_value TEXT,                      -- JSON
        new_value TEXT,                      -- JSON
        reason TEXT NOT NULL,
        operator TEXT,
        amended_at TEXT NOT NULL
    );
    CREATE TABLE deviations (
        id INTEGER PRIMARY KEY,
        kind TEXT NOT NULL,                  -- repeat_completed_slot, out_of_order, recalibration_in_block, skipped_item, counted_attempt
        participant TEXT NOT NULL,
        slot INTEGER,
        attempt INTEGER,
        detail TEXT,
        reason TEXT NOT NULL,
        operator TEXT,
        recorded_at TEXT NOT NULL
    );
    CREATE TRIGGER notes_append_only BEFORE UPDATE ON notes BEGIN SELECT RAISE(ABORT, 'notes are append-only'); END;
    CREATE TRIGGER amendments_append_only BEFORE UPDATE ON amendments BEGIN SELECT RAISE(ABORT, 'amendments are append-only'); END;
    CREATE TRIGGER deviations_append_only BEFORE UPDATE ON deviations BEGIN SELECT RAISE(ABORT, 'deviations are append-only'); END;
    """,
    # 8: who did what (issue 13): the operator of every row a person is responsible for, and the
    # hash-chained audit log (skingrip_cli/study/audit.py). The journal triggers on every table are
    # made by audit.ensure_triggers each time a study is opened, so later tables get them too.
    """
    ALTER TABLE calibrations ADD COLUMN operator TEXT;
    ALTER TABLE registrations ADD COLUMN operator TEXT;
    ALTER TABLE attempts ADD COLUMN operator TEXT;
    ALTER TABLE likert ADD COLUMN operator TEXT;
    ALTER TABLE preferences ADD COLUMN operator TEXT;
    ALTER TABLE cleaning_scores ADD COLUMN operator TEXT;
    ALTER TABLE masks ADD COLUMN operator TEXT;
    CREATE TABLE audit (                     -- append-only; each row's hash chains it to the one before
        seq INTEGER PRIMARY KEY,
        kind TEXT NOT NULL,                  -- begin, end, interrupted, outside, baseline
        at TEXT NOT NULL,
        operator TEXT,
        command TEXT,
        arguments TEXT,                      -- JSON list, as typed
        tool_version TEXT NOT NULL,
        pid INTEGER,
        hostname TEXT,
        begin_seq INTEGER,                   -- end, interrupted: the begin row they close
        outcome TEXT,
        detail TEXT,                         -- JSON
        changes TEXT,                        -- JSON: per table, rows inserted, updated, deleted
        n_changes INTEGER NOT NULL,
        changes_sha256 TEXT,                 -- digest of this row's audit_changes
        prev_hash TEXT NOT NULL,
        hash TEXT NOT NULL                   -- sha256(prev_hash, canonical content)
    );
    CREATE INDEX audit_begin_seq ON audit(begin_seq);
    CREATE TABLE audit_changes (             -- the rows each audit row changed, with their content hash
        audit_seq INTEGER NOT NULL REFERENCES audit(seq),
        tbl TEXT NOT NULL,
        key TEXT NOT NULL,                   -- the row's primary key, a JSON array
        op TEXT NOT NULL,                    -- insert, update, delete
        row_sha256 TEXT,                     -- NULL for delete
        PRIMARY KEY (audit_seq, tbl, key)
    ) WITHOUT ROWID;
    CREATE INDEX audit_changes_row ON audit_changes(tbl, key, audit_seq);
    CREATE TABLE audit_journal (             -- written by the triggers, emptied into audit_changes
        id INTEGER PRIMARY KEY,
        tbl TEXT NOT NULL,
        key TEXT NOT NULL,
        op TEXT NOT NULL
    );
    CREATE TRIGGER audit_no_update BEFORE UPDATE ON audit BEGIN SELECT RAISE(ABORT, 'the audit log is append-only'); END;
    CREATE TRIGGER audit_no_delete BEFORE DELETE ON audit BEGIN SELECT RAISE(ABORT, 'the audit log is append-only'); END;
    CREATE TRIGGER audit_changes_no_update BEFORE UPDATE ON audit_changes BEGIN SELECT RAISE(ABORT, 'the audit log is append-only'); END;
    CREATE TRIGGER audit_changes_no_delete BEFORE DELETE ON audit_changes BEGIN SELECT RAISE(ABORT, 'the audit log is append-only'); END;
    """,
    # 9 (issue 26): a hardware rig whose devices were the tool's own emulators (the emulated bench,
    # skingrip emulate --robot stretch-re1) is a rehearsal: what showed it, in words, recorded with
    # each attempt and registration when its rig was opened (skingrip_cli.bench_marker), and
    # with each calibration from the registration its rig used (a hardware calibration always uses
    # the limb's newest; the trigger below). NULL: real devices. Existing hardware rows are filled
    # from the one fact the study kept: a port of the study's devices then was a pseudo-terminal.
    f"""
    ALTER TABLE attempts ADD COLUMN emulated TEXT;
    ALTER TABLE registrations ADD COLUMN emulated TEXT;
    ALTER TABLE calibrations ADD COLUMN emulated TEXT;
    UPDATE attempts SET emulated = {_pty_then("attempts.started_at", "(SELECT s.effector FROM schedule s WHERE "
                                              "s.participant = attempts.participant AND s.slot = attempts.slot)")}
        WHERE rig = 'hardware';
    UPDATE calibrations SET emulated = {_pty_then("calibrations.created_at", "calibrations.effector")} WHERE rig = 'hardware';
    UPDATE registrations SET emulated = {_pty_then("registrations.created_at")} WHERE rig = 'hardware';
    CREATE TRIGGER calibrations_emulated AFTER INSERT ON calibrations
        WHEN NEW.rig = 'hardware' AND NEW.emulated IS NULL BEGIN
        UPDATE calibrations SET emulated = (SELECT r.emulated FROM registrations r WHERE r.participant = NEW.participant
                                            AND r.limb = NEW.limb ORDER BY r.version DESC LIMIT 1)
            WHERE id = NEW.id;
    END;
    """,
    # 10 (issue 27): the interpreter that runs the robot's process on the hardware rig (skingrip
    # devices set --robot-python), one new version per setting; NULL python: the tool's own.
    """
    CREATE TABLE robot_devices (
        version INTEGER PRIMARY KEY,
        python TEXT,
        set_at TEXT NOT NULL
    );
    """,
    # 11 (issue 28): how far an automatic mask can be trusted (skingrip_cli.imaging.segment.
    # confidence, 0-1) and why not (JSON list of reasons), recorded when it is made; below 0.5 its
    # score waits for a reviewer. NULL: another source, or a mask made before this version.
    """
    ALTER TABLE masks ADD COLUMN confidence REAL;
    ALTER TABLE masks ADD COLUMN doubts TEXT;
    """,
]

SCHEMA_VERSION = len(MIGRATIONS)
AUDIT_VERSION = 8  # the schema version that brought the audit log (migration 8)
