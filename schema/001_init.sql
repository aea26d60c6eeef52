-- mocapdb library, schema version 1.
-- Applied inside one transaction by engine/store/library.cc, which then sets
-- PRAGMA user_version = 1 and PRAGMA application_id = 0x4D434442 ('MCDB').

CREATE TABLE sessions (
  id            INTEGER PRIMARY KEY,
  name          TEXT NOT NULL UNIQUE,
  subject       TEXT NOT NULL DEFAULT '',
  capture_date  TEXT NOT NULL DEFAULT '',
  notes         TEXT NOT NULL DEFAULT '',
  created_at    TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%SZ', 'now'))
);

-- One row per distinct hierarchy (names, parents, offsets, channels).
CREATE TABLE skeletons (
  id          INTEGER PRIMARY KEY,
  hash        TEXT NOT NULL UNIQUE,   -- XXH3-128 of `hierarchy`
  signature   TEXT NOT NULL,          -- SkeletonSignature (names + parents)
  num_joints  INTEGER NOT NULL,
  hierarchy   TEXT NOT NULL           -- a BVH file with 0 frames
);

CREATE TABLE takes (
  id            INTEGER PRIMARY KEY,
  session_id    INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
  name          TEXT NOT NULL,
  source_path   TEXT NOT NULL,        -- absolute path at ingest time
  content_hash  TEXT NOT NULL UNIQUE, -- XXH3-128 of the file's bytes
  source_bytes  INTEGER NOT NULL,
  skeleton_id   INTEGER NOT NULL REFERENCES skeletons(id),
  fps           REAL NOT NULL,
  num_frames    INTEGER NOT NULL,
  ingested_at   TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%SZ', 'now')),
  UNIQUE (session_id, name)
);
CREATE INDEX takes_by_source ON takes(source_path);
CREATE INDEX takes_by_name ON takes(name);

-- The take's motion as float32 (engine/store/motion_blob.h), so a new model
-- can re-encode without the source files. Written in the take's transaction.
CREATE TABLE take_motion (
  take_id  INTEGER PRIMARY KEY REFERENCES takes(id) ON DELETE CASCADE,
  data     BLOB NOT NULL
);

CREATE TABLE take_labels (
  take_id  INTEGER NOT NULL REFERENCES takes(id) ON DELETE CASCADE,
  key      TEXT NOT NULL,             -- 'content', 'style', 'name', ...
  value    TEXT NOT NULL,
  PRIMARY KEY (take_id, key, value)
) WITHOUT ROWID;
CREATE INDEX labels_by_value ON take_labels(value, key);

CREATE TABLE models (
  id                  INTEGER PRIMARY KEY,
  name                TEXT NOT NULL,
  variant             TEXT NOT NULL,  -- vq | ae | cnn-vq
  spacing             TEXT NOT NULL,  -- learned | uniform
  fps                 REAL NOT NULL,
  window_frames       INTEGER NOT NULL,
  keyframes           INTEGER NOT NULL,
  channels            INTEGER NOT NULL,
  skeleton_signature  TEXT NOT NULL,
  config              TEXT NOT NULL,  -- ModelConfig JSON
  training_stats      TEXT NOT NULL DEFAULT '{}',
  data                BLOB NOT NULL,  -- the .mkf model file
  created_at          TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%SZ', 'now'))
);

CREATE TABLE settings (
  key    TEXT PRIMARY KEY,            -- 'active_model', ...
  value  TEXT NOT NULL
) WITHOUT ROWID;

-- A take is encoded by a model when this row exists; it is written in the
-- same transaction as all of the take's windows (num_windows may be 0 for a
-- take shorter than the model's window).
CREATE TABLE encoded_takes (
  model_id       INTEGER NOT NULL REFERENCES models(id) ON DELETE CASCADE,
  take_id        INTEGER NOT NULL REFERENCES takes(id) ON DELETE CASCADE,
  stride_frames  INTEGER NOT NULL,    -- at the model's fps
  num_windows    INTEGER NOT NULL,
  PRIMARY KEY (model_id, take_id)
) WITHOUT ROWID;
CREATE INDEX encoded_by_take ON encoded_takes(take_id);

-- One row per (model, window). start_frame counts frames at the model's fps.
CREATE TABLE windows (
  id           INTEGER PRIMARY KEY,
  model_id     INTEGER NOT NULL REFERENCES models(id) ON DELETE CASCADE,
  take_id      INTEGER NOT NULL REFERENCES takes(id) ON DELETE CASCADE,
  start_frame  INTEGER NOT NULL,
  times        BLOB NOT NULL,         -- float32[KF], normalised 0..1
  codes        BLOB,                  -- uint16[KF]; NULL for AE models
  latents      BLOB NOT NULL,         -- float32[KF][C]
  UNIQUE (model_id, take_id, start_frame)
);
CREATE INDEX windows_by_take ON windows(take_id);
