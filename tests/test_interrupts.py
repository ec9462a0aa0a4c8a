import signal
import sys

import pytest

from wbvs_lightning.interrupts import interrupts_held

SWALLOWING_MODULE = """
import signal
try:  # as trimesh loads its optional libraries
    signal.raise_signal(signal.SIGINT)
    loaded_whole = True
except BaseException:
    loaded_whole = False
"""


@pytest.fixture(autouse=True)
def ctrl_c_as_in_a_terminal():
    """Python's own Ctrl-C handler, as a terminal's process has: one started as a background job
    (``nohup ... &``) inherits Ctrl-C ignored, which ``interrupts_held`` rightly leaves so."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


@pytest.fixture
def swallowing_module(tmp_path, monkeypatch):
    name = f"swallowing_{tmp_path.name}"
    (tmp_path / f"{name}.py").write_text(SWALLOWING_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield name
    sys.modules.pop(name, None)


def test_a_ctrl_c_during_an_import_that_swallows_it_is_delivered_once_the_import_is_whole(
    swallowing_module,
):
    with pytest.raises(KeyboardInterrupt), interrupts_held():
        __import__(swallowing_module)
    assert sys.modules[swallowing_module].loaded_whole
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_without_the_hold_the_module_swallows_the_ctrl_c_and_is_left_half_loaded(
    swallowing_module,
):
    __import__(swallowing_module)  # no KeyboardInterrupt reaches the caller
    assert not sys.modules[swallowing_module].loaded_whole


def test_a_ctrl_c_held_where_it_was_ignored_stays_ignored(swallowing_module):
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with interrupts_held():
            assert __import__(swallowing_module).loaded_whole
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_block_without_a_ctrl_c_runs_through_and_restores_the_handler():
    with interrupts_held():
        assert signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
