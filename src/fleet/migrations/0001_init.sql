-- evomotion fleet store, schema version 1: snapshots, the active pointer with its history, jobs.

-- One row per stored snapshot: the verified file bytes, unchanged, and its listing fields.
CREATE TABLE snapshots (
    id          text PRIMARY KEY,
    checksum    text NOT NULL,
    created_at  text NOT NULL,
    parent_id   text,
    description text NOT NULL,
    structure   text NOT NULL,
    primitives  integer NOT NULL,
    size_bytes  bigint NOT NULL,
    content     bytea NOT NULL,
    stored_at   timestamptz NOT NULL DEFAULT now(),
    stored_by   text NOT NULL
);

-- Every activation, in order; the active snapshot is the one of the highest seq.
CREATE TABLE activations (
    seq          bigserial PRIMARY KEY,
    snapshot_id  text NOT NULL REFERENCES snapshots (id),
    activated_at timestamptz NOT NULL DEFAULT now(),
    activated_by text NOT NULL
);

-- Evolve jobs: the record as the HTTP API shows it, plus who runs it and until when.
CREATE TABLE jobs (
    id          text PRIMARY KEY,
    seq         bigserial NOT NULL,
    state       text NOT NULL CHECK (state IN
                    ('queued', 'running', 'succeeded', 'failed', 'cancelled', 'interrupted')),
    record      jsonb NOT NULL,
    owner       text,
    lease_until timestamptz,
    updated_at  timestamptz NOT NULL DEFAULT now()
);
CREATE INDEX jobs_by_state ON jobs (state, seq);
