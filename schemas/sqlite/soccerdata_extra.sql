-- soccerdata's own tables beside SoccerDiffusion's (theirs are never altered).
CREATE TABLE IF NOT EXISTS soccerdata_recording (
    recording_id INTEGER PRIMARY KEY REFERENCES "Recording" (_id),
    name TEXT NOT NULL UNIQUE,
    source_hash TEXT NOT NULL,
    t0_ns INTEGER NOT NULL,
    -- the RecordingMeta (sources, profile, import report) as JSON
    meta_json TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS ix_soccerdata_recording_hash ON soccerdata_recording (source_hash);

-- one row per 50 Hz tick: absolute time and what the SoccerDiffusion tables do not hold
CREATE TABLE IF NOT EXISTS soccerdata_tick (
    recording_id INTEGER NOT NULL REFERENCES "Recording" (_id),
    tick INTEGER NOT NULL,
    time_ns INTEGER NOT NULL,
    roll FLOAT NOT NULL,
    pitch FLOAT NOT NULL,
    game_state VARCHAR NOT NULL,
    PRIMARY KEY (recording_id, tick)
);

-- one row per 10 Hz image tick: which stored frame it holds and that frame's own time
CREATE TABLE IF NOT EXISTS soccerdata_image_tick (
    recording_id INTEGER NOT NULL REFERENCES "Recording" (_id),
    tick INTEGER NOT NULL,
    time_ns INTEGER NOT NULL,
    source_time_ns INTEGER,
    image_id INTEGER REFERENCES "Image" (_id),
    PRIMARY KEY (recording_id, tick)
);
