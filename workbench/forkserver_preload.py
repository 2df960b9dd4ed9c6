"""Imported first by the worker pools' fork server (:data:`workbench.parallel.PRELOAD`).

CPython's fork server ignores SIGINT only once its preload is imported (about 1 s of numpy, SciPy
and OpenCV), so a Ctrl-C in a command's first second killed the server with a traceback on the
terminal. This module is imported before the heavy ones and ignores SIGINT at once: Ctrl-C belongs
to the parent, which stops the pool and writes its checkpoint. It has no other use.
"""

import signal

signal.signal(signal.SIGINT, signal.SIG_IGN)
