"""Write campaign.mat, a made-up measurement file with the structure a campaign publishes, from
fgslam's simulation of mosaic-room-2d (so that `fgslam run` on the import can be checked):

    python docs/import-example/make_campaign.py campaign.mat
"""

import sys

import numpy as np
import scipy.io

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate


def compass_deg(ccw_rad):
    """Counter-clockwise from x [rad] to clockwise from north [deg] (x east, y north)."""
    return np.degrees(np.pi / 2 - ccw_rad) % 360.0


data, truth = simulate(load_scenario("mosaic-room-2d"), progress=False)
p, k_total, bs = data.paths, data.num_snapshots, data.anchors[0]
yaw = truth.trajectory.yaw_rad
paths, power = np.empty((1, k_total), dtype=object), np.empty((1, k_total), dtype=object)
for k in range(k_total):
    r = data.rows_of(k)
    range_m = (p.toa_s[r] + 2.5e-9) * SPEED_OF_LIGHT_M_S  # the system's constant delay
    aod = compass_deg(p.aod_az_rad[r] + bs.ypr_rad[0])  # the anchor's frame to the world's
    aoa = compass_deg(p.aoa_az_rad[r] + yaw[k])  # the receiver's frame to the world's
    paths[0, k] = np.column_stack([range_m, aod, aoa])
    power[0, k] = p.power_dbm[r].reshape(-1, 1)
scipy.io.savemat(
    sys.argv[1] if len(sys.argv) > 1 else "campaign.mat",
    {
        "pos": truth.trajectory.positions_m,
        "heading": compass_deg(yaw).reshape(-1, 1),
        "t": data.times_s.reshape(-1, 1),
        "paths": paths,
        "power": power,
        "bs_pos": bs.position_m.reshape(1, 2),
        "bs_yaw_deg": compass_deg(bs.ypr_rad[0]),
    },
)
