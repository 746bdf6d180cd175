"""Write the attitude-response data file the imitation's inner loop is checked against (tests/data).

Input: a flight log (our MCAP) of `flightops fly --control nlhinf` against a PX4 vehicle, and the
vehicle's true attitude sampled during that flight (an ``.npz`` with ``wall`` (s since the epoch) and
``quaternion`` (N, 4) w, x, y, z, world ENU / body FLU), as the real-firmware tests sample it from
`flightops sim px4 --firmware`. Output: a gzipped CSV on a 100 Hz grid over ``--seconds`` of the
mission: the outer loop's attitude and thrust commands (held, as the vehicle receives them) and the
true roll, pitch and yaw.

    python tools/px4_attitude_response_data.py LOG.mcap TRUTH.npz -o tests/data/px4_attitude_response.csv.gz
"""

from __future__ import annotations

import argparse
import gzip
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flightops.flightlog import read_log  # noqa: E402
from flightops.vehicle.dynamics import euler_from_quaternion  # noqa: E402

COLUMNS = ("t", "roll_cmd", "pitch_cmd", "yaw_cmd", "thrust_cmd_n", "roll", "pitch", "yaw")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log")
    parser.add_argument("truth")
    parser.add_argument("-o", "--output", required=True)
    parser.add_argument("--skip", type=float, default=20.0, help="seconds of the mission left out at its start")
    parser.add_argument("--seconds", type=float, default=40.0)
    args = parser.parse_args(argv)
    log = read_log(args.log)
    truth = np.load(args.truth)
    modes = list(log.mode.mode)
    start = float(log.mode.t[modes.index("MISSION")]) + args.skip
    command = log.command
    wall = command.log_time_ns.astype(float) * 1e-9
    inside = (command.t >= start) & (command.t < start + args.seconds)
    grid = np.arange(wall[inside][0], wall[inside][-1], 0.01)
    held = np.searchsorted(wall, grid, side="right") - 1  # the newest command at each instant
    angles = euler_from_quaternion(np.asarray(truth["quaternion"], dtype=float))
    true = np.column_stack([np.interp(grid, truth["wall"], np.unwrap(angles[:, k])) for k in range(3)])
    table = np.column_stack([grid - grid[0], command.roll[held], command.pitch[held], command.yaw[held],
                             command.thrust[held], true])
    with gzip.open(args.output, "wt") as out:
        out.write(",".join(COLUMNS) + "\n")
        np.savetxt(out, table, delimiter=",", fmt="%.6f")
    print(f"wrote {args.output}: {len(table)} rows over {grid[-1] - grid[0]:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
