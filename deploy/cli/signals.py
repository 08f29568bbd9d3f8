"""How a `lanebus` process takes signals: SIGTERM and SIGINT end it the way Ctrl-C does, SIGUSR1 and a native
crash write every thread's stack to its log."""

from __future__ import annotations

import faulthandler
import signal

__all__ = ["sigterm_as_interrupt", "ctrl_c_interrupts"]


def sigterm_as_interrupt() -> None:
    """SIGTERM ends a role the way Ctrl-C does (it finishes its files); SIGUSR1 writes every
    thread's stack to its log, for a role that seems stuck (`kill -USR1 <pid>`); a crash in native
    code (SIGSEGV, SIGABRT, SIGBUS, SIGFPE, SIGILL) writes them there too before the process dies."""
    def handler(signum, frame):
        # once: a killed launcher's threads each send the parent-death SIGTERM as they die (the kernel hands
        # the child to the next thread, then signals again), and a second KeyboardInterrupt would cut the
        # clean shutdown the first one started (measured: four in one recorder, the last inside its fsync)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, handler)
    faulthandler.enable(all_threads=True)
    faulthandler.register(signal.SIGUSR1, all_threads=True)


def ctrl_c_interrupts() -> None:
    """SIGINT raises KeyboardInterrupt even where it came ignored: a shell without job control starts a
    background job (``lanebus train ... &`` in a script, a CI step) with SIGINT ignored, and Python then
    installs no handler of its own, so ``kill -INT`` did nothing (a run given SIGINT that way trained on)."""
    try:
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
            signal.signal(signal.SIGINT, signal.default_int_handler)
    except ValueError:  # not the main thread (main() called from a thread): leave the process's handlers alone
        pass
