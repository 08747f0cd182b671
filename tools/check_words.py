"""Words of how the project was made, not of what it does, in the files users read: the README, docs/, the
package, the tests, config/ and launch/. Users have no tracker, no sessions and no seed code to look up.

    python tools/check_words.py [FILE ...]     (default: every tracked file of those folders; exit 1 on a hit)
"""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHECKED = ('README.md', 'docs/', 'particle_sim/', 'test/', 'config/', 'launch/', 'tools/')
PROCESS_WORDS = re.compile(r"\bthe seed's\b|\bthe seed\b(?! key| value|=)|\bsessions?\b|\bissue \d+|\bissue #\d+|"
                           r"\bprevious release\b|\bnot tried here\b|\bover two rounds\b", re.IGNORECASE)


def tracked() -> list[Path]:
    """The tracked text files of CHECKED (this file excepted: it names the words)."""
    names = subprocess.run(['git', 'ls-files', *CHECKED], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    return [ROOT / name for name in names if not name.endswith(('.png', '.gif', '.mp4')) and
            ROOT / name != Path(__file__).resolve()]


def hits(paths: list[Path]) -> list[str]:
    """'path:line: text' for every line with a process word."""
    found = []
    for path in paths:
        for number, line in enumerate(path.read_text(errors='replace').splitlines(), 1):
            if PROCESS_WORDS.search(line):
                shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
                found.append(f'{shown}:{number}: {line.strip()}')
    return found


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    found = hits([Path(a).resolve() for a in args] if args else tracked())
    for line in found:
        print(line)
    return 1 if found else 0


if __name__ == '__main__':
    sys.exit(main())
