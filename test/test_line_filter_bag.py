"""The line filter and the batch on a bag written by record_sim and read back with bagio.

Also checks that sim.passive's in-memory streams are those record_sim writes (same command,
seed and lines), so the acceptance runs of test_line_filter.py stand for bags.
"""

import numpy as np
import pytest

from active_sfm_lines.bags.bagio import BagReader
from active_sfm_lines.bags.record import record_sim
from active_sfm_lines.core.batch import fit_bag
from active_sfm_lines.core.extrinsic import Extrinsic
from active_sfm_lines.core.geometry import line_error
from active_sfm_lines.core.line_filter import LineFilter
from active_sfm_lines.core.simulation import board_lines
from active_sfm_lines.ros import msgs
from active_sfm_lines.sim.passive import MOTIONS, passive_run

DURATION = 10.0


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('bags') / 'passive'
    record_sim(path, duration=DURATION, n_lines=3, seed=7, odom_noise=0.02,
               normal_noise=5e-4, command=MOTIONS['straight'])
    return path


def _read(path):
    odom, normals, truth = [], [], {}
    with BagReader(path) as rd:
        for topic, _, m in rd.messages(['odom', 'lines/normals', 'ground_truth/lines']):
            t = msgs.stamp_to_sec(m.header.stamp)
            if topic == 'odom':
                odom.append((t, *msgs.odom_twist(m)))
            elif topic == 'lines/normals':
                normals.append((t, *msgs.cloud_to_normals(m)))
            else:
                ids, d, h, l = msgs.cloud_to_estimates(m)   # noqa: E741
                truth[t] = (ids, d, l, h)
    return odom, normals, truth


def test_bag_streams_equal_the_passive_run(bag):
    odom, normals, _ = _read(bag)
    d, n = board_lines(1.5, 0.3)
    run = passive_run('straight', duration=DURATION, seed=7, odom_noise=0.02,
                      normal_noise=5e-4, extrinsic=Extrinsic(), lines=(d, n))
    assert len(odom) == len(run.odom_t) and len(normals) == len(run.normals)
    assert np.allclose([o[1] for o in odom], run.odom_v, atol=1e-12)
    assert np.allclose([o[2] for o in odom], run.odom_w, atol=1e-12)
    assert np.allclose([m[2] for m in normals], [m[2] for m in run.normals], atol=1e-12)


def test_filter_and_batch_on_the_bag(bag):
    odom, normals, truth = _read(bag)
    f = LineFilter(Extrinsic(), noise_h=5e-4, noise_twist=0.02)
    events = sorted([(o[0], 0, k) for k, o in enumerate(odom)]
                    + [(m[0], 1, k) for k, m in enumerate(normals)])
    for t, kind, k in events:                 # log order, odometry first at equal stamps
        if kind == 0:
            f.add_odom(*odom[k])
        else:
            out = f.add_normals(*normals[k])
    t_end = normals[-1][0]
    ids, d, l, h = truth[t_end]
    assert out['ids'].tolist() == ids.tolist()
    ef = line_error(d, l, h, out['d'], out['l'], out['h'])
    fits = fit_bag(([o[0] for o in odom], [o[1] for o in odom], [o[2] for o in odom]),
                   normals, Extrinsic())
    eb = np.array([line_error(d[k], l[k], h[k], fits[int(i)].d[-1], fits[int(i)].l[-1],
                              fits[int(i)].h[-1]) for k, i in enumerate(ids)])
    assert np.all(ef < 0.02) and np.all(eb < 0.02), (ef, eb)
    assert np.all(ef <= 3 * eb), (ef, eb)
    assert np.all(out['std_max'] < 0.05) and np.all(np.isfinite(out['info_eig']))
