"""Run shell commands as a user would and write what they print, with command, commit, date and machine.

The README's and the docs' sample outputs (``make demo``, the rl-zoo's ``train`` and ``enjoy``) come from here::

    python benchmarks/transcript.py --title "rl-zoo: train and enjoy on PointGoal-v0" \\
        --out benchmarks/results/rl_zoo_transcript.md --cwd /tmp/zoo_run \\
        "rl_zoo3 train --algo vibmeta --env PointGoal-v0 -conf vibmeta_cpu.yml -f logs --seed 0" \\
        "rl_zoo3 enjoy --algo vibmeta --env PointGoal-v0 -f logs/ -n 60 --no-render"

Each command runs in ``--cwd`` (made if absent) through ``bash -c`` with this interpreter's ``bin/`` first on
``PATH``; the transcript keeps the last ``--tail`` lines of its output (stdout and stderr as they interleave) and
every line that matches ``--keep`` (by default the meta-tests' lines), its exit status and wall time. A command
that fails stops the rest and is written too.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # benchmarks/
import common
from table3_record import run_metadata


def run(command: str, cwd: Path) -> tuple[int, float, list[str]]:
    """(exit status, wall seconds, output lines) of one shell command."""
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    start = time.time()
    proc = subprocess.run(
        ["bash", "-c", command], cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    return proc.returncode, time.time() - start, proc.stdout.splitlines()


def excerpt(lines: list[str], keep: re.Pattern[str], tail: int) -> list[str]:
    """The lines matching ``keep`` before the last ``tail`` lines, "..." where lines were left out, then the tail."""
    head, last = lines[:-tail] if tail else lines, lines[-tail:] if tail else []
    kept = [line for line in head if keep.search(line)]
    left_out = len(head) - len(kept)
    return kept + ([f"... ({left_out} lines left out)"] if left_out else []) + last


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("commands", nargs="+", help="shell commands, run in order")
    parser.add_argument("--title", required=True)
    parser.add_argument("--out", type=Path, required=True, help="the markdown transcript to write")
    parser.add_argument("--cwd", type=Path, default=common.REPO, help="folder the commands run in")
    parser.add_argument("--tail", type=int, default=25, help="output lines kept from each command's end")
    parser.add_argument("--keep", default=r"Meta-eval|New best", help="regex of the lines kept before the tail")
    parser.add_argument("--note", default="", help="a line on the conditions (e.g. other jobs on the machine)")
    args = parser.parse_args(argv)
    args.cwd.mkdir(parents=True, exist_ok=True)
    meta = run_metadata("python benchmarks/transcript.py " + shlex.join(sys.argv[1:] if argv is None else argv))
    out = [f"# {args.title}", "", f"- Commit: {meta['commit']}", f"- Date: {meta['date']}"]
    out += [f"- Machine: {meta['machine']}; load average at the start {meta['load_average_1_5_15_min']}"]
    out += [f"- Made by: `{meta['command']}`"] + ([f"- {args.note}"] if args.note else [])
    for command in args.commands:
        status, wall, lines = run(command, args.cwd)
        out += ["", f"## `{command}`", "", f"Exit status {status}, {wall:.0f} s wall.", "", "```"]
        out += [*excerpt(lines, re.compile(args.keep), args.tail), "```"]
        print(f"{command}: exit {status}, {wall:.0f} s")
        if status:
            break
    args.out.write_text("\n".join(out) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
