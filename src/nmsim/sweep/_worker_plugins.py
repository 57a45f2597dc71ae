"""Dask worker plugins of the local cluster (imported only when one starts)."""

from __future__ import annotations

import signal
import threading

from distributed.diagnostics.plugin import WorkerPlugin


class IgnoreSigint(WorkerPlugin):
    """Ctrl-C is the client's to handle: a worker of our local cluster ignores
    SIGINT, which a terminal sends to the whole process group, so that it does
    not print a traceback while the client closes the cluster."""

    def setup(self, worker):
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
