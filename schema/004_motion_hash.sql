-- mocapdb library, schema version 4: a hash of each take's stored motion,
-- so `mocapdb stats --check` names a take whose BLOB was damaged after it
-- was written (takes.content_hash is of the source file's bytes, which the
-- library does not keep). Written with the motion, in the take's
-- transaction; existing rows are hashed here, by the mocapdb_hash() SQL
-- function the library registers on its connections (XXH3-128, hex, as
-- ContentHash in engine/store/library.h).
ALTER TABLE take_motion ADD COLUMN data_hash TEXT;
UPDATE take_motion SET data_hash = mocapdb_hash(data);
