-- mocapdb library, schema version 3, PostgreSQL dialect of
-- ../003_take_sources.sql: a file holds clips (an FBX animation stack or a
-- glTF animation is a take of its own, "FILE#CLIP"), so a take records
-- where in which file it came from. See the SQLite file for each column.

ALTER TABLE takes ADD COLUMN source_format TEXT NOT NULL DEFAULT 'bvh';
ALTER TABLE takes ADD COLUMN source_detail TEXT NOT NULL DEFAULT '';
ALTER TABLE takes ADD COLUMN clip_name TEXT NOT NULL DEFAULT '';
ALTER TABLE takes ADD COLUMN source_hash TEXT NOT NULL DEFAULT '';
ALTER TABLE takes ADD COLUMN sampled_fps DOUBLE PRECISION NOT NULL DEFAULT 0;

UPDATE takes SET source_hash = content_hash, sampled_fps = fps;
CREATE INDEX takes_by_source_hash ON takes(source_hash);
