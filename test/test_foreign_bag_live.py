"""A foreign bag (test/foreign_bag.py) played over DDS into the estimator node: as the replay.

The bag the package did not write, with faults (random signs of h, clutter, lost messages,
missing lines) and the camera off the default mount (``camera_xyz`` / ``camera_rpy`` given as
node parameters), is played on simulated time (:meth:`BagPlayer.run_stepped`: every message
handled before the next, whatever the load) into an :class:`EstimatorNode` with
``use_sim_time``; its estimates must be those of the offline replay of the same bag
(``replay_bag``), stamp for stamp, with either method.
"""

import numpy as np
import pytest

import foreign_bag as fb

rclpy = pytest.importorskip('rclpy')
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

from active_sfm_lines.bags.bagio import BagReader  # noqa: E402
from active_sfm_lines.bags.replay import estimator_params, replay_bag  # noqa: E402
from active_sfm_lines.ros import msgs  # noqa: E402
from active_sfm_lines.ros.loop import config_file  # noqa: E402
from active_sfm_lines.ros.nodes.estimator import EstimatorNode  # noqa: E402
from active_sfm_lines.ros.nodes.player import BagPlayer  # noqa: E402
from active_sfm_lines.ros.stepping import isolated_context, Stepper  # noqa: E402

R_BC, _ = fb.camera_in_base()
XYZ, RPY = list(fb.CAMERA_XYZ), list(fb.rpy_of(R_BC))


def play_into_node(bag, method):
    """Play odom + normals into a fresh estimator node on /clock; {stamp: (ids, d, h, l)}."""
    ctx = isolated_context(['--ros-args', '--params-file', config_file('estimator')])
    got = {}
    try:
        est = EstimatorNode(context=ctx, parameter_overrides=[
            Parameter('use_sim_time', value=True), Parameter('camera_xyz', value=XYZ),
            Parameter('camera_rpy', value=RPY), Parameter('method', value=method)])
        col = rclpy.create_node('collector', context=ctx)
        col.create_subscription(PointCloud2, 'lines/estimates', lambda m: got.__setitem__(
            msgs.stamp_to_sec(m.header.stamp), msgs.cloud_to_estimates(m)), 10)
        reader = BagReader(str(bag))
        player = BagPlayer(reader, topics=['odom', 'lines/normals'], context=ctx, clock=False)
        stepper = Stepper(ctx, [est, col, player], t0=1.0)
        played = player.run_stepped(stepper)
        dropped = est.dropped
        stepper.shutdown()
        for n in (player, est, col):
            n.destroy_node()
        reader.close()
    finally:
        rclpy.try_shutdown(context=ctx)
    return got, played, dropped


@pytest.mark.parametrize('method', ['observer', 'filter'])
def test_played_foreign_bag_gives_the_replays_estimates(tmp_path, method):
    bag = tmp_path / 'bag'
    fb.write_foreign_bag(str(bag), seed=3, duration=6.0, faults=fb.FAULTS)
    params = estimator_params('', {'camera_xyz': XYZ, 'camera_rpy': RPY, 'method': method})
    res = replay_bag(str(bag), params)
    off = {t: (x['ids'], x['d'], x['h'], x['l']) for _, _, t, x in res.est}
    live, played, dropped = play_into_node(bag, method)
    with BagReader(str(bag)) as rd:
        n_normals = sum(1 for _ in rd.messages(['lines/normals']))
    assert played['lines/normals'] == n_normals and dropped == 0
    assert sorted(live) == sorted(off) and len(live) == n_normals
    ids = {int(i) for x in live.values() for i in x[0]}
    assert set(fb.IDS) <= ids and any(i >= 1000 for i in ids)    # real lines and phantoms
    diff = max(np.abs(np.asarray(live[t][k], float) - np.asarray(off[t][k], float)).max()
               for t in live for k in range(4) if len(live[t][0]))
    assert diff < 1e-9, diff
