"""Run every script matching a pattern in a folder, in turn (``make bench``).

    python tools/run_scripts.py benchmarks 'bench_*.py'

(``make experiments`` runs the experiments as make targets instead, in dependency order.)

Each script prints its own table and writes its JSON; a failing script is reported and the rest
still run. The exit status is 1 if any failed.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def main(folder: str, pattern: str) -> int:
    scripts = sorted(Path(folder).glob(pattern))
    if not scripts:
        print(f"no {pattern} in {folder}", file=sys.stderr)
        return 1
    failed = []
    for script in scripts:
        print(f"== {script}", flush=True)
        if subprocess.run([sys.executable, str(script)], check=False).returncode != 0:
            failed.append(script.name)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    sys.exit(main(sys.argv[1], sys.argv[2]))
