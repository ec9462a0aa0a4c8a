"""bench-bank: the build time of a fit's banks with each worker count, and the same banks."""

from pathlib import Path

import pytest

from wbvs_lightning.cli import main
from wbvs_lightning.data import workers as workers_module

ROOT = Path(__file__).resolve().parents[2]
MAIN = str(ROOT / "sweeps" / "centering.yaml")
TINY = str(ROOT / "tests" / "fixtures" / "tiny.yaml")


def test_one_and_two_workers_are_timed_and_build_the_same_banks(capsys, monkeypatch):
    monkeypatch.setattr(workers_module, "CHUNK", 2)
    monkeypatch.setattr(workers_module, "IMAGES_PER_WORKER", 2)
    main(["bench-bank", "--workers", "1", "2", "--", "-c", MAIN, "-c", TINY])
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("workers=")]
    assert [line.split()[0] for line in lines] == ["workers=1", "workers=2"]
    assert len({tuple(line.split()[-2:]) for line in lines}) == 1  # the same digests


def test_bench_bank_without_a_fit_or_with_no_workers_is_a_one_line_error(capsys):
    for argv, message in [
        (["bench-bank"], "needs the fit's arguments after --"),
        (["bench-bank", "--workers", "0", "--", "-c", MAIN], "at least 1"),
    ]:
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 2
        assert message in capsys.readouterr().err
