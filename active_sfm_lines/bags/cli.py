"""The ``replay``, ``play`` and ``record`` subcommands of ``active-sfm-lines``.

Wired into cli.py with::

    from .bags import cli as bag_cli
    bag_cli.register(sub)

Each subcommand accepts ``--json PATH``. Errors in the input (missing topic, unreadable
bag, existing output, bad option, unwritable output path) are printed as one line and exit
with status 2 (cli.main turns the ValueError into that), the arguments and output paths
checked before any work starts (the ``check_*`` functions). Ctrl-C ends ``replay`` with
status 130 and no output left behind; it ends ``record`` and ``play`` as their normal stop
(the bag is finished, the --json summary written), with one line saying so and status
128 + the signal (130 for SIGINT). ``bag repair`` recovers a recording whose recorder was
killed (:mod:`.repair`).
"""

import os
import sys
import time

from .. import guards
from ..guards import UsageError

__all__ = ['register', 'cmd_replay', 'cmd_play', 'cmd_record', 'cmd_repair',
           'check_bag_output']


def _write_json(a, obj):
    from ..core.metrics import write_json
    if a.json:
        write_json(a.json, obj)
        a.written.append(a.json)


def _check_json(a):
    if a.json:
        guards.writable_file(a.json, '--json')


def check_bag_output(path, overwrite, what):
    """Check a bag can be written at ``path``: no bag there (unless overwrite), writable."""
    from .bagio import BagWriter
    BagWriter(path, overwrite=overwrite)       # BagExistsError now, not after the work
    guards.writable_dir(os.path.dirname(os.path.abspath(path)), what)


def _check_bag_input(path):
    """Check the input bag exists; send a crashed recording to ``bag repair``."""
    from .bagio import BagError, partial_hint
    hint = partial_hint(path)
    if hint or not os.path.exists(path):
        raise BagError(f'cannot read bag {path}: '
                       + ('no such file or directory' + (f'; {hint}' if hint else '')
                          if not os.path.exists(path) else hint))


def _remaps(items):
    out = {}
    for item in items or ():
        src, sep, dst = item.partition(':=')
        if not sep or not src or not dst:
            raise ValueError(f"bad --remap {item!r}: expected FROM:=TO, e.g. /robot/odom:=odom")
        out[src] = dst
    return out


def _replay_output(a):
    return a.output or os.path.join('out', 'replay', os.path.basename(
        os.path.normpath(a.bag)) or 'bag')


def check_replay(a):
    """replay: the bag, the output directory, --json, the tracker's line count."""
    from .. import params as schema
    _check_bag_input(a.bag)
    if a.tracker_lines is not None:
        guards.integer('--tracker-lines', a.tracker_lines,
                       *map(int, schema.ranges(schema.TRACKER)['n_lines']))
    out = _replay_output(a)
    from .outputs import check_output
    from pathlib import Path
    check_output(Path(os.path.abspath(out)), a.overwrite)
    guards.writable_dir(os.path.dirname(os.path.abspath(out)), '--output')
    _check_json(a)


def cmd_replay(a):
    """Offline replay of a bag through the estimator (no DDS)."""
    from .replay import replay
    progress = sys.stderr.isatty() if a.progress is None else a.progress
    out = _replay_output(a)
    topics = {}
    for role in ('odom', 'normals', 'image', 'camera_info', 'truth'):
        v = getattr(a, f'{role}_topic')
        if v:
            topics[role] = v
    t0 = time.time_ns()
    try:
        s = replay(a.bag, out, params_files=a.params_file or (), overwrite=a.overwrite,
                   remap=_remaps(a.remap), topics=topics, input_kind=a.input,
                   tracker_params_files=a.tracker_params_file or (),
                   tracker_overrides=({'n_lines': a.tracker_lines} if a.tracker_lines else None),
                   overrides=a.param, method=a.method, compare=a.compare, loss=a.loss,
                   loss_scale=a.loss_scale,
                   figures=not a.no_figures, overlays=a.overlays,
                   storage=a.storage, progress=progress)
    except KeyboardInterrupt as exc:
        try:      # interrupted once the output was in place (the install is not cut short)
            done = os.stat(os.path.join(out, 'summary.json')).st_mtime_ns >= t0 - 10 ** 7
        except OSError:
            done = False
        print(('\n' if progress else '') + 'active-sfm-lines replay: interrupted; '
              + (f'wrote {os.path.abspath(out)}, nothing else' if done else
                 'no output written'), file=sys.stderr)
        return 128 + guards.signal_of(exc)
    a.written.append(s['output'])
    print(s.pop('table'))
    if 'compare' in s:
        print('\ncompare (observer, filter, batch):\n')
        print(s['compare'].pop('table'))
    for ln in s['lines']:
        c = ln['convergence_time']
        if ln['error'] is not None:
            print(f"line {ln['id']}: final error {ln['error']:.3g}, convergence time "
                  f"{'not converged' if c is None else f'{c:.3f} s'}")
    dropped = {k: v for k, v in s['dropped'].items() if v}
    if dropped:
        print(f'dropped: {dropped} ({s["drop_reasons"]})', file=sys.stderr)
    print(f"replayed {s['bag_duration']:.2f} s of bag in {s['replay_wall_time']:.2f} s "
          f"({s['speed']:.0f}x real time); output: {s['output']}")
    _write_json(a, s)
    return 0


