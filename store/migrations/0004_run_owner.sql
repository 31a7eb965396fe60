-- dfr catalog, version 4: which process runs a run, so that a later process can tell a run
-- whose process was killed (it stays 'running' forever otherwise) and mark it failed.

ALTER TABLE runs ADD COLUMN pid INTEGER;   -- the process that started the run
ALTER TABLE runs ADD COLUMN host TEXT;     -- and the machine it ran on
