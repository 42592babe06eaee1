"""Parameter files and overrides, layered as ROS 2 layers them; unknown names refused.

A node's parameters are its schema's defaults, then each ROS 2 YAML parameter file in the
order given (the sections that apply to the node: ``/**``, ``/*``, ``<node>``,
``/<node>``, ``/**/<node>``), then the ``NAME:=VALUE`` overrides. This is what rcl does
with several ``--params-file`` and ``-p`` arguments; the offline replay does it here
(:func:`resolve`), without ROS.

Unlike rcl, a name the node does not declare is an error here, naming the closest declared
name (:func:`unknown_message`). In a wildcard section (``/**``, shared by every node of a
launch) only names that no node of the package declares are refused.
"""

import difflib
import re

import yaml

from .schema import BUILTIN, check_value, NODES, schema_of


class _Loader(yaml.SafeLoader):
    """YAML as rcl reads it: ``1e-3`` is a float (PyYAML's YAML 1.1 makes it a string)."""


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$'),
    list('-+0123456789'))


def parse_yaml(text, what):
    """Parse YAML text as rcl would (see :class:`_Loader`); ValueError in one line."""
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        raise ValueError(f'cannot parse {what}: {" ".join(str(exc).split())}') from None


def load_file(path):
    """Read a ROS 2 parameter file; ValueError (one line) if unreadable or not a mapping."""
    try:
        with open(path) as f:
            text = f.read()
    except OSError as exc:
        raise ValueError(f'cannot read parameter file {path}: {exc.strerror or exc}') from None
    doc = parse_yaml(text, f'parameter file {path}') or {}
    if not isinstance(doc, dict):
        raise ValueError(f'parameter file {path} must be a mapping of node names')
    return doc


def _wildcard(key):
    return key in ('/**', '/*')


def _applies(key, node):
    return _wildcard(key) or key in (node, '/' + node, '/**/' + node)


def sections(doc, node, path):
    """[(key, {name: value})] of the sections of ``doc`` that apply to ``node``, in order."""
    out = []
    for key, sec in doc.items():
        if not isinstance(key, str) or not _applies(key, node):
            continue
        if not isinstance(sec, dict) or not isinstance(sec.get('ros__parameters') or {}, dict):
            raise ValueError(f"parameter file {path}: section '{key}' has no ros__parameters "
                             'mapping')
        extra = set(sec) - {'ros__parameters'}
        if extra:
            raise ValueError(f"parameter file {path}: section '{key}' has "
                             f"{', '.join(sorted(map(str, extra)))} beside ros__parameters "
                             '(namespaced nodes are not supported offline)')
        out.append((key, dict(sec.get('ros__parameters') or {})))
    return out


def closest(name, names):
    """Return the name of ``names`` closest to ``name`` (difflib), or None if none is close."""
    m = difflib.get_close_matches(str(name), list(names), n=1, cutoff=0.6)
    return m[0] if m else None


def unknown_message(node, name, where=''):
    """One line: ``name`` is not a parameter of ``node``, with the closest one."""
    near = closest(name, [p.name for p in schema_of(node)])
    hint = f"; did you mean '{near}'?" if near else ''
    return f"unknown {node} parameter '{name}'{where}{hint}"


def _known_anywhere(name):
    return name in BUILTIN or any(p.name == name for s in NODES.values() for p in s)


def parse_override(item):
    """Split ``[node:]NAME:=VALUE`` (``-p`` of ros2) into (node or None, name, value).

    The value is YAML, as rcl reads it: ``300`` an integer, ``1e-3`` and ``0.5`` doubles,
    ``[0.3, 0.6]`` a list, ``true`` a bool, anything else a string.
    """
    lhs, sep, text = str(item).partition(':=')
    node, _, name = lhs.rpartition(':')
    if not sep or not name or not text.strip():
        raise ValueError(f"bad parameter override {item!r}: expected NAME:=VALUE, e.g. "
                         'alpha:=500.0')
    return node or None, name, parse_yaml(text, f'the value of {item!r}')


def split_overrides(items, nodes, default=None):
    """{node: {name: value}} of ``[node:]NAME:=VALUE`` strings, for each of ``nodes``.

    An item without a node goes to ``default`` (the first of ``nodes`` if None); a node
    that is not one of ``nodes`` is an error naming the closest. Later items win.
    """
    default = nodes[0] if default is None else default
    out = {n: {} for n in nodes}
    for item in items or ():
        target, name, value = parse_override(item)
        target = (target or default).lstrip('/')
        if target not in out:
            near = closest(target, nodes)
            hint = f"; did you mean '{near}'?" if near else ''
            raise ValueError(f"parameter override {item!r}: no node '{target}' here "
                             f"(nodes: {', '.join(nodes)}){hint}")
        out[target][name] = value
    return out


def resolve(node, files=(), overrides=None, require_section=True):
    """Return {name: value} of ``node``: schema defaults, then each file, then overrides.

    :param files: paths of ROS 2 parameter files, applied in order.
    :param overrides: {name: value}, or a list of ``NAME:=VALUE`` / ``node:NAME:=VALUE``
        strings (those for another node are skipped).
    :param require_section: a file without a section for ``node`` is an error (it was
        surely meant for another node).
    :raises ValueError: one line: unreadable file, unknown name (with the closest known
        one), wrong type, value out of range.
    """
    schema = {p.name: p for p in schema_of(node)}
    raw = {}
    for path in files or ():
        path = str(path)
        doc = load_file(path)
        secs = sections(doc, node, path)
        if require_section and not secs:
            have = ', '.join(map(str, doc)) or 'none'
            raise ValueError(f'parameter file {path} has no section for {node} '
                             f'(sections: {have})')
        for key, values in secs:
            for name, v in values.items():
                if name in schema:
                    raw[name] = (v, f' in {path}')
                elif _wildcard(key) and _known_anywhere(name):
                    continue                  # another node's parameter, in a shared section
                elif name not in BUILTIN:
                    raise ValueError(unknown_message(node, name, f" in {path} (section '{key}')"))
    if isinstance(overrides, dict):
        items = [(None, k, v) for k, v in overrides.items()]
    else:
        items = [parse_override(o) for o in overrides or ()]
    for target, name, v in items:
        if target is not None and target.lstrip('/') != node:
            continue
        if name not in schema:
            if name in BUILTIN:
                continue
            raise ValueError(unknown_message(node, name, ' (override)'))
        raw[name] = (v, ' (override)')
    out = {}
    for name, p in schema.items():
        if name in raw:
            v, where = raw[name]
            try:
                out[name] = check_value(p, v, node)
            except ValueError as exc:
                raise ValueError(f'{exc}{where}') from None
        else:
            out[name] = check_value(p, p.default, node)
    return out
