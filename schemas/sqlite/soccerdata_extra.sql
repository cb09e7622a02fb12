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

-- one row per stored frame: its own time exactly ("Image".stamp is clamped at 0 for the
-- frame the robot held at the origin, as their CHECK needs)
CREATE TABLE IF NOT EXISTS soccerdata_frame (
    image_id INTEGER PRIMARY KEY REFERENCES "Image" (_id),
    recording_id INTEGER NOT NULL REFERENCES "Recording" (_id),
    time_ns INTEGER NOT NULL
);
CREATE INDEX IF NOT EXISTS ix_soccerdata_frame_recording ON soccerdata_frame (recording_id);
