"""Local worker processes that end with the process that started them (``asmwarp bench``'s
pool): a worker of a killed run would otherwise live on, idle, holding its memory and any GPU
context."""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading

PR_SET_PDEATHSIG = 1
"""Linux prctl(2) option: the signal this process gets when the thread that started it ends
(<linux/prctl.h>)."""
ORPHAN_EXIT_STATUS = 1
"""Exit status of a worker that ends because its parent died (nobody is left to read it)."""


def set_parent_death_signal() -> bool:
    """Ask Linux to send this process SIGKILL when its parent dies; False where that fails."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, ctypes.c_ulong(signal.SIGKILL), ctypes.c_ulong(0), ctypes.c_ulong(0),
                          ctypes.c_ulong(0)) == 0
    except (OSError, AttributeError):  # no libc, or no prctl in it
        return False


def exit_when_parent_ends(parent: multiprocessing.process.BaseProcess) -> None:
    """Block until ``parent`` ends, then end this process at once (no cleanup: the run is gone)."""
    parent.join()
    os._exit(ORPHAN_EXIT_STATUS)


def die_with_parent(parent_pid: int, death_signal: bool = True) -> None:
    """Initializer of a local worker: make it end when the bench process that started it dies.

    A worker of a killed run would otherwise live on, idle, holding its memory and any GPU
    context, since nothing of a SIGKILLed parent tells it to stop. Two mechanisms, either
    enough on its own:

    * Linux (``death_signal``): prctl(PR_SET_PDEATHSIG, SIGKILL), delivered by the kernel even
      while the worker is inside a long native call. The signal follows the *thread* that
      started the worker; the pool starts its workers from the thread that submits the tasks,
      which lives as long as the run. A parent that died before the call (between the spawn and
      here, while the worker imported its modules) is caught by comparing ``os.getppid()`` with
      ``parent_pid``: the orphan has been handed to another process.
    * Everywhere: a daemon thread that waits on multiprocessing's parent sentinel (a pipe whose
      other end only the parent holds, on Windows the parent's process handle), which becomes
      ready when the parent ends, and then exits the process.

    Args:
        parent_pid: ``os.getpid()`` of the process that made the pool.
        death_signal: arm the Linux signal (off only to test the portable mechanism alone).
    """
    if death_signal and sys.platform.startswith("linux"):
        set_parent_death_signal()
    if os.name == "posix" and os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(ORPHAN_EXIT_STATUS)
    parent = multiprocessing.parent_process()
    if parent is not None:
        threading.Thread(target=exit_when_parent_ends, args=(parent,), name="asmwarp-parent-watch",
                         daemon=True).start()
