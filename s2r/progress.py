"""Progress bars (tqdm) on a terminal; nothing when output goes to a file or a pipe (CI logs, tests)."""

from tqdm import tqdm as _tqdm


def tqdm(*args, **kwargs):
    kwargs.setdefault("disable", None)  # None: tqdm turns itself off when stderr is not a TTY
    kwargs.setdefault("dynamic_ncols", True)
    return _tqdm(*args, **kwargs)
