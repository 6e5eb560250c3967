"""benchmarks/transcript.py: the results file behind a sample output shows what each command printed, its exit
status, and the command, commit, date and machine."""

from __future__ import annotations

import re

from tests.benchmark_import import benchmark_module


def test_excerpt_keeps_matching_lines_then_the_tail_and_counts_what_it_left_out():
    transcript = benchmark_module("transcript")
    lines = ["a", "Meta-eval 1", "b", "c", "Meta-eval 2", "d", "e"]
    assert transcript.excerpt(lines, re.compile("Meta-eval"), tail=2) == [
        "Meta-eval 1",
        "Meta-eval 2",
        "... (3 lines left out)",
        "d",
        "e",
    ]
    assert transcript.excerpt(lines[:2], re.compile("Meta-eval"), tail=5) == lines[:2]


def test_transcript_runs_the_commands_in_order_in_cwd_and_stops_at_the_first_that_fails(tmp_path):
    transcript = benchmark_module("transcript")
    out = tmp_path / "t.md"
    commands = ["pwd; echo Meta-eval one", "echo to stderr >&2; exit 3", "echo never"]
    transcript.main(["--title", "T", "--out", str(out), "--cwd", str(tmp_path / "run"), "--tail", "5", *commands])
    text = out.read_text()
    assert text.startswith("# T\n") and "- Commit: " in text and "- Machine: " in text and "- Date: " in text
    assert f"{tmp_path / 'run'}\nMeta-eval one" in text  # ran in --cwd, made for it
    assert "Exit status 3" in text and "to stderr" in text  # stderr interleaved, the status recorded
    assert "echo never" in text.split("## ")[0] and "## `echo never`" not in text  # named in the command, not run
