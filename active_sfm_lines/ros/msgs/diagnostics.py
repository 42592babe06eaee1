"""diagnostic_msgs statuses: one per line, a summary, values formatted for humans."""


from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np

from .checks import _check_header


def _level_byte(level):
    if isinstance(level, (bytes, bytearray)):
        if len(level) != 1:
            raise ValueError(f'diagnostic level must be a single byte, got {level!r}')
        value = level[0]
    elif isinstance(level, (int, np.integer)) and not isinstance(level, (bool, np.bool_)):
        value = int(level)
    else:
        raise ValueError(f'diagnostic level must be an int or 1-byte bytes, got {level!r}')
    if value not in (0, 1, 2, 3):
        raise ValueError(f'diagnostic level must be OK/WARN/ERROR/STALE (0..3), got {value}')
    return bytes([value])


def _format_value(value):
    """Format a diagnostic value: floats with '%.6g', sequences element-wise."""
    if isinstance(value, str):
        return value
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return '%.6g' % float(value)
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_format_value(v) for v in value) + ']'
    return str(value)


def diagnostic_status(name, level, message, values=None, hardware_id=''):
    """Build a diagnostic_msgs/DiagnosticStatus.

    :param level: ``DiagnosticStatus.OK/WARN/ERROR/STALE`` (1-byte bytes) or int 0..3.
    :param values: dict whose keys become KeyValue keys (``str(key)``) and values are
        formatted as strings: floats with ``'%.6g'``, ints/bools/str as is, lists, tuples
        and arrays element-wise as ``'[a, b]'``. Non-finite floats print as nan/inf.
    :raises ValueError: on an invalid level.
    """
    kv = [KeyValue(key=str(k), value=_format_value(v)) for k, v in (values or {}).items()]
    return DiagnosticStatus(level=_level_byte(level), name=str(name), message=str(message),
                            hardware_id=str(hardware_id), values=kv)


def status_array(header, name, hardware_id, per_line, level=None, message='', values=None):
    """Build a DiagnosticArray: one summary status followed by one status per line.

    The summary status is named ``name`` and carries ``num_lines`` plus ``values``. Each
    entry of ``per_line`` is a dict; the reserved keys ``'level'`` (default OK) and
    ``'message'`` (default '') set that status' level and message, all other keys become
    values. The per-line status is named ``'<name>/line_<id>'`` when the entry has an
    ``'id'`` key, else ``'<name>/line#<index>'``.

    :param level: summary level; ``None`` means the maximum of the per-line levels (OK if
        there are none).
    :raises ValueError: on invalid levels or a header that is not a std_msgs/Header.
    """
    _check_header(header)
    statuses = []
    for i, entry in enumerate(per_line):
        entry = dict(entry)
        lvl = entry.pop('level', DiagnosticStatus.OK)
        msg = entry.pop('message', '')
        label = f'line_{entry["id"]}' if 'id' in entry else f'line#{i}'
        statuses.append(diagnostic_status(f'{name}/{label}', lvl, msg, entry, hardware_id))
    if level is None:
        level = max((s.level[0] for s in statuses), default=0)
    summary_values = {'num_lines': len(statuses)}
    summary_values.update(values or {})
    summary = diagnostic_status(name, level, message, summary_values, hardware_id)
    return DiagnosticArray(header=header, status=[summary] + statuses)
