"""Imported by the batch's forkserver, never by a main process: Ctrl-C is ignored.

The forkserver of :mod:`demo_gen.batch` imports this module before it serves
(:func:`multiprocessing.set_forkserver_preload`); the episode processes it forks
inherit its SIGINT disposition, so they ignore a terminal's Ctrl-C from their
first instruction (the main process stops them), and none prints a traceback of
an interrupted start-up.
"""

import signal

signal.signal(signal.SIGINT, signal.SIG_IGN)
