"""Comparing runs across backends and machines."""


def numbers(run):
    """A run's result without what depends on the machine (times, host)."""
    if isinstance(run, dict):
        return {k: numbers(v) for k, v in run.items() if "seconds" not in k and k != "host"}
    if isinstance(run, list):
        return [numbers(v) for v in run]
    return run
