"""Work handed to the second core, or kept on the calling thread."""

import threading

import pytest

from hlle_uv.execution import on_second_core


def _where():
    return threading.current_thread().name


def _fails():
    raise ValueError("inside")


def test_small_work_stays_on_the_calling_thread_and_big_work_moves():
    assert on_second_core(False, _where).result() == threading.current_thread().name
    assert on_second_core(True, _where).result().startswith("hlle_uv")


@pytest.mark.parametrize("parallel", [False, True])
def test_errors_come_out_of_result_either_way(parallel):
    future = on_second_core(parallel, _fails)
    with pytest.raises(ValueError, match="inside"):
        future.result()
