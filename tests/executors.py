"""An executor for tests of the parallel paths (sweep, atlas, batch) without processes."""

from concurrent.futures import Executor, Future


class InlineExecutor(Executor):
    """Runs each submitted call at once; ``calls`` keeps the positional arguments of each (what would
    travel to a worker), one entry per chunk submitted."""

    def __init__(self):
        self.calls = []

    def submit(self, fn, *args, **kwargs):
        self.calls.append(args)
        fut = Future()
        fut.set_result(fn(*args, **kwargs))
        return fut
