"""``python -m active_sfm_lines.params``: write or check config/*.yaml and docs/nodes.md."""

import argparse
import sys

from .generate import write_config, write_docs


def main(argv=None):
    """Regenerate (or ``--check``) the files named; exit status 1 if ``--check`` differs."""
    ap = argparse.ArgumentParser(prog='python -m active_sfm_lines.params', description=__doc__)
    ap.add_argument('--write-config', metavar='DIR',
                    help='write DIR/<node>.yaml for the four nodes')
    ap.add_argument('--write-docs', metavar='NODES_MD',
                    help='regenerate the parameter tables of docs/nodes.md')
    ap.add_argument('--check', action='store_true',
                    help='only compare; list the files that differ (exit status 1)')
    a = ap.parse_args(argv)
    if not (a.write_config or a.write_docs):
        ap.error('nothing to do: give --write-config DIR and/or --write-docs FILE')
    try:
        changed = []
        if a.write_config:
            changed += write_config(a.write_config, check=a.check)
        if a.write_docs:
            changed += write_docs(a.write_docs, check=a.check)
    except (OSError, ValueError) as exc:
        print(f'active_sfm_lines.params: error: {exc}', file=sys.stderr)
        return 2
    for path in changed:
        print(f'{"differs" if a.check else "written"}: {path}')
    return 1 if (a.check and changed) else 0


if __name__ == '__main__':
    sys.exit(main())
