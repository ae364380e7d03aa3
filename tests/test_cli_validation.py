"""Up-front validation of ``vista-mani eval``: every bad argument is refused before anything runs,
with exit status 2 and one line on stderr naming the argument and the value (never a traceback),
and nothing is written. Runs the CLI in-process on the fake corridor env (``fake_nav``); the
issue's own example once as a subprocess."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from vista_mani.cli import main

OUT = "@OUT"
"""Placeholder for the test's run directory in a case's arguments."""

# (extra arguments, text the one-line error must contain)
BAD = [
    (["--env", "Bogus-v1"], "--env 'Bogus-v1': unknown environment"),
    (["--env", "no_such_module_h2:Env-v0"], "cannot import module 'no_such_module_h2'"),
    (["--split", "nosuchsplit"], "--split 'nosuchsplit'"),
    (["--agent", "nope"], "unknown policy 'nope'"),
    (["--agent", "no_such_module_h2:Policy"], "cannot import module 'no_such_module_h2'"),
    (["--agent-opt", "include_stop"], "--agent-opt 'include_stop': expected key=value"),
    (["--agent-opt", "speed=3"], "no option 'speed' (value '3')"),
    (["--agent-opt", "include_stop=maybe"], "include_stop='maybe'"),
    (["--agent", "cow", "--agent-opt", "localizer=nope"], "localizer: unknown 'nope'"),
    (["--agent", "cow", "--agent-opt", "explore_horizon=45"], "explore_horizon=45"),
    (["--agent", "cow", "--agent-opt", "stop_distance=1.5"], "stop_distance"),
    (["--preset", "habitat"], "preset 'habitat'"),
    (["--episodes", "0"], "argument --episodes: expected a positive integer, got 0"),
    (["--episodes", "many"], "argument --episodes: expected a positive integer, got 'many'"),
    (["--episode-ids", "nope"], "--episode-ids: ['nope'] not in split"),
    (["--workers", "-1"], "argument --workers: expected an integer >= 0, got -1"),
    (["--width", "0"], "argument --width"),
    (["--seed", "x"], "argument --seed: invalid int value: 'x'"),
    (["--out", "/proc/vista-h2-x"], "--out /proc/vista-h2-x: cannot create the run directory"),
    (["--out", "@FILE"], "exists and is not a directory"),
    (["--shard", "2/2"], "argument --shard: expected I/N with 0 <= I < N, got '2/2'"),
    (["--shard", "x"], "argument --shard: expected I/N such as 0/4, got 'x'"),
    (["--shard", "1/0"], "argument --shard: expected I/N with 0 <= I < N, got '1/0'"),
    (["--shard", "3/4", "--episodes", "3"], "--shard 3/4: no episodes"),
    (["--episode-timeout", "0"], "argument --episode-timeout: expected a finite number > 0"),
    (["--episode-timeout", "-5"], "argument --episode-timeout"),
    (["--episode-timeout", "nan"], "argument --episode-timeout: expected a finite number > 0"),
    (["--max-worker-rss", "0"], "argument --max-worker-rss: expected a finite number > 0"),
    (["--max-worker-rss", "lots"], "argument --max-worker-rss: expected a number > 0, got 'lots'"),
    (["--backend", "spark"], "argument --backend: invalid choice: 'spark'"),
    (["--backend", "ray", "--workers", "0"], "--workers must be >= 1 with --backend ray, got 0"),
    (["--ray-address", "10.0.0.1:6379"], "--ray-address '10.0.0.1:6379' needs --backend ray"),
    (["--batch-size", "0"], "argument --batch-size: expected a positive integer, got 0"),
    (["--batch-size", "two"], "argument --batch-size: expected a positive integer, got 'two'"),
    (
        ["--backend", "ray", "--workers", "1", "--batch-size", "2"],
        "--batch-size 2: the ray backend",
    ),
    (
        ["--episodes-file", "/nonexistent/h2.jsonl"],
        "--episodes-file /nonexistent/h2.jsonl: no such",
    ),
    (["--retry-errors"], "--retry-errors only applies with --resume"),
    (["--force"], "--force only applies with --resume"),
    (["--dataset-root", "/nonexistent-h2-root"], "--dataset-root /nonexistent-h2-root: no such"),
    (["--no-such-flag"], "unrecognized arguments: --no-such-flag"),
]


@pytest.mark.parametrize("extra, needle", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_eval_argument_is_one_line_exit_2(tmp_path, capsys, fake_nav, extra, needle):
    root = tmp_path / "data"
    fake_nav.write_split(root)
    out = tmp_path / "run"
    afile = tmp_path / "a-file"
    afile.write_text("x")
    extra = [str(afile) if a == "@FILE" else a for a in extra]
    argv = [
        *["eval", "--env", fake_nav.ENV_ID, "--agent", "random", "--workers", "0"],
        *["--out", str(out), "--dataset-root", str(root), "--no-progress", *extra],
    ]
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse's own errors
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    assert err.strip("\n").count("\n") == 0, err
    assert needle in err, err
    assert not out.exists()


def test_issue_example_refused_in_a_subprocess(tmp_path):
    """The reported case end to end: exit 2 and one line, not a traceback with exit 1."""
    env = {**os.environ, "LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "vista_mani.cli", "eval", "--env", "Bogus-v1", "--out", str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.count("\n") == 1 and "--env 'Bogus-v1'" in p.stderr
    assert not out.exists()


def test_merge_refusal_is_one_line(tmp_path, capsys):
    assert main(["merge", str(tmp_path / "m"), str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing: no such run directory" in err
