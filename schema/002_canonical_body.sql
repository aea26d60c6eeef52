-- mocapdb library, schema version 2: every take's mapping onto the canonical
-- body, and windows of several lengths per model.

-- How a take's skeleton maps onto the canonical body (engine/motion/
-- skeleton_map.h), or why it does not. One row per distinct mapping.
CREATE TABLE mappings (
  id           INTEGER PRIMARY KEY,
  skeleton_id  INTEGER NOT NULL REFERENCES skeletons(id),
  hash         TEXT NOT NULL UNIQUE,       -- XXH3-128 of skeleton id + record
  complete     INTEGER NOT NULL,           -- 1: every part mapped (encodable)
  convention   TEXT NOT NULL DEFAULT '',   -- "bandai", "cmu", ... or "unknown"
  confidence   REAL NOT NULL DEFAULT 0,    -- 0..1
  problem      TEXT NOT NULL DEFAULT '',   -- why it cannot be mapped
  record       TEXT NOT NULL DEFAULT '{}'  -- the mapping as JSON
);

-- NULL for takes ingested before version 2: their skeleton is mapped when
-- they are next encoded (mocapdb reindex stores it).
ALTER TABLE takes ADD COLUMN mapping_id INTEGER REFERENCES mappings(id);

-- Windows gain their length: a model's library windows come in several
-- lengths (4, 2, 1 and 0.5 s by default), each searched on its own.
CREATE TABLE windows_v2 (
  id           INTEGER PRIMARY KEY,
  model_id     INTEGER NOT NULL REFERENCES models(id) ON DELETE CASCADE,
  take_id      INTEGER NOT NULL REFERENCES takes(id) ON DELETE CASCADE,
  num_frames   INTEGER NOT NULL,     -- window length at the model's fps
  start_frame  INTEGER NOT NULL,
  times        BLOB NOT NULL,        -- float32[KF], normalised 0..1
  codes        BLOB,                 -- uint16[KF]; NULL for AE models
  latents      BLOB NOT NULL,        -- float32[KF][C]
  UNIQUE (model_id, take_id, num_frames, start_frame)
);
INSERT INTO windows_v2(id, model_id, take_id, num_frames, start_frame, times,
                       codes, latents)
  SELECT w.id, w.model_id, w.take_id, m.window_frames, w.start_frame, w.times,
         w.codes, w.latents
  FROM windows w JOIN models m ON m.id = w.model_id;
DROP TABLE windows;
ALTER TABLE windows_v2 RENAME TO windows;
CREATE INDEX windows_by_take ON windows(take_id);
CREATE INDEX windows_by_model_length ON windows(model_id, num_frames, id);