#: ``play --clock-rate`` upper bound (Hz): each /clock message costs tens of microseconds
MAX_CLOCK_RATE = 1000.0


def check_play(a):
    """play: rate, clock rate, delay, topics, the bag, --json."""
    if a.topics and a.exclude:
        raise UsageError('--topics and --exclude are exclusive')
    guards.number('--rate', a.rate, 1e-3, 1e3)
    guards.number('--clock-rate', a.clock_rate, 0.0, MAX_CLOCK_RATE, lo_open=True)
    guards.number('--delay', a.delay, 0.0, 3600.0)
    _remaps(a.remap)
    _check_bag_input(a.bag)
    _check_json(a)


def cmd_play(a):
    """Publish a bag into the ROS graph with its timing and /clock."""
    from .play import play
    counts, wall, interrupted = play(
        a.bag, topics=a.topics or None, exclude=a.exclude or (), remap=_remaps(a.remap),
        rate=a.rate, clock=not a.no_clock, clock_rate=a.clock_rate, delay=a.delay)
    text = (f"published {sum(counts.values())} messages in {wall:.2f} s: "
            + ', '.join(f'{k} {v}' for k, v in counts.items()))
    _write_json(a, {'bag': os.path.abspath(a.bag), 'messages': counts, 'wall_time': wall,
                    'rate': a.rate, 'interrupted': bool(interrupted)})
    if interrupted:
        print(f'active-sfm-lines play: interrupted; {text}'
              + (f'; summary {a.json}' if a.json else ''), file=sys.stderr)
        return 128 + interrupted
    print(text)
    return 0


def check_record(a):
    """record: duration, topics, the output bag, --json."""
    from ..ros.msgtypes import message_class
    from .record import parse_topics
    if a.duration is not None:
        guards.number('--duration', a.duration, 0.0, lo_open=True)
    for t in parse_topics(a.topics).values():
        if t:
            message_class(t)        # spelled pkg/msg/Name and importable
    check_bag_output(a.output, a.overwrite, '--output')
    _check_json(a)


def cmd_record(a):
    """Record topics of the ROS graph into a bag."""
    from .record import DEFAULT_TOPICS, parse_topics, record
    topics = parse_topics(a.topics) if a.topics else {t: None for t in DEFAULT_TOPICS}
    counts = record(a.output, topics, storage=a.storage, duration=a.duration,
                    overwrite=a.overwrite)
    a.written.append(os.path.abspath(a.output))
    text = (f'recorded {sum(counts.values())} messages into {a.output}: '
            + ', '.join(f'{k} {v}' for k, v in counts.items()))
    _write_json(a, {'bag': os.path.abspath(a.output), 'storage': a.storage,
                    'messages': dict(counts), 'signal': counts.signum})
    if counts.signum is not None:
        print(f'active-sfm-lines record: interrupted; {text} (bag complete)'
              + (f'; summary {a.json}' if a.json else ''), file=sys.stderr)
        return 128 + counts.signum
    print(text)
    return 0


def check_repair(a):
    """Check ``bag repair``: the recording, the output bag, --json."""
    from .repair import find_recording
    _, _, out = find_recording(a.path)
    check_bag_output(a.output or out, a.overwrite, '--output')
    _check_json(a)


def cmd_repair(a):
    """Recover a recording whose recorder was killed into a readable bag."""
    from .repair import format_report, repair
    rep = repair(a.path, a.output, overwrite=a.overwrite)
    a.written.append(rep['output'])
    print(format_report(rep))
    _write_json(a, rep)
    return 0


