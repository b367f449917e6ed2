"""How the fclib benchmarks repeat a timed solve (stdlib only: also run by Debian's Python for
Siconos, in benchmarks/siconos_nsgs.py)."""

MIN_SECONDS = 0.05  # short solves are repeated until their runs fill this, for stable medians
MAX_RUNS = 2000


def repeated_times(run, repeats):
    """Seconds returned by `repeats` calls of run() (each times its own solve), or by as many as
    fill MIN_SECONDS, at most MAX_RUNS."""
    times = []
    runs = repeats
    while len(times) < runs:
        times.append(run())
        if len(times) == 1:
            runs = max(repeats, min(MAX_RUNS, int(MIN_SECONDS / max(times[0], 1e-9))))
    return times
