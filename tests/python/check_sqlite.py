"""Reads a soccerdata SQLite dataset with nothing but Python's sqlite3, as SoccerDiffusion's
loader would, and checks it against what the Rust test expects (JSON on argv[2])."""
import json
import math
import sqlite3
import sys

db, expected = sys.argv[1], json.loads(sys.argv[2])
con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
fail = []

def check(what, got, want):
    if got != want:
        fail.append(f"{what}: got {got!r}, want {want!r}")

for table, n in expected["counts"].items():
    check(f"rows of {table}", con.execute(f'SELECT count(*) FROM "{table}"').fetchone()[0], n)
row = con.execute('SELECT stamp, "HeadPan", "RKnee", "RElbowYaw" FROM "JointStates" ORDER BY _id LIMIT 1').fetchone()
check("first JointStates stamp", row[0], 0.0)
for got, want, name in zip(row[1:], expected["first_state_shifted"], ["HeadPan", "RKnee", "RElbowYaw"]):
    if not math.isclose(got, want, rel_tol=0, abs_tol=1e-12):
        fail.append(f"first JointStates {name}: {got} != {want}")
# Joint angles are stored shifted into [0, 2pi): every value must lie there.
lo, hi = con.execute('SELECT min("LKnee"), max("LKnee") FROM "JointCommands"').fetchone()
if not (0 <= lo and hi < 2 * math.pi):
    fail.append(f"LKnee outside [0, 2pi): {lo}..{hi}")
sizes = {r[0] for r in con.execute('SELECT length(data) FROM "Image"')}
check("image blob sizes", sizes, {480 * 480 * 3} if expected["counts"]["Image"] else set())
# Frames at their own times, as SoccerDiffusion's importer stamps them: increasing, >= 0.
for (rid,) in con.execute('SELECT _id FROM "Recording"').fetchall():
    im = [r[0] for r in con.execute('SELECT stamp FROM "Image" WHERE recording_id = ? ORDER BY _id', (rid,))]
    if any(b <= a for a, b in zip(im, im[1:])) or any(x < 0 for x in im):
        fail.append(f"recording {rid}: Image stamps not increasing from 0")
stamps = [r[0] for r in con.execute('SELECT stamp FROM "Rotation" ORDER BY _id')]
if any(b <= a for a, b in zip(stamps, stamps[1:])):
    fail.append("Rotation stamps not increasing")
rec = con.execute('SELECT team_name, robot_type, img_width, img_height FROM "Recording"').fetchone()
check("Recording", list(rec), expected["recording"])
states = [r[0] for r in con.execute('SELECT state FROM "GameState" ORDER BY stamp')]
check("game states", set(states) - {"PLAYING", "POSITIONING", "STOPPED", "UNKNOWN"}, set())
if fail:
    print("\n".join(fail))
    sys.exit(1)
print("python sqlite3 check: ok")
