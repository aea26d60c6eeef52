-- mocapdb library, schema version 3: a file holds clips. An FBX animation
-- stack or a glTF animation is a take of its own ("FILE#CLIP"), so a take
-- records where in which file it came from.

-- "bvh", "fbx" or "gltf" (engine/io/motion_file.h MotionFormatName).
ALTER TABLE takes ADD COLUMN source_format TEXT NOT NULL DEFAULT 'bvh';
-- What the reader said of the file: "BVH", "FBX 7400 binary", "glTF 2.0
-- (.glb)"; '' for takes ingested before version 3.
ALTER TABLE takes ADD COLUMN source_detail TEXT NOT NULL DEFAULT '';
-- The clip's name in the file ('' for a BVH, its index when it has none).
ALTER TABLE takes ADD COLUMN clip_name TEXT NOT NULL DEFAULT '';
-- XXH3-128 of the whole file's bytes. content_hash identifies the take: for
-- a BVH it is this same hash; for a clip, a hash of it with the clip's
-- index and name, so several takes can come from one file.
ALTER TABLE takes ADD COLUMN source_hash TEXT NOT NULL DEFAULT '';
-- The rate the clip was sampled at when read (the file's frame rate for a
-- BVH or FBX; for glTF the rate its keys imply, else 30). fps is the stored
-- motion's rate, the same number unless the motion is resampled.
ALTER TABLE takes ADD COLUMN sampled_fps REAL NOT NULL DEFAULT 0;

UPDATE takes SET source_hash = content_hash, sampled_fps = fps;
CREATE INDEX takes_by_source_hash ON takes(source_hash);