def register(sub):
    """Add the replay, play and record subcommands to an argparse subparsers object."""
    p = sub.add_parser('replay', help='offline replay of a bag through the estimator (no DDS)')
    p.add_argument('bag', help='rosbag2 bag (directory, or .mcap / .db3 file)')
    p.add_argument('--output', '-o', help='output directory (default out/replay/<bag name>)')
    p.add_argument('--overwrite', action='store_true', help='replace an existing output')
    p.add_argument('--params-file', action='append', metavar='FILE',
                   help='estimator parameters (ROS 2 YAML), layered on the node\'s defaults '
                        '(= config/estimator.yaml) like ros2 --params-file: repeatable, later '
                        'files win; an unknown name is an error')
    p.add_argument('-p', '--param', action='append', metavar='NAME:=VALUE',
                   help='estimator parameter override after the files, like ros2 -p '
                        '(repeatable; line_tracker:NAME:=VALUE for the tracker of image bags)')
    p.add_argument('--method', choices=('observer', 'filter', 'batch'), default=None,
                   help="estimates written: the node's observer or filter (sets the estimator "
                        "parameter method), or 'batch': all of the bag's data fitted at once "
                        '(default: the parameter method, observer)')
    p.add_argument('--compare', action='store_true',
                   help='run observer, filter and batch on the bag: one table per line (final '
                        'error and convergence time with ground truth, otherwise their '
                        'disagreement) and compare.png, error over time of all three')
    p.add_argument('--loss', choices=('l2', 'huber', 'cauchy'), default='l2',
                   help='batch: robust loss (l2)')
    p.add_argument('--loss-scale', type=float, default=3.0,
                   help='batch: scale of the robust loss in units of noise_h (3.0)')
    p.add_argument('--input', choices=('auto', 'normals', 'images'), default='auto',
                   help='lines/normals, or camera images through the tracker (auto: normals '
                        'if the bag has them)')
    p.add_argument('--remap', action='append', metavar='FROM:=TO',
                   help='rename a bag topic, e.g. /robot/odom:=odom (repeatable)')
    for role, default in (('odom', 'odom'), ('normals', 'lines/normals'),
                          ('image', 'camera/image_raw'), ('camera-info', 'camera/camera_info'),
                          ('truth', 'ground_truth/lines')):
        p.add_argument(f'--{role}-topic', metavar='NAME', help=f'topic name ({default})')
    p.add_argument('--tracker-params-file', action='append', metavar='FILE',
                   help='image bags: line_tracker parameters (ROS 2 YAML), layered on its '
                        'defaults (= config/line_tracker.yaml); repeatable')
    p.add_argument('--tracker-lines', type=int, default=None,
                   help='image bags: lines the tracker initialises (overrides n_lines)')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                   help='storage of the estimates bag (mcap)')
    p.add_argument('--no-figures', action='store_true', help='skip the PNG figures')
    p.add_argument('--overlays', metavar='DIR',
                   help='image bags: write an overlay PNG per image here (sites by state, '
                        'segments, ids, good-site ratios)')
    g = p.add_mutually_exclusive_group()
    g.add_argument('--progress', dest='progress', action='store_true', default=None,
                   help='progress bar on stderr (default: when stderr is a terminal)')
    g.add_argument('--no-progress', dest='progress', action='store_false')
    p.add_argument('--json', metavar='PATH', help='write a JSON summary here')
    p.set_defaults(func=cmd_replay, check=check_replay)

    p = sub.add_parser('play', help='publish a bag into the ROS graph (timing, /clock)')
    p.add_argument('bag', help='rosbag2 bag')
    p.add_argument('--rate', '-r', type=float, default=1.0, help='time scale (1.0)')
    p.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics')
    p.add_argument('--exclude', nargs='+', metavar='TOPIC', help='do not play these topics')
    p.add_argument('--remap', action='append', metavar='FROM:=TO',
                   help='publish a bag topic under another name (repeatable)')
    p.add_argument('--no-clock', action='store_true', help='do not publish /clock')
    p.add_argument('--clock-rate', type=float, default=100.0, help='/clock rate, Hz (100)')
    p.add_argument('--delay', type=float, default=0.5,
                   help='wait this long (s) after creating the publishers (0.5)')
    p.add_argument('--json', metavar='PATH', help='write a JSON summary here')
    p.set_defaults(func=cmd_play, check=check_play)

    p = sub.add_parser('record', help='record topics into a bag (MCAP or sqlite3)')
    p.add_argument('topics', nargs='*', metavar='TOPIC[:TYPE]',
                   help='topics, optionally with their type pkg/msg/Name (default: the '
                        'package interface topics, types discovered)')
    p.add_argument('--output', '-o', required=True, help='bag directory to create')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                   help='storage plugin (mcap)')
    p.add_argument('--duration', type=float, help='stop after this many seconds (Ctrl-C)')
    p.add_argument('--overwrite', action='store_true', help='replace an existing bag')
    p.add_argument('--json', metavar='PATH', help='write a JSON summary here')
    p.set_defaults(func=cmd_record, check=check_record)

    p = sub.add_parser('bag', help='bag tools: repair a recording whose recorder was killed')
    bag_sub = p.add_subparsers(dest='bag_cmd', required=True, metavar='TOOL')
    p = bag_sub.add_parser(
        'repair', help='recover a crashed recording (.partial directory) into a bag',
        description='Turn a recording whose recorder was killed (the hidden '
                    '.<name>.<random>.partial directory it leaves, or the .mcap/.db3 file in '
                    'it) into a readable rosbag2 bag next to it, and report what was '
                    'recovered and what was lost.')
    p.add_argument('path', help='the .partial directory, the bag directory in it, or the '
                                '.mcap / .db3 file')
    p.add_argument('--output', '-o', help='repaired bag (default: the name the recording '
                                          'was to have, next to the .partial directory)')
    p.add_argument('--overwrite', action='store_true', help='replace an existing bag')
    p.add_argument('--json', metavar='PATH', help='write the report as JSON here')
    p.set_defaults(func=cmd_repair, check=check_repair, cmd='bag repair')
