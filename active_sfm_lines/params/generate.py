"""config/<node>.yaml and the parameter tables of docs/nodes.md, generated from the schema.

``python -m active_sfm_lines.params --write-config config/ --write-docs docs/nodes.md``
rewrites both; ``--check`` only compares (exit status 1 and the names of the files that
differ). The tests check that the committed files are the generated ones.
"""

import math
import os
import textwrap

from .schema import NODES, schema_of

WIDTH = 99

HEADER = """\
# Parameters of the {node} node: its declared defaults, with a description, range and
# read-only flag per parameter. The node started without this file behaves exactly the same;
# a file of your own needs only the keys it changes (give several with --params-file, later
# ones win, then -p NAME:=VALUE). Generated from active_sfm_lines/params/schema.py by
# `python -m active_sfm_lines.params --write-config config/`; edit the schema, not this file.
"""


def _num(x):
    """Write a number as the YAML files and docs do: 300.0, 0.034, 1e-06 -> 1.0e-06."""
    if isinstance(x, bool):
        return 'true' if x else 'false'
    if isinstance(x, int):
        return str(x)
    s = repr(float(x))
    if 'e' in s and '.' not in s.split('e')[0]:
        m, e = s.split('e')
        s = f'{m}.0e{e}'          # PyYAML reads a float only with a dot
    return s


def _short(x):
    """Write a number short, for a range or a table: 1e-06 -> 1e-6, 1000000.0 -> 1e6."""
    if isinstance(x, int) and not isinstance(x, bool):
        return str(x)
    if x == 0:
        return '0'
    if math.isfinite(x) and x == int(x) and abs(x) < 1e5:
        return str(int(x))
    s = f'{x:g}'
    return s.replace('e+0', 'e').replace('e+', 'e').replace('e-0', 'e-')


def yaml_value(p):
    """Return the default of ``p`` as YAML that rcl and PyYAML read back with its type."""
    v = p.default
    if p.kind == 'double_array':
        return '[' + ', '.join(_num(x) for x in v) + ']'
    if p.kind == 'string':
        import yaml
        s = yaml.safe_dump(v, default_style=None).strip()
        if s.endswith('...'):
            s = s[:-3].strip()
        return s if s else "''"
    return _num(v)


def constraint(p):
    """Return the range, choices or lengths of ``p`` as text ('' if none)."""
    if p.choices:
        return 'one of ' + ', '.join(map(str, p.choices))
    if p.lo is not None:
        return f'{_short(p.lo)} .. {_short(p.hi)}'
    parts = []
    if p.allowed_lengths:
        parts.append(' or '.join(map(str, p.allowed_lengths)) + ' values')
    if p.multiple:
        parts.append(f'a multiple of {p.multiple} values')
    return '; '.join(parts)


def _comment(text, indent):
    pre = ' ' * indent + '# '
    return textwrap.wrap(text, WIDTH - len(pre), initial_indent=pre, subsequent_indent=pre,
                         break_on_hyphens=False)


def config_yaml(node):
    """Return the text of config/<node>.yaml: every parameter, its default, comments."""
    lines = HEADER.format(node=node).splitlines()
    lines += [f'{node}:', '  ros__parameters:']
    for p in schema_of(node):
        tags = [t for t in (constraint(p), 'read-only' if p.read_only else '') if t]
        text = p.description + (f' [{", ".join(tags)}]' if tags else '')
        lines += _comment(text, 4)
        if p.note:
            lines += _comment(p.note, 4)
        lines.append(f'    {p.name}: {yaml_value(p)}')
    return '\n'.join(lines) + '\n'


def _doc_default(p):
    if p.doc_default is not None:
        return p.doc_default
    if p.kind == 'string':
        return f'`{p.default}`' if p.default else "'' (any)"
    return yaml_value(p)


def table(node, group=None):
    """Return the markdown table of ``node``'s parameters of ``group`` (None: the main one)."""
    rows = ['| parameter | default | range | runtime | meaning |', '|---|---|---|---|---|']
    for p in schema_of(node):
        if p.group != group:
            continue
        desc = p.description.replace('|', '\\|')
        rows.append(f'| `{p.name}` | {_doc_default(p)} | {constraint(p)} | '
                    f"{'no' if p.read_only else 'yes'} | {desc} |")
    return '\n'.join(rows)


def _marker(node, group):
    return f'<!-- params: {node}{" " + group if group else ""} (generated) -->'


END = '<!-- /params -->'


def render_docs(text):
    """Return ``text`` (docs/nodes.md) with every marked parameter table regenerated.

    A table sits between ``<!-- params: NODE [GROUP] (generated) -->`` and
    ``<!-- /params -->``; ValueError if a node's table is missing.
    """
    for node in NODES:
        groups = [None] + sorted({p.group for p in schema_of(node) if p.group})
        for g in groups:
            start = _marker(node, g)
            i = text.find(start)
            j = text.find(END, i + 1)
            if i < 0 or j < 0:
                raise ValueError(f'docs: no {start} ... {END} block')
            text = text[:i] + start + '\n' + table(node, g) + '\n' + text[j:]
    return text


def write_config(directory, check=False):
    """Write (or with ``check`` compare) config/<node>.yaml; return the paths that differ."""
    changed = []
    for node in NODES:
        path = os.path.join(directory, node + '.yaml')
        want = config_yaml(node)
        try:
            with open(path) as f:
                have = f.read()
        except FileNotFoundError:
            have = None
        if have != want:
            changed.append(path)
            if not check:
                with open(path, 'w') as f:
                    f.write(want)
    return changed


def write_docs(path, check=False):
    """Regenerate (or with ``check`` compare) the tables of docs/nodes.md; [path] if changed."""
    with open(path) as f:
        have = f.read()
    want = render_docs(have)
    if have == want:
        return []
    if not check:
        with open(path, 'w') as f:
            f.write(want)
    return [path]
