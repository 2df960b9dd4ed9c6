"""Worker pools (workbench.parallel): workers start clean whatever the parent's threads hold, with
one BLAS/OpenCV thread each, and leave the parent's own OpenCV thread count alone."""

from __future__ import annotations

import os
import threading

import cv2

from workbench.parallel import WorkerPool

#: held by the test's main thread while another thread starts a pool, as the TUI's event loop (or
#: the Live tab's reader inside OpenCV) holds its locks while the Sessions tab's worker thread runs
HELD = threading.Lock()


def _take_the_lock(_: int) -> bool:
    """In a worker: can this module's lock be taken? (bounded: a forked copy of a held lock never frees)"""
    got = HELD.acquire(timeout=10)
    if got:
        HELD.release()
    return got


def _worker_setup(_: int) -> tuple[int, int, str]:
    import time
    time.sleep(0.3)  # both workers take a job
    return os.getpid(), cv2.getNumThreads(), os.environ.get("OPENBLAS_NUM_THREADS", "")


def _in_thread(job, timeout_s: float = 120) -> list:
    out: list = []
    thread = threading.Thread(target=lambda: out.extend(job()), daemon=True)
    thread.start()
    thread.join(timeout_s)
    assert not thread.is_alive(), f"the pool had not finished after {timeout_s} s"
    return out


def test_a_pool_started_from_a_thread_does_not_inherit_a_lock_another_thread_holds():
    """The case the fork start method failed: a worker forked from the pool's thread inherited HELD
    locked by a thread that does not exist in the child, and waited for it forever."""
    def run():
        with WorkerPool(2) as pool:
            return list(pool.imap(_take_the_lock, range(4)))

    with HELD:
        assert _in_thread(run) == [True] * 4


def test_workers_run_one_opencv_thread_and_the_parent_keeps_its_own():
    before = cv2.getNumThreads()
    with WorkerPool(2) as pool:
        during = cv2.getNumThreads()
        setups = list(pool.imap(_worker_setup, range(2)))
    assert during == before == cv2.getNumThreads()
    assert len({pid for pid, _, _ in setups}) == 2 and os.getpid() not in {pid for pid, _, _ in setups}
    assert all(threads == 1 and blas == "1" for _, threads, blas in setups), setups


_CTRL_C_AT_EXIT = """
import os, signal, threading
from multiprocessing import forkserver
from workbench.parallel import WorkerPool, _stop_fork_server_at_exit

if __name__ == "__main__":
    with WorkerPool(2) as pool:
        assert list(pool.imap(abs, [-1, -2, -3])) == [1, 2, 3]
    server = forkserver._forkserver._forkserver_pid
    os.kill(server, signal.SIGSTOP)  # a server slow to go, so the Ctrl-C lands during the wait
    threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT)).start()
    _stop_fork_server_at_exit()
    try:
        os.kill(server, 0)
        print("server left behind")
    except ProcessLookupError:
        print("server reaped")
"""


def test_ctrl_c_while_the_fork_server_stops_at_exit_leaves_no_traceback_and_no_server(tmp_path):
    """A SIGINT landing as a finished run exits (the fork server's short wait) printed
    'Exception ignored in atexit callback ... KeyboardInterrupt' (seen in the fault-injection test)."""
    import subprocess
    import sys

    script = tmp_path / "ctrl_c_at_exit.py"
    script.write_text(_CTRL_C_AT_EXIT)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    assert done.stdout.strip() == "server reaped"


def test_a_script_without_a_main_guard_is_told_the_fix(tmp_path):
    """Workers re-run a script's top level (fork server / spawn); a script without the guard then
    starts pools inside them and the pool broke with only 'terminated abruptly'."""
    import subprocess
    import sys

    script = tmp_path / "noguard.py"
    script.write_text("from workbench.parallel import WorkerPool\n"
                      "with WorkerPool(2) as pool:\n    print(list(pool.imap(abs, [-1, -2])))\n")
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert done.returncode != 0
    # the workers' own failures and multiprocessing's resource tracker also write to stderr
    told = [line for line in done.stderr.splitlines()
            if line.startswith(f"workbench.errors.UserError: {script}: the worker processes could not start")]
    assert told and all('if __name__ == "__main__":' in line for line in told), done.stderr


_POOL_IN_A_TEXTUAL_APP = """
from textual.app import App
from workbench.parallel import WorkerPool

class PoolApp(App):
    def on_mount(self) -> None:
        import sys
        self.stderr_fileno = sys.stderr.fileno()
        with WorkerPool(2) as pool:
            self.squares = list(pool.imap(abs, [-1, -2, -3]))
        self.exit()

async def main():
    app = PoolApp()
    async with app.run_test():
        pass
    print(app.stderr_fileno, app.squares)

if __name__ == "__main__":
    import asyncio
    asyncio.run(main())
"""


def test_the_first_pool_of_a_textual_app_starts(tmp_path):
    """Inside a Textual app sys.stderr's fileno() is -1; multiprocessing's resource tracker, started
    by a process's first pool, passed it to its child and the TUI's first run failed with 'bad
    value(s) in fds_to_keep' (a fresh process: the test suite's own process has its tracker)."""
    import subprocess
    import sys

    script = tmp_path / "pool_in_app.py"
    script.write_text(_POOL_IN_A_TEXTUAL_APP)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[-2] == "-1 [1, 2, 3]", done.stdout
