"""Live replay: publish a bag's messages into the ROS graph with their original timing.

Like ``ros2 bag play --clock`` on a machine with rosbag2: every message is published, still
serialized (raw CDR, no conversion), at its recorded log time scaled by ``rate``, and
``/clock`` (rosgraph_msgs/Clock) carries the bag time, so nodes started with
``use_sim_time:=true`` run on the bag's timeline::

    active-sfm-lines play run1 --topics odom lines/normals --rate 1.0
    estimator --ros-args -p use_sim_time:=true --params-file config/estimator.yaml

Publishers are reliable, volatile, depth ``depth`` (they match reliable and best-effort
subscribers); ``/clock`` is published at ``clock_rate`` Hz and before each message.
"""

import signal
import time

from ..ros.nodes.player import BagPlayer
from .bagio import BagReader

__all__ = ['play']


def play(bag, args=None, **kw):
    """Play ``bag`` in its own rclpy context until done or SIGINT/SIGTERM; return the counts.

    ``remap`` (``{bag topic: name}``) goes to the bag reader, the other ``kw`` to
    :class:`~active_sfm_lines.ros.nodes.player.BagPlayer`. Returns ``(counts, wall seconds,
    interrupted)``, ``interrupted`` the number of the signal that stopped the playing (0 if
    none). A signal before the playing started raises KeyboardInterrupt.
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    ctx = rclpy.Context()
    rclpy.init(args=args, context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    fired = []

    def interrupt(signum, frame):
        # the first signal stops the playing; later ones must not cut the cleanup short
        if not fired:
            fired.append(signum)
            raise KeyboardInterrupt(signum)
    old = {s: signal.signal(s, interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    player = None
    reader = None
    interrupted = 0
    t0 = time.perf_counter()
    try:
        reader = BagReader(bag, remap=kw.pop('remap', None))
        player = BagPlayer(reader, context=ctx, **kw)
        try:
            counts = player.run()
        except KeyboardInterrupt as exc:
            interrupted = exc.args[0] if exc.args and isinstance(exc.args[0], int) \
                else signal.SIGINT
            counts = dict(player.counts)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if player is not None:
            player.destroy_node()
        if reader is not None:
            reader.close()
        rclpy.try_shutdown(context=ctx)
    return counts, time.perf_counter() - t0, interrupted
