"""Work handed to the second thread, or kept on the calling thread."""

import os
import threading

import pytest

from hlle_uv import execution
from hlle_uv.execution import Executor, default_executor


def _where():
    return threading.current_thread().name


def _fails():
    raise ValueError("inside")


def test_small_work_stays_on_the_calling_thread_and_big_work_moves():
    executor = Executor.two_threads()
    assert executor.maybe(False, _where).result() == threading.current_thread().name
    assert executor.maybe(True, _where).result().startswith("hlle_uv")
    assert executor.submit(_where).result().startswith("hlle_uv")


def test_a_serial_executor_keeps_everything_on_the_calling_thread():
    executor = Executor.serial()
    assert executor.is_serial and not Executor.two_threads().is_serial
    assert executor.submit(_where).result() == threading.current_thread().name
    assert executor.maybe(True, _where).result() == threading.current_thread().name


@pytest.mark.parametrize("executor", [Executor.serial(), Executor.two_threads()],
                         ids=["serial", "two_threads"])
@pytest.mark.parametrize("parallel", [False, True])
def test_errors_come_out_of_result_either_way(executor, parallel):
    future = executor.maybe(parallel, _fails)
    with pytest.raises(ValueError, match="inside"):
        future.result()
    with pytest.raises(ValueError, match="inside"):
        executor.submit(_fails).result()


def test_one_second_thread_takes_the_work_in_turn():
    executor = Executor.two_threads()
    names = {executor.submit(_where).result() for _ in range(5)}
    assert len(names) == 1


def test_the_default_executor_is_shared():
    assert default_executor() is default_executor()
    assert not default_executor().is_serial


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_a_forked_child_gets_a_second_thread_of_its_own():
    executor = Executor.two_threads()
    assert executor.submit(_where).result().startswith("hlle_uv")  # the parent's thread
    pid = os.fork()
    if pid == 0:  # the child inherits the pool without its thread
        ok = False
        try:
            ok = executor.submit(_where).result(timeout=30).startswith("hlle_uv")
        finally:
            os._exit(0 if ok else 1)
    _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0


@pytest.mark.parametrize("refine", ["none", "isometric"])
def test_unwrap_gives_the_same_bits_on_one_thread_as_on_two(refine, monkeypatch):
    """Every hand-off of the check, the extension and the metrics taken
    (thresholds lowered, the extension solved iteratively): the serial
    executor's map and metrics equal the two threads' to the bit."""
    import numpy as np

    import hlle_uv
    from hlle_uv import synthetic, tolerances

    monkeypatch.setattr(execution, "PARALLEL_CHECK_MIN_FACES", 1)
    monkeypatch.setattr(tolerances, "DIRECT_EXTENSION_LIMIT", 0)
    vertices, faces, _ = synthetic.swiss_roll_with_hole()
    handed = []
    submit = Executor.submit

    def counting(self, fn, *args, **kwargs):
        handed.append((self.is_serial, getattr(fn, "__name__", "")))
        return submit(self, fn, *args, **kwargs)

    monkeypatch.setattr(Executor, "submit", counting)
    runs = {}
    for executor in (Executor.serial(), Executor.two_threads()):
        handed.clear()
        runs[executor.is_serial] = hlle_uv.unwrap(vertices, faces, samples=400, refine=refine,
                                                  executor=executor)
        names = {name for serial, name in handed if serial == executor.is_serial}
        assert {"connected_components", "nonmanifold_vertices", "full_hessian",
                "extension_setup", "coverage_counts", "branch_vertices"} <= names
    serial, threaded = runs[True], runs[False]
    assert serial.uv.tobytes() == threaded.uv.tobytes()
    assert np.array_equal(serial.samples, threaded.samples)
    assert serial.eigenvalues.tobytes() == threaded.eigenvalues.tobytes()
    without_seconds = [{k: v for k, v in r.metrics.items() if k != "seconds"}
                       for r in (serial, threaded)]
    assert without_seconds[0] == without_seconds[1]
