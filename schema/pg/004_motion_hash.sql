-- mocapdb library, schema version 4, PostgreSQL dialect of
-- ../004_motion_hash.sql: a hash of each take's stored motion, so
-- `mocapdb stats --check` names a take whose bytes were damaged after they
-- were written. PostgreSQL has no XXH3, so the rows stored before this
-- version are hashed by the library in the migration's transaction
-- (PgLibrary::BackfillMotionHashes, ContentHash in C++), after this runs.
ALTER TABLE take_motion ADD COLUMN data_hash TEXT;
