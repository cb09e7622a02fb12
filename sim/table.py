"""The closed-loop table in the paper's form (its Table 3), from `closed_loop.sh`'s rows:

    python3 sim/table.py OUT_DIR ROW...

one line per controller: per direction its first-try successes / partials (recovered after
retries) / failures, then first-try successes and falls detected of all its tries, as
Markdown, from OUT_DIR/ROW/table.json."""

import json
import os
import sys


def main():
    out, rows = sys.argv[1], sys.argv[2:]
    directions = ("front", "back", "left", "right")
    print("| controller | " + " | ".join(directions) + " | first try | fall detected |")
    print("|---|" + "---|" * (len(directions) + 2))
    for row in rows:
        with open(os.path.join(out, row, "table.json")) as f:
            table = json.load(f)["table"]
        cells = [f"{table[d]['success']} / {table[d]['partial']} / {table[d]['failure']}" for d in directions]
        tries = sum(table[d]["tries"] for d in directions)
        first = sum(table[d]["success"] for d in directions)
        detected = sum(table[d]["fall_detected"] for d in directions)
        print(f"| {row} | " + " | ".join(cells) + f" | **{first}/{tries}** | {detected}/{tries} |")


if __name__ == "__main__":
    main()
