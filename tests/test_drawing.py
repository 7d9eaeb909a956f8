"""drawing.Drawer: every call made once, by this process and a child process at once; the
child's errors raised here; calls the child cannot load or dies in made here."""

import os

import numpy as np
import pytest

from wpn_jax import drawing

# Each call is Python source run by exec (a builtin, so the child can load it): it
# writes the pid of the process that made it to its own file, then waits until two
# processes have made calls, so that neither can make them all before the other starts.
_MADE = """
import os, pathlib, time
out = pathlib.Path({out!r})
(out / "{name}").write_text(str(os.getpid()))
deadline = time.monotonic() + 60
while len({{p.read_text() for p in out.iterdir()}}) < 2 and time.monotonic() < deadline:
    time.sleep(0.01)
"""


def _made(tmp_path, name):
    return _MADE.format(out=str(tmp_path), name=name)


def _makers(tmp_path) -> dict[str, int]:
    return {p.name: int(p.read_text()) for p in tmp_path.iterdir()}


def _waits_for(path) -> str:
    """Source of a call that waits (up to 60 s) until ``path`` exists."""
    return ("import pathlib, time\n"
            "deadline = time.monotonic() + 60\n"
            f"while not pathlib.Path({str(path)!r}).exists() and time.monotonic() < deadline:\n"
            "    time.sleep(0.01)")


def test_every_call_is_made_once_by_this_process_and_the_child(tmp_path):
    with drawing.Drawer(processes=2) as drawer:
        for k in range(8):
            drawer.submit(exec, _made(tmp_path, f"call{k}"))
    makers = _makers(tmp_path)
    assert sorted(makers) == [f"call{k}" for k in range(8)]
    assert os.getpid() in makers.values() and len(set(makers.values())) == 2
    assert drawer._child.returncode == 0  # ended when the block was left


def test_one_core_makes_every_call_here(tmp_path):
    calls = []
    with drawing.Drawer(processes=1) as drawer:
        for k in range(3):
            drawer.submit(calls.append, k)
    assert sorted(calls) == [0, 1, 2] and drawer._child is None


def _append_here(calls, k, payload=None):
    calls.append((os.getpid(), k))


def test_calls_the_child_cannot_load_are_made_here(tmp_path):
    # The child meets a test module's function first (it cannot import it there), with
    # 800 kB of arguments behind it in the pipe; then a call it can load, which this
    # process's first call waits for. A lambda does not pickle at all.
    calls = []  # a list of this process: it fills only if the calls are made here
    ran = tmp_path / "ran"
    with drawing.Drawer(processes=2) as drawer:
        drawer.submit(_append_here, calls, 0, np.zeros(100_000))
        drawer.submit(lambda: calls.append((os.getpid(), 1)))
        drawer.submit(exec, f"import os; open({str(ran)!r}, 'x').write(str(os.getpid()))")
        drawer.submit(exec, _waits_for(ran))
    assert sorted(calls) == [(os.getpid(), 0), (os.getpid(), 1)]
    assert int(ran.read_text()) != os.getpid()  # the child read the call after, whole


def test_an_error_in_the_child_is_raised_here_with_its_traceback(tmp_path):
    raising = _made(tmp_path, "raising") + "\nraise ValueError('no such figure')"
    with pytest.raises(ValueError, match="no such figure") as caught:
        with drawing.Drawer(processes=2) as drawer:
            drawer.submit(exec, raising)  # the front: the child's
            for k in range(3):
                drawer.submit(exec, _made(tmp_path, f"call{k}"))
    notes = "".join(getattr(caught.value, "__notes__", []))
    assert "in the drawing process" in notes and "Traceback" in notes
    assert _makers(tmp_path)["raising"] != os.getpid()
    assert len(_makers(tmp_path)) == 4  # the other calls were made


def test_an_error_here_stops_the_child_and_makes_no_more_calls(tmp_path):
    with pytest.raises(RuntimeError, match="here"):
        with drawing.Drawer(processes=2) as drawer:
            for k in range(3):
                drawer.submit(exec, f"open({str(tmp_path / str(k))!r}, 'w').close()")
            raise RuntimeError("here")
    assert drawer._child is None or drawer._child.returncode is not None
    assert len(list(tmp_path.iterdir())) <= 1  # at most the one the child had started


def _taken_and_waited(tmp_path, in_the_child: str):
    """Two calls: the first, where a child makes it, says it took it and runs
    ``in_the_child``; where this process makes it, it writes its pid. The second, this
    process's first, waits until the child took the first."""
    taken, made = tmp_path / "taken", tmp_path / "made"
    first = ("import os, pathlib, signal, time\n"
             f"if os.getpid() != {os.getpid()}:\n"
             f"    pathlib.Path({str(taken)!r}).touch()\n"
             f"    {in_the_child}\n"
             f"pathlib.Path({str(made)!r}).write_text(str(os.getpid()))")
    return first, _waits_for(taken), taken, made


@pytest.mark.parametrize("in_the_child", ["os.kill(os.getpid(), signal.SIGKILL)",
                                          "time.sleep(3600)"], ids=["dies", "hangs"])
def test_a_call_the_child_dies_or_hangs_in_is_made_here(tmp_path, monkeypatch, in_the_child):
    monkeypatch.setattr(drawing, "ANSWER_TIMEOUT_S", 1.0)
    first, waits, taken, made = _taken_and_waited(tmp_path, in_the_child)
    with drawing.Drawer(processes=2) as drawer:
        drawer.submit(exec, first)
        drawer.submit(exec, waits)
    assert taken.exists() and int(made.read_text()) == os.getpid()
    assert drawer._child.returncode == -9  # killed: by itself, or as hung
