"""make-episodes and servo as real processes: two writers of one file, and Ctrl-C at random
moments (the exit status, the one line, and what is left on disk)."""

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wbvs_lightning.servo.episodes import load_episodes

ROOT = Path(__file__).resolve().parents[2]
ALL_KINDS = "light,distractors,occluder,noise,intrinsics"


def command(*arguments: str) -> list[str]:
    return [sys.executable, "-m", "wbvs_lightning", *arguments]


def interruptible() -> None:  # a shell's background job inherits SIGINT ignored
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(arguments: list[str]) -> subprocess.Popen:
    environment = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(
        arguments, stderr=subprocess.PIPE, text=True, env=environment, cwd=ROOT,
        preexec_fn=interruptible,
    )  # fmt: skip


def small_base(tmp_path: Path, count: int = 2) -> Path:
    """The first ``count`` episodes of the shipped ``ycb6.json``."""
    content = json.loads((ROOT / "wbvs_lightning/servo/episodes/ycb6.json").read_text())
    content["episodes"] = content["episodes"][:count]
    path = tmp_path / "base.json"
    path.write_text(json.dumps(content))
    return path


def wait_for(condition, process: subprocess.Popen, what: str) -> None:
    deadline = time.monotonic() + 120
    while not condition():
        assert process.poll() is None and time.monotonic() < deadline, what
        time.sleep(0.05)


@pytest.mark.slow
def test_two_writers_of_one_episodes_file_one_refuses_and_the_file_is_whole(tmp_path):
    out = tmp_path / "e.json"
    arguments = command(
        "make-episodes", "--out", str(out), "--base", str(small_base(tmp_path)),
        "--perturb", ALL_KINDS,
    )  # fmt: skip
    first = start(arguments)
    lock = tmp_path / ".e.json.lock"
    wait_for(lambda: lock.is_file() and lock.read_text() == str(first.pid), first, "the lock")
    first.send_signal(signal.SIGSTOP)  # held while it writes, however fast this machine is
    second = subprocess.run(arguments, capture_output=True, text=True, cwd=ROOT)
    first.send_signal(signal.SIGCONT)
    _, first_stderr = first.communicate(timeout=300)
    assert second.returncode == 2
    assert second.stderr.strip().splitlines() == [
        f"error: the episodes file {out} is in use by process {first.pid}: wait for it to "
        "finish, or pass another --out"
    ]
    assert first.returncode == 0, first_stderr
    episodes, _ = load_episodes(out, None)
    assert [e.kinds for e in episodes] == ["light", "distractors"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".e.json.lock", "base.json", "e.json"]


def ctrl_c_at_random_moments(arguments: list[str], moments: list[float]) -> list[tuple]:
    """Each run of ``arguments`` interrupted ``moment`` seconds after its start: (exit status,
    its last line on stderr)."""
    outcomes = []
    for moment in moments:
        process = start(arguments)
        time.sleep(moment)
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=120)
        outcomes.append((process.returncode, (stderr.strip().splitlines() or [""])[-1]))
    return outcomes


@pytest.mark.slow
def test_ctrl_c_at_any_moment_of_a_perturbed_make_episodes_exits_130_leaving_no_part(tmp_path):
    out = tmp_path / "e.json"
    arguments = command(
        "make-episodes", "--out", str(out), "--base", str(small_base(tmp_path)),
        "--perturb", ALL_KINDS, "--overwrite",
    )  # fmt: skip
    rng = random.Random(4)
    moments = [rng.uniform(0.5, 12.0) for _ in range(3)] + [0.5, 20.0]
    for code, line in ctrl_c_at_random_moments(arguments, moments):
        assert code in (0, 130), (code, line)
        if code == 130:
            assert line.startswith("interrupted: "), line
        if out.exists():  # whole or absent, never half-written
            assert len(load_episodes(out, None)[0]) == 2
        assert not [p for p in tmp_path.iterdir() if "partial" in p.name]


@pytest.mark.slow
def test_ctrl_c_at_any_moment_of_a_servo_run_among_distractors_exits_130(tmp_path):
    content = json.loads((ROOT / "wbvs_lightning/servo/episodes/ycb6_perturbed.json").read_text())
    among = [e for e in content["episodes"] if "distractors" in e["perturbation"]["kinds"]]
    content["episodes"] = among[:3]
    episodes = tmp_path / "distractors.json"
    episodes.write_text(json.dumps(content))
    out = tmp_path / "run"
    arguments = command(
        "servo", "--controller", "oracle", "--episodes", str(episodes), "--out", str(out),
        "--wrist_image_size", "96",
    )  # fmt: skip
    rng = random.Random(5)
    moments = [rng.uniform(0.5, 12.0) for _ in range(3)] + [0.5]
    for code, line in ctrl_c_at_random_moments(arguments, moments):
        assert code in (0, 130), (code, line)
        if code == 130:
            assert line.startswith("interrupted: "), line
