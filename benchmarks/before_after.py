"""One benchmark, two checkouts, one run: the code before a change beside the code after.

    xvfb-run -a -s "-screen 0 1400x1000x24" python benchmarks/before_after.py \\
        --before ../old-checkout bench_frame.py [ARGS ...]

Runs ``benchmarks/SCRIPT`` of each checkout in turn (``--rounds`` times,
alternating, so a machine's drift falls on both), each in a fresh process
that imports that checkout's ``bodyshape_app`` (``PYTHONPATH`` and working
folder set to it), and prints their outputs labelled.  The script is each
checkout's own, so a benchmark that moved with the code still runs.
``git worktree add ../old-checkout REV`` makes a checkout of any revision.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(checkout: Path, script: str, args: list[str]) -> str:
    env = dict(os.environ, PYTHONPATH=str(checkout), OPENBLAS_NUM_THREADS="1")
    res = subprocess.run([sys.executable, str(checkout / "benchmarks" / script), *args],
                         cwd=checkout, env=env, capture_output=True, text=True)
    if res.returncode:
        return f"(failed, exit {res.returncode})\n{res.stderr[-2000:]}"
    return res.stdout


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--before", type=Path, required=True, help="the checkout to compare with")
    p.add_argument("--after", type=Path, default=ROOT, help="default: this checkout")
    p.add_argument("--rounds", type=int, default=1)
    p.add_argument("script", help="a file name in benchmarks/ (bench_frame.py, ...)")
    p.add_argument("args", nargs=argparse.REMAINDER, help="passed to the script")
    a = p.parse_args()
    for r in range(a.rounds):
        for label, checkout in (("before", a.before.resolve()), ("after", a.after.resolve())):
            print(f"== {label} ({checkout}), round {r + 1} ==")
            print(run(checkout, a.script, a.args).rstrip())


if __name__ == "__main__":
    main()
