"""Imported first by the worker pools' fork server (:data:`workbench.parallel.PRELOAD`).

CPython's fork server ignores SIGINT only once its preload is imported (about 1 s of numpy, SciPy
and OpenCV), so a Ctrl-C in a command's first second killed the server with a traceback on the
terminal. This module is imported before the heavy ones and ignores SIGINT at once: Ctrl-C belongs
to the parent, which stops the pool and writes its checkpoint. It has no other use.
"""

import signal

signal.signal(signal.SIGINT, signal.SIG_IGN)
# the parent blocks both while it starts the server (workbench.parallel._stop_signals_deferred), so a
# Ctrl-C cannot reach the interpreter before the line above; the workers forked later need SIGTERM
signal.pthread_sigmask(signal.SIG_UNBLOCK, (signal.SIGINT, signal.SIGTERM))
