-- SoccerDiffusion v1.0.0 schema, as its alembic migrations create it (read from a
-- database its importer wrote). Do not edit: its loader reads ours and ours reads theirs.
CREATE TABLE alembic_version (
	version_num VARCHAR(32) NOT NULL, 
	CONSTRAINT alembic_version_pkc PRIMARY KEY (version_num)
);

CREATE TABLE "Recording" (
	_id INTEGER NOT NULL, 
	allow_public BOOLEAN NOT NULL, 
	original_file VARCHAR NOT NULL, 
	team_name VARCHAR NOT NULL, 
	team_color VARCHAR, 
	robot_type VARCHAR NOT NULL, 
	start_time DATETIME, 
	end_time DATETIME, 
	location VARCHAR, 
	simulated BOOLEAN NOT NULL, 
	img_width INTEGER NOT NULL, 
	img_height INTEGER NOT NULL, 
	img_width_scaling FLOAT NOT NULL, 
	img_height_scaling FLOAT NOT NULL, 
	CONSTRAINT "pk_Recording" PRIMARY KEY (_id), 
	CONSTRAINT "ck_Recording_team_color_enum" CHECK (team_color IN ('BLUE', 'RED', 'YELLOW', 'BLACK', 'WHITE', 'GREEN', 'ORANGE', 'PURPLE', 'BROWN', 'GRAY')), 
	CONSTRAINT "ck_Recording_end_time_ge_start_time" CHECK (end_time >= start_time), 
	CONSTRAINT "ck_Recording_img_height_value" CHECK (img_height > 0), 
	CONSTRAINT "ck_Recording_img_width_value" CHECK (img_width > 0)
);

CREATE TABLE "GameState" (
	_id INTEGER NOT NULL, 
	stamp FLOAT NOT NULL, 
	recording_id INTEGER NOT NULL, 
	state VARCHAR NOT NULL, 
	CONSTRAINT "pk_GameState" PRIMARY KEY (_id), 
	CONSTRAINT "ck_GameState_state_enum" CHECK (state IN ('PLAYING', 'POSITIONING', 'STOPPED', 'UNKNOWN')), 
	CONSTRAINT "fk_GameState_recording_id_Recording" FOREIGN KEY(recording_id) REFERENCES "Recording" (_id)
);

CREATE INDEX "ix_GameState_recording_id" ON "GameState" (recording_id, stamp ASC);

CREATE TABLE "Image" (
	_id INTEGER NOT NULL, 
	stamp FLOAT NOT NULL, 
	recording_id INTEGER NOT NULL, 
	data BLOB NOT NULL, 
	CONSTRAINT "pk_Image" PRIMARY KEY (_id), 
	CONSTRAINT "ck_Image_stamp_value" CHECK (stamp >= 0), 
	CONSTRAINT "fk_Image_recording_id_Recording" FOREIGN KEY(recording_id) REFERENCES "Recording" (_id)
);

CREATE INDEX "ix_Image_recording_id" ON "Image" (recording_id, stamp ASC);

CREATE TABLE "Rotation" (
	_id INTEGER NOT NULL, 
	stamp FLOAT NOT NULL, 
	recording_id INTEGER NOT NULL, 
	x FLOAT NOT NULL, 
	y FLOAT NOT NULL, 
	z FLOAT NOT NULL, 
	w FLOAT NOT NULL, 
	CONSTRAINT "pk_Rotation" PRIMARY KEY (_id), 
	CONSTRAINT "ck_Rotation_stamp_value" CHECK (stamp >= 0), 
	CONSTRAINT "ck_Rotation_w_value" CHECK (w >= -1 AND w <= 1), 
	CONSTRAINT "ck_Rotation_x_value" CHECK (x >= -1 AND x <= 1), 
	CONSTRAINT "ck_Rotation_y_value" CHECK (y >= -1 AND y <= 1), 
	CONSTRAINT "ck_Rotation_z_value" CHECK (z >= -1 AND z <= 1), 
	CONSTRAINT "fk_Rotation_recording_id_Recording" FOREIGN KEY(recording_id) REFERENCES "Recording" (_id)
);

CREATE INDEX "ix_Rotation_recording_id" ON "Rotation" (recording_id, stamp ASC);

CREATE TABLE "JointCommands" (
	_id INTEGER NOT NULL, 
	stamp FLOAT NOT NULL, 
	recording_id INTEGER NOT NULL, 
	"RShoulderPitch" FLOAT NOT NULL, 
	"LShoulderPitch" FLOAT NOT NULL, 
	"RShoulderRoll" FLOAT NOT NULL, 
	"LShoulderRoll" FLOAT NOT NULL, 
	"RElbow" FLOAT NOT NULL, 
	"LElbow" FLOAT NOT NULL, 
	"RHipYaw" FLOAT NOT NULL, 
	"LHipYaw" FLOAT NOT NULL, 
	"RHipRoll" FLOAT NOT NULL, 
	"LHipRoll" FLOAT NOT NULL, 
	"RHipPitch" FLOAT NOT NULL, 
	"LHipPitch" FLOAT NOT NULL, 
	"RKnee" FLOAT NOT NULL, 
	"LKnee" FLOAT NOT NULL, 
	"RAnklePitch" FLOAT NOT NULL, 
	"LAnklePitch" FLOAT NOT NULL, 
	"RAnkleRoll" FLOAT NOT NULL, 
	"LAnkleRoll" FLOAT NOT NULL, 
	"HeadPan" FLOAT NOT NULL, 
	"HeadTilt" FLOAT NOT NULL, 
	"RElbowYaw" FLOAT NOT NULL, 
	"LElbowYaw" FLOAT NOT NULL, 
	PRIMARY KEY (_id), 
	CONSTRAINT "ck_JointCommands_LAnkleRoll_value" CHECK (LAnkleRoll >= 0 AND LAnkleRoll < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_RHipPitch_value" CHECK (RHipPitch >= 0 AND RHipPitch < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_LHipYaw_value" CHECK (LHipYaw >= 0 AND LHipYaw < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_HeadPan_value" CHECK (HeadPan >= 0 AND HeadPan < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_RShoulderPitch_value" CHECK (RShoulderPitch >= 0 AND RShoulderPitch < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_RAnklePitch_value" CHECK (RAnklePitch >= 0 AND RAnklePitch < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_LElbow_value" CHECK (LElbow >= 0 AND LElbow < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_RHipRoll_value" CHECK (RHipRoll >= 0 AND RHipRoll < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_LKnee_value" CHECK (LKnee >= 0 AND LKnee < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_RShoulderRoll_value" CHECK (RShoulderRoll >= 0 AND RShoulderRoll < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_RAnkleRoll_value" CHECK (RAnkleRoll >= 0 AND RAnkleRoll < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_LHipPitch_value" CHECK (LHipPitch >= 0 AND LHipPitch < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_RHipYaw_value" CHECK (RHipYaw >= 0 AND RHipYaw < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_LShoulderPitch_value" CHECK (LShoulderPitch >= 0 AND LShoulderPitch < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_stamp_value" CHECK (stamp >= 0), 
	CONSTRAINT "ck_JointCommands_LAnklePitch_value" CHECK (LAnklePitch >= 0 AND LAnklePitch < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_RElbow_value" CHECK (RElbow >= 0 AND RElbow < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_LHipRoll_value" CHECK (LHipRoll >= 0 AND LHipRoll < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_RKnee_value" CHECK (RKnee >= 0 AND RKnee < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_HeadTilt_value" CHECK (HeadTilt >= 0 AND HeadTilt < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_LShoulderRoll_value" CHECK (LShoulderRoll >= 0 AND LShoulderRoll < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_RElbowYaw_value" CHECK (RElbowYaw >= 0 AND RElbowYaw < 2 * pi()), 
	CONSTRAINT "ck_JointCommands_LElbowYaw_value" CHECK (LElbowYaw >= 0 AND LElbowYaw < 2 * pi()), 
	FOREIGN KEY(recording_id) REFERENCES "Recording" (_id)
);

CREATE INDEX "ix_JointCommands_recording_id" ON "JointCommands" (recording_id, stamp);

CREATE TABLE "JointStates" (
	_id INTEGER NOT NULL, 
	stamp FLOAT NOT NULL, 
	recording_id INTEGER NOT NULL, 
	"RShoulderPitch" FLOAT NOT NULL, 
	"LShoulderPitch" FLOAT NOT NULL, 
	"RShoulderRoll" FLOAT NOT NULL, 
	"LShoulderRoll" FLOAT NOT NULL, 
	"RElbow" FLOAT NOT NULL, 
	"LElbow" FLOAT NOT NULL, 
	"RHipYaw" FLOAT NOT NULL, 
	"LHipYaw" FLOAT NOT NULL, 
	"RHipRoll" FLOAT NOT NULL, 
	"LHipRoll" FLOAT NOT NULL, 
	"RHipPitch" FLOAT NOT NULL, 
	"LHipPitch" FLOAT NOT NULL, 
	"RKnee" FLOAT NOT NULL, 
	"LKnee" FLOAT NOT NULL, 
	"RAnklePitch" FLOAT NOT NULL, 
	"LAnklePitch" FLOAT NOT NULL, 
	"RAnkleRoll" FLOAT NOT NULL, 
	"LAnkleRoll" FLOAT NOT NULL, 
	"HeadPan" FLOAT NOT NULL, 
	"HeadTilt" FLOAT NOT NULL, 
	"RElbowYaw" FLOAT NOT NULL, 
	"LElbowYaw" FLOAT NOT NULL, 
	PRIMARY KEY (_id), 
	CONSTRAINT "ck_JointStates_RHipYaw_value" CHECK (RHipYaw >= 0 AND RHipYaw < 2 * pi()), 
	CONSTRAINT "ck_JointStates_HeadPan_value" CHECK (HeadPan >= 0 AND HeadPan < 2 * pi()), 
	CONSTRAINT "ck_JointStates_RShoulderRoll_value" CHECK (RShoulderRoll >= 0 AND RShoulderRoll < 2 * pi()), 
	CONSTRAINT "ck_JointStates_LShoulderRoll_value" CHECK (LShoulderRoll >= 0 AND LShoulderRoll < 2 * pi()), 
	CONSTRAINT "ck_JointStates_RHipPitch_value" CHECK (RHipPitch >= 0 AND RHipPitch < 2 * pi()), 
	CONSTRAINT "ck_JointStates_LHipYaw_value" CHECK (LHipYaw >= 0 AND LHipYaw < 2 * pi()), 
	CONSTRAINT "ck_JointStates_LElbow_value" CHECK (LElbow >= 0 AND LElbow < 2 * pi()), 
	CONSTRAINT "ck_JointStates_RAnklePitch_value" CHECK (RAnklePitch >= 0 AND RAnklePitch < 2 * pi()), 
	CONSTRAINT "ck_JointStates_RKnee_value" CHECK (RKnee >= 0 AND RKnee < 2 * pi()), 
	CONSTRAINT "ck_JointStates_stamp_value" CHECK (stamp >= 0), 
	CONSTRAINT "ck_JointStates_LKnee_value" CHECK (LKnee >= 0 AND LKnee < 2 * pi()), 
	CONSTRAINT "ck_JointStates_LAnkleRoll_value" CHECK (LAnkleRoll >= 0 AND LAnkleRoll < 2 * pi()), 
	CONSTRAINT "ck_JointStates_LHipPitch_value" CHECK (LHipPitch >= 0 AND LHipPitch < 2 * pi()), 
	CONSTRAINT "ck_JointStates_RAnkleRoll_value" CHECK (RAnkleRoll >= 0 AND RAnkleRoll < 2 * pi()), 
	CONSTRAINT "ck_JointStates_RHipRoll_value" CHECK (RHipRoll >= 0 AND RHipRoll < 2 * pi()), 
	CONSTRAINT "ck_JointStates_RShoulderPitch_value" CHECK (RShoulderPitch >= 0 AND RShoulderPitch < 2 * pi()), 
	CONSTRAINT "ck_JointStates_LAnklePitch_value" CHECK (LAnklePitch >= 0 AND LAnklePitch < 2 * pi()), 
	CONSTRAINT "ck_JointStates_LShoulderPitch_value" CHECK (LShoulderPitch >= 0 AND LShoulderPitch < 2 * pi()), 
	CONSTRAINT "ck_JointStates_HeadTilt_value" CHECK (HeadTilt >= 0 AND HeadTilt < 2 * pi()), 
	CONSTRAINT "ck_JointStates_LHipRoll_value" CHECK (LHipRoll >= 0 AND LHipRoll < 2 * pi()), 
	CONSTRAINT "ck_JointStates_RElbow_value" CHECK (RElbow >= 0 AND RElbow < 2 * pi()), 
	CONSTRAINT "ck_JointStates_LElbowYaw_value" CHECK (LElbowYaw >= 0 AND LElbowYaw < 2 * pi()), 
	CONSTRAINT "ck_JointStates_RElbowYaw_value" CHECK (RElbowYaw >= 0 AND RElbowYaw < 2 * pi()), 
	FOREIGN KEY(recording_id) REFERENCES "Recording" (_id)
);

CREATE INDEX "ix_JointStates_recording_id" ON "JointStates" (recording_id, stamp);

INSERT INTO alembic_version (version_num) VALUES ('14ae0e795470');
